"""The loop the runtime runs, as a linear system with several time-varying delays.

From a gain file and a law, ``loop_model`` builds

    z[k+1] = A0 z[k] + sum_j B_j C_j z[k - tau_j(k)],   tau_j(k) in [lo_j, hi_j],

with z = [x (plant, n); xhat (the filter (16), n); w (integrator, q); u[k-1..k-H] (law B/C
at a fixed horizon H = max(H_hat, L) only, m H)] and u[k] = Fu z[k] (r = 0; the reference
enters affinely and does not change stability). Every matrix comes from a runtime
``Controller`` built on the gain file: the filter's fused product [Ad - K C | Bd | K]
(``KalmanEstimator.fused_matrix``), the law's [F0 | H0 | G] (``Controller.law_matrix``), F1,
the tracked rows, Ad^i and Ad^i Bd of (19); the tests step the runtime Controller against
this model (``run_runtime_loop``).

Delay channels (j), each a signal v_j = C_j z delayed and fed in through B_j:
- ``y<i>`` (one per node i): the rows of C node i owns, held by eq. (3) (newest sample wins):
  tau = k - (sample of the held packet) = the sensor-to-controller age; they enter the filter
  (K's columns) and, for the tracked row, the integrator (w[k+1] = w[k] + r - y_track).
- ``u_plant``: the command acting on the plant, u[k - tau] with tau = L + (k - L) - (index of the
  command the plant node holds at k - L): the controller-to-actuator age plus the constant L.
- ``u_filter``: the input the filter (16) models, u[k - kd(k)], kd = L + floor(rtt_1[k] / 2)
  (the Controller's "auto" kalman_input_delay; rtt_1 the echo age of node 0, eq. (3)), or a
  constant kd (lo = hi; kd = 0 folds into A0).

Network terms -> delay bands (``channel_bands``), the simulator's split rules
(``sim.simulate.LinkDelays.from_samples``): a link's round trip q [samples] (eq. (2), ceil) is
split d_ca = floor(q/2) down and d_sc1 = q - d_ca up on link 1; on link 2 d_sc2 = q (split
"uplink", the default) or q - floor(q/2) ("half"). If every packet's round trip on link i lies
in [a_i, b_i] and none is lost, hold-last (3) keeps every age in the band of the packets'
one-way delays, so: y0 in [ceil(a1/2), ceil(b1/2)], u_plant in L + [floor(a1/2), floor(b1/2)],
the echo age rtt_1 = (y0 age) + 1 + (command age) in [a1 + 1, b1 + 1], hence u_filter in
L + [floor((a1+1)/2), floor((b1+1)/2)]; y1 in [a2, b2] (uplink). A lost packet lets an age grow
past its band: such ticks are outside the certified region.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..runtime.controller import Arrival, Controller
from ..runtime.lawt import ActuatorBuffer
from ..runtime.predictor import ConstantPredictor

MODELED_LAWS = ("A", "B", "C", "T")


@dataclass(frozen=True)
class DelayChannel:
    """One delayed signal: v = C z (r, nz) enters z[k+1] through B (nz, r) with delay in
    [lo, hi] samples."""

    name: str
    B: np.ndarray
    C: np.ndarray
    lo: int = 0
    hi: int = 0

    def with_band(self, lo: int, hi: int) -> DelayChannel:
        return DelayChannel(self.name, self.B, self.C, int(lo), int(hi))


@dataclass
class LoopModel:
    """z[k+1] = A0 z[k] + sum_j B_j C_j z[k - tau_j(k)]; u[k] = Fu z[k]; ``parts`` names the
    slices of z (x, xhat, w, ubuf)."""

    law: str
    A0: np.ndarray
    channels: list[DelayChannel]
    Fu: np.ndarray
    parts: dict[str, slice]
    horizon: int = 0
    kalman_input_delay: int | str = "auto"
    facts: dict = field(default_factory=dict)

    @property
    def nz(self) -> int:
        return self.A0.shape[0]

    def channel(self, name: str) -> DelayChannel:
        return next(c for c in self.channels if c.name == name)

    def with_bands(self, bands: dict[str, tuple[int, int]]) -> LoopModel:
        """A copy whose channels carry the given [lo, hi] per channel name."""
        ch = [c.with_band(*bands[c.name]) if c.name in bands else c for c in self.channels]
        return LoopModel(self.law, self.A0, ch, self.Fu, self.parts, self.horizon,
                         self.kalman_input_delay, dict(self.facts))

    def simulate(self, taus: dict[str, np.ndarray], steps: int,
                 disturbance: np.ndarray | None = None) -> np.ndarray:
        """Trajectory Z (steps + 1, nz) from z[t] = 0 for t <= 0, with per-tick delays
        ``taus[name][k]`` (any non-negative int; a delay reaching before 0 reads 0) and a plant
        disturbance d[k] (steps, n) added to x[k+1]."""
        nz = self.nz
        Z = np.zeros((steps + 1, nz))
        xs = self.parts["x"]
        for k in range(steps):
            zn = self.A0 @ Z[k]
            for c in self.channels:
                t = k - int(taus[c.name][k])
                if t >= 0:
                    zn = zn + c.B @ (c.C @ Z[t])
            if disturbance is not None:
                zn[xs] += disturbance[k]
            Z[k + 1] = zn
        return Z


def loop_model(gains, law: str = "A", *, horizon: int | None = None,
               node_rows: Sequence[Sequence[int]] | None = None,
               kalman_input_delay: int | str = "auto",
               lags: tuple[int, int] | None = None) -> LoopModel:
    """The running loop of ``law`` (A, or B/C at a fixed ``horizon`` H >= 1) for a GainSet.

    Built from a runtime ``Controller`` on ``gains`` (the same matrices, products and tracked
    rows the runtime uses; module docstring). Channel bands are left at [0, 0]: set them with
    ``LoopModel.with_bands`` / ``channel_bands``. Law T (``lags`` = (La, Ls), default the
    Controller's): ``law_t_model``, an LTI system with no delay channel.
    """
    law = law.upper()
    if law not in MODELED_LAWS:
        raise ValueError(f"the running-loop model covers laws {MODELED_LAWS}, not {law!r}")
    preds = []
    if law in ("B", "C"):
        if horizon is None or int(horizon) < 1:
            raise ValueError(f"law {law} is modeled at a fixed horizon H >= 1")
        nn = len(node_rows) if node_rows is not None else np.atleast_2d(gains.C).shape[0]
        preds = [ConstantPredictor(int(horizon)) for _ in range(nn)]
    if law == "T":
        la, ls = (None, None) if lags is None else (int(lags[0]), int(lags[1]))
        return law_t_model(Controller(gains, (), "T", node_rows=node_rows, lag_actuator=la,
                                      lag_sensor=ls))
    ctrl = Controller(gains, preds, law, node_rows=node_rows,
                      kalman_input_delay=kalman_input_delay)
    return model_from_controller(ctrl, horizon=int(horizon or 0))


def law_t_model(ctrl: Controller) -> LoopModel:
    """Law T's running loop z[k+1] = A0 z[k] (no delay channel: every delay sequence with
    command delays <= La and measurement delays <= Ls gives this one system).

    z = [x[k] (n); xhat (n, the filter (16) before tick k's fusion: xhat[k-Ls|k-Ls-1]); w (q);
    u[k-1], ..., u[k-M] (m M, M = Ls + La + L); y[k-1], ..., y[k-Ls] (p Ls, the samples in
    flight)]. Per tick (``Controller._fuse_t``): ys = y[k-Ls], nu = ys - C xhat,
    xhat+ = [Ad - K C | Bd | K] [xhat; u[k-Ls-La-L]; ys] (``KalmanEstimator.fused_matrix``),
    x_T = Ad^N xhat+ + sum_{i=1}^{N} Ad^{i-1} Bd u[k-i] (19), N = Ls + La + L - 1,
    u[k] = [F0 | H0 | G] [x_T; 0; F1 x_T + w] (``Controller.law_matrix``, r = 0),
    w+ = w - C_track (x_T + S_N K nu) - nu_track, x+ = Ad x + Bd u[k-La-L].
    """
    if ctrl.law != "T":
        raise ValueError("law_t_model needs a law-T Controller")
    n, m, p, q = ctrl.n, ctrl.m, ctrl.p, ctrl.q
    La, Ls, L, N = ctrl.La, ctrl.Ls, ctrl.L, ctrl.NT
    D = La + L
    M = Ls + D
    nz = 2 * n + q + m * M + p * Ls
    sx, se, sw = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + q)
    sb = slice(2 * n + q, 2 * n + q + m * M)
    sy = slice(sb.stop, nz)

    def sel(start: int, size: int) -> np.ndarray:
        S = np.zeros((size, nz))
        S[:, start:start + size] = np.eye(size)
        return S

    Sx, Se, Sw = sel(0, n), sel(n, n), sel(2 * n, q)
    Su = [None] + [sel(sb.start + (i - 1) * m, m) for i in range(1, M + 1)]   # u[k-i]
    Sy = [None] + [sel(sy.start + (j - 1) * p, p) for j in range(1, Ls + 1)]  # y[k-j]
    ys = ctrl.C @ Sx if Ls == 0 else Sy[Ls]
    nu = ys - ctrl.C @ Se
    Mf = ctrl.est.fused_matrix                 # [Ad - K C | Bd | K]  (16)
    xplus = Mf[:, :n] @ Se + Mf[:, n:n + m] @ Su[M] + Mf[:, n + m:] @ ys
    xT = ctrl.Apow[N] @ xplus
    for i in range(1, N + 1):
        xT = xT + ctrl.ABpow[i - 1] @ Su[i]
    Lw = ctrl.law_matrix                       # [F0 | H0 | G]
    F0, G = Lw[:, :n], Lw[:, n + q:]
    Fu = F0 @ xT + G @ (ctrl.F1 @ xT + Sw)
    wn = Sw - ctrl.C_track @ (xT + ctrl.SK @ nu)
    if ctrl.track_rows is not None:
        wn = wn - nu[ctrl.track_rows]
    A0 = np.zeros((nz, nz))
    A0[sx] = ctrl.Ad @ Sx + ctrl.Bd @ (Su[D] if D >= 1 else Fu)
    A0[se] = xplus
    A0[sw] = wn
    A0[sb.start:sb.start + m] = Fu
    for i in range(1, M):
        A0[sb.start + i * m:sb.start + (i + 1) * m] = Su[i]
    if Ls:
        A0[sy.start:sy.start + p] = ctrl.C @ Sx
        for j in range(1, Ls):
            A0[sy.start + j * p:sy.start + (j + 1) * p] = Sy[j]
    parts = {"x": sx, "xhat": se, "w": sw, "ubuf": sb, "ybuf": sy}
    return LoopModel("T", A0, [], Fu, parts, N, 0,
                     {"n": n, "m": m, "p": p, "q": q, "L": L, "La": La, "Ls": Ls,
                      "node_rows": [list(r) for r in ctrl.node_rows]})


def delay_free_loop(ctrl: Controller) -> np.ndarray:
    """The two-DOF servo loop (12)-(13) with no delay and full state, [x; w] (n + q):
    x+ = (Ad + Bd (F0 + G F1)) x + Bd G w, w+ = w - C_track x (r = 0)."""
    n, q = ctrl.n, ctrl.q
    F0, G = ctrl.F0, ctrl.G
    A = np.zeros((n + q, n + q))
    A[:n, :n] = ctrl.Ad + ctrl.Bd @ (F0 + G @ ctrl.F1)
    A[:n, n:] = ctrl.Bd @ G
    A[n:, :n] = -ctrl.C_track
    A[n:, n:] = np.eye(q)
    return A


def model_from_controller(ctrl: Controller, horizon: int = 0) -> LoopModel:
    """The running-loop model of an existing runtime ``Controller`` (Kalman estimator)."""
    if ctrl.estimator_kind != "kalman":
        raise ValueError("the running-loop model needs the Kalman estimator (16)")
    n, m, p, q = ctrl.n, ctrl.m, ctrl.p, ctrl.q
    H = int(horizon) if ctrl.law in ("B", "C") else 0
    if ctrl.law in ("B", "C"):
        H = min(max(H, ctrl.floor), ctrl.hmax)
    nz = 2 * n + q + m * H
    sx, se, sw = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + q)
    sb = slice(2 * n + q, nz)
    M = ctrl.est.fused_matrix                  # [Ad - K C | Bd | K]  (16)
    AmKC, Bd, K = M[:, :n], M[:, n:n + m], M[:, n + m:]
    Lw = ctrl.law_matrix                       # [F0 | H0 | G]
    F0, G = Lw[:, :n], Lw[:, n + q:]
    # u[k] = F0 xl + G (F1 xhat + w), xl = Ad^H xhat + sum_{i=1}^{H} Ad^{i-1} Bd u[k-i] (19)
    Fu = np.zeros((m, nz))
    Fu[:, se] = F0 @ ctrl.Apow[H] + G @ ctrl.F1
    Fu[:, sw] = G
    for i in range(1, H + 1):
        Fu[:, sb.start + (i - 1) * m: sb.start + i * m] = F0 @ ctrl.ABpow[i - 1]
    A0 = np.zeros((nz, nz))
    A0[sx, sx] = ctrl.Ad
    A0[se, se] = AmKC
    A0[sw, sw] = np.eye(q)
    if H > 0:
        A0[sb.start:sb.start + m, :] = Fu
        for i in range(1, H):
            r0 = sb.start + i * m
            A0[r0:r0 + m, r0 - m:r0] = np.eye(m)
    channels: list[DelayChannel] = []
    track = ctrl.track_rows
    for i, rows in enumerate(ctrl.node_rows):
        Ci = np.zeros((len(rows), nz))
        Ci[:, sx] = ctrl.C[rows]
        Bi = np.zeros((nz, len(rows)))
        Bi[se] = K[:, rows]
        if track is not None:
            for a, tr in enumerate(track):
                if tr in rows:
                    Bi[2 * n + a, rows.index(tr)] = -1.0   # w[k+1] = w[k] + r - y_track
        channels.append(DelayChannel(f"y{i}", Bi, Ci))
    if track is None:
        A0[sw, se] -= ctrl.C_track                     # w[k+1] = w[k] + r - C_track xhat
    Bp = np.zeros((nz, m))
    Bp[sx] = ctrl.Bd
    channels.append(DelayChannel("u_plant", Bp, Fu.copy()))
    Bf = np.zeros((nz, m))
    Bf[se] = Bd
    kd: int | str = "auto" if ctrl.kd_auto else int(ctrl.est.input_delay)
    if kd == 0:
        A0 = A0 + Bf @ Fu
    else:
        lo = 0 if kd == "auto" else int(kd)
        channels.append(DelayChannel("u_filter", Bf, Fu.copy(), lo, lo))
    parts = {"x": sx, "xhat": se, "w": sw, "ubuf": sb}
    return LoopModel(ctrl.law, A0, channels, Fu, parts, H, kd,
                     {"n": n, "m": m, "p": p, "q": q, "L": ctrl.L,
                      "node_rows": [list(r) for r in ctrl.node_rows]})


def channel_bands(model: LoopModel, rtt_lo: Sequence[int], rtt_hi: Sequence[int],
                  split2: str = "uplink") -> dict[str, tuple[int, int]]:
    """Delay band [lo, hi] of each channel when link i's round trip q_i [samples] stays in
    [rtt_lo[i], rtt_hi[i]] with no loss (module docstring; link 1 = node 0 with the actuator,
    link 2 = node 1). Nodes beyond 2 are treated like link 2."""
    L = int(model.facts["L"])
    a1, b1 = int(rtt_lo[0]), int(rtt_hi[0])
    out = {"y0": (a1 - a1 // 2, b1 - b1 // 2), "u_plant": (L + a1 // 2, L + b1 // 2)}
    if model.kalman_input_delay == "auto":
        out["u_filter"] = (L + (a1 + 1) // 2, L + (b1 + 1) // 2)
    for i in range(1, len(model.facts["node_rows"])):
        a, b = int(rtt_lo[min(i, len(rtt_lo) - 1)]), int(rtt_hi[min(i, len(rtt_hi) - 1)])
        out[f"y{i}"] = (a, b) if split2 == "uplink" else (a - a // 2, b - b // 2)
    return out


# ----------------------------------------------------------------------------- the driver


@dataclass
class RuntimeRun:
    """What ``run_runtime_loop`` records per tick k: X (N+1, n) plant states, U (N, m) commands
    computed, Xhat (N, n) the filter estimate used at k, and the delays each channel saw at k
    (``taus[name]`` (N,), as the model's channels define them)."""

    X: np.ndarray
    U: np.ndarray
    Xhat: np.ndarray
    taus: dict[str, np.ndarray]


def run_runtime_loop(ctrl: Controller, Ad: np.ndarray, Bd: np.ndarray, L: int,
                     ca: Sequence[int], sc: Sequence[Sequence[int]], cs: Sequence[Sequence[int]],
                     steps: int, *, disturbance: np.ndarray | None = None,
                     r: float = 0.0) -> RuntimeRun:
    """Step the runtime ``ctrl`` against the noise-free plant x[k+1] = Ad x[k] + Bd u_p[k - L]
    (+ disturbance[k]) with given per-packet delays, in the simulator's tick order
    (``sim.simulate``): (1) node i samples y_i = C[rows_i] x[k] and sends it with the
    timestamp it holds (node 0: the command the plant holds; others: the newest poll), arriving
    at k + sc[i][k]; (2) ``ctrl.step`` with the packets arrived by k; the command reaches the
    plant at k + ca[k], the poll reaches node i at k + cs[i][k]; (3) the plant takes the
    newest command delivered by k (by timestamp, eq. (3)) into its L-sample delay line.
    Delays are ints >= 0 per send tick (index k); -1 = lost. A node sends nothing before it
    holds a timestamp. ``cs[0]`` is unused (node 0's timestamp is the command's). Law T: the
    plant node is ``runtime.lawt.ActuatorBuffer`` (the command scheduled for k, else hold).
    """
    Ad = np.asarray(Ad, float)
    n = Ad.shape[0]
    Bd = np.asarray(Bd, float).reshape(n, -1)
    nn = ctrl.nnodes
    pad = steps + 2 + int(max(np.max(ca), *(np.max(s) for s in sc), 0))
    inbox_c: list[list] = [[] for _ in range(steps + pad)]
    inbox_p: list[list] = [[] for _ in range(steps + pad)]
    inbox_n: list[list] = [[[] for _ in range(steps + pad)] for _ in range(nn)]
    held_ts, held_u = -1, np.zeros(Bd.shape[1])
    act = ActuatorBuffer() if ctrl.law == "T" else None   # law T's actuator node
    poll = [-1] * nn
    held_hist = np.full(steps, -1, dtype=np.int64)
    uline: list[np.ndarray] = [np.zeros(Bd.shape[1])] * max(int(L), 0)
    X = np.zeros((steps + 1, n))
    U = np.zeros((steps, Bd.shape[1]))
    XH = np.zeros((steps, n))
    taus = {f"y{i}": np.zeros(steps, dtype=np.int64) for i in range(nn)}
    taus["u_plant"] = np.zeros(steps, dtype=np.int64)
    taus["u_filter"] = np.zeros(steps, dtype=np.int64)
    C = ctrl.C
    for k in range(steps):
        x = X[k]
        for i, rows in enumerate(ctrl.node_rows):
            ts = held_ts if i == 0 else poll[i]
            d = int(sc[i][k])
            if ts >= 0 and d >= 0:
                v = C[rows] @ x
                inbox_c[k + d].append(Arrival(i, ts, v if len(rows) > 1 else float(v[0]), k))
        u = ctrl.step(k, inbox_c[k], r)
        inbox_c[k] = []
        U[k] = u
        XH[k] = ctrl.xhat
        for i in range(nn):
            taus[f"y{i}"][k] = k - ctrl.sample_new[i]
        taus["u_filter"][k] = (L + int(ctrl.rtt[0]) // 2 if ctrl.kd_auto
                               else int(ctrl.est.input_delay))
        if int(ca[k]) >= 0:
            inbox_p[k + int(ca[k])].append((k, u) if act is None else (k, u, ctrl.apply_tick))
        for i in range(1, nn):
            if int(cs[i][k]) >= 0:
                inbox_n[i][k + int(cs[i][k])].append(k)
        if act is None:
            for ts, uu in inbox_p[k]:
                if ts > held_ts:
                    held_ts, held_u = ts, uu
        else:
            ts, uu = act.step(k, inbox_p[k])
            if ts >= 0:
                held_ts, held_u = ts, uu
        for i in range(1, nn):
            for ts in inbox_n[i][k]:
                poll[i] = max(poll[i], ts)
        held_hist[k] = held_ts
        if L > 0:
            uline.append(held_u)
            u_act = uline.pop(0)
        else:
            u_act = held_u
        t = k - L
        taus["u_plant"][k] = (L + t - held_hist[t]) if t >= 0 and held_hist[t] >= 0 else k + 1
        X[k + 1] = Ad @ x + Bd @ u_act
        if disturbance is not None:
            X[k + 1] += disturbance[k]
    return RuntimeRun(X, U, XH, taus)

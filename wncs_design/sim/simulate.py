"""Closed-loop WNCS simulation of Section V-C/V-D: the plant (35) with its L-sample input delay,
the Fig. 8 packet exchange over two links with per-packet delays from an RTT trace, and runtime
controllers (laws A-D) side by side on the same trace and the same noise.

Tick k (period h) in this order: (1) the plant node samples theta[k] and sends [TS, theta, k]
where TS is the command it holds (Sensor1 packet); the Sensor2 node samples alpha[k] + noise and
sends [TS2, alpha, k] where TS2 is the newest controller poll it received; (2) the controller
gets the packets that arrived by k and computes u[k], sending [k, u] to the plant and a poll [k]
to Sensor2; (3) the plant node takes the newest command delivered by k (hold-last, eq. (3)) into
its L-sample delay line and x[k+1] = Ad x[k] + Bd u_plant[k - L] (35). A hop with delay 0 is
delivered in the same tick (computation is instantaneous); the loop delay of law (A) is
d = d_sc1 + d_ca + L (+1 for the predictor-form filter (16)).

Trace -> per-packet delays (``LinkDelays.from_trace``), RTTs quantized by ceil (eq. (2)):
- link 1 (controller <-> plant/Sensor1): q1[k] = the round trip of packets sent at k, split
  d_ca = floor(q1/2) down, d_sc1 = q1 - d_ca up: both directions congest together (Section V-D,
  RTT1 = 2D, the rtt1_doubled rule);
- link 2 (controller <-> Sensor2), ``split2``: "uplink" (default, Section V-D: RTT2 is a single
  trip, so the whole RTT2 delays the alpha packet: d_sc2 = q2, poll delay 0) or "half" (as link 1).
NaN (lost) drops that tick's packets on the link, both directions.

Divergence: a controller's run stops when |alpha| exceeds ``diverge_deg`` (the linear model is
meaningless beyond it and the real pendulum has fallen) or anything becomes non-finite; it is
reported with the time, never as a NaN crash.

The result is written to RUN.h5 by :func:`wncs_design.formats.run.write_run` (the layout is
there); :mod:`wncs_design.sim.plots` draws it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..runtime.controller import LAWS, Arrival, Controller
from ..runtime.predictor import OraclePredictor, PersistencePredictor, RttPredictor

DEG = math.pi / 180.0


# ----------------------------------------------------------------------------- delays


@dataclass
class LinkDelays:
    """Per-packet delays in samples by send tick (-1 = lost). ca: controller->plant command,
    sc1: plant->controller theta, cs2: controller->Sensor2 poll, sc2: Sensor2->controller alpha.
    rtt_ms (N, 2): the trace values they came from (NaN where unknown)."""

    ca: np.ndarray
    sc1: np.ndarray
    cs2: np.ndarray
    sc2: np.ndarray
    rtt_ms: np.ndarray
    split2: str = "uplink"

    @property
    def n(self) -> int:
        return len(self.ca)

    @classmethod
    def constant(cls, n: int, ca: int, sc1: int, cs2: int = 0, sc2: int | None = None
                 ) -> LinkDelays:
        sc2 = sc1 if sc2 is None else sc2
        f = lambda v: np.full(n, int(v), dtype=np.int64)  # noqa: E731
        return cls(f(ca), f(sc1), f(cs2), f(sc2), np.full((n, 2), np.nan))

    @classmethod
    def from_samples(cls, q1: np.ndarray, q2: np.ndarray, split2: str = "uplink",
                     rtt_ms: np.ndarray | None = None) -> LinkDelays:
        """Round trips in samples per send tick (NaN/negative = lost) -> one-way delays."""
        q1 = np.asarray(q1, dtype=float)
        q2 = np.asarray(q2, dtype=float)
        lost1, lost2 = ~np.isfinite(q1), ~np.isfinite(q2)
        a1 = np.where(lost1, 0, q1).astype(np.int64)
        a2 = np.where(lost2, 0, q2).astype(np.int64)
        ca = a1 // 2
        sc1 = a1 - ca
        if split2 == "uplink":
            cs2 = np.zeros_like(a2)
            sc2 = a2
        elif split2 == "half":
            cs2 = a2 // 2
            sc2 = a2 - cs2
        else:
            raise InputError(f"split2 must be 'uplink' or 'half', got {split2!r}")
        for arr, lost in ((ca, lost1), (sc1, lost1), (cs2, lost2), (sc2, lost2)):
            arr[lost] = -1
        if rtt_ms is None:
            rtt_ms = np.full((len(q1), 2), np.nan)
        return cls(ca, sc1, cs2, sc2, np.asarray(rtt_ms, dtype=float), split2)

    @classmethod
    def from_trace(cls, trace: Any, h: float, split2: str = "uplink",
                   n: int | None = None) -> LinkDelays:
        """From a Trace (``wncs_design.network.traces``) on the h clock with >= 2 columns
        (rtt1 = Sensor1 link, rtt2 = Sensor2 link); a 1-column trace is used for both links.
        Tiled (repeated) when shorter than n ticks."""
        from ..network.traces import quantize

        if trace.h is not None and abs(trace.h - h) > 1e-9:
            from ..network.traces import resample_trace

            trace = resample_trace(trace, h)
        r = np.asarray(trace.rtt_ms, dtype=float)
        if r.ndim == 1:
            r = r[:, None]
        if r.shape[1] == 1:
            r = np.column_stack([r[:, 0], r[:, 0]])
        r = r[:, :2]
        if n is not None and len(r) < n:
            r = np.tile(r, (int(math.ceil(n / len(r))), 1))
        if n is not None:
            r = r[:n]
        q = quantize(r, h)
        return cls.from_samples(q[:, 0], q[:, 1], split2, r)


# ----------------------------------------------------------------------------- reference


def reference_profile(n: int, h: float, amp_deg: float = 5.0, hold_s: float = 8.0,
                      ramp_s: float = 2.0, start_s: float = 1.0) -> np.ndarray:
    """Theta reference [rad] (Section V-D): 0 until ``start_s``, ramp to +amp, then between
    +amp and -amp with linear ramps of ``ramp_s`` every ``hold_s + ramp_s`` seconds."""
    t = np.arange(n) * h
    r = np.zeros(n)
    tt = t - start_s
    first = (tt >= 0) & (tt < ramp_s)
    r[first] = amp_deg * tt[first] / ramp_s
    per = hold_s + ramp_s
    after = tt >= ramp_s
    s = tt[after] - ramp_s
    cyc = np.floor(s / per)
    ph = s - cyc * per
    sign = np.where(cyc % 2 == 0, 1.0, -1.0)
    val = np.where(ph < hold_s, sign * amp_deg,
                   sign * amp_deg - sign * 2 * amp_deg * (ph - hold_s) / ramp_s)
    r[after] = val
    return r * DEG


# ----------------------------------------------------------------------------- one loop


class _Loop:
    """Plant (35) + input delay line + the two sensor nodes, for one controller."""

    def __init__(self, ctrl: Controller, Ad, Bd, C, L: int, n: int, pad: int) -> None:
        self.ctrl, self.Ad, self.Bd, self.C, self.L = ctrl, Ad, Bd, C, int(L)
        nx = Ad.shape[0]
        self.x = np.zeros(nx)
        self.inbox_c: list[list] = [[] for _ in range(n + pad)]  # controller arrivals
        self.inbox_p: list[list] = [[] for _ in range(n + pad)]  # plant: (ts, u)
        self.inbox_s: list[list] = [[] for _ in range(n + pad)]  # Sensor2: ts
        self.held_ts, self.held_u = -1, 0.0
        self.poll_ts = -1
        self.line = [0.0] * max(self.L, 0)  # u_plant[k-L], ..., u_plant[k-1]
        self.alive = True
        self.X = np.full((n, nx), np.nan)
        self.U = np.full(n, np.nan)
        self.UP = np.full(n, np.nan)
        self.AM = np.full(n, np.nan)
        self.H = np.full(n, -1, dtype=np.int64)
        self.Hhat = np.full((n, 2), -1, dtype=np.int64)
        self.RTT = np.full((n, 2), -1, dtype=np.int64)
        self.XH = np.full((n, nx), np.nan)
        self.XL = np.full((n, nx), np.nan)
        self.INSIDE = np.zeros(n, dtype=np.int8)  # runtime monitor, per tick
        self.diverged_at = -1


def simulate_loops(
    controllers: dict[str, Controller],
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, L: int,
    delays: LinkDelays, reference: np.ndarray, noise: np.ndarray,
    *, diverge_deg: float = 30.0, alpha_row: int = 1, theta_row: int = 0,
    x0: np.ndarray | None = None,
) -> dict[str, _Loop]:
    """Run every controller on its own copy of the plant over the same delays and noise.

    C : (2, n) rows [theta, alpha] (Sensor1, Sensor2). noise (N,) [rad] added to alpha.
    Returns the per-controller loop records (arrays of length N = delays.n).
    """
    N = delays.n
    Ad = np.asarray(Ad, float)
    Bd = np.asarray(Bd, float).reshape(Ad.shape[0])
    C = np.asarray(C, float)
    c1, c2 = C[theta_row], C[alpha_row]
    pad = int(max(delays.ca.max(), delays.sc1.max(), delays.cs2.max(), delays.sc2.max(), 0)) + 2
    loops = {name: _Loop(c, Ad, Bd, C, L, N, pad) for name, c in controllers.items()}
    for lp in loops.values():
        if x0 is not None:
            lp.x = np.asarray(x0, float).copy()
    lim = diverge_deg * DEG
    ca, sc1, cs2, sc2 = delays.ca, delays.sc1, delays.cs2, delays.sc2
    for k in range(N):
        r = reference[k]
        for lp in loops.values():
            if not lp.alive:
                continue
            x = lp.x
            # (1) sensor nodes sample x[k]; Sensor1 echoes the command the plant holds
            theta = float(c1 @ x)
            if lp.held_ts >= 0 and sc1[k] >= 0:
                lp.inbox_c[k + sc1[k]].append(Arrival(0, lp.held_ts, theta, k))
            am = float(c2 @ x) + noise[k]
            lp.AM[k] = am
            if lp.poll_ts >= 0 and sc2[k] >= 0:
                lp.inbox_c[k + sc2[k]].append(Arrival(1, lp.poll_ts, am, k))
            # (2) controller: packets arrived by k -> u[k]; command and poll sent
            arr = lp.inbox_c[k]
            lp.inbox_c[k] = []
            u = float(lp.ctrl.step(k, arr, r)[0])
            st = lp.ctrl
            lp.H[k] = st.H
            lp.Hhat[k, : len(st.Hhat)] = st.Hhat[:2]
            lp.RTT[k, : len(st.rtt)] = st.rtt[:2]
            lp.XH[k] = st.xhat
            lp.XL[k] = st.xlaw
            lp.INSIDE[k] = st.monitor.inside
            if ca[k] >= 0:
                lp.inbox_p[k + ca[k]].append((k, u))
            if cs2[k] >= 0:
                lp.inbox_s[k + cs2[k]].append(k)
            # (3) nodes take what arrived by k: newest by ts (eq. (3)); plant delay line
            for ts, uu in lp.inbox_p[k]:
                if ts > lp.held_ts:
                    lp.held_ts, lp.held_u = ts, uu
            lp.inbox_p[k] = []
            for ts in lp.inbox_s[k]:
                lp.poll_ts = max(lp.poll_ts, ts)
            lp.inbox_s[k] = []
            if lp.L > 0:
                lp.line.append(lp.held_u)
                u_act = lp.line.pop(0)
            else:
                u_act = lp.held_u
            lp.U[k], lp.UP[k] = u, u_act
            lp.X[k] = x
            # (3) plant (35)
            xn = Ad @ x + Bd * u_act
            if not (np.all(np.isfinite(xn)) and abs(xn[alpha_row_state(C)]) <= lim):
                lp.alive = False
                lp.diverged_at = k + 1
            lp.x = xn
    return loops


def monitor_summary(ctrl: Controller, h: float) -> dict[str, Any]:
    """The runtime monitor's figures of a run: region certified, ticks and seconds outside,
    longest excursion (ticks, seconds)."""
    m = ctrl.monitor
    return {"region_certified": m.certified, "ticks_outside": m.ticks_outside,
            "time_outside_s": m.ticks_outside * h, "longest_excursion": m.longest,
            "longest_excursion_s": m.longest * h}


def alpha_row_state(C: np.ndarray) -> int:
    """State index of alpha: the state the Sensor2 row measures (paper: 0)."""
    return int(np.argmax(np.abs(C[1])))


# ----------------------------------------------------------------------------- results


@dataclass
class ControllerRun:
    """One controller's trajectory and figures (see the module docstring for units)."""

    name: str
    law: str
    x: np.ndarray
    u: np.ndarray
    u_plant: np.ndarray
    alpha_meas: np.ndarray
    H: np.ndarray
    Hhat: np.ndarray
    rtt: np.ndarray
    xhat: np.ndarray
    xlaw: np.ndarray
    stable: bool
    diverged_at_s: float
    rms_tracking_deg: float
    max_abs_alpha_deg: float
    max_abs_u: float
    rejected: int = 0
    stale: int = 0
    inside_region: np.ndarray | None = None
    monitor: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {"law": self.law, "stable": self.stable, "diverged_at_s": self.diverged_at_s,
                "rms_tracking_deg": self.rms_tracking_deg,
                "max_abs_alpha_deg": self.max_abs_alpha_deg, "max_abs_u": self.max_abs_u,
                "rejected": self.rejected, "stale": self.stale, **self.monitor}


@dataclass
class SimResult:
    """A whole run: shared inputs and one ControllerRun per controller."""

    h: float
    L: int
    t: np.ndarray
    reference: np.ndarray
    delays: LinkDelays
    runs: dict[str, ControllerRun]
    seed: int = 0
    diverge_deg: float = 30.0
    noise_deg: float = 1.0
    attrs: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, dict[str, Any]]:
        return {name: r.summary() for name, r in self.runs.items()}


def _figures(lp: _Loop, ref: np.ndarray, h: float, theta_state: int, alpha_state: int,
             settle: int) -> dict[str, Any]:
    ok = np.isfinite(lp.X[:, 0])
    stable = lp.diverged_at < 0
    th = lp.X[ok, theta_state]
    e = th - ref[ok]
    e = e[settle:] if e.size > settle else e
    rms = float(np.sqrt(np.mean(e**2)) / DEG) if e.size else float("nan")
    return {
        "stable": bool(stable),
        "diverged_at_s": float("nan") if stable else lp.diverged_at * h,
        "rms_tracking_deg": rms if stable else float("inf"),
        "max_abs_alpha_deg": float(np.max(np.abs(lp.X[ok, alpha_state])) / DEG)
        if ok.any() else float("nan"),
        "max_abs_u": float(np.nanmax(np.abs(lp.U))) if ok.any() else float("nan"),
    }


# ----------------------------------------------------------------------------- predictors


def make_predictors(kind: str, h: float, delays: LinkDelays | None = None) -> list[RttPredictor]:
    """Predictors for (Sensor1, Sensor2) of ``kind``: "persistence", "oracle" (the true
    round trips of the packets being sent, eq. (30) without error), "const:N", "gru" (the
    shipped GRU predictor), or a predictor file (one two-node file, or "PATH1,PATH2")."""
    if kind == "persistence":
        return [PersistencePredictor(h), PersistencePredictor(h)]
    if kind == "oracle":
        if delays is None:
            raise InputError("the oracle predictor needs the delays")
        q1 = np.where(delays.ca >= 0, delays.ca + delays.sc1, 0)
        q2 = np.where(delays.sc2 >= 0, delays.cs2 + delays.sc2, 0)
        return [OraclePredictor(q1), OraclePredictor(q2)]
    from ..runtime.predictor import load_predictor

    paths = kind.split(",")
    if len(paths) == 1:
        if kind.startswith("const:"):
            return [load_predictor(kind, h), load_predictor(kind, h)]
        return [load_predictor(kind, h)]  # one multi-node predictor file (rtt1, rtt2)
    return [load_predictor(p, h) for p in paths[:2]]


class SharedPredictor:
    """One predictor serving several controllers of one simulation.

    Every controller on a trace sees the same packet timestamps (the delays do not depend on
    the law), hence the same RTTs, so the predictor's answer at tick k is the same for all:
    it is computed once and replayed to the others. A proxy whose input ever differs from the
    recorded one gets its own private predictor (built by ``factory``) from then on.
    """

    def __init__(self, factory: Callable[[], RttPredictor]) -> None:
        self.factory = factory
        self.pred = factory()
        self.calls: list[tuple[bytes, Any]] = []

    def proxy(self) -> _SharedProxy:
        return _SharedProxy(self)


class _SharedProxy:
    def __init__(self, owner: SharedPredictor) -> None:
        self.owner = owner
        self.i = 0
        self.private: RttPredictor | None = None
        self.n_nodes = int(getattr(owner.pred, "n_nodes", 1))

    def update(self, rtt_ms):
        key = np.asarray(rtt_ms, dtype=float).tobytes()
        o = self.owner
        i = self.i
        self.i += 1
        if self.private is not None:
            return self.private.update(rtt_ms)
        if i == len(o.calls):
            out = o.pred.update(rtt_ms)
            o.calls.append((key, np.copy(out)))
            return out
        if o.calls[i][0] == key:
            return np.copy(o.calls[i][1])
        self.private = o.factory()  # diverging inputs: replay history into a fresh predictor
        for _k, _ in o.calls[:i]:
            self.private.update(np.frombuffer(_k))
        return self.private.update(rtt_ms)

    def reset(self) -> None:
        pass


def default_predictor_kind() -> str:
    """The shipped GRU predictor if present ("gru"), else "persistence"."""
    from ..formats.predictor import default_predictor_path

    return "gru" if default_predictor_path().exists() else "persistence"


# ----------------------------------------------------------------------------- top level


def run_simulation(
    gains: Any,
    delays: LinkDelays,
    controllers: Sequence[str] = ("A", "B", "C"),
    *,
    seed: int = 0,
    predictors: str | Callable[[], list[RttPredictor]] = "persistence",
    noise_deg: float = 1.0,
    diverge_deg: float = 30.0,
    reference: np.ndarray | None = None,
    controller_options: dict[str, Any] | None = None,
) -> SimResult:
    """Section V-C/V-D experiment for a GainSet on given delays; controllers are law letters
    (optionally "C:oracle" style "LAW:predictors" overrides). Noise: uniform +-noise_deg on
    alpha (seeded)."""
    h, L = float(gains.h), int(gains.L)
    N = delays.n
    rng = np.random.default_rng(seed)
    noise = rng.uniform(-noise_deg, noise_deg, N) * DEG
    ref = reference_profile(N, h) if reference is None else np.asarray(reference, float)
    ctrls: dict[str, Controller] = {}
    opts = dict(controller_options or {})
    shared: dict[Any, list[SharedPredictor]] = {}
    for spec in controllers:
        name = spec
        law, _, pk = spec.partition(":")
        law = law.upper()
        if law not in LAWS:
            raise InputError(f"unknown controller {spec!r}; expected one of {', '.join(LAWS)}")
        kind = pk or predictors
        if law in ("A", "D") and str(opts.get("monitor_law")).upper() not in ("B", "C"):
            preds: list = []  # these laws use no RTT prediction (nor the monitor's law)
        else:
            if kind not in shared:
                def fac(i: int, kind=kind):
                    return lambda: (kind() if callable(kind)
                                    else make_predictors(kind, h, delays))[i]
                n_p = len(kind() if callable(kind) else make_predictors(kind, h, delays))
                shared[kind] = [SharedPredictor(fac(i)) for i in range(n_p)]
            preds = [sp.proxy() for sp in shared[kind]]
        ctrls[name] = Controller(gains, preds, law, **opts)
    loops = simulate_loops(ctrls, gains.Ad, gains.Bd, gains.C, L, delays, ref, noise,
                           diverge_deg=diverge_deg)
    C = np.asarray(gains.C, float)
    a_state = alpha_row_state(C)
    t_state = int(np.argmax(np.abs(np.asarray(gains.C_track, float).reshape(-1))))
    settle = int(round(1.0 / h))
    runs = {}
    for name, lp in loops.items():
        fig = _figures(lp, ref, h, t_state, a_state, settle)
        c = lp.ctrl
        runs[name] = ControllerRun(name, c.law, lp.X, lp.U, lp.UP, lp.AM, lp.H, lp.Hhat,
                                   lp.RTT, lp.XH, lp.XL, rejected=c.rejected, stale=c.stale,
                                   inside_region=lp.INSIDE, monitor=monitor_summary(c, h), **fig)
    return SimResult(h, L, np.arange(N) * h, ref, delays, runs, seed, diverge_deg, noise_deg)


def simulate(
    gains: Any,
    trace: Any,
    controllers: Sequence[str] = ("A", "B", "C"),
    *,
    duration_s: float | None = None,
    seed: int = 0,
    predictors: str | None = None,
    split2: str = "uplink",
    diverge_deg: float = 30.0,
    controller_options: dict[str, Any] | None = None,
) -> SimResult:
    """Simulate controllers side by side on a recorded RTT trace (``wncs simulate``).

    Parameters
    ----------
    gains : str, PathLike or GainSet
        A gain file or a GainSet.
    trace : str, PathLike or Trace
        An RTT trace file (CSV or HDF5) or a Trace (``wncs_design.network.generate``).
    controllers : sequence of str
        Law letters ``"A"`` .. ``"D"``, optionally ``"LAW:predictors"`` (e.g. ``"C:oracle"``).
    duration_s : float, optional
        Length [s] (default: the whole trace when it is on the gains' clock).
    seed : int
        Seed of the measurement noise.
    predictors : str, optional
        RTT predictors of laws B, C: ``"gru"``, ``"persistence"``, ``"oracle"`` (default: the
        shipped GRU if present, else persistence).
    split2 : str
        How RTT2 splits into up- and downlink delays (eq. (2)-(3)).
    diverge_deg : float
        |alpha| [deg] beyond which a run counts as diverged.
    controller_options : dict, optional
        Keyword arguments of every ``Controller`` (e.g. ``monitor``, ``monitor_law``).

    Returns
    -------
    SimResult
        t [s], the reference, the delays and one ControllerRun per controller (states, inputs,
        horizons, stable, RMS tracking error [deg]).
    """
    from ..formats.gainfile import read_gains
    from ..network.traces import read_trace

    gs = read_gains(gains) if isinstance(gains, (str, os.PathLike)) else gains
    tr = read_trace(trace) if isinstance(trace, (str, os.PathLike)) else trace
    n = None if duration_s is None else int(round(duration_s / gs.h))
    if n is None and tr.h is not None and abs(tr.h - gs.h) < 1e-9:
        n = len(tr.t)
    delays = LinkDelays.from_trace(tr, gs.h, split2, n)
    kind = predictors or default_predictor_kind()
    res = run_simulation(gs, delays, controllers, seed=seed, predictors=kind,
                         diverge_deg=diverge_deg, controller_options=controller_options)
    name = lambda src: str(src) if isinstance(src, (str, os.PathLike)) else "(in memory)"  # noqa: E731
    res.attrs.update({"trace": name(trace), "gains": name(gains), "predictors": kind})
    return res


# ----------------------------------------------------------------------------- consistency


def run_constant_delay(ctrl: Controller, Ad: np.ndarray, Bd: np.ndarray, L: int, d_sc: int,
                       x0: np.ndarray, steps: int) -> np.ndarray:
    """The linear plant x[k+1] = Ad x[k] + Bd u[k - L] under a controller that receives every
    node's output of x[k - d_sc] at tick k (ctrl.C, ctrl.node_rows; full state: C = I owned by
    one node): loop delay d = d_sc + L, the setting of (12)-(15) and (36)-(41).
    Returns X (steps + 1, n)."""
    n = Ad.shape[0]
    Bd = np.asarray(Bd, float).reshape(n, -1)
    X = np.zeros((steps + 1, n))
    X[0] = x0
    uc = np.zeros((steps + 1, Bd.shape[1]))
    C = ctrl.C
    for k in range(steps):
        arr = []
        if k >= d_sc:
            y = C @ X[k - d_sc]
            arr = [Arrival(i, k - d_sc, y[rows], k - d_sc)
                   for i, rows in enumerate(ctrl.node_rows)]
        uc[k] = ctrl.step(k, arr, 0.0)
        ua = uc[k - L] if k >= L else 0.0
        X[k + 1] = Ad @ X[k] + Bd @ np.atleast_1d(ua)
    return X

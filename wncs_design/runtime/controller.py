"""The runtime controller: one ``step`` per control tick (h), laws (A)-(D). numpy (+ h5py) only.

Per tick k the caller passes the packets that arrived during the tick. The controller
1. keeps, per node, the newest packet by echoed timestamp (hold-last, eq. (3)): late,
   duplicated and out-of-order packets never replace a newer one; non-finite, implausible
   (|y_i| > output_bounds_i) or malformed values, non-integral timestamps and samples more than
   ``clock_tolerance`` ticks ahead are rejected and counted before anything is stored (law D's
   history included); u32 timestamps from the wire are unwrapped by serial-number arithmetic;
   a non-finite or implausible reference is replaced by the last good one (``guards``);
2. updates each node's RTT, ``rtt_i[k] = k - ts_newest_i`` (which is eq. (3): +1 per tick
   without a packet), and asks the node's predictor for its horizon H_hat_i (30);
3. computes u[k] by the chosen law, with zeta the two-DOF servo state of (12)-(13),
   ``zeta[k] = F1 xhat[k] + w[k]``, ``w[k+1] = w[k] + (r[k] - y_track[k])``: from (13),
   ``zeta[k+1] - zeta[k] = F1 (x[k+1] - x[k]) + r - C x[k] = F1 Bd (u[k] - F0 x[k] - H0 r)``
   because F1 (Ad + Bd F0 - I) = C (11) and F1 Bd H0 = -I (10);
   (A) eq. (17):  u = F0 xhat[k] + H0 r + G zeta[k];
   (B) eq. (18)-(19), H = max(H_hat_1, L):  u = F0 xhat[k + H] + H0 r + G zeta[k];
   (C) eq. (20), H = max(H_hat_1, H_hat_2, L) (the worse RTT, floored at the constant delay L);
       with xhat[k+H] = Ad^H xhat[k] + sum_{j=k-H}^{k-1} Ad^{k-j-1} Bd u[j]  (19);
   (D) beyond the paper: the timestamp-aware estimate (estimator.FusionEstimator) propagated to
       the sample at which this command will act, u = F0 x_T + H0 r + G (F1 x_T + w);
   (T) beyond the paper (``runtime.lawt``): the command carries its apply tick k + La (the
       actuator node applies it then, ``lawt.ActuatorBuffer``); the filter (16) fuses exactly the
       sample k - Ls of every node, xhat+ = xhat[k-Ls+1|k-Ls] with the input u[k-Ls-La-L] the
       plant had; x_T = (19) from xhat+ over N = Ls + La + L - 1 steps, the state at which u[k]
       acts; u = F0 x_T + H0 r + G (F1 x_T + w); the integrator
       w[k+1] = w[k] + r - (C_track (x_T + S_N K nu) + nu_track), nu = y[k-Ls] - C xhat the
       innovation, S_N = sum_{j<N} Ad^j: in steady state x_T + S_N K nu = xhat, so the integrated
       error is the measured one r - y_track[k-Ls] (integral action on the measured error); the
       innovation terms enter the integrator only (in x_T they amplified noise 20x in u). With an
       exact model the loop separates (``lti.loop.law_t_model``);
4. stores u for (19); the estimator (16) and integrator updates for k + 1 follow in
   ``prepare_next()`` (after u is sent: off the latency path) or first in the next ``step``;
   the integrator is frozen while the tracked outputs' RTT exceeds ``integrator_max_age``
   (no wind-up in an outage). Actuator limits (``u_min``, ``u_max``, ``u_rate``): u[k] is clipped
   to [u_min, u_max] and to |u[k] - u[k-1]| <= u_rate; the limited u is what is sent and what
   (19) predicts with; anti-windup by conditional integration: the integrator w is not updated
   in a tick where a limited input's integral action G (r - y) would push it further past the
   limit.
Units: those of the gain file (u [rad]); RTTs in ms to the predictors, horizons in samples.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from . import lawt
from .estimator import DirectEstimator, FusionEstimator, KalmanEstimator
from .guards import DEFAULT_OUTPUT_BOUND, SERIAL, Guards, as_tick, unwrap_serial
from .monitor import Monitor
from .predictor import RttPredictor

LAWS = ("A", "B", "C", "D", "T")
#: the prediction tables Ad^i (i = 0..horizon_max) may hold at most this many numbers (160 MB)
MAX_TABLE_ELEMENTS = 20_000_000


@dataclass(frozen=True)
class Arrival:
    """A measurement packet as the controller sees it.

    node : index of the sending node (0 = Sensor1/theta + actuator, 1 = Sensor2/alpha).
    ts : the controller timestamp (tick) echoed by the node: for the actuator node, the command
         the plant held when it sampled; for others, the newest controller packet the node had.
    value : the node's measured output(s), in the rows of C the node owns.
    sample : tick at which the value was sampled (synchronised node clock), used by law (D);
             None: unknown (law D then assumes it was sampled when the echoed packet arrived,
             half the RTT after ts).
    """

    node: int
    ts: int
    value: float | Sequence[float] | np.ndarray
    sample: int | None = None


class Controller:
    """Runtime two-DOF servo controller with dynamic state prediction (laws A-D).

    Parameters
    ----------
    gains : GainSet
        An object with Ad (n, n), Bd (n, m), C (p, n), C_track (q, n), F0 (m, n), F1 (q, n),
        G (m, q), H0 (m, q), K (n, p), h [s], L [samples] (a ``gainfile.GainSet``).
    predictors : sequence of RttPredictor
        One predictor per node, or one multi-node predictor with ``n_nodes`` (laws B, C; A and
        D ignore them).
    law : str
        ``"A"``, ``"B"``, ``"C"``, ``"D"`` or ``"T"`` (timestamped, fixed lags).
    estimator : str
        ``"kalman"`` (eq. (16)) or ``"direct"`` (full state, xhat = pinv(C) Y).
    node_rows : sequence of sequence of int, optional
        Rows of C owned by each node (default: the gain file's ``node_rows``, else one row per
        node, in C's order).
    horizon_floor : int, optional
        Minimum horizon of (B)/(C) [samples] (default L: Section V-C).
    horizon_max : int
        Largest prediction horizon [samples] (the powers Ad^i of (19) are precomputed).
    kalman_input_delay : int or str
        Input delay the filter (16) models: an int, or ``"auto"`` (default):
        L + floor(rtt_1 / 2), the plant's delay plus the actuator-side half of RTT1 (the
        symmetric-link reading of Section V-D, RTT1 = 2D); 0 is the literal (16).
    buffer : int
        Length of the input and measurement ring buffers [samples], >= 2 horizon_max.
    monitor : str
        Action outside the certified RTT region (``runtime.monitor``): ``"alarm"`` (default),
        ``"hold"`` (repeat the last command) or ``"switch"`` (to ``monitor_law``); the region is
        the gain file's ``running_loop[law]`` unless ``region`` is given. Without a certified
        region the monitor only alarms.
    monitor_law : str, optional
        The law used outside the region when ``monitor="switch"``.
    region : dict, optional
        A certified region (``rtt_min_samples``, ``rtt_max_samples`` per node, ``certified``)
        instead of the gain file's.
    output_bounds : array_like or float, optional
        (p,) bound on |y_i| per row of C beyond which a value is implausible (rejected,
        counted; see ``guards``); default: the gain file's ``output_bounds`` (from the spec's
        ``plant.output_bounds``), else ``guards.DEFAULT_OUTPUT_BOUND``; a scalar applies to
        every row; inf: no bound.
    clock_tolerance : int
        Ticks a node's sample clock may run ahead (read as k; default 1).
    integrator_max_age : int, optional
        Freeze the integrator w while the tracked outputs' newest packets are older (RTT,
        ticks) than this (default: horizon_max, the oldest data (19) predicts across).
    u_min, u_max : array_like or float, optional
        (m,) or scalar actuator saturation [units of u]. Default: the gain file's
        (``gains.u_min`` ...), else none.
    u_rate : array_like or float, optional
        (m,) or scalar maximum |u[k] - u[k-1]| per tick. Default: the gain file's, else none.
    lag_actuator, lag_sensor : int, optional
        Law T's lags La, Ls [samples]. Default: the gain file's ``running_loop/T`` entry, else
        ``lawt.lags_for_box`` of ``lawt.DEFAULT_RTT_BOX``.
    """

    def __init__(
        self,
        gains,
        predictors: Sequence[RttPredictor] = (),
        law: str = "C",
        *,
        estimator: str = "kalman",
        node_rows: Sequence[Sequence[int]] | None = None,
        horizon_floor: int | None = None,
        horizon_max: int = 200,
        kalman_input_delay: int | str = "auto",
        buffer: int = 512,
        monitor: str = "alarm",
        monitor_law: str | None = None,
        region: dict | None = None,
        output_bounds: Sequence[float] | np.ndarray | None = None,
        clock_tolerance: int = 1,
        integrator_max_age: int | None = None,
        u_min: Sequence[float] | float | None = None,
        u_max: Sequence[float] | float | None = None,
        u_rate: Sequence[float] | float | None = None,
        lag_actuator: int | None = None,
        lag_sensor: int | None = None,
    ) -> None:
        law = law.upper()
        if law not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
        self.law = law
        f = lambda a: np.atleast_2d(np.asarray(a, dtype=float))  # noqa: E731
        self.Ad, self.Bd, self.C = f(gains.Ad), f(gains.Bd), f(gains.C)
        n, m = self.Bd.shape
        if self.Bd.shape[0] != n or self.Ad.shape != (n, n):
            self.Bd = self.Bd.reshape(n, -1)
            n, m = self.Bd.shape
        p = self.C.shape[0]
        self.C_track = f(gains.C_track).reshape(-1, n)
        q = self.C_track.shape[0]
        self.F0 = f(gains.F0).reshape(m, n)
        self.F1 = f(gains.F1).reshape(q, n)
        self.G = f(gains.G).reshape(m, q)
        self.H0 = f(gains.H0).reshape(m, q)
        self.K = f(gains.K).reshape(n, p)
        self.h = float(gains.h)
        self.L = int(gains.L)
        self.n, self.m, self.p, self.q = n, m, p, q
        # the law u = F0 x + H0 r + G zeta as one product [F0 | H0 | G] [x; r; zeta]
        self._Lw = np.hstack([self.F0, self.H0, self.G])
        self._lz = np.zeros(n + 2 * q)
        self._lz_x, self._lz_r, self._lz_z = self._lz[:n], self._lz[n:n + q], self._lz[n + q:]
        self.node_rows = [list(r) for r in (node_rows or getattr(gains, "node_rows", None)
                                            or [[i] for i in range(p)])]
        self.nnodes = len(self.node_rows)
        # one predictor per node, or one multi-node predictor (``n_nodes`` > 1, e.g. the
        # shipped wncs_design.runtime.gru.GruPredictor: update([rtt1_ms, rtt2_ms]) -> (nodes,))
        if not isinstance(predictors, (list, tuple)):
            predictors = [predictors]
        self.predictors = list(predictors)
        self._prepares = [pr.prepare for pr in self.predictors if hasattr(pr, "prepare")]
        self.multi = (len(self.predictors) == 1
                      and int(getattr(self.predictors[0], "n_nodes", 1)) > 1)
        npred = int(self.predictors[0].n_nodes) if self.multi else len(self.predictors)
        if law in ("B", "C") and npred < (1 if law == "B" else self.nnodes):
            raise ValueError(f"law {law} needs {'1' if law == 'B' else self.nnodes} predictor(s)")
        self.floor = self.L if horizon_floor is None else int(horizon_floor)
        self.hmax = int(horizon_max)
        self.nb = int(buffer)
        if self.nb < 2 * self.hmax:
            raise ValueError("buffer must be at least twice horizon_max")
        if (self.hmax + 1) * n * n > MAX_TABLE_ELEMENTS:
            raise ValueError(f"horizon_max {self.hmax} with {n} states needs a table of "
                             f"{(self.hmax + 1) * n * n:.3g} elements (limit {MAX_TABLE_ELEMENTS})")
        # Ad^i and Ad^i Bd for (19), i = 0..hmax
        self.Apow = np.empty((self.hmax + 1, n, n))
        self.Apow[0] = np.eye(n)
        for i in range(1, self.hmax + 1):
            self.Apow[i] = self.Ad @ self.Apow[i - 1]
        self.ABpow = self.Apow[:-1] @ self.Bd  # (hmax, n, m)
        # reversed, m = 1: rows Ad^{hmax-1} Bd, ..., Ad Bd, Bd (a contiguous tail for each N)
        self.ABrev1 = np.ascontiguousarray(self.ABpow[::-1, :, 0]) if m == 1 else None
        # measured channel for the tracked output, if Sensor rows contain it
        self.track_rows: list[int] | None = []
        for row in self.C_track:
            hit = [i for i in range(p) if np.allclose(self.C[i], row)]
            if not hit:
                self.track_rows = None
                break
            self.track_rows.append(hit[0])
        ob = output_bounds if output_bounds is not None else getattr(gains, "output_bounds", None)
        ob = np.full(p, DEFAULT_OUTPUT_BOUND) if ob is None else np.asarray(ob, dtype=float)
        if ob.ndim == 0:
            ob = np.full(p, float(ob))
        if ob.shape != (p,):
            raise ValueError(f"output_bounds: expected {p} values (rows of C), got {ob.shape}")
        self.guards = Guards(ob, q, self.track_rows, clock_tolerance,
                             self.hmax if integrator_max_age is None else integrator_max_age)
        trows = self.track_rows if self.track_rows is not None else range(p)
        self._track_nodes = [i for i, rows in enumerate(self.node_rows)
                             if any(r in rows for r in trows)]
        self.kd_auto = kalman_input_delay == "auto"
        kd = self.L if self.kd_auto else int(kalman_input_delay)
        if estimator == "direct":
            self.est = DirectEstimator(self.C)
        elif estimator == "kalman":
            self.est = KalmanEstimator(self.Ad, self.Bd, self.C, self.K, kd)
        else:
            raise ValueError("estimator must be 'kalman' or 'direct'")
        self.estimator_kind = estimator
        # the runtime monitor of the certified region and the law used outside it
        entry = ((getattr(gains, "running_loop", None) or {}).get(law)
                 if region is None else region)
        self.samples: lawt.SampleBuffer | None = None
        self.apply_tick: int | None = None
        if law == "T":
            entry = lawt.setup(self, entry, lag_actuator, lag_sensor)
        self.monitor = Monitor(entry, self.nnodes, monitor)
        if law == "T" and getattr(self, "_t_reason", ""):
            self.monitor.reason = self._t_reason
        self.law_out = law if monitor_law is None else str(monitor_law).upper()
        if self.law_out not in LAWS or (monitor == "switch" and monitor_law is None):
            raise ValueError(f"monitor 'switch' needs monitor_law, one of {', '.join(LAWS)}")
        if "T" in (law, self.law_out) and self.law_out != law:
            raise ValueError("monitor 'switch' to or from law T is not supported")
        if self.law_out in ("B", "C") and npred < (1 if self.law_out == "B" else self.nnodes):
            raise ValueError(f"monitor law {self.law_out} needs predictors")
        self.law_active = law
        lims = []
        for v, nm, sign in ((u_min, "u_min", -1.0), (u_max, "u_max", 1.0), (u_rate, "u_rate", 1.0)):
            v = getattr(gains, nm, None) if v is None else v
            v = np.full(m, sign * math.inf) if v is None else np.asarray(v, dtype=float)
            v = np.full(m, float(v)) if v.ndim == 0 else v.reshape(-1)
            if v.shape != (m,):
                raise ValueError(f"{nm}: expected {m} values (one per input), got {v.shape}")
            lims.append(v)
        self.u_min, self.u_max, self.u_rate = lims
        if np.any(self.u_min >= self.u_max) or np.any(self.u_rate <= 0):
            raise ValueError("actuator limits: expected u_min < u_max and u_rate > 0")
        self.limited = bool(np.isfinite(lims[0]).any() or np.isfinite(lims[1]).any()
                            or np.isfinite(lims[2]).any())
        self.fusion = None
        if "D" in (law, self.law_out):
            self.fusion = FusionEstimator(self.Ad, self.Bd, self.C, self.K, self.L,
                                          self.node_rows, 0, self.nb,
                                          max_lag=self.hmax - self.L - 40)
        self.reset()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_files(cls, gains: str, predictors: Sequence[str] = (), law: str = "C",
                   **kw) -> Controller:
        """Load a gain file ("wncs-gains/1") and predictor files (or "persistence", "const:N")."""
        from ..formats.gainfile import read_gains
        from .predictor import load_predictor

        gs = read_gains(gains)
        preds = [load_predictor(p, gs.h) for p in predictors]
        return cls(gs, preds, law, **kw)

    @property
    def law_matrix(self) -> np.ndarray:
        """[F0 | H0 | G] (m, n + 2q): the law's one product (read-only view, for the
        running-loop model ``lti.loop``)."""
        v = self._Lw.view()
        v.flags.writeable = False
        return v

    def reset(self) -> None:
        """Forget all history (a fresh run)."""
        n, m, p, q = self.n, self.m, self.p, self.q
        self.ubuf = np.zeros((2 * self.nb, m))  # u[j] at j % nb and j % nb + nb
        self.y = np.zeros(p)
        self.have = np.zeros(p, dtype=bool)
        self._have_all = p == 0           # every row of C has had a packet (then stays so)
        # per-node bookkeeping as Python ints: a tick touches a handful of them, and a numpy
        # scalar access costs more than the arithmetic (this is the latency path)
        self.ts_new = [-1] * self.nnodes
        self.sample_new = [-1] * self.nnodes
        self.rtt = [0] * self.nnodes
        self.Hhat = [0] * self.nnodes
        self.H = 0
        self.w = np.zeros(q)
        self.zeta = np.zeros(q)
        self.xhat = np.zeros(n)
        self.xlaw = np.zeros(n)
        self.u = np.zeros(m)
        self.k = -1
        self._scalar_rows = [np.zeros(1) for _ in range(self.nnodes)]
        self._track_all = False           # every tracked output measured (see _finish)
        self.rejected = 0
        self.stale = 0
        self._pending: tuple | None = None
        self._u_excess: np.ndarray | None = None
        if self.samples is not None:
            self.samples.reset()
            self._nu = np.zeros(self.p)
        self.monitor.reset()
        self.guards.reset()
        self.est.reset()
        if self.fusion is not None:
            self.fusion.reset()
        for pr in self.predictors:
            pr.reset()

    # ------------------------------------------------------------------ helpers
    def _u_at(self, j: int) -> np.ndarray:
        if j < 0 or j <= self.k - self.nb:
            return self.ubuf[0] * 0.0 if j < 0 else self.ubuf[j % self.nb]
        return self.ubuf[j % self.nb]

    def _accept(self, a: Arrival, k: int) -> None:
        # every check before anything is stored (law D's history included): see guards
        node = as_tick(a.node)
        if node is None or not 0 <= node < self.nnodes:
            self.rejected += 1
            return
        g = self.guards
        rows = self.node_rows[node]
        val = a.value
        if isinstance(val, float) and len(rows) == 1:
            v = self._scalar_rows[node]
            v[0] = val
            ok = math.isfinite(val) and g.plausible_scalar(rows[0], val)
        else:
            try:
                v = np.asarray(val, dtype=float).reshape(len(rows))
            except (TypeError, ValueError):
                self.rejected += 1
                return
            ok = bool(np.isfinite(v).all()) and g.plausible(rows, v)
        if not ok:
            self.rejected += 1
            return
        ts = as_tick(a.ts)
        sample = None if a.sample is None else as_tick(a.sample)
        if ts is None or (sample is None and a.sample is not None):
            g.counts["bad_ts"] += 1
            self.rejected += 1
            return
        if 0 <= ts < SERIAL:                 # a u32 from the wire: serial-number arithmetic
            ts = unwrap_serial(ts, k)
        if ts < 0 or ts > k:
            self.rejected += 1
            return
        if sample is not None:
            if 0 <= sample < SERIAL:
                sample = unwrap_serial(sample, k)
            if sample > k:
                if sample > k + g.clock_tolerance:
                    g.counts["clock_ahead"] += 1
                    self.rejected += 1
                    return
                sample = k                   # a node clock ahead within the tolerance
            if sample < ts:
                self.rejected += 1
                return
        if self.samples is not None:         # law T: every sample by its tick, in any order
            if sample is None:
                self.rejected += 1
                return
            self.samples.record(rows, sample, v, ts, node)
        # eq. (3): only a newer packet replaces the held one (by sample, then by echoed ts)
        ts_old = self.ts_new[node]
        key_new = (sample if sample is not None else ts, ts)
        key_old = (self.sample_new[node] if sample is not None else ts_old, ts_old)
        if key_new <= key_old:
            self.stale += 1
            return
        if self.fusion is not None:
            s = sample if sample is not None else ts + (k - ts + 1) // 2
            self.fusion.record(node, s, v, ts)
        self.ts_new[node] = ts
        if sample is not None:
            self.sample_new[node] = sample
        if len(rows) == 1:
            self.y[rows[0]] = v[0]
            self.have[rows[0]] = True
        else:
            self.y[rows] = v
            self.have[rows] = True
        if not self._have_all:
            self._have_all = bool(self.have.all())
            self._track_all = (self.track_rows is not None
                               and bool(self.have[self.track_rows].all()))

    def _predict19(self, x: np.ndarray, H: int, k: int) -> np.ndarray:
        """(19): Ad^H x + sum_{j=k-H}^{k-1} Ad^{k-j-1} Bd u[j]."""
        if H <= 0:
            return x
        s = (k - H) % self.nb
        U = self.ubuf[s:s + H]  # u[k-H], ..., u[k-1]
        return self.Apow[H] @ x + self._conv(H, U)

    def _conv(self, N: int, U: np.ndarray) -> np.ndarray:
        """sum_{i=0}^{N-1} Ad^{N-1-i} Bd U[i] for U (N, m)."""
        if self.m == 1:
            return self.ABrev1[self.hmax - N:] .T @ U[:, 0]
        return np.einsum("inm,im->n", self.ABpow[N - 1::-1], U)

    # ------------------------------------------------------------------ the tick
    def step(self, k: int, arrivals: Iterable[Arrival] = (),
             r: float | Sequence[float] | np.ndarray = 0.0) -> np.ndarray:
        """One control tick: packets arrived in tick k, reference r (q,) -> u[k] (m,)."""
        k = int(k)
        if k <= self.k:
            raise ValueError(f"ticks must increase: got {k} after {self.k}")
        if self._pending is not None:
            self._finish()
        self.k = k
        for a in arrivals:
            self._accept(a, k)
        r = self.guards.reference(r)         # non-finite / implausible: the last good one
        h_ms = 1000.0 * self.h
        rtt, Hhat = self.rtt, self.Hhat
        for i, ts in enumerate(self.ts_new):
            rtt[i] = k - ts if ts >= 0 else 0
        if self.multi:
            npn = int(self.predictors[0].n_nodes)
            hh = self.predictors[0].update([v * h_ms for v in rtt[:npn]])
            for i, v in enumerate(np.asarray(hh).reshape(-1).tolist()):
                Hhat[i] = max(0, v)
        else:
            for i, pr in enumerate(self.predictors[: self.nnodes]):
                Hhat[i] = max(0, int(pr.update(float(rtt[i]) * h_ms)))
        # the monitor: a few integer compares (data age per node inside the certified region?);
        # its action applies only where a region is certified
        mon = self.monitor
        if self.samples is not None:              # law T (module docstring)
            xl, inside = lawt.fuse(self, k)
            out = not mon.check_flag(inside) and mon.certified
            xhat = self.xhat
            zeta = self.F1 @ xl + self.w
            self.H = self.NT
            self.apply_tick = k + self.La
            law = "T"
        else:
            out = not mon.check(k, self.ts_new) and mon.certified
            xhat = self.est.estimate(self.y, self.have)
            self.xhat = xhat
            zeta = self.F1 @ xhat + self.w
            law = self.law_out if out and mon.action == "switch" else self.law
        self.law_active = law
        if law == "T":
            pass
        elif law == "A":
            self.H = 0
            xl = xhat
        elif law in ("B", "C"):
            H = Hhat[0] if law == "B" else max(Hhat)
            H = min(max(H, self.floor), self.hmax)
            self.H = H
            xl = self._predict19(xhat, H, k)
        else:  # D
            fu = self.fusion
            fu.advance(k, self._u_at)
            T = k + fu.d_ca + self.L
            N = min(T - fu.t_c, self.hmax)
            T = fu.t_c + N
            U = fu.inputs_to(k, T, self._u_at)
            xl = self.Apow[N] @ fu.x
            if N > 0:
                xl = xl + self._conv(N, U)
            self.H = N
            zeta = self.F1 @ xl + self.w
        self._lz_x[:] = xl
        self._lz_r[:] = r
        self._lz_z[:] = zeta
        u = self._Lw @ self._lz                   # F0 xl + H0 r + G zeta
        if not all(map(math.isfinite, u.tolist())):  # never store a non-finite input
            u = np.zeros(self.m)
            self.rejected += 1
        if out and mon.action == "hold":
            u = self.u.copy()
        self._u_excess = None
        if self.limited:
            raw = u
            lo = np.maximum(self.u_min, self.u - self.u_rate) if k > 0 else self.u_min
            hi = np.minimum(self.u_max, self.u + self.u_rate) if k > 0 else self.u_max
            u = np.minimum(np.maximum(raw, lo), hi)
            if not np.array_equal(u, raw):
                self._u_excess = raw - u      # > 0: limited from above
                self.guards.counts["u_limited"] = self.guards.counts.get("u_limited", 0) + 1
        self.u = u
        self.zeta = zeta
        self.xlaw = xl
        j = k % self.nb
        self.ubuf[j] = u
        self.ubuf[j + self.nb] = u
        # the estimator (16) and integrator updates for k+1 do not change u[k]: they run in
        # prepare_next() (after u is sent) or, at the latest, first thing in the next step
        self._pending = (k, r.copy(), xhat)
        return u.copy()

    def _finish(self) -> None:
        """Estimator (16) and integrator updates of the last step, for tick k + 1."""
        k, r, xhat = self._pending
        self._pending = None
        if self.fusion is not None and self.law != "D":  # law D kept current for "switch"
            self.fusion.advance(k, self._u_at)
        if self.samples is None:          # law T fused its sample in step
            kd = self.est.input_delay
            if self.kd_auto and self.estimator_kind == "kalman":
                kd = self.L + int(self.rtt[0]) // 2
            self.est.update(self.y, self.have, self._u_at(k - kd), self._have_all)
        rtt = self.rtt
        if max((rtt[i] for i in self._track_nodes), default=0) > self.guards.integrator_max_age:
            self.guards.counts["integrator_frozen"] += 1   # no wind-up on stale data
            return
        if self.samples is not None:      # law T: predicted output + measured innovation
            yt = self.C_track @ (self.xlaw + self.SK @ self._nu)
            if self.track_rows is not None:
                yt = yt + self._nu[self.track_rows]
        else:
            yt = self.y[self.track_rows] if self._track_all else self.C_track @ xhat
        dw = r - yt
        ex = self._u_excess
        if ex is not None and np.any((self.G @ dw) * ex > 0):
            self.guards.counts["integrator_clamped"] = (
                self.guards.counts.get("integrator_clamped", 0) + 1)   # anti-windup
            return
        self.w = self.w + dw

    def prepare_next(self) -> None:
        """Optional, after u[k] has been sent: the updates of the estimator (16) and the
        integrator for tick k + 1, and the predictors' precomputation of what the next tick
        needs independently of its packets (``GruPredictor.prepare``), so that the next
        ``step``, the latency path, is shorter. Without it the next ``step`` does the first
        part itself; the commands are identical either way."""
        if self._pending is not None:
            self._finish()
        for prep in self._prepares:
            prep()

    @property
    def state(self) -> dict:
        """Loggable snapshot: tick, estimates, horizons, RTTs (samples), zeta, u, counters."""
        return {
            "k": self.k, "xhat": self.xhat.copy(), "xlaw": self.xlaw.copy(), "H": self.H,
            "Hhat": np.array(self.Hhat), "rtt": np.array(self.rtt), "zeta": self.zeta.copy(),
            "u": self.u.copy(), "rejected": self.rejected, "stale": self.stale,
            "law_active": self.law_active, **self.monitor.state(),
            **self.guards.counts, **self._law_t_state(),
        }

    def _law_t_state(self) -> dict:
        if self.samples is None:
            return {}
        return {"lag_actuator": self.La, "lag_sensor": self.Ls,
                "late_samples": self.samples.late}

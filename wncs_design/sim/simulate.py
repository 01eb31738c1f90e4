"""Closed-loop WNCS simulation of Section V-C/V-D: the plant (35) with its L-sample input delay,
the Fig. 8 packet exchange over two links with per-packet delays from an RTT trace, and runtime
controllers (laws A-D, and T) side by side on the same trace and the same noise.

Tick k (period h) in this order: (1) the plant node samples theta[k] and sends [TS, theta, k]
where TS is the command it holds (Sensor1 packet); the Sensor2 node samples alpha[k] + noise and
sends [TS2, alpha, k] where TS2 is the newest controller poll it received; (2) the controller
gets the packets that arrived by k and computes u[k], sending [k, u] to the plant and a poll [k]
to Sensor2; (3) the plant node takes the newest command delivered by k (hold-last, eq. (3)) into
its L-sample delay line and x[k+1] = Ad x[k] + Bd u_plant[k - L] (35); for law (T) the plant node
instead takes the command scheduled for k (``runtime.lawt.ActuatorBuffer``; hold if missing).
A hop with delay 0 is delivered in the same tick (computation is instantaneous); the loop delay of law (A) is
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
from ..runtime.lawt import ActuatorBuffer
from ..runtime.predictor import RttPredictor
from .delays import LinkDelays  # noqa: F401 (part of this module's interface)
from .predictors import (  # noqa: F401 (part of this module's interface)
    SharedPredictor,
    default_predictor_kind,
    make_predictors,
)
from .setup import DEG, Reference, SimSetup, default_setup, reference_matrix, reference_signal

# ----------------------------------------------------------------------------- reference


def reference_profile(n: int, h: float, amp_deg: float = 5.0, hold_s: float = 8.0,
                      ramp_s: float = 2.0, start_s: float = 1.0) -> np.ndarray:
    """Theta reference [rad] (Section V-D): 0 until ``start_s``, ramp to +amp, then between
    +amp and -amp with linear ramps of ``ramp_s`` every ``hold_s + ramp_s`` seconds."""
    ref = Reference("trapezoid", amp_deg, start_s, ramp_s, hold_s)
    return reference_signal(ref, n, h) * DEG


# ----------------------------------------------------------------------------- one loop


class _Loop:
    """Plant (35) + input delay line + the network nodes, for one controller."""

    def __init__(self, ctrl: Controller, n: int, nx: int, m: int, p: int, nn: int,
                 pad: int) -> None:
        self.ctrl = ctrl
        self.x = np.zeros(nx)
        self.inbox_c: list[list] = [[] for _ in range(n + pad)]  # controller arrivals
        self.inbox_p: list[list] = [[] for _ in range(n + pad)]  # plant (node 0): (ts, u)
        self.inbox_s: list[list] = [[] for _ in range(n + pad)]  # other nodes: (node, ts)
        self.held_ts, self.held_u = -1, np.zeros(m)
        # law T: the actuator node applies each command at the tick it carries (runtime.lawt)
        self.act = ActuatorBuffer() if ctrl.law == "T" else None
        self.poll_ts = [-1] * nn
        self.line: list[np.ndarray] = []  # u_plant[k-L], ..., u_plant[k-1]
        self.alive = True
        self.X = np.full((n, nx), np.nan)
        self.U = np.full((n, m), np.nan)
        self.UP = np.full((n, m), np.nan)
        self.YM = np.full((n, p), np.nan)
        self.H = np.full(n, -1, dtype=np.int64)
        self.Hhat = np.full((n, max(nn, 2)), -1, dtype=np.int64)
        self.RTT = np.full((n, max(nn, 2)), -1, dtype=np.int64)
        self.XH = np.full((n, nx), np.nan)
        self.XL = np.full((n, nx), np.nan)
        self.INSIDE = np.zeros(n, dtype=np.int8)  # runtime monitor, per tick
        self.diverged_at = -1


def simulate_loops(
    controllers: dict[str, Controller],
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, L: int,
    delays: LinkDelays, reference: np.ndarray, noise: np.ndarray,
    *, diverge_deg: float = 30.0, diverge: np.ndarray | None = None,
    x0: np.ndarray | None = None,
) -> dict[str, _Loop]:
    """Run every controller on its own copy of the plant over the same delays and noise.

    The network nodes are those of the controllers (``Controller.node_rows``: the rows of C
    each node measures; node 0 also holds the actuator and echoes the command it holds, the
    others echo the newest poll they received); node i's packets take ``delays`` column i.
    C : (p, n). reference (N,) or (N, q) [model units]. noise (N, p) added to the measured
    outputs, or (N,) added to row 1 (the paper's alpha). diverge : (p,) the run stops when
    |y_i| = |C_i x| exceeds it (inf: not checked); default: ``diverge_deg`` on row 1 (alpha).
    Returns the per-controller loop records (arrays of length N = delays.n).
    """
    N = delays.n
    Ad = np.asarray(Ad, float)
    nx = Ad.shape[0]
    Bd = np.asarray(Bd, float).reshape(nx, -1)
    m = Bd.shape[1]
    C = np.atleast_2d(np.asarray(C, float))
    p = C.shape[0]
    node_rows = [list(r) for r in next(iter(controllers.values())).node_rows]
    if any([list(r) for r in c.node_rows] != node_rows for c in controllers.values()):
        raise InputError("every controller of one simulation must have the same node_rows")
    nn = len(node_rows)
    if delays.nnodes < nn:
        raise InputError(f"the delays have {delays.nnodes} link(s) for {nn} node(s)")
    noise = np.asarray(noise, float)
    if noise.ndim == 1:
        z = np.zeros((N, p))
        z[:, 1 if p > 1 else 0] = noise
        noise = z
    if diverge is None:
        diverge = np.full(p, math.inf)
        diverge[1 if p > 1 else 0] = diverge_deg * DEG
    lim = np.asarray(diverge, float).reshape(p)
    check = np.isfinite(lim)
    Cc, limc = C[check], lim[check]
    pad = int(max(delays.down.max(), delays.up.max(), 0)) + 2
    loops = {name: _Loop(c, N, nx, m, p, nn, pad) for name, c in controllers.items()}
    for lp in loops.values():
        if x0 is not None:
            lp.x = np.asarray(x0, float).copy()
    down, up = delays.down, delays.up
    L = int(L)
    single = [len(r) == 1 for r in node_rows]
    for k in range(N):
        r = reference[k]
        dk, uk = down[k], up[k]
        for lp in loops.values():
            if not lp.alive:
                continue
            x = lp.x
            # (1) nodes sample x[k]; node 0 echoes the command the plant holds, the others
            # the newest poll
            y = C @ x + noise[k]
            lp.YM[k] = y
            for i, rows in enumerate(node_rows):
                ts = lp.held_ts if i == 0 else lp.poll_ts[i]
                if ts >= 0 and uk[i] >= 0:
                    v = float(y[rows[0]]) if single[i] else y[rows]
                    lp.inbox_c[k + uk[i]].append(Arrival(i, ts, v, k))
            # (2) controller: packets arrived by k -> u[k]; command and polls sent
            arr = lp.inbox_c[k]
            lp.inbox_c[k] = []
            u = lp.ctrl.step(k, arr, r)
            st = lp.ctrl
            lp.H[k] = st.H
            lp.Hhat[k, : len(st.Hhat)] = st.Hhat
            lp.RTT[k, : len(st.rtt)] = st.rtt
            lp.XH[k] = st.xhat
            lp.XL[k] = st.xlaw
            lp.INSIDE[k] = st.monitor.inside
            if dk[0] >= 0:
                lp.inbox_p[k + dk[0]].append((k, u) if lp.act is None
                                             else (k, u, st.apply_tick))
            for i in range(1, nn):
                if dk[i] >= 0:
                    lp.inbox_s[k + dk[i]].append((i, k))
            # (3) nodes take what arrived by k: newest by ts (eq. (3)); plant delay line
            if lp.act is None:
                for ts, uu in lp.inbox_p[k]:
                    if ts > lp.held_ts:
                        lp.held_ts, lp.held_u = ts, uu
            else:
                ts, uu = lp.act.step(k, lp.inbox_p[k])
                if ts >= 0:
                    lp.held_ts, lp.held_u = ts, uu
            lp.inbox_p[k] = []
            for i, ts in lp.inbox_s[k]:
                lp.poll_ts[i] = max(lp.poll_ts[i], ts)
            lp.inbox_s[k] = []
            if L > 0:
                lp.line.append(lp.held_u)
                u_act = lp.line.pop(0) if len(lp.line) > L else np.zeros(m)
            else:
                u_act = lp.held_u
            lp.U[k], lp.UP[k] = u, u_act
            lp.X[k] = x
            # (3) plant (35)
            xn = Ad @ x + (Bd[:, 0] * u_act[0] if m == 1 else Bd @ u_act)
            if not (np.all(np.isfinite(xn)) and np.all(np.abs(Cc @ xn) <= limc)):
                lp.alive = False
                lp.diverged_at = k + 1
            lp.x = xn
    return loops


def describe_figures(summary: dict[str, Any], setup: SimSetup | None) -> list[str]:
    """Human-readable figures of a run summary, with the signals' names and units:
    "rms tracking 1.328 deg", "max |alpha| 0.73 deg", "max |u| 0.113"."""
    out = []
    su = setup
    if su is None:
        return [f"{k} {v:.4g}" for k, v in summary.items()
                if k.startswith(("rms_tracking", "max_abs")) and isinstance(v, float)]
    for sig in su.tracked:
        for key in (sig.key("rms_tracking"), "rms_tracking" + (f"_{sig.unit}" if sig.unit else "")):
            if key in summary:
                lab = "rms tracking" + ("" if len(su.tracked) == 1 else f" {sig.name}")
                out.append(f"{lab} {summary[key]:.3f}{' ' + sig.unit if sig.unit else ''}")
                break
    for sig in su.outputs:
        if sig.key("max_abs") in summary:
            out.append(f"max |{sig.name}| {summary[sig.key('max_abs')]:.3g}"
                       f"{' ' + sig.unit if sig.unit else ''}")
    shown = False
    for sig in su.inputs:   # per input in its display unit, where the figures have it
        if sig.key("max_abs") in summary and sig.key("max_abs") != "max_abs_u":
            out.append(f"max |{sig.name}| {summary[sig.key('max_abs')]:.3g}"
                       f"{' ' + sig.unit if sig.unit else ''}")
            shown = True
    if not shown:
        out.append(f"max |u| {summary['max_abs_u']:.3f} (model units)")
    return out


def monitor_summary(ctrl: Controller, h: float) -> dict[str, Any]:
    """The runtime monitor's figures of a run: region certified, ticks and seconds outside,
    longest excursion (ticks, seconds)."""
    m = ctrl.monitor
    return {"region_certified": m.certified, "ticks_outside": m.ticks_outside,
            "time_outside_s": m.ticks_outside * h, "longest_excursion": m.longest,
            "longest_excursion_s": m.longest * h}


# ----------------------------------------------------------------------------- results


@dataclass
class ControllerRun:
    """One controller's trajectory and figures (units: the model's; figures in display units,
    keys named after the spec's signals, e.g. ``rms_tracking_deg``, ``max_abs_alpha_deg``).

    x (N, n); u, u_plant (N,) for one input, (N, m) for several; y_meas (N, p) the measured
    outputs with noise; alpha_meas: y_meas's noisy row of the paper's layout (row 1), kept
    for RUN.h5 "wncs-run/1"."""

    name: str
    law: str
    x: np.ndarray
    u: np.ndarray
    u_plant: np.ndarray
    y_meas: np.ndarray
    H: np.ndarray
    Hhat: np.ndarray
    rtt: np.ndarray
    xhat: np.ndarray
    xlaw: np.ndarray
    stable: bool
    diverged_at_s: float
    figures: dict
    rejected: int = 0
    stale: int = 0
    inside_region: np.ndarray | None = None
    monitor: dict = field(default_factory=dict)

    @property
    def alpha_meas(self) -> np.ndarray:
        return self.y_meas[:, 1 if self.y_meas.shape[1] > 1 else 0]

    @property
    def max_abs_u(self) -> float:
        return self.figures["max_abs_u"]

    def __getattr__(self, key: str) -> Any:  # rms_tracking_deg, max_abs_alpha_deg, ...
        figs = self.__dict__.get("figures") or {}
        if key in figs:
            return figs[key]
        raise AttributeError(key)

    def summary(self) -> dict[str, Any]:
        return {"law": self.law, "stable": self.stable, "diverged_at_s": self.diverged_at_s,
                **self.figures, "rejected": self.rejected, "stale": self.stale, **self.monitor}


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
    setup: SimSetup | None = None

    def summary(self) -> dict[str, dict[str, Any]]:
        return {name: r.summary() for name, r in self.runs.items()}


def _figures(lp: _Loop, ref: np.ndarray, h: float, C: np.ndarray, C_track: np.ndarray,
             setup: SimSetup, settle: int) -> dict[str, Any]:
    """RMS tracking error per tracked output (after ``settle`` ticks; inf if diverged), max
    |y_i| per measured output, max |u|, in display units, keyed by the signals' names."""
    ok = np.isfinite(lp.X[:, 0])
    stable = lp.diverged_at < 0
    X = lp.X[ok]
    R = np.asarray(ref, float).reshape(len(ref), -1)[ok]
    out: dict[str, Any] = {"stable": bool(stable),
                           "diverged_at_s": float("nan") if stable else lp.diverged_at * h}
    rms = []
    for j, sig in enumerate(setup.tracked):
        row = C_track[j]
        hit = np.flatnonzero(row)
        yt = X[:, hit[0]] * row[hit[0]] if len(hit) == 1 and row[hit[0]] == 1.0 else X @ row
        e = yt - R[:, j]
        e = e[settle:] if e.size > settle else e
        v = float(np.sqrt(np.mean(e**2)) / sig.per_unit) if e.size else float("nan")
        rms.append(v if stable else float("inf"))
    if len(rms) == 1:
        out["rms_tracking" + (f"_{setup.tracked[0].unit}" if setup.tracked[0].unit else "")] = rms[0]
    else:
        for sig, v in zip(setup.tracked, rms, strict=True):
            out[sig.key("rms_tracking")] = v
    for i, sig in enumerate(setup.outputs):
        row = C[i]
        hit = np.flatnonzero(row)
        yi = X[:, hit[0]] * row[hit[0]] if len(hit) == 1 and row[hit[0]] == 1.0 else X @ row
        out[sig.key("max_abs")] = (float(np.max(np.abs(yi)) / sig.per_unit) if ok.any()
                                   else float("nan"))
    out["max_abs_u"] = float(np.nanmax(np.abs(lp.U))) if ok.any() else float("nan")
    for j, sig in enumerate(setup.inputs):
        if sig.key("max_abs") != "max_abs_u":
            out[sig.key("max_abs")] = (float(np.nanmax(np.abs(lp.U[:, j])) / sig.per_unit)
                                       if ok.any() else float("nan"))
    return out


# ----------------------------------------------------------------------------- top level


def run_simulation(
    gains: Any,
    delays: LinkDelays,
    controllers: Sequence[str] = ("A", "B", "C"),
    *,
    seed: int = 0,
    predictors: str | Callable[[], list[RttPredictor]] = "persistence",
    noise_deg: float | None = None,
    diverge_deg: float | None = None,
    reference: np.ndarray | None = None,
    controller_options: dict[str, Any] | None = None,
    setup: SimSetup | None = None,
) -> SimResult:
    """Section V-C/V-D experiment for a GainSet on given delays; controllers are law letters
    (optionally "C:oracle" style "LAW:predictors" overrides).

    setup : names, units, nodes, reference, noise, divergence (``sim.setup``); default
        ``default_setup(gains)`` (the paper's for a gain file of the pendulum's layout).
    noise_deg, diverge_deg : the paper's knobs, override the setup's noise / divergence limit
        of row 1 (alpha) [display units]. Noise: uniform +-noise per output (seeded).
    """
    h, L = float(gains.h), int(gains.L)
    N = delays.n
    su = setup or default_setup(gains)
    p = len(su.outputs)
    if noise_deg is not None or diverge_deg is not None:
        row = 1 if p > 1 else 0
        nz, dv = su.noise.copy(), su.diverge.copy()
        if noise_deg is not None:
            nz[row] = noise_deg
        if diverge_deg is not None:
            dv[row] = diverge_deg
        su = su.replace(noise=nz, diverge=dv)
    rng = np.random.default_rng(seed)
    noise = su.noise_samples(N, rng)
    ref = (reference_matrix(su, N, h, su.extra.get("base_dir", ".")) if reference is None
           else np.asarray(reference, float))
    nn = len(su.node_rows)
    ctrls: dict[str, Controller] = {}
    opts = dict(controller_options or {})
    opts.setdefault("node_rows", [list(r) for r in su.node_rows])
    for key in ("u_min", "u_max", "u_rate"):
        if getattr(su, key, None) is not None and key not in opts:
            opts[key] = getattr(su, key)
    shared: dict[Any, list[SharedPredictor]] = {}
    for spec in controllers:
        name = spec
        law, _, pk = spec.partition(":")
        law = law.upper()
        if law not in LAWS:
            raise InputError(f"unknown controller {spec!r}; expected one of {', '.join(LAWS)}")
        kind = pk or predictors
        if law == "T" and opts.get("monitor") == "switch":
            raise InputError("law T: monitor action 'switch' is not supported (alarm or hold)")
        if law in ("A", "D", "T") and str(opts.get("monitor_law")).upper() not in ("B", "C"):
            preds: list = []  # these laws use no RTT prediction (nor the monitor's law)
        else:
            if kind not in shared:
                def fac(i: int, kind=kind):
                    return lambda: (kind() if callable(kind)
                                    else make_predictors(kind, h, delays, nn))[i]
                n_p = len(kind() if callable(kind) else make_predictors(kind, h, delays, nn))
                shared[kind] = [SharedPredictor(fac(i)) for i in range(n_p)]
            preds = [sp.proxy() for sp in shared[kind]]
        ctrls[name] = Controller(gains, preds, law, **opts)
    loops = simulate_loops(ctrls, gains.Ad, gains.Bd, gains.C, L, delays, ref, noise,
                           diverge=su.diverge_model)
    C = np.atleast_2d(np.asarray(gains.C, float))
    Ct = np.atleast_2d(np.asarray(gains.C_track, float)).reshape(-1, C.shape[1])
    settle = int(round(1.0 / h))
    runs = {}
    for name, lp in loops.items():
        fig = _figures(lp, ref, h, C, Ct, su, settle)
        stable, div = fig.pop("stable"), fig.pop("diverged_at_s")
        c = lp.ctrl
        U, UP = (lp.U[:, 0], lp.UP[:, 0]) if lp.U.shape[1] == 1 else (lp.U, lp.UP)
        runs[name] = ControllerRun(name, c.law, lp.X, U, UP, lp.YM, lp.H, lp.Hhat,
                                   lp.RTT, lp.XH, lp.XL, stable, div, fig, rejected=c.rejected,
                                   stale=c.stale, inside_region=lp.INSIDE,
                                   monitor=monitor_summary(c, h))
    row = 1 if p > 1 else 0
    su = su.replace(extra={**su.extra, "C": C, "C_track": Ct})
    return SimResult(h, L, np.arange(N) * h, ref, delays, runs, seed, float(su.diverge[row]),
                     float(su.noise[row]), setup=su)


def simulate(
    gains: Any,
    trace: Any,
    controllers: Sequence[str] = ("A", "B", "C"),
    *,
    duration_s: float | None = None,
    seed: int = 0,
    predictors: str | None = None,
    split2: str = "uplink",
    diverge_deg: float | None = None,
    controller_options: dict[str, Any] | None = None,
    setup: SimSetup | None = None,
) -> SimResult:
    """Simulate controllers side by side on a recorded RTT trace (``wncs simulate``).

    Parameters
    ----------
    gains : str, PathLike or GainSet
        A gain file or a GainSet.
    trace : str, PathLike or Trace
        An RTT trace file (CSV or HDF5) or a Trace (``wncs_design.network.generate``).
    controllers : sequence of str
        Law letters ``"A"`` .. ``"D"``, ``"T"``, optionally ``"LAW:predictors"`` (e.g. ``"C:oracle"``).
    duration_s : float, optional
        Length [s] (default: the whole trace when it is on the gains' clock).
    seed : int
        Seed of the measurement noise.
    predictors : str, optional
        RTT predictors of laws B, C: ``"gru"``, ``"persistence"``, ``"oracle"`` (default: the
        shipped GRU if present, else persistence).
    split2 : str
        How RTT2 splits into up- and downlink delays (eq. (2)-(3)).
    diverge_deg : float, optional
        |alpha| [deg] beyond which a run counts as diverged (default: the setup's divergence
        criterion per output).
    controller_options : dict, optional
        Keyword arguments of every ``Controller`` (e.g. ``monitor``, ``monitor_law``).
    setup : SimSetup, optional
        Signal names and units, reference, noise and divergence per output, node layout
        (:func:`wncs_design.sim.setup.setup_from_spec`; default: from the gain file's shape).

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
    su = setup or default_setup(gs)
    n = None if duration_s is None else int(round(duration_s / gs.h))
    if n is None and tr.h is not None and abs(tr.h - gs.h) < 1e-9:
        n = len(tr.t)
    delays = LinkDelays.from_trace(tr, gs.h, split2, n, len(su.node_rows))
    kind = predictors or default_predictor_kind(gs.h, len(su.node_rows))
    res = run_simulation(gs, delays, controllers, seed=seed, predictors=kind,
                         diverge_deg=diverge_deg, controller_options=controller_options,
                         setup=su)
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

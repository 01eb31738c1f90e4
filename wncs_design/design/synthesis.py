"""Step 2 (synthesis): a state feedback F0 (u = F0 x, eq. 7/14) maximizing the certified d_M.

The closed loop x[k+1] = Ad x[k] + Bd F0 x[k - d(k)] is bilinear in (F0, LKF matrices), so we
use an analysis-and-improve iteration, always closed by the step-1 analysis:

1. **LQR-weight scan** (the baseline the result must beat): the spec's LQR gain is analyzed
   first (Jensen+RCC, then the criterion, by bisection); then discrete LQR gains for a grid of
   (Q, R) around the spec's weights are screened by the constant-delay bound (necessary),
   scored by one cheap Jensen+RCC SDP each (margin t at the start gain's Jensen d_M + 1), and
   the best few analyzed with the criterion by bisection (``analysis.max_certified_dM``).
2. **Gain-scale search** (:func:`scale_search`): the certified d_M along alpha F for the best
   gain so far, alpha on a grid; each alpha screened by the constant-delay bound and by a
   performance guard (the delay-free loop Ad + Bd F0 no slower than ``max_time_constant``,
   default 5 x the LQR gain's), then asked with one SDP whether it beats the best, and only
   then bisected. This is the classical low-gain trade of delay robustness against speed.
3. **Improve** (``method="nelder-mead"``, :func:`improve_nelder_mead`, budget
   10 x ``max_iters`` margin SDPs in total, default ``DEFAULT_MAX_ITERS``): at the target D =
   (best certified) + 1, maximize the equilibrated SDP
   margin t*(F0) of the criterion over the gain by Nelder-Mead on log-multipliers of its
   entries; candidates that fail the constant-delay necessary condition on [d_m, D] or the
   guard are rejected without an SDP; when t* > 0 the gain is analyzed afresh and verified, and
   D grows. ``method="gradient"`` (:func:`improve`) ascends t* along its exact first-order
   sensitivity instead: by the envelope theorem dt*/dtheta = sum_b <Z_b, dY_b/dtheta> with Z_b
   the optimal duals of the (equilibrated) block constraints; t* is a max-min of eigenvalues,
   non-smooth, and the ascent zigzags (measured: t* at 26 from -2.9e-5 to -2.3e-5 in 40 s).
4. **Final analysis**: the F0 found is analyzed by bisection (the scale search's own analysis
   when nothing improved on it) and its verified certificate is what is reported; the LQR
   baseline is reported beside it.

Measured on the paper plant (issue 3, d_m = 5, wirtinger, 2-core machine): the spec's LQR gain
is certified to 25 (margin 1.2e-6, Clarabel "optimal"), the best two scan gains to 23; the
gain-scale search certifies 0.625 x LQR = [0.9311, 0.1877, 1.2244, 0.3726] to 34 (margin
1.2e-5, "optimal", delay-free time constant 0.91 s against 0.22 s for LQR and a 1.11 s guard);
the whole default synthesis then took about 48 s on an idle machine (when its stages were
budgeted in seconds, and so gave 34 under load and 36 on an idle machine). Every stage is now
budgeted in counts (grids, SDPs, steps), the start is the spec's LQR gain and the solver runs on
one thread, so the same spec gives the same gains on every machine (``time_budget_s`` remains
an optional upper bound that stops early; the gain file records the budget). Today (issue 16):
d in [5, 36], 99 SDPs in 19-22 s with ``lmi.ipm`` against 96 in 40 s with Clarabel, the same F0
to 5e-12 relative (``benchmarks/bench_lmi.py --synth``). Nelder-Mead from the LQR gain alone
had reached
26 after ~130 s, 28 after ~300 s and 29 after ~510 s. Before the equilibration (trace
normalization) t* was 0 at v = 0 for every infeasible target, which is why the former
gradient ascent stalled at t* ~ -1e-9.

theta are the gain entries in balanced coordinates (F0 T with T the balancing scales), so all
entries have comparable sensitivity.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InfeasibleError
from ..lmi import analysis, criteria
from .improve import QuadraticMaps, improve, improve_nelder_mead, margin_and_gradient
from .search import (
    DEFAULT_ALPHAS,
    ScaleEntry,
    ScanEntry,
    default_grid,
    lqr_gain,
    lqr_scan,
    nominal_time_constant,
    scale_search,
)

__all__ = ["DEFAULT_ALPHAS", "DEFAULT_MAX_ITERS", "QuadraticMaps", "ScaleEntry", "ScanEntry",
           "SynthesisResult", "default_grid", "improve", "improve_nelder_mead", "lqr_gain",
           "lqr_scan", "margin_and_gradient", "nominal_time_constant", "scale_search",
           "d_M_cap", "spec_solvers", "synthesize", "synthesize_gainset"]

# The default improvement budget after the gain-scale search, in units of 10 Nelder-Mead margin
# SDPs (``max_iters``; 10 x max_iters SDPs in total over all targets): a count, not seconds, so
# the same spec gives the same gains on every machine
DEFAULT_MAX_ITERS = 3
SDPS_PER_ITER = 10


@dataclass
class SynthesisResult:
    """F0 found, its final analysis, the LQR baseline and a log of the improvement."""

    F0: np.ndarray
    result: analysis.MaxDelayResult
    baseline: ScanEntry | None
    scan: list[ScanEntry] = field(default_factory=list)
    history: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    scale: list[ScaleEntry] = field(default_factory=list)
    max_time_constant: float = float("inf")   # samples, the guard used

    @property
    def d_M(self) -> int | None:
        return self.result.d_M


def synthesize(
    Ad: np.ndarray,
    Bd: np.ndarray,
    d_m: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    F_start: np.ndarray | None = None,
    Q: np.ndarray | None = None,
    R: np.ndarray | None = None,
    scan: bool = True,
    analyse_top: int = 1,
    max_iters: int = DEFAULT_MAX_ITERS,
    time_budget_s: float | None = None,
    d_cap: int = 200,
    progress: Callable[[str], None] | None = None,
    method: str = "nelder-mead",
    scale: bool = True,
    max_time_constant: float | None = None,
    solvers: tuple[str, ...] = analysis.DEFAULT_SOLVERS,
) -> SynthesisResult:
    """Find F0 maximizing the certified d_M for d(k) in [d_m, d_M] (eq. 14).

    Stages (modules ``search`` and ``improve``): the start gain and the LQR scan (baseline: the
    ``analyse_top`` best-screened scan
    gains are analyzed with ``criterion``), the gain-scale search
    (:func:`scale_search`, ``scale``), then the improvement (``method``; budget ``max_iters``:
    10 x max_iters margin SDPs in total for Nelder-Mead, max_iters steps for the gradient;
    ``time_budget_s`` only an optional upper bound that stops early), then the final
    analysis. ``max_time_constant`` [samples] bounds the slowest mode of the
    delay-free loop Ad + Bd F0 for every gain the scale search and Nelder-Mead may return
    (default: 5 x that of the start gain, or of the best baseline gain).
    Raises InfeasibleError if no gain (scan or start) is certified for even [d_m, d_m + 1].
    """
    t0 = time.perf_counter()
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float).reshape(Ad.shape[0], -1)
    entries: list[ScanEntry] = []
    cands: list[tuple[np.ndarray, int]] = []
    D_screen = d_m + 1
    if F_start is not None:
        F_start = np.atleast_2d(np.asarray(F_start, dtype=float))
        rj = analysis.max_certified_dM(Ad, Bd @ F_start, d_m, "jensen", d_cap=d_cap,
                                       solvers=solvers)
        r = analysis.max_certified_dM(Ad, Bd @ F_start, d_m, criterion, d_cap=d_cap,
                                      solvers=solvers, from_top=True)
        if progress:
            progress(f"start gain: jensen d_M={rj.d_M}, {criterion} d_M={r.d_M}")
        if r.d_M is not None:
            cands.append((F_start, r.d_M))
        if rj.d_M is not None:
            D_screen = rj.d_M + 1
    if scan:
        Q = Q if Q is not None else np.eye(Ad.shape[0])
        R = R if R is not None else np.eye(Bd.shape[1])
        entries = lqr_scan(Ad, Bd, d_m, Q, R, criterion, D_screen=D_screen,
                           analyse_top=analyse_top, d_cap=d_cap, progress=progress,
                           solvers=solvers)
    for e in entries:
        if e.d_M is not None:
            cands.append((e.F0, e.d_M))
    if not cands:
        raise InfeasibleError(
            f"no candidate gain is certified by the {criterion} criterion even for d in "
            f"[{d_m}, {d_m + 1}]; the plant may not be stabilisable by static feedback at this "
            "delay (try a smaller --dm or another --criterion)"
        )
    F_base, D_base = max(cands, key=lambda c: c[1])
    if max_time_constant is None:
        ref = F_start if F_start is not None else F_base
        max_time_constant = 5.0 * nominal_time_constant(Ad, Bd, ref)
    scale_rows: list[ScaleEntry] = []
    scale_res = None
    if scale:
        F_s, D_s, scale_rows, scale_res = scale_search(
            Ad, Bd, F_base, d_m, D_base, criterion, max_time_constant=max_time_constant,
            d_cap=d_cap, progress=progress, solvers=solvers)
        if D_s > D_base:
            F_base, D_base = F_s, D_s
    F_best, D_best, hist = (F_base, D_base, [])
    nm_certs: dict = {}
    may_improve = max_iters > 0 and (time_budget_s is None or time_budget_s > 0)
    if may_improve and method == "gradient":
        F_best, D_best, hist = improve(Ad, Bd, F_base, d_m, D_base, criterion, max_iters,
                                       float("inf") if time_budget_s is None else time_budget_s,
                                       progress=progress, solvers=solvers)
    elif may_improve:
        F_best, D_best, hist = improve_nelder_mead(Ad, Bd, F_base, d_m, D_base, criterion,
                                                   max_evals=SDPS_PER_ITER * max_iters,
                                                   time_budget_s=time_budget_s,
                                                   progress=progress,
                                                   max_time_constant=max_time_constant,
                                                   certificates=nm_certs, solvers=solvers)
    if scale_res is not None and scale_res.d_M == D_best and np.array_equal(F_best, F_base):
        final = scale_res   # the step-1 analysis (bisection, verified) of this very F0
    else:   # the improvement's own verified certificate at D_best starts the bisection
        final = analysis.max_certified_dM(Ad, Bd @ F_best, d_m, criterion, d_cap=d_cap,
                                          solvers=solvers, start=D_best,
                                          known=nm_certs.get(D_best))
    if final.d_M is None or final.d_M < D_base:
        # cannot happen for a verified improvement; keep the baseline rather than regress
        F_best = F_base
        final = analysis.max_certified_dM(Ad, Bd @ F_best, d_m, criterion, d_cap=d_cap,
                                          solvers=solvers, start=D_base)
    baseline = next((e for e in entries if e.d_M is not None), None)
    return SynthesisResult(F_best, final, baseline, entries, hist, time.perf_counter() - t0,
                           scale_rows, float(max_time_constant))


#: the synthesis' d_M cap of a spec without design.d_M_range
DEFAULT_D_M_CAP = 200


def d_M_cap(design) -> int:
    """The largest d_M the synthesis analyzes for a spec's ``design`` section: its
    ``d_M_range[1]``, else ``DEFAULT_D_M_CAP``."""
    rng = getattr(design, "d_M_range", None)
    return int(rng[1]) if rng else DEFAULT_D_M_CAP


def spec_solvers(design) -> tuple[str, ...]:
    """The SDP solvers a spec's ``design.solver`` names, in order: ``name``, its ``fallback``,
    then the rest of ``lmi.analysis.DEFAULT_SOLVERS`` (all of them when it names none)."""
    named = [str(design.solver[k]).upper() for k in ("name", "fallback")
             if design.solver.get(k)]
    return tuple(dict.fromkeys(named + list(analysis.DEFAULT_SOLVERS)))


def synthesize_gainset(
    spec: Any,
    *,
    d_m: int | None = None,
    criterion: str | None = None,
    scan: bool = True,
    max_iters: int = DEFAULT_MAX_ITERS,
    method: str = "nelder-mead",
    time_budget_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    command: str = "synth-lmi",
    scale: bool = True,
    max_time_constant_s: float | None = None,
    solvers: tuple[str, ...] | None = None,
):
    """Synthesize a certified gain set for a spec (``wncs synth-lmi`` as a library call).

    F0 maximizing the certified d_M for d(k) in [d_m, d_M] (14) (:func:`synthesize` from the
    spec's LQR gain (8), with the LQR-weight scan), its numpy-verified certificate, and the
    servo gains F1, H0 (10)-(11), G (9) and K (16) derived for that F0
    (:func:`wncs_design.design.gainset.gainset_from_F0`).

    Parameters
    ----------
    spec : SystemSpec
        A loaded spec (plant, design: d_m, d_M_range, LQR weights, criterion).
    d_m : int, optional
        Smallest loop delay [samples] (default: the spec's).
    criterion : str, optional
        ``"jensen"`` or ``"wirtinger"`` (default: the spec's).
    scan : bool
        Scan LQR weights for a better start than the spec's LQR gain.
    max_iters : int
        Improvement budget N, a count (0: none): 10 x N Nelder-Mead margin SDPs in total, or
        N gradient steps (default ``DEFAULT_MAX_ITERS``), so the result does not depend on the
        machine's speed.
    method : str
        Improvement method, ``"nelder-mead"`` or ``"gradient"``.
    time_budget_s : float, optional
        Optional wall-clock upper bound of the improvement [s]: stops early (default: none).
    progress : callable, optional
        Called with one line of progress text per step.
    command : str
        The command recorded in the provenance.
    scale : bool
        Run the gain-scale search (:func:`scale_search`).
    max_time_constant_s : float, optional
        Bound on the slowest delay-free closed-loop mode [s] (default: the spec's, else 5 x
        the start gain's).
    solvers : sequence of str, optional
        SDP solvers of every analysis, in order (default: the spec's ``design.solver``,
        :func:`spec_solvers`; single screening solves use the first).

    Returns
    -------
    GainSet
        F0 (m, n), F1, H0, G, K and d_M certified; its ``certificate`` group holds the
        criterion, d_m, d_M, margin, solver facts and the LQR-scan baseline.

    Raises
    ------
    InfeasibleError
        When nothing is certified for even [d_m, d_m + 1].
    """
    from ..lmi import certify as cert_mod
    from .gainset import gainset_from_F0

    plant = spec.plant.build()
    design = spec.design
    d_m = design.d_m if d_m is None else int(d_m)
    if d_m < 0:
        raise InfeasibleError(f"d_m must be >= 0, got {d_m}")
    criterion = criterion or design.criterion
    d_cap = d_M_cap(design)
    F_lqr = lqr_gain(plant.Ad, plant.Bd, design.Q, design.R)
    if max_time_constant_s is None:
        max_time_constant_s = design.max_time_constant_s
    h = float(plant.h)
    tc_max = None if max_time_constant_s is None else float(max_time_constant_s) / h
    res = synthesize(plant.Ad, plant.Bd, d_m, criterion, F_start=F_lqr, Q=design.Q, R=design.R,
                     scan=scan, max_iters=max_iters, time_budget_s=time_budget_s, d_cap=d_cap,
                     progress=progress, method=method, scale=scale, max_time_constant=tc_max,
                     solvers=tuple(solvers) if solvers else spec_solvers(design))
    r = res.result
    if r.d_M is None or r.certificate is None or not r.certificate.certified:
        raise InfeasibleError(f"no verified certificate ({criterion}) for d in [{d_m}, {d_m + 1}]")
    cert = cert_mod.certificate_dict(r, plant.Ad, plant.Bd @ res.F0)
    cert["lqr_start_F0"] = np.asarray(F_lqr, float).ravel()
    if res.baseline is not None:
        cert["lqr_scan_best"] = res.baseline.as_dict()
    cert["synthesis_wall_s"] = float(res.wall_s)
    # the budget that determines the result (counts, not seconds) and whether a time bound cut
    # it short (then the gains depend on the machine)
    used = sum(1 for h in res.history if "t" in h)
    cert["synthesis_budget"] = {
        "method": method, "max_iters": int(max_iters),
        "improve_max_sdps": int(SDPS_PER_ITER * max_iters) if method == "nelder-mead" else int(max_iters),
        "improve_sdps_used": int(used),
        # -1: none (the default); otherwise an upper bound that may have stopped it early
        "time_budget_s": -1.0 if time_budget_s is None else float(time_budget_s),
    }
    cert["nominal_time_constant_s"] = h * nominal_time_constant(plant.Ad, plant.Bd, res.F0)
    cert["lqr_time_constant_s"] = h * nominal_time_constant(plant.Ad, plant.Bd, F_lqr)
    cert["max_time_constant_s"] = h * res.max_time_constant
    if res.scale:
        cert["scale_search"] = {
            "alpha": np.array([r.alpha for r in res.scale]),
            "time_constant_s": h * np.array([r.time_constant for r in res.scale]),
            "constant_delay_max_stable": np.array([r.constant_delay_max_stable
                                                   for r in res.scale]),
            "d_M": np.array([-1 if r.d_M is None else r.d_M for r in res.scale]),
        }
    gs = gainset_from_F0(spec, res.F0, d_M=int(r.d_M), certificate=cert,
                         tuning={"G": "nominal LQR of J2 (9)"}, command=command,
                         method=f"LMI synthesis ({method}), {criterion} criterion")
    return gs.replace(d_m=d_m)

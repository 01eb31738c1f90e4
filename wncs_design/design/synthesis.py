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
3. **Improve** (``method="nelder-mead"``, :func:`improve_nelder_mead`, within
   ``time_budget_s``): at the target D = (best certified) + 1, maximize the equilibrated SDP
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
the whole default synthesis takes about 48 s. Nelder-Mead from the LQR gain alone had reached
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
from ..lmi import analysis, criteria, scaling, verify


def lqr_gain(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain with the paper's sign, u = F0 x (F0 = -K), on (Ad, Bd) without delay."""
    from ..lti.servo import lqr_F0

    return lqr_F0(Ad, Bd, Q, R)


@dataclass
class ScanEntry:
    """One LQR gain of the scan: weights, gain, constant-delay bound, certified d_M (or None
    when not analyzed)."""

    q: tuple[float, ...]
    r: float
    F0: np.ndarray
    constant_delay_max_stable: int
    d_M: int | None = None
    score: float = float("-inf")

    def as_dict(self) -> dict:
        return {"q": list(self.q), "r": self.r, "F0": self.F0.ravel().tolist(),
                "constant_delay_max_stable": self.constant_delay_max_stable,
                "d_M": -1 if self.d_M is None else self.d_M, "jensen_screen_t": self.score}


def default_grid(Q: np.ndarray, R: np.ndarray) -> tuple[list[tuple[float, ...]], list[float]]:
    """Q diagonals and R values of the default scan around the spec's (Q, R): each diagonal
    entry of Q scaled by 1/3, 1 or 3 on the odd (position) and even (rate) states as a group,
    R scaled by 1/3, 1, 3 (27 gains)."""
    q0 = np.diag(np.atleast_2d(Q)).astype(float)
    r0 = float(np.atleast_2d(R)[0, 0])
    qs = []
    for fp in (1 / 3, 1.0, 3.0):
        for fr in (1 / 3, 1.0, 3.0):
            f = np.where(np.arange(q0.size) % 2 == 0, fp, fr)
            qs.append(tuple(float(x) for x in q0 * f))
    return qs, [r0 / 3, r0, 3 * r0]


def lqr_scan(
    Ad: np.ndarray,
    Bd: np.ndarray,
    d_m: int,
    Q: np.ndarray,
    R: np.ndarray,
    criterion: str = criteria.DEFAULT_CRITERION,
    D_screen: int | None = None,
    qs: list[tuple[float, ...]] | None = None,
    rs: list[float] | None = None,
    analyse_top: int = 2,
    d_cap: int = 200,
    progress: Callable[[str], None] | None = None,
) -> list[ScanEntry]:
    """LQR-weight scan: gains for a grid of (Q, R); each screened by the constant-delay bound
    (necessary), scored by the cheap Jensen+RCC SDP margin t at d_M = ``D_screen`` (one solve
    per gain, :func:`analysis.screen_margin`), and the ``analyse_top`` best analyzed with
    ``criterion`` by bisection.

    (Ranking by the constant-delay bound alone is misleading: on the paper plant the gains
    with the best constant-delay bound, 34, are certified only to 14.)
    Sorted best first (certified d_M, then screen score)."""
    dq, dr = default_grid(Q, R)
    qs = qs if qs is not None else dq
    rs = rs if rs is not None else dr
    entries = []
    for q in qs:
        for r in rs:
            try:
                F = lqr_gain(Ad, Bd, np.diag(q), np.atleast_2d(r))
            except (np.linalg.LinAlgError, ValueError):
                continue
            cm = verify.constant_delay_max_stable(Ad, Bd @ F, d_m, d_cap, fast=True)
            if cm >= d_m + 1:
                entries.append(ScanEntry(tuple(float(x) for x in q), float(r), F, cm))
    D_screen = D_screen if D_screen is not None else d_m + 1
    for e in entries:
        if e.constant_delay_max_stable < D_screen:
            e.score = float("-inf")
            continue
        e.score = analysis.screen_margin(Ad, Bd @ e.F0, d_m, D_screen, "jensen")
    entries.sort(key=lambda e: -e.score)
    for e in entries[:analyse_top]:
        # the screened gains are good ones: their d_M is near their constant-delay bound
        res = analysis.max_certified_dM(Ad, Bd @ e.F0, d_m, criterion, d_cap=d_cap,
                                        from_top=True)
        e.d_M = res.d_M
        if progress:
            progress(f"scan q={e.q} r={e.r:g}: constant-delay {e.constant_delay_max_stable}, "
                     f"jensen t@{D_screen}={e.score:.3g}, certified d_M={e.d_M}")
    entries.sort(key=lambda e: (-(e.d_M if e.d_M is not None else -1), -e.score))
    return entries


def nominal_time_constant(Ad: np.ndarray, Bd: np.ndarray, F0: np.ndarray) -> float:
    """Slowest mode of the delay-free loop Ad + Bd F0 as a time constant in samples,
    -1 / ln rho (inf when rho >= 1): the guard that keeps a delay-robust gain from being
    needlessly sluggish."""
    rho = float(np.max(np.abs(np.linalg.eigvals(Ad + Bd @ F0))))
    return float("inf") if rho >= 1.0 else -1.0 / np.log(rho)


@dataclass
class ScaleEntry:
    """One gain alpha F of the gain-scale search."""

    alpha: float
    time_constant: float          # samples
    constant_delay_max_stable: int   # -1: excluded by the time-constant guard, not computed
    d_M: int | None = None        # None: not analyzed (pruned by the bound or the guard)
    tested: bool = False

    def as_dict(self) -> dict:
        return {"alpha": self.alpha, "time_constant_samples": self.time_constant,
                "constant_delay_max_stable": self.constant_delay_max_stable,
                "d_M": -1 if self.d_M is None else self.d_M, "tested": self.tested}


# The default improvement budget after the gain-scale search, in units of 50 Nelder-Mead margin
# SDPs (``max_iters``; 50 x max_iters SDPs in total over all targets): a count, not seconds, so
# the same spec gives the same gains on every machine
DEFAULT_MAX_ITERS = 2

DEFAULT_ALPHAS = tuple(float(a) for a in np.round(np.arange(1.25, 0.0, -0.025), 3))


def scale_search(
    Ad: np.ndarray,
    Bd: np.ndarray,
    F: np.ndarray,
    d_m: int,
    d_best: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    *,
    alphas: tuple[float, ...] = DEFAULT_ALPHAS,
    max_time_constant: float = float("inf"),
    d_cap: int = 200,
    time_budget_s: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[np.ndarray, int, list[ScaleEntry], analysis.MaxDelayResult | None]:
    """Certified d_M along the gain direction alpha F (the classical low-gain trade: a smaller
    gain tolerates more delay until the delay-free loop becomes too slow or unstable).

    Every alpha is screened by the guard (nominal time constant <= ``max_time_constant``
    samples) and by the constant-delay bound (necessary, cheap: no certificate beyond the first
    unstable constant delay); the survivors are taken in decreasing order of that bound, each
    first asked with ONE SDP whether it beats the best certified d_M so far (``d_best``), and
    only then analyzed by bisection. Returns (best gain, its d_M, the table of every alpha, the
    best gain's :class:`analysis.MaxDelayResult`, None when nothing beat ``d_best``).
    Measured on the paper plant (wirtinger, d_m = 5): the LQR gain x 0.65 is certified to 34
    in about 30 s, against 26 after 120 s of Nelder-Mead from the LQR gain itself.
    """
    t0 = time.perf_counter()
    rows: list[ScaleEntry] = []
    for a in alphas:
        Fa = a * F
        tc = nominal_time_constant(Ad, Bd, Fa)
        cm = (verify.constant_delay_max_stable(Ad, Bd @ Fa, d_m, d_cap, fast=True)
              if tc <= max_time_constant else -1)    # -1: excluded by the guard, not computed
        rows.append(ScaleEntry(float(a), tc, int(cm)))
    best_F, best_D, best_res = F, d_best, None
    order = sorted((r for r in rows if r.constant_delay_max_stable > d_best),
                   key=lambda r: (-r.constant_delay_max_stable, -r.alpha))
    for r in order:
        if time_budget_s is not None and time.perf_counter() - t0 > time_budget_s:
            break                       # an upper bound only: the default has none
        if r.constant_delay_max_stable <= best_D:
            continue                    # the necessary condition already rules it out
        Fa = r.alpha * F
        r.tested = True
        c = analysis.analyze(Ad, Bd @ Fa, d_m, best_D + 1, criterion, check_necessary=False)
        if not c.certified:
            continue
        res = analysis.max_certified_dM(Ad, Bd @ Fa, d_m, criterion, d_cap=d_cap, known=c)
        r.d_M = res.d_M
        if res.d_M is not None and res.d_M > best_D:
            best_F, best_D, best_res = Fa, res.d_M, res
            if progress:
                progress(f"gain scale {r.alpha:g}: certified d_M={res.d_M} (time constant "
                         f"{r.time_constant:.0f} samples), {time.perf_counter() - t0:.0f} s")
    return best_F, best_D, rows, best_res


def margin_and_gradient(
    criterion: str, Az: np.ndarray, Bz: np.ndarray, Fz: np.ndarray, d_m: int, d_M: int,
    solver: str = "CLARABEL",
    block_scales: dict[str, np.ndarray] | None = None,
    maps: tuple | None = None,
    gradient: bool = True,
) -> tuple[float, np.ndarray, dict, str]:
    """t*(Fz) of the criterion at [d_m, d_M] (balanced coordinates) and its gradient in Fz.

    Returns (t, grad (same shape as Fz), primal values, status); grad is zeros if the solve
    failed.
    """
    prob = analysis.CertProblem(criterion, Az, Bz @ Fz, d_m, d_M, block_scales=block_scales
                                if block_scales is not None else {}, maps=maps)
    status, t, vals = prob.solve(solver)
    g = np.zeros_like(Fz)
    if not vals or not np.isfinite(t):
        return float("-inf"), g, {}, status
    if not gradient:
        return t, g, vals, status
    duals = prob.duals
    np_bk = criteria.NumpyBackend()
    n = Az.shape[0]
    h = 1e-4
    for idx in np.ndindex(Fz.shape):
        Fp, Fm = Fz.copy(), Fz.copy()
        Fp[idx] += h
        Fm[idx] -= h
        Bp = criteria.blocks(criterion, Az, Bz @ Fp, d_m, d_M, vals, np_bk)
        Bm = criteria.blocks(criterion, Az, Bz @ Fm, d_m, d_M, vals, np_bk)
        acc = 0.0
        for name, Z in zip(prob.block_names, duals, strict=True):
            if Z is None:
                continue
            dM = (np.asarray(Bp[name]) - np.asarray(Bm[name])) / (2 * h)
            # the constraint is on the equilibrated block D T' M T D (linear in M)
            dY, _ = verify.transform_block(name, dM, n, (block_scales or {}).get(name))
            acc += float(np.sum(np.asarray(Z) * dY))
        # dt*/dtheta = +sum <Z_b, dY_b/dtheta> (Z_b >= 0 the PSD duals cvxpy reports);
        # checked against central differences of t* (tests/test_lmi.py)
        g[idx] = acc
    return t, g, vals, status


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


def improve(
    Ad: np.ndarray,
    Bd: np.ndarray,
    F0: np.ndarray,
    d_m: int,
    d_M: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    max_iters: int = 60,
    time_budget_s: float = 300.0,
    t_accept: float = 1e-8,
    progress: Callable[[str], None] | None = None,
) -> tuple[np.ndarray, int, list[dict]]:
    """Analysis-and-improve from a gain certified up to ``d_M``: raise the target d_M + 1 by
    gradient ascent on the SDP margin t*(F0). Returns (best F0, its certified d_M, history)."""
    s = scaling.balancing_scales(Ad, Bd @ F0)
    Az = (1.0 / s)[:, None] * Ad * s[None, :]
    Bz = (1.0 / s)[:, None] * Bd
    Fz = F0 * s[None, :]
    best_F, best_D = F0.copy(), d_M
    target = d_M + 1
    step = 0.05 * float(np.linalg.norm(Fz))
    t0 = time.perf_counter()
    history: list[dict] = []
    def mg(F: np.ndarray, D: int, bs: dict | None) -> tuple:
        return margin_and_gradient(criterion, Az, Bz, F, d_m, D, block_scales=bs)

    def rescale(D: int) -> tuple:
        # Jacobi scales at the current gain's solution, kept fixed while F moves (any scales
        # give the same feasible set; fixed ones keep t* comparable between steps)
        _, _, vals, _ = mg(Fz, D, None)
        bs = analysis.equilibration(criterion, Az, Bz @ Fz, d_m, D, vals) if vals else None
        return bs, mg(Fz, D, bs)

    bs, (t_cur, g, _, st) = rescale(target)
    for it in range(max_iters):
        if time.perf_counter() - t0 > time_budget_s:
            break
        if t_cur > t_accept:
            F_try = Fz / s[None, :]
            cert = analysis.analyze(Ad, Bd @ F_try, d_m, target, criterion)
            history.append({"iter": it, "d_M": target, "t": t_cur, "certified": cert.certified})
            if cert.certified:
                best_F, best_D = F_try.copy(), target
                if progress:
                    progress(f"improve: certified d_M={target} (margin {cert.margin:.3g})")
                target += 1
                bs, (t_cur, g, _, st) = rescale(target)
                continue
        gn = float(np.linalg.norm(g))
        if gn == 0 or not np.isfinite(gn):
            break
        accepted = False
        while step > 1e-6 * float(np.linalg.norm(Fz)):
            F_new = Fz + step * g / gn
            t_new, g_new, _, st = mg(F_new, target, bs)
            if t_new > t_cur:
                Fz, t_cur, g = F_new, t_new, g_new
                step *= 1.5
                accepted = True
                break
            step *= 0.4
        history.append({"iter": it, "d_M": target, "t": t_cur, "step": step,
                        "accepted": accepted})
        if progress:
            progress(f"improve: target d_M={target}, t*={t_cur:.3e}, step={step:.3g}")
        if not accepted:
            break
    return best_F, best_D, history


class QuadraticMaps:
    """``analysis.linear_maps`` of the criterion with A_d = Bz F, as an exact quadratic
    polynomial in the entries of F: every block is at most quadratic in A_d (x[k+1]' P x[k+1]
    and y' W y terms), so 1 + 2k + k(k-1)/2 evaluations (k = F.size) give all coefficients and
    each later F costs a linear combination instead of a rebuild. Used for screening inside
    the search only; every gain reported is analyzed afresh from its own matrices."""

    def __init__(self, criterion: str, Az: np.ndarray, Bz: np.ndarray, F_ref: np.ndarray,
                 d_m: int, d_M: int) -> None:
        def lm(F: np.ndarray) -> dict:
            self.index, M = analysis.linear_maps(criterion, Az, Bz @ F, d_m, d_M)
            return M

        self.F_ref = F_ref.copy()
        k = F_ref.size
        M0 = lm(F_ref)
        self.N = {b: M0[b][0] for b in M0}
        self.C0 = {b: M0[b][1] for b in M0}
        unit = [np.eye(k)[i].reshape(F_ref.shape) for i in range(k)]
        Mp = [lm(F_ref + u) for u in unit]
        Mm = [lm(F_ref - u) for u in unit]
        self.lin = [{b: 0.5 * (Mp[i][b][1] - Mm[i][b][1]) for b in M0} for i in range(k)]
        self.sq = [{b: 0.5 * (Mp[i][b][1] + Mm[i][b][1]) - self.C0[b] for b in M0}
                   for i in range(k)]
        self.cross = {}
        for i in range(k):
            for j in range(i + 1, k):
                Mij = lm(F_ref + unit[i] + unit[j])
                self.cross[i, j] = {b: Mij[b][1] - self.C0[b] - self.lin[i][b] - self.lin[j][b]
                                    - self.sq[i][b] - self.sq[j][b] for b in M0}

    def __call__(self, F: np.ndarray) -> tuple:
        th = (np.asarray(F, float) - self.F_ref).ravel()
        out = {}
        for b, C0 in self.C0.items():
            C = C0.copy()
            for i, x in enumerate(th):
                C += x * self.lin[i][b] + (x * x) * self.sq[i][b]
            for (i, j), Cij in self.cross.items():
                C += (th[i] * th[j]) * Cij[b]
            out[b] = (self.N[b], C)
        return self.index, out


def improve_nelder_mead(
    Ad: np.ndarray,
    Bd: np.ndarray,
    F0: np.ndarray,
    d_m: int,
    d_M: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    max_evals: int = 400,
    time_budget_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    max_time_constant: float = float("inf"),
    certificates: dict | None = None,
) -> tuple[np.ndarray, int, list[dict]]:
    """Derivative-free analysis-and-improve: Nelder-Mead on the log-multipliers x of the gain
    entries (F = F0 * exp(x), balanced coordinates) maximizing t*(F) of the equilibrated SDP at
    the target D = d_M + 1 (Jacobi scales fixed at the start gain's solution, so t* values are
    comparable). t* is a max-min of eigenvalues (non-smooth), where the dual gradient of
    :func:`improve` zigzags; the simplex does not need a gradient. Whenever t* > 0 the gain is
    analyzed afresh (``analysis.analyze``, numpy-verified); a verified gain raises the target.
    Candidates that are not constant-delay stable on [d_m, D], or whose delay-free loop is
    slower than ``max_time_constant`` samples, are rejected without an SDP.
    ``certificates``: if given, receives the verified certificate of every improvement (d_M ->
    :class:`analysis.Certificate`). ``max_evals``: the budget, margin SDPs over all targets
    (deterministic); ``time_budget_s``: an optional upper bound that stops early (the result
    then depends on the machine). Returns (best F0, its certified d_M, history)."""
    from scipy.optimize import minimize

    s = scaling.balancing_scales(Ad, Bd @ F0)
    Az = (1.0 / s)[:, None] * Ad * s[None, :]
    Bz = (1.0 / s)[:, None] * Bd
    F_ref = F0 * s[None, :]
    best_F, best_D = F0.copy(), d_M
    history: list[dict] = []
    t0 = time.perf_counter()
    x0 = np.zeros(F_ref.size)

    def out_of_time() -> bool:
        return time_budget_s is not None and time.perf_counter() - t0 > time_budget_s

    while len(history) < max_evals and not out_of_time():
        target = best_D + 1
        _, _, vals, _ = margin_and_gradient(criterion, Az, Bz, F_ref * np.exp(x0).reshape(
            F_ref.shape), d_m, target)
        if not vals:
            break
        bs = analysis.equilibration(criterion, Az, Bz @ (F_ref * np.exp(x0).reshape(
            F_ref.shape)), d_m, target, vals)
        qm = QuadraticMaps(criterion, Az, Bz, F_ref, d_m, target)
        found: dict = {}

        class _Done(Exception):
            pass

        def f(x: np.ndarray, target: int = target, bs: dict = bs, found: dict = found,
              qm: QuadraticMaps = qm) -> float:
            if len(history) >= max_evals or out_of_time():
                raise _Done
            Fz = F_ref * np.exp(x).reshape(F_ref.shape)
            if verify.constant_delay_max_stable(Az, Bz @ Fz, d_m, target, fast=True) < target:
                return 1.0  # necessary condition fails: no certificate at this target
            if nominal_time_constant(Az, Bz, Fz) > max_time_constant:
                return 1.0  # too sluggish without delay (the performance guard)
            t, _, _, st = margin_and_gradient(criterion, Az, Bz, Fz, d_m, target,
                                              block_scales=bs, maps=qm(Fz), gradient=False)
            t = t if np.isfinite(t) else -1.0
            history.append({"d_M": target, "t": t, "x": x.tolist(), "status": st})
            if t > 0:
                F_try = Fz / s[None, :]
                cert = analysis.analyze(Ad, Bd @ F_try, d_m, target, criterion)
                history[-1]["certified"] = cert.certified
                if cert.certified:
                    found["F"], found["x"] = F_try, x.copy()
                    if certificates is not None:
                        certificates[target] = cert
                    raise _Done
            return -t

        simplex = np.vstack([x0, x0 + 0.1 * np.eye(x0.size)])
        try:
            minimize(f, x0, method="Nelder-Mead",
                     options={"initial_simplex": simplex, "maxfev": max_evals - len(history),
                              "xatol": 1e-4, "fatol": 1e-9})
        except _Done:
            pass
        if "F" not in found:
            break
        best_F, best_D, x0 = found["F"], target, found["x"]
        if progress:
            progress(f"improve (Nelder-Mead): certified d_M={target} after "
                     f"{len(history)} SDPs, {time.perf_counter() - t0:.0f} s")
    return best_F, best_D, history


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
) -> SynthesisResult:
    """Find F0 maximizing the certified d_M for d(k) in [d_m, d_M] (eq. 14).

    Stages: the start gain and the LQR scan (baseline: the ``analyse_top`` best-screened scan
    gains are analyzed with ``criterion``), the gain-scale search
    (:func:`scale_search`, ``scale``), then the improvement (``method``; budget ``max_iters``:
    50 x max_iters margin SDPs in total for Nelder-Mead, max_iters steps for the gradient;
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
        rj = analysis.max_certified_dM(Ad, Bd @ F_start, d_m, "jensen", d_cap=d_cap)
        r = analysis.max_certified_dM(Ad, Bd @ F_start, d_m, criterion, d_cap=d_cap,
                                      from_top=True)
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
                           analyse_top=analyse_top, d_cap=d_cap, progress=progress)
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
            d_cap=d_cap, progress=progress)
        if D_s > D_base:
            F_base, D_base = F_s, D_s
    F_best, D_best, hist = (F_base, D_base, [])
    nm_certs: dict = {}
    may_improve = max_iters > 0 and (time_budget_s is None or time_budget_s > 0)
    if may_improve and method == "gradient":
        F_best, D_best, hist = improve(Ad, Bd, F_base, d_m, D_base, criterion, max_iters,
                                       float("inf") if time_budget_s is None else time_budget_s,
                                       progress=progress)
    elif may_improve:
        F_best, D_best, hist = improve_nelder_mead(Ad, Bd, F_base, d_m, D_base, criterion,
                                                   max_evals=50 * max_iters,
                                                   time_budget_s=time_budget_s,
                                                   progress=progress,
                                                   max_time_constant=max_time_constant,
                                                   certificates=nm_certs)
    if scale_res is not None and scale_res.d_M == D_best and np.array_equal(F_best, F_base):
        final = scale_res   # the step-1 analysis (bisection, verified) of this very F0
    else:   # the improvement's own verified certificate at D_best starts the bisection
        final = analysis.max_certified_dM(Ad, Bd @ F_best, d_m, criterion, d_cap=d_cap,
                                          start=D_best, known=nm_certs.get(D_best))
    if final.d_M is None or final.d_M < D_base:
        # cannot happen for a verified improvement; keep the baseline rather than regress
        F_best = F_base
        final = analysis.max_certified_dM(Ad, Bd @ F_best, d_m, criterion, d_cap=d_cap,
                                          start=D_base)
    baseline = next((e for e in entries if e.d_M is not None), None)
    return SynthesisResult(F_best, final, baseline, entries, hist, time.perf_counter() - t0,
                           scale_rows, float(max_time_constant))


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
):
    """``wncs synth-lmi`` as a library call: F0 maximizing the certified d_M for ``spec``
    (:func:`synthesize` from the spec's LQR gain, with the LQR-weight scan), its verified
    certificate, and the servo gains F1, H0, G and K derived for that F0
    (:func:`wncs_design.design.gainset.gainset_from_F0`). Returns a GainSet whose ``certificate`` group
    holds the criterion, d_m, d_M, margin, solver facts and the LQR-scan baseline.

    Raises InfeasibleError when nothing is certified for even [d_m, d_m + 1].
    """
    from ..lmi import certify as cert_mod
    from .gainset import gainset_from_F0

    plant = spec.plant.build()
    design = spec.design
    d_m = design.d_m if d_m is None else int(d_m)
    if d_m < 0:
        raise InfeasibleError(f"d_m must be >= 0, got {d_m}")
    criterion = criterion or design.criterion
    d_cap = int(design.d_M_range[1]) if design.d_M_range else 200
    F_lqr = lqr_gain(plant.Ad, plant.Bd, design.Q, design.R)
    if max_time_constant_s is None:
        max_time_constant_s = design.max_time_constant_s
    h = float(plant.h)
    tc_max = None if max_time_constant_s is None else float(max_time_constant_s) / h
    res = synthesize(plant.Ad, plant.Bd, d_m, criterion, F_start=F_lqr, Q=design.Q, R=design.R,
                     scan=scan, max_iters=max_iters, time_budget_s=time_budget_s, d_cap=d_cap,
                     progress=progress, method=method, scale=scale, max_time_constant=tc_max)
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
        "improve_max_sdps": int(50 * max_iters) if method == "nelder-mead" else int(max_iters),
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

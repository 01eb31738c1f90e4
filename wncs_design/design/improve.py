"""Synthesis stage 3 (see ``synthesis``): improve F0 on the equilibrated SDP margin t*(F0),
by Nelder-Mead (the default) or the dual gradient; budgets in SDP counts / steps, with an
optional wall-clock bound that only stops early.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..lmi import analysis, criteria, scaling, verify
from .search import nominal_time_constant


def margin_and_gradient(
    criterion: str, Az: np.ndarray, Bz: np.ndarray, Fz: np.ndarray, d_m: int, d_M: int,
    solver: str = analysis.DEFAULT_SOLVERS[0],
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
    solvers: tuple[str, ...] = analysis.DEFAULT_SOLVERS,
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
        return margin_and_gradient(criterion, Az, Bz, F, d_m, D, solver=solvers[0],
                                   block_scales=bs)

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
            cert = analysis.analyze(Ad, Bd @ F_try, d_m, target, criterion, solvers)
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
    solvers: tuple[str, ...] = analysis.DEFAULT_SOLVERS,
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
            F_ref.shape), d_m, target, solver=solvers[0])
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
            if verify.constant_delay_max_stable(Az, Bz @ Fz, d_m, target) < target:
                return 1.0  # necessary condition fails: no certificate at this target
            if nominal_time_constant(Az, Bz, Fz) > max_time_constant:
                return 1.0  # too sluggish without delay (the performance guard)
            t, _, _, st = margin_and_gradient(criterion, Az, Bz, Fz, d_m, target,
                                              solver=solvers[0], block_scales=bs, maps=qm(Fz),
                                              gradient=False)
            t = t if np.isfinite(t) else -1.0
            history.append({"d_M": target, "t": t, "x": x.tolist(), "status": st})
            if t > 0:
                F_try = Fz / s[None, :]
                cert = analysis.analyze(Ad, Bd @ F_try, d_m, target, criterion, solvers)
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

"""Synthesis stages 1-2 (see ``synthesis``): the LQR-weight scan and the gain-scale search.

Every candidate is pruned by the constant-delay necessary condition (structured radii,
``lmi.verify.constant_delay_max_stable``) before any SDP; budgets are counts (grid sizes), so
the result does not depend on the machine's speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError
from ..lmi import analysis, criteria, verify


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
    R scaled by 1/3, 1, 3 (27 gains). An R value r stands for the spec's R (m, m) scaled to
    R[0, 0] = r (``scan_R``)."""
    q0 = np.diag(np.atleast_2d(Q)).astype(float)
    r0 = float(np.atleast_2d(R)[0, 0])
    qs = []
    for fp in (1 / 3, 1.0, 3.0):
        for fr in (1 / 3, 1.0, 3.0):
            f = np.where(np.arange(q0.size) % 2 == 0, fp, fr)
            qs.append(tuple(float(x) for x in q0 * f))
    return qs, [r0 / 3, r0, 3 * r0]


def scan_R(R: np.ndarray, r: float) -> np.ndarray:
    """The spec's R (m, m) scaled so that its first entry is r: (R / R[0, 0]) r (for m = 1
    exactly [[r]])."""
    R = np.atleast_2d(np.asarray(R, dtype=float))
    return R / R[0, 0] * r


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
    solvers: tuple[str, ...] = analysis.DEFAULT_SOLVERS,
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
                F = lqr_gain(Ad, Bd, np.diag(q), scan_R(R, r))
            except (np.linalg.LinAlgError, ValueError, InfeasibleError):
                continue     # a grid point with no stabilising LQR solution is skipped
            cm = verify.constant_delay_max_stable(Ad, Bd @ F, d_m, d_cap)
            if cm >= d_m + 1:
                entries.append(ScanEntry(tuple(float(x) for x in q), float(r), F, cm))
    D_screen = D_screen if D_screen is not None else d_m + 1
    for e in entries:
        if e.constant_delay_max_stable < D_screen:
            e.score = float("-inf")
            continue
        e.score = analysis.screen_margin(Ad, Bd @ e.F0, d_m, D_screen, "jensen",
                                         solver=solvers[0])
    entries.sort(key=lambda e: -e.score)
    for e in entries[:analyse_top]:
        # the screened gains are good ones: their d_M is near their constant-delay bound
        res = analysis.max_certified_dM(Ad, Bd @ e.F0, d_m, criterion, d_cap=d_cap,
                                        solvers=solvers, from_top=True)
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
    solvers: tuple[str, ...] = analysis.DEFAULT_SOLVERS,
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
        cm = (verify.constant_delay_max_stable(Ad, Bd @ Fa, d_m, d_cap)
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
        c = analysis.analyze(Ad, Bd @ Fa, d_m, best_D + 1, criterion, solvers,
                             check_necessary=False)
        if not c.certified:
            continue
        res = analysis.max_certified_dM(Ad, Bd @ Fa, d_m, criterion, d_cap=d_cap,
                                        solvers=solvers, known=c)
        r.d_M = res.d_M
        if res.d_M is not None and res.d_M > best_D:
            best_F, best_D, best_res = Fa, res.d_M, res
            if progress:
                progress(f"gain scale {r.alpha:g}: certified d_M={res.d_M} (time constant "
                         f"{r.time_constant:.0f} samples), {time.perf_counter() - t0:.0f} s")
    return best_F, best_D, rows, best_res

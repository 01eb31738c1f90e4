"""Choice of the servo gain G (Section III-B): G minimizing rho(Phi(d)) of eq. (15) at d = d_M.

The paper chose G = -0.002 by hand so that Phi(d_M) is Schur; ``tune_g`` searches it: F0, F1
(and H0) do not depend on G, so only Phi's last block column changes.

- one input and one tracked output (G scalar): a coarse scan of the bracket, then a bounded
  Brent search (scipy ``minimize_scalar``) between the neighbours of the best scan point;
- several (G of shape (m, q)): a coarse random scan of the box bracket^(m q), then bounded
  Nelder-Mead from the best point.

rho(Phi) is a maximum of eigenvalue moduli: continuous, not smooth, possibly multimodal in G,
hence the scan before any local search. The result is never worse than the best scanned point
nor than the starting G (when given and inside the bracket); both are reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from ..errors import InputError
from ..lti.spectra import rho_phi

__all__ = ["TuneResult", "tune_g"]


@dataclass(frozen=True)
class TuneResult:
    """Outcome of ``tune_g``. G (m, q); rho = rho(Phi(d)) with it; *_ref for the given G0."""

    G: np.ndarray
    rho: float
    d: int
    bracket: tuple[float, float]
    method: str
    n_evals: int
    G_ref: np.ndarray | None = None
    rho_ref: float | None = None
    scan_G: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scan_rho: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def at_bound(self) -> bool:
        """Some entry of G sits on the bracket's edge: widen the bracket and search again."""
        lo, hi = self.bracket
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        return bool(np.any(np.abs(self.G - lo) <= tol) or np.any(np.abs(self.G - hi) <= tol))

    @property
    def stable(self) -> bool:
        """Phi(d) Schur (rho < 1) with the tuned G."""
        return bool(self.rho < 1.0)

    def as_tuning(self) -> dict[str, Any]:
        """The gain file's ``tuning`` group (attrs and datasets)."""
        out: dict[str, Any] = {
            "criterion": "min rho(Phi(d)), eq. (15)",
            "d": int(self.d),
            "rho": float(self.rho),
            "stable": self.stable,
            "at_bound": self.at_bound,
            "method": self.method,
            "n_evals": int(self.n_evals),
            "bracket": np.asarray(self.bracket, dtype=float),
            "G": np.asarray(self.G, dtype=float),
            "scan_G": np.asarray(self.scan_G, dtype=float),
            "scan_rho": np.asarray(self.scan_rho, dtype=float),
        }
        if self.G_ref is not None:
            out["G_previous"] = np.asarray(self.G_ref, dtype=float)
            out["rho_previous"] = float(self.rho_ref)
        return out


def _check_bracket(bracket) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in bracket)
    except (TypeError, ValueError):
        raise InputError(f"bracket must be two numbers (lo, hi), got {bracket!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise InputError(f"bracket must be finite with lo < hi, got ({lo}, {hi})")
    return lo, hi


def tune_g(
    Ad, Bd, F0, F1, d: int, *,
    bracket: tuple[float, float] = (-0.05, 0.05),
    G0: np.ndarray | float | None = None,
    n_scan: int = 101,
    xatol: float = 1e-8,
    seed: int = 0,
    method: str = "structured",
) -> TuneResult:
    """G (m, q) minimizing rho(Phi(d)) of eq. (15), each entry of G within ``bracket``.

    A coarse scan, then a bounded local search (Brent for a scalar G, Nelder-Mead otherwise).

    Parameters
    ----------
    Ad : (n, n) array_like
        Discrete plant matrix.
    Bd : (n, m) array_like
        Discrete input matrix.
    F0 : (m, n) array_like
        State feedback.
    F1 : (q, n) array_like
        Tracked-output map (10).
    d : int
        Loop delay [samples] (includes L; usually d_M).
    bracket : (float, float)
        Interval of each entry of G.
    G0 : (m, q) array_like or float, optional
        The current G: evaluated and kept as a candidate.
    n_scan : int
        Coarse scan size (>= 3).
    xatol : float
        Tolerance of the local search on G.
    seed : int
        Seed of the random scan points (m q > 1).
    method : str
        How rho(Phi(d)) is computed (``wncs_design.lti.spectra.rho_phi``).

    Returns
    -------
    TuneResult
        G (m, q), rho = rho(Phi(d)) with it, the scan, and rho of G0 (``rho_ref``).
    """
    lo, hi = _check_bracket(bracket)
    if int(d) != d or d < 0:
        raise InputError(f"delay d must be an integer >= 0 [samples], got {d!r}")
    if n_scan < 3:
        raise InputError(f"n_scan must be >= 3, got {n_scan}")
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    Bd = np.asarray(Bd, dtype=float).reshape(Ad.shape[0], -1)
    F1 = np.atleast_2d(np.asarray(F1, dtype=float))
    m, q = Bd.shape[1], F1.shape[0]
    shape = (m, q)
    n_evals = 0

    def f(g: np.ndarray) -> float:
        nonlocal n_evals
        n_evals += 1
        return rho_phi(Ad, Bd, F0, F1, np.reshape(g, shape), int(d), method=method)

    G_ref = rho_ref = None
    if G0 is not None:
        G_ref = np.asarray(G0, dtype=float).reshape(shape)
        rho_ref = f(G_ref)

    candidates: list[tuple[float, np.ndarray]] = []
    if m * q == 1:
        grid = np.linspace(lo, hi, int(n_scan))
        vals = np.array([f(g) for g in grid])
        i = int(np.argmin(vals))
        candidates.append((vals[i], np.array([grid[i]])))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        res = minimize_scalar(lambda g: f(np.array([g])), bounds=(a, b), method="bounded",
                              options={"xatol": xatol})
        candidates.append((float(res.fun), np.array([float(res.x)])))
        scan_G, scan_rho = grid, vals
        how = "scan+bounded-brent"
    else:
        rng = np.random.default_rng(seed)
        pts = rng.uniform(lo, hi, size=(int(n_scan), m * q))
        if G_ref is not None and np.all((G_ref >= lo) & (G_ref <= hi)):
            pts = np.vstack([pts, G_ref.ravel()])
        vals = np.array([f(p) for p in pts])
        i = int(np.argmin(vals))
        candidates.append((vals[i], pts[i]))
        res = minimize(f, pts[i], method="Nelder-Mead", bounds=[(lo, hi)] * (m * q),
                       options={"xatol": xatol, "fatol": 1e-12, "maxfev": 400 * m * q})
        candidates.append((float(res.fun), np.asarray(res.x, dtype=float)))
        scan_G, scan_rho = pts, vals
        how = "scan+nelder-mead"
    if G_ref is not None and np.all((G_ref >= lo) & (G_ref <= hi)):
        candidates.append((rho_ref, G_ref.ravel()))
    rho_best, g_best = min(candidates, key=lambda c: c[0])
    return TuneResult(
        G=np.reshape(g_best, shape).copy(), rho=float(rho_best), d=int(d), bracket=(lo, hi),
        method=how, n_evals=n_evals, G_ref=G_ref, rho_ref=rho_ref,
        scan_G=np.asarray(scan_G), scan_rho=np.asarray(scan_rho),
    )

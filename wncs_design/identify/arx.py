"""ARX initialization of the identification of (31): equation-error least squares on the sampled
model, Steiglitz-McBride refinement, and the continuous (a1, a2) read from the discrete poles;
a coarse (omega_n, zeta) grid is the last-resort start.

Units: h [s], L [samples], a1 [1/s], a2 [1/s^2].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..formats.iolog import Experiment
from .joint import _fit_b1_x0, lfilter


@dataclass
class ArxFit:
    """Equation-error fit of the sampled model and its continuous-time reading."""

    c: np.ndarray          # (c1, c2) denominator z^2 + c1 z + c2
    n: np.ndarray          # (n1, n2) numerator n1 z + n2
    rss: float             # equation-error residual sum of squares (same rows for every L)
    cond: float            # condition number of the column-normalized regressor
    p: np.ndarray | None   # (a1, a2, b1) or None when the discrete poles have no real log


def _arx_ls(us: list[np.ndarray], ys: list[np.ndarray], L: int, k0: int):
    """Least squares of y[k] = -c1 y[k-1] - c2 y[k-2] + n1 u[k-1-L] + n2 u[k-2-L], k >= k0."""
    Phis, Ys = [], []
    for u, th in zip(us, ys, strict=True):
        k = np.arange(k0, th.size)
        Phis.append(np.column_stack([-th[k - 1], -th[k - 2], u[k - 1 - L], u[k - 2 - L]]))
        Ys.append(th[k])
    Phi = np.vstack(Phis)
    Y = np.concatenate(Ys)
    scale = np.linalg.norm(Phi, axis=0)
    if np.any(scale == 0) or not np.all(np.isfinite(scale)):
        return None
    Pn = Phi / scale
    G = Pn.T @ Pn  # normal equations of the column-normalized regressor (4 x 4, cond ~ kappa^2)
    ev = np.linalg.eigvalsh(G)
    kappa = float(math.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else math.inf
    if not kappa < 1e7:
        return None
    sol = np.linalg.solve(G, Pn.T @ Y) / scale
    return sol[:2], sol[2:], float(np.sum((Y - Phi @ sol) ** 2)), kappa


def arx_fit(exps: list[Experiment], L: int, k0: int | None = None, sm_iters: int = 0,
            sm_rtol: float = 1e-9) -> ArxFit:
    """Linear least squares on theta[k] = -c1 th[k-1] - c2 th[k-2] + n1 u[k-1-L] + n2 u[k-2-L].

    Rows k = k0..N-1 with k0 = max(L + 2, 2) by default (a common k0 makes RSS comparable across
    candidate delays). ``sm_iters`` Steiglitz-McBride iterations (ARX on u and theta prefiltered
    by 1/A(q) of the previous estimate) remove most of the equation-error bias that output noise
    causes. The poles z of z^2 + c1 z + c2 give s = ln(z) / h, a1 = -(s1 + s2), a2 = s1 s2; b1
    is left NaN (it comes from the linear output-error fit with (a1, a2) fixed). ``rss`` is the
    plain ARX equation error.
    """
    k0 = max(L + 2, 2) if k0 is None else k0
    us = [e.u for e in exps]
    ys = [e.theta for e in exps]
    first = _arx_ls(us, ys, L, k0)
    if first is None:
        return ArxFit(np.zeros(2), np.zeros(2), math.inf, math.inf, None)
    c, n, rss, cond = first
    for _ in range(sm_iters):
        if np.any(np.abs(np.roots([1.0, c[0], c[1]])) >= 1.0):
            break
        den = [1.0, c[0], c[1]]
        nxt = _arx_ls([lfilter([1.0], den, u) for u in us],
                      [lfilter([1.0], den, y) for y in ys], L, k0)
        if nxt is None:
            break
        c_new = nxt[0]
        done = np.allclose(c_new, c, rtol=sm_rtol, atol=1e-12)
        c, n = c_new, nxt[1]
        if done:
            break
    return ArxFit(c, n, rss, cond, _continuous_a(c, exps[0].h))


def _continuous_a(c: np.ndarray, h: float) -> np.ndarray | None:
    """(a1, a2, nan) from the discrete denominator z^2 + c1 z + c2, or None if not ZOH-like."""
    z = np.roots([1.0, c[0], c[1]]).astype(complex)
    if np.any(np.abs(z) == 0) or np.any((np.abs(z.imag) < 1e-12) & (z.real <= 0)):
        return None
    if np.all(np.abs(z.imag) < 1e-12):
        s = np.log(z.real) / h
    else:
        s = np.log(z) / h
    a1, a2 = float(-(s[0] + s[1]).real), float((s[0] * s[1]).real)
    if not (np.isfinite(a1) and np.isfinite(a2)):
        return None
    return np.array([a1, a2, np.nan])


def _grid_init(segs, h: float) -> tuple[float, float]:
    """Coarse (omega_n, zeta) grid on the variable-projection cost: the last-resort start."""
    wmax = 0.5 * math.pi / h
    best = (math.inf, 1.0, 1.0)
    for wn in np.geomspace(0.05, wmax, 40):
        for zeta in (0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 3.0):
            a1, a2 = 2 * zeta * wn, wn**2
            rss = _fit_b1_x0(a1, a2, segs, h)[2]
            if rss < best[0]:
                best = (rss, a1, a2)
    return best[1], best[2]

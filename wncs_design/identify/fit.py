"""Identification of the joint model (31): theta'' + a1 theta' + a2 theta = b1 u(t - L).

Method (Section V-B says a1, a2, b1 "were identified experimentally using the input and output
sequences"; this module is one way to do that):

1. ARX initialization: linear least squares on the sampled model
   theta[k] = -c1 theta[k-1] - c2 theta[k-2] + n1 u[k-1-L] + n2 u[k-2-L], refined by
   Steiglitz-McBride iterations (output noise biases plain ARX), mapped back to (a1, a2) through
   the discrete poles (s = ln z / h) and to b1 (and the initial states) by a linear fit with
   (a1, a2) fixed; the spec's values and, last, a coarse (omega_n, zeta) grid are other starts.
2. Output-error fit of the *sampled continuous* model: the exact ZOH discretization (5) of
   A = [[0, 1], [-a2, -a1]], B = [0, b1]^T with the input delayed by L samples is simulated from a
   free initial state per experiment and the sum of squared output errors is minimized, with
   casadi + IPOPT (symbolic ZOH by scaling-and-squaring of the augmented exponential) or with
   scipy.optimize.least_squares (the fallback, and an independent second method).
   With --estimate-delay every integer L in 0..max_delay is scored on a common set of samples
   and the output-error minimum wins.
3. Standard errors from the output-error Jacobian, cov = s^2 (J^T J)^-1, s^2 = RSS / (N - n_p);
   held-out NRMSE (%), residual whiteness (autocorrelation bounds + Ljung-Box) and the input /
   residual cross-correlation; excitation check by the condition number of the normalized
   sensitivity matrix.

Units: h [s], L [samples], a1 [1/s], a2 [1/s^2], b1 [1/s^2], u and theta [rad].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import special
from scipy.linalg import lapack

from ..errors import DataError, SolverError, SpecError
from ..formats.iolog import Experiment

PARAMS = ("a1", "a2", "b1")

#: Limit on the condition number of the column-normalized sensitivity matrix dtheta/dln(p) of
#: (a1, a2, b1), initial states projected out. Measured at 0.5 % noise: PRBS / chirp / random
#: steps give 3-60, a single step 230 (relative standard errors 0.8 %), a steady-state single
#: sine 1.5e4 (relative standard errors ~180 %: one frequency fixes only gain and phase).
COND_LIMIT = 1e3

#: Fewest samples (per log, estimation part) to fit 3 parameters + 2 initial states sensibly.
MIN_SAMPLES = 50


# --------------------------------------------------------------------------------------------
# model (31) and its exact ZOH sampling
# --------------------------------------------------------------------------------------------


def joint_AB(a1: float, a2: float, b1: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous state space of (31) with x = [theta, theta_dot]: A (2, 2), B (2, 1)."""
    A = np.array([[0.0, 1.0], [-a2, -a1]])
    B = np.array([[0.0], [b1]])
    return A, B


def joint_zoh(a1: float, a2: float, b1: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (5) of (31) at sample time h [s]: Ad (2, 2), Bd (2,).

    exp([[A, B], [0, 0]] h) by scaling-and-squaring of a 12-term Taylor series (the same
    algorithm as the symbolic casadi model; agrees with scipy's expm / plant.zoh to ~1e-15 and
    is ~10x faster for 3x3, which matters inside the fit loops).
    """
    M = np.array([[0.0, 1.0, 0.0], [-a2, -a1, b1], [0.0, 0.0, 0.0]]) * h
    sq = _squarings(np.array([a1, a2, b1]), h)
    Ms = M / (2.0**sq)
    E = np.eye(3)
    T = np.eye(3)
    for k in range(1, 13):
        T = T @ Ms / k
        E = E + T
    for _ in range(sq):
        E = E @ E
    return E[:2, :2].copy(), E[:2, 2].copy()


def joint_zoh_reference(a1: float, a2: float, b1: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The same ZOH through wncs_design.lti.plant.zoh (scipy expm): the independent reference."""
    from ..lti.plant import zoh

    A, B = joint_AB(a1, a2, b1)
    Ad, Bd = zoh(A, B, h)
    return Ad, Bd[:, 0]


def _tf_coeffs(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete transfer function theta(z)/v(z) = (n1 z + n2)/(z^2 + c1 z + c2), v = u[k-L]."""
    c1 = -np.trace(Ad)
    c2 = np.linalg.det(Ad)
    h1 = Bd[0]
    h2 = Ad[0] @ Bd
    return np.array([0.0, h1, h2 + c1 * h1]), np.array([1.0, c1, c2])


def simulate_joint(
    a1: float, a2: float, b1: float, h: float, L: int, u: np.ndarray,
    x0: np.ndarray | None = None, u_before: float = 0.0,
) -> np.ndarray:
    """Sampled response of (31): x[k+1] = Ad x[k] + Bd u[k-L], theta[k] = x[k][0], k = 0..N-1.

    u (N,) [rad] is held constant over each sample (ZOH); u[k] for k < 0 is ``u_before``;
    x0 = [theta, theta_dot] at k = 0 (default rest). Returns theta (N,) [rad].
    """
    u = np.asarray(u, dtype=float)
    N = u.size
    Ad, Bd = joint_zoh(a1, a2, b1, h)
    v = np.concatenate([np.full(L, u_before), u])[:N]
    x = np.zeros(2) if x0 is None else np.asarray(x0, dtype=float)
    return _sim(Ad, Bd, v, x)


def lfilter(num, den, x: np.ndarray) -> np.ndarray:
    """Zero-initial-condition filter y = num(q^-1) / (1 + d1 q^-1 + d2 q^-2) x, (N,) -> (N,).

    The recursion is the forward substitution of the banded lower-triangular Toeplitz system
    (LAPACK dtbtrs, O(N)); same output as scipy.signal.lfilter (tested), without importing
    scipy.signal (which pulls in scipy.stats: seconds of start-up on a loaded machine).
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    num = np.asarray(num, dtype=float)
    rhs = np.convolve(x, num)[:n] if num.size > 1 else x * num[0]
    ab = np.empty((3, n))
    ab[0], ab[1], ab[2] = den[0], den[1], den[2]
    y, info = lapack.dtbtrs(ab, rhs[:, None], uplo="L")
    if info != 0:  # pragma: no cover - den[0] = 1 is never singular
        raise SolverError(f"dtbtrs failed (info {info})")
    return y[:, 0]


def _sim(Ad: np.ndarray, Bd: np.ndarray, v: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """theta[j] = C x[j], x[0] = x0, x[j+1] = Ad x[j] + Bd v[j], by lfilter (C speed)."""
    num, den = _tf_coeffs(Ad, Bd)
    y = lfilter(num, den, v)
    return y + _free(Ad, x0, v.size, den)


def _free(Ad: np.ndarray, x0: np.ndarray, n: int, den: np.ndarray) -> np.ndarray:
    """Free response C Ad^j x0, j = 0..n-1 (homogeneous recurrence with the same poles)."""
    y0 = x0[0]
    y1 = Ad[0] @ x0
    imp = np.zeros(n)
    imp[0] = 1.0
    return lfilter([y0, y1 + den[1] * y0], den, imp)


def _free_basis(Ad: np.ndarray, n: int, den: np.ndarray) -> np.ndarray:
    """(n, 2) free responses to x0 = e1 and x0 = e2."""
    return np.column_stack([_free(Ad, np.array([1.0, 0.0]), n, den),
                            _free(Ad, np.array([0.0, 1.0]), n, den)])


# --------------------------------------------------------------------------------------------
# experiments and the output-error residual
# --------------------------------------------------------------------------------------------


def _segments(exps: list[Experiment], L: int, k0: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per experiment: v[j] = u[k0 + j - L] and y[j] = theta[k0 + j], j = 0..N-k0-1."""
    out = []
    for e in exps:
        v = e.u[k0 - L: e.N - L]
        out.append((v, e.theta[k0:]))
    return out


def _oe_residual(p: np.ndarray, segs, h: float, x0s: np.ndarray) -> np.ndarray:
    """Stacked output errors y - theta_hat for parameters p = (a1, a2, b1), x0s (n_exp, 2)."""
    Ad, Bd = joint_zoh(p[0], p[1], p[2], h)
    return np.concatenate([y - _sim(Ad, Bd, v, x0) for (v, y), x0 in zip(segs, x0s, strict=True)])


def _fit_b1_x0(a1: float, a2: float, segs, h: float) -> tuple[float, np.ndarray, float]:
    """With (a1, a2) fixed the output is linear in (b1, x0 per experiment): solve it exactly.

    Returns b1, x0s (n_exp, 2) and the residual sum of squares (variable projection).
    """
    Ad, Bd1 = joint_zoh(a1, a2, 1.0, h)
    num, den = _tf_coeffs(Ad, Bd1)
    n_exp = len(segs)
    rows, ys = [], []
    for i, (v, y) in enumerate(segs):
        n = y.size
        block = np.zeros((n, 1 + 2 * n_exp))
        block[:, 0] = lfilter(num, den, v)
        block[:, 1 + 2 * i: 3 + 2 * i] = _free_basis(Ad, n, den)
        rows.append(block)
        ys.append(y)
    Phi = np.vstack(rows)
    Y = np.concatenate(ys)
    sol, *_ = np.linalg.lstsq(Phi, Y, rcond=None)
    rss = float(np.sum((Y - Phi @ sol) ** 2))
    return float(sol[0]), sol[1:].reshape(n_exp, 2), rss


# --------------------------------------------------------------------------------------------
# ARX initialization
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# output-error fit: casadi + IPOPT, and scipy least_squares
# --------------------------------------------------------------------------------------------


def _ca_expm(M, order: int = 12, squarings: int = 4):
    """exp(M) of a small casadi matrix by scaling-and-squaring a Taylor series (smooth in M).

    With ||M|| <= ~3 (a2 h ~ 2 for the paper) the truncation error is far below 1e-15.
    """
    import casadi as ca

    n = M.shape[0]
    Ms = M / (2.0 ** squarings)
    E = ca.DM.eye(n)
    term = ca.DM.eye(n)
    for k in range(1, order + 1):
        term = ca.mtimes(term, Ms) / k
        E = E + term
    for _ in range(squarings):
        E = ca.mtimes(E, E)
    return E


def _squarings(p: np.ndarray, h: float) -> int:
    """Squarings so that ||M h|| / 2^s <= 0.25 around the expected parameters."""
    nrm = h * (1.0 + abs(p[0]) + abs(p[1]) + abs(p[2]))
    return max(2, int(math.ceil(math.log2(max(nrm, 1e-12) / 0.25))) + 2)


def _oe_casadi(p0: np.ndarray, x00: np.ndarray, segs, h: float, tol: float,
               block: int = 100) -> dict:
    """Output-error fit with casadi + IPOPT (single shooting, Gauss-Newton Hessian).

    (a1, a2, b1) = p0 * w and x0_i = xsc * s_i are the variables (scaled to O(1)). The exact ZOH
    (Ad, Bd) is a symbolic function of w; the recursion x[j+1] = Ad x[j] + Bd v[j] is an SX block
    of ``block`` samples chained by mapaccum (fast to build and to evaluate). The objective is
    sum_j (y[j] - x[j][0])^2 / (N ysc^2); IPOPT gets the exact gradient and the Gauss-Newton
    Hessian 2 J^T J of the residual Jacobian J (forward mode), the standard choice for
    least-squares fits (same minimizer, no second derivatives through the recursion).
    """
    import casadi as ca

    n_exp = len(segs)
    ysc = max(float(np.std(np.concatenate([y for _, y in segs]))), 1e-12)
    xsc = np.array([ysc, ysc / h * 0.1])
    w = ca.MX.sym("w", 3)
    s = ca.MX.sym("s", 2 * n_exp)
    p = ca.DM(p0) * w
    M = ca.MX.zeros(3, 3)
    M[0, 1] = 1.0
    M[1, 0] = -p[1]
    M[1, 1] = -p[0]
    M[1, 2] = p[2]
    E = _ca_expm(M * h, squarings=_squarings(p0, h))
    Ad, Bd = E[:2, :2], E[:2, 2]

    B = block
    xk = ca.SX.sym("x", 2)
    vb = ca.SX.sym("v", B)
    yb = ca.SX.sym("y", B)
    wb = ca.SX.sym("wt", B)
    ad = ca.SX.sym("ad", 2, 2)
    bd = ca.SX.sym("bd", 2)
    x = xk
    res = []
    for j in range(B):
        res.append(wb[j] * (yb[j] - x[0]))
        x = ca.mtimes(ad, x) + bd * vb[j]
    blk = ca.Function("blk", [xk, vb, yb, wb, ad, bd], [x, ca.vertcat(*res)])

    n_tot = sum(y.size for _, y in segs)
    rs = []
    for i, (v, y) in enumerate(segs):
        n = y.size
        nb = -(-n // B)
        pad = nb * B - n
        vp = np.concatenate([v[:n], np.zeros(pad)]).reshape(nb, B).T
        yp = np.concatenate([y, np.zeros(pad)]).reshape(nb, B).T
        wp = np.concatenate([np.ones(n), np.zeros(pad)]).reshape(nb, B).T
        acc = blk.mapaccum(f"acc{i}", nb, [0], [0])
        _, R = acc(ca.DM(xsc) * s[2 * i: 2 * i + 2], ca.DM(vp), ca.DM(yp), ca.DM(wp), Ad, Bd)
        rs.append(ca.vec(R))
    r = ca.vertcat(*rs) / (ysc * math.sqrt(n_tot))
    z = ca.vertcat(w, s)
    f = ca.sumsqr(r)
    Jr = ca.jacobian(r, z)
    lam_f = ca.MX.sym("lam_f")
    hess = ca.Function("nlp_hess_l", [z, ca.MX.sym("p", 0), lam_f, ca.MX.sym("lam_g", 0)],
                       [ca.triu(2 * lam_f * ca.mtimes(Jr.T, Jr))],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": tol, "ipopt.max_iter": 200, "hess_lag": hess}
    solver = ca.nlpsol("oe", "ipopt", {"x": z, "f": f}, opts)
    xinit = np.concatenate([np.ones(3), (x00 / xsc).ravel()])
    lbx = np.concatenate([np.full(3, 1e-3), np.full(2 * n_exp, -np.inf)])
    sol = solver(x0=xinit, lbx=lbx)
    st = solver.stats()
    zopt = np.array(sol["x"]).ravel()
    return {
        "p": p0 * zopt[:3],
        "x0s": zopt[3:].reshape(n_exp, 2) * xsc,
        "success": bool(st.get("success", False)),
        "status": str(st.get("return_status", "")),
        "iterations": int(st.get("iter_count", -1)),
    }


def _oe_scipy(p0: np.ndarray, x00: np.ndarray, segs, h: float, tol: float,
              max_nfev: int = 500) -> dict:
    """Output-error fit with scipy.optimize.least_squares (trust region reflective)."""
    from scipy.optimize import least_squares

    n_exp = len(segs)
    ysc = max(float(np.std(np.concatenate([y for _, y in segs]))), 1e-12)
    xsc = np.array([ysc, ysc / h * 0.1])

    def fun(w: np.ndarray) -> np.ndarray:
        return _oe_residual(p0 * w[:3], segs, h, w[3:].reshape(n_exp, 2) * xsc) / ysc

    xinit = np.concatenate([np.ones(3), (x00 / xsc).ravel()])
    lb = np.concatenate([np.full(3, 1e-3), np.full(2 * n_exp, -np.inf)])
    res = least_squares(fun, xinit, bounds=(lb, np.inf), method="trf", x_scale="jac",
                        xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev)
    return {
        "p": p0 * res.x[:3],
        "x0s": res.x[3:].reshape(n_exp, 2) * xsc,
        "success": bool(res.success),
        "status": str(res.message),
        "iterations": int(res.nfev),
    }


def _jacobian(p: np.ndarray, x0s: np.ndarray, segs, h: float) -> np.ndarray:
    """d theta_hat / d (a1, a2, b1, x0s) by central differences, (N_tot, 3 + 2 n_exp)."""
    n_exp = len(segs)
    z = np.concatenate([p, x0s.ravel()])
    cols = []
    for j in range(z.size):
        dz = 1e-6 * max(abs(z[j]), 1e-3 if j < 3 else 1e-6)
        zp, zm = z.copy(), z.copy()
        zp[j] += dz
        zm[j] -= dz
        rp = _oe_residual(zp[:3], segs, h, zp[3:].reshape(n_exp, 2))
        rm = _oe_residual(zm[:3], segs, h, zm[3:].reshape(n_exp, 2))
        cols.append(-(rp - rm) / (2 * dz))  # residual = y - yhat
    return np.column_stack(cols)


def sensitivity_cond(p: np.ndarray, x0s: np.ndarray, segs, h: float) -> float:
    """Condition number of the normalized sensitivity d theta_hat / d ln(a1, a2, b1).

    The initial-state directions are projected out first (they are nuisance parameters), and
    each column is scaled to unit norm: a large value means the log cannot tell the three
    parameters apart.
    """
    Jf = _jacobian(p, x0s, segs, h)
    Jp = Jf[:, :3] * p
    Jx = Jf[:, 3:]
    if Jx.size:
        q, _ = np.linalg.qr(Jx)
        Jp = Jp - q @ (q.T @ Jp)
    nrm = np.linalg.norm(Jp, axis=0)
    if np.any(nrm == 0) or not np.all(np.isfinite(Jp)):
        return math.inf
    sv = np.linalg.svd(Jp / nrm, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


# --------------------------------------------------------------------------------------------
# residual tests
# --------------------------------------------------------------------------------------------


def whiteness(res: list[np.ndarray], u: list[np.ndarray] | None = None, lags: int = 25,
              alpha: float = 0.01) -> dict:
    """Residual whiteness: normalized autocorrelation r(tau)/r(0), tau = 1..lags, against the
    +-z_{1-alpha/2}/sqrt(N) bounds, and the Ljung-Box statistic Q = N(N+2) sum r^2/(N-tau) ~
    chi2(lags). Optionally the input/residual cross-correlation at tau = 0..lags (same bounds).

    ``white`` is True when the Ljung-Box p-value >= alpha (the standard test at level alpha).
    """
    rho = np.zeros(lags)
    N = 0
    for e in res:
        e = e - e.mean()
        N += e.size
        rho += np.array([e[:-tau] @ e[tau:] if tau < e.size else 0.0
                         for tau in range(1, lags + 1)])
    r0 = sum(float(np.sum((e - e.mean()) ** 2)) for e in res)
    rho = rho / r0
    bound = float(special.ndtri(1 - alpha / 2)) / math.sqrt(N)
    tau = np.arange(1, lags + 1)
    Q = float(N * (N + 2) * np.sum(rho**2 / (N - tau)))
    pval = float(special.chdtrc(lags, Q))
    out = {
        "lags": lags, "alpha": alpha, "bound": float(bound),
        "max_abs_autocorr": float(np.max(np.abs(rho))),
        "n_outside": int(np.sum(np.abs(rho) > bound)),
        "ljung_box_Q": Q, "ljung_box_p": pval, "white": bool(pval >= alpha),
        "autocorr": rho,
    }
    if u is not None:
        xc = np.zeros(lags + 1)
        su = 0.0
        for e, uu in zip(res, u, strict=True):
            e = e - e.mean()
            uu = uu - uu.mean()
            xc += np.array([e[tau:] @ uu[: e.size - tau] if tau < e.size else 0.0
                            for tau in range(lags + 1)])  # sum_k e[k+tau] u[k]
            su += float(np.sum(uu**2))
        xc = xc / math.sqrt(r0 * su) if su > 0 else xc * np.nan
        out["max_abs_crosscorr_u"] = float(np.nanmax(np.abs(xc)))
        out["n_outside_crosscorr_u"] = int(np.sum(np.abs(xc) > bound))
    return out


def nrmse_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE (%) = 100 ||y - yhat|| / ||y - mean(y)|| (0 is a perfect fit)."""
    den = float(np.linalg.norm(y - np.mean(y)))
    return 100.0 * float(np.linalg.norm(y - yhat)) / den if den > 0 else math.inf


# --------------------------------------------------------------------------------------------
# the whole identification
# --------------------------------------------------------------------------------------------


@dataclass
class IdentResult:
    """Identified parameters of (31) and the evidence for them."""

    a1: float
    a2: float
    b1: float
    L: int
    h: float
    stderr: dict
    ci95: dict
    cov: np.ndarray
    nrmse_percent: float
    nrmse_on: str              # "held-out" or "estimation"
    whiteness: dict
    cond: float
    method: str
    solver_status: str
    iterations: int
    delay_estimated: bool
    delay_costs: dict = field(default_factory=dict)
    n_samples: int = 0
    n_estimation: int = 0
    noise_std: float = 0.0
    x0s: np.ndarray | None = None
    arx: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def params(self) -> dict:
        return {"a1": self.a1, "a2": self.a2, "b1": self.b1}

    def summary(self) -> dict:
        """Plain dict for JSON output (arrays kept as arrays; echo_json converts them)."""
        w = dict(self.whiteness)
        w.pop("autocorr", None)
        return {
            "a1": self.a1, "a2": self.a2, "b1": self.b1, "L": self.L, "h": self.h,
            "stderr": self.stderr, "ci95": self.ci95, "cov": self.cov,
            "nrmse_percent": self.nrmse_percent, "nrmse_on": self.nrmse_on,
            "whiteness": w, "cond": self.cond, "method": self.method,
            "solver_status": self.solver_status, "iterations": self.iterations,
            "delay_estimated": self.delay_estimated,
            "delay_costs": {str(k): v for k, v in self.delay_costs.items()},
            "n_samples": self.n_samples, "n_estimation": self.n_estimation,
            "noise_std": self.noise_std, "arx_init": self.arx, "seconds": self.seconds,
            "notes": self.notes,
        }


def _init_params(exps: list[Experiment], L: int, k0: int, prior: np.ndarray | None,
                 grid: bool = True, sm_iters: int = 20) -> tuple:
    """Start for the output-error fit: (a1, a2) from ARX + Steiglitz-McBride (or the prior, or
    a coarse grid), each with b1 and x0 by linear least squares; the lowest output error wins."""
    arx = arx_fit(exps, L, max(k0, L + 2), sm_iters=sm_iters)
    segs = _segments(exps, L, k0)
    h = exps[0].h
    notes = []
    cand = []
    if arx.p is not None and arx.p[0] > 0 and arx.p[1] > 0:
        cand.append(("arx-sm", arx.p[:2]))
    else:
        notes.append("ARX poles gave no stable continuous (a1, a2); tried other starts")
    if prior is not None:
        cand.append(("prior", np.asarray(prior, dtype=float)[:2]))
    if not cand:
        if not grid:
            raise SolverError("no start for the output-error fit")
        cand.append(("grid", np.array(_grid_init(segs, h))))
    best = None
    for src, (a1, a2) in cand:
        b1, x0s, rss = _fit_b1_x0(a1, a2, segs, h)
        if best is None or rss < best[4]:
            best = (src, np.array([a1, a2, b1]), x0s, arx, rss)
    if best[1][2] <= 0:
        raise SolverError(f"initial b1 = {best[1][2]:.4g} <= 0 ({best[0]} start): the log's "
                          "input and output do not look like model (31) with a positive gain")
    return best, notes


def _check_experiments(exps: list[Experiment], L: int) -> None:
    h = exps[0].h
    for e in exps:
        if abs(e.h - h) > 1e-9 * h:
            raise DataError(f"sample time {e.h} s differs from {h} s of the first log",
                            file=e.name)
        if e.N < MIN_SAMPLES + L + 2:
            raise DataError(f"too short to identify a1, a2, b1: {e.N} samples in the estimation "
                            f"part, need at least {MIN_SAMPLES + L + 2} (with L = {L})",
                            file=e.name)
        if float(np.ptp(e.u)) == 0.0:
            raise DataError("not exciting enough to identify a1, a2, b1: the input u is "
                            f"constant over the {e.N} samples fitted (condition number inf)",
                            file=e.name)


def identify(
    exps: list[Experiment],
    L: int | None = None,
    *,
    estimate_delay: bool = False,
    max_delay: int = 30,
    holdout: float = 0.3,
    method: str = "casadi",
    prior: tuple[float, float, float] | None = None,
    tol: float = 1e-10,
    cond_limit: float = COND_LIMIT,
    progress: bool | None = None,
) -> IdentResult:
    """Fit a1, a2, b1 (and L when ``estimate_delay``) of (31) to the experiments.

    exps : experiments sharing one sample time h [s]. L : the known input delay [samples]
    (required unless estimate_delay). When estimating, L in 0..max_delay is chosen by minimum
    output-error cost over a common set of samples: every candidate gets the cheap
    Steiglitz-McBride start, the best three and the neighbours of the best get a full
    output-error fit (``delay_costs`` lists them).
    holdout : fraction of each log kept out of the fit (its tail) for the NRMSE; 0 = in-sample.
    method : "casadi" (IPOPT) or "scipy" (least_squares); casadi falls back to scipy when it is
    not installed or IPOPT does not converge (recorded in ``method`` and ``notes``).
    prior : (a1, a2, b1) used as an alternative start (e.g. the spec's values).
    progress : a tqdm bar on stderr for the delay search (None: when stderr is a terminal).
    """
    t_start = time.perf_counter()
    if not exps:
        raise DataError("no logs given")
    if method not in ("casadi", "scipy"):
        raise ValueError(f"method must be 'casadi' or 'scipy', not {method!r}")
    if not estimate_delay and (L is None or L < 0):
        raise DataError("the delay L [samples] must be given (spec plant.L) or estimated")
    h = exps[0].h
    est = [e.split(holdout)[0] for e in exps]
    notes: list[str] = []
    _check_experiments(est, max_delay if estimate_delay else int(L))
    if prior is not None:
        prior = np.asarray(prior, dtype=float)

    delay_costs: dict[int, float] = {}
    if estimate_delay:
        k0 = max_delay + 2
        # shortlist by the output error of the Steiglitz-McBride start (b1, x0 optimal), then a
        # full output-error fit for the best few and their neighbours
        import sys

        from tqdm.auto import tqdm

        start_rss = {}
        bar = tqdm(range(max_delay + 1), desc="delay search", file=sys.stderr, leave=False,
                   disable=not (sys.stderr.isatty() if progress is None else progress))
        for d in bar:
            try:
                start_rss[d] = _init_params(est, d, k0, prior, grid=False, sm_iters=4)[0][4]
            except SolverError:
                start_rss[d] = math.inf
        order = sorted(start_rss, key=start_rss.get)
        shortlist = set(order[:3])
        shortlist |= {d + s for d in order[:1] for s in (-1, 1) if 0 <= d + s <= max_delay}
        if L is not None and 0 <= L <= max_delay:
            shortlist |= {int(L)}
        best_fit = None
        for d in sorted(shortlist):
            init, _ = _init_params(est, d, k0, prior)
            segs_d = _segments(est, d, k0)
            # a delay longer than the true one drives the fit towards an ever faster joint
            # (a degenerate direction): 100 evaluations bound that cost, and its error is high
            fit = _oe_scipy(init[1], init[2], segs_d, h, 1e-8, max_nfev=100)
            cost = float(np.sum(_oe_residual(fit["p"], segs_d, h, fit["x0s"]) ** 2))
            delay_costs[d] = cost
            if best_fit is None or cost < best_fit[0]:
                best_fit = (cost, d)
        L = best_fit[1]
    L = int(L)
    k0 = L
    segs = _segments(est, L, k0)
    (src, p0, x00, arx, _), init_notes = _init_params(est, L, k0, prior)
    notes += init_notes
    cond0 = sensitivity_cond(p0, x00, segs, h)
    if not np.isfinite(cond0) or cond0 > cond_limit:
        raise DataError(f"not exciting enough to identify a1, a2, b1: condition number "
                        f"{cond0:.3g} of the normalized sensitivity matrix exceeds "
                        f"{cond_limit:.0e}; use a richer input (PRBS, chirp) or a longer log",
                        file=", ".join(e.name for e in exps))

    used = method
    fit = None
    if method == "casadi":
        try:
            fit = _oe_casadi(p0, x00, segs, h, tol)
            if not fit["success"]:
                notes.append(f"IPOPT did not converge ({fit['status']}); used scipy fallback")
                fit = None
        except ImportError:
            notes.append("casadi not installed; used scipy least_squares fallback")
            fit = None
        if fit is None:
            used = "scipy"
    if fit is None:
        fit = _oe_scipy(p0, x00, segs, h, tol)
        if not fit["success"]:
            raise SolverError(f"output-error fit did not converge: {fit['status']}")
    p, x0s = fit["p"], fit["x0s"]
    if not np.all(np.isfinite(p)):
        raise SolverError("output-error fit returned non-finite parameters")

    r = _oe_residual(p, segs, h, x0s)
    n_tot = r.size
    n_par = 3 + 2 * len(segs)
    s2 = float(r @ r) / max(n_tot - n_par, 1)
    Jf = _jacobian(p, x0s, segs, h)
    try:
        cov_full = s2 * np.linalg.inv(Jf.T @ Jf)
    except np.linalg.LinAlgError as exc:
        raise DataError("not exciting enough: singular output-error Jacobian") from exc
    cov = cov_full[:3, :3]
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    tq = float(special.stdtrit(max(n_tot - n_par, 1), 0.975))
    cond = sensitivity_cond(p, x0s, segs, h)
    if not np.isfinite(cond) or cond > cond_limit:
        raise DataError(f"not exciting enough to identify a1, a2, b1: condition number "
                        f"{cond:.3g} of the normalized sensitivity matrix at the fit exceeds "
                        f"{cond_limit:.0e}; use a richer input (PRBS, chirp) or a longer log",
                        file=", ".join(e.name for e in exps))

    # residuals per experiment for whiteness; held-out NRMSE by free simulation of whole logs
    res_list, u_list, off = [], [], 0
    for (v, y) in segs:
        res_list.append(r[off: off + y.size])
        u_list.append(v)
        off += y.size
    wt = whiteness(res_list, u_list)
    Ad, Bd = joint_zoh(p[0], p[1], p[2], h)
    ys, yh = [], []
    for e, x0, e_est in zip(exps, x0s, est, strict=True):
        v_all = e.u[k0 - L: e.N - L]
        yhat = _sim(Ad, Bd, v_all, x0)
        if holdout > 0:
            sl = slice(e_est.N - k0, None)
        else:
            sl = slice(None)
        ys.append(e.theta[k0:][sl])
        yh.append(yhat[sl])
    nr = nrmse_percent(np.concatenate(ys), np.concatenate(yh))

    return IdentResult(
        a1=float(p[0]), a2=float(p[1]), b1=float(p[2]), L=L, h=h,
        stderr={k: float(s) for k, s in zip(PARAMS, se, strict=True)},
        ci95={k: [float(v - tq * s), float(v + tq * s)] for k, v, s in
              zip(PARAMS, p, se, strict=True)},
        cov=cov, nrmse_percent=nr, nrmse_on="held-out" if holdout > 0 else "estimation",
        whiteness=wt, cond=cond,
        method={"casadi": "output-error, casadi+IPOPT",
                "scipy": "output-error, scipy least_squares"}[used],
        solver_status=fit["status"], iterations=fit["iterations"],
        delay_estimated=bool(estimate_delay), delay_costs=delay_costs,
        n_samples=int(sum(e.N for e in exps)), n_estimation=int(n_tot),
        noise_std=math.sqrt(s2), x0s=x0s,
        arx={"source": src, "a1": float(p0[0]), "a2": float(p0[1]), "b1": float(p0[2]),
             "cond_regressor": arx.cond},
        seconds=time.perf_counter() - t_start, notes=notes,
    )


# --------------------------------------------------------------------------------------------
# spec level: logs named on the command line or in the spec, and the identified spec copy
# --------------------------------------------------------------------------------------------

#: The joint-angle column of model (31) in logs (state ``theta`` of (32)).
JOINT_OUTPUT = "theta"


def _joint_plant(spec) -> None:
    if spec.plant.kind != "pendulum_manipulator":
        raise spec.error("plant.type", "identify fits the joint model (31) of the "
                         "'pendulum_manipulator' template (plant.params a1, a2, b1); got "
                         f"{spec.plant.kind!r}")


def read_spec_logs(spec, paths: list | None = None, *, resample: bool = False) -> list:
    """Read the logs (``paths``, else the spec's ``logs:``) against the spec's h and outputs."""
    from ..formats.iolog import read_log

    _joint_plant(spec)
    paths = list(paths) if paths else list(spec.logs)
    if not paths:
        raise spec.error("logs", "no logs given: name LOG files or list them under logs:")
    allowed = tuple(o for o in spec.plant.outputs if o != JOINT_OUTPUT)
    return [read_log(p, required=(JOINT_OUTPUT,), allowed=allowed, h=spec.plant.h,
                     resample=resample) for p in paths]


def identify_spec(spec, logs: list, **kw) -> IdentResult:
    """Identify (31) from validated :class:`~wncs_design.formats.iolog.IOLog` logs of ``spec``'s plant.

    L defaults to plant.L; the spec's a1, a2, b1 serve as an alternative starting point.
    Keyword arguments go to :func:`identify`.
    """
    _joint_plant(spec)
    prm = spec.plant.params
    kw.setdefault("prior", (prm["a1"], prm["a2"], prm["b1"]))
    return identify([lg.experiment(JOINT_OUTPUT) for lg in logs], spec.plant.L, **kw)


def _fmt(v: float) -> str:
    return f"{float(v):.10g}"


def _replace_scalar(lines: list[str], lineno: int | None, key: str, value: str) -> bool:
    """Replace the scalar after ``key:`` on 1-based line ``lineno``, keeping its comment."""
    import re

    if lineno is None or not 1 <= lineno <= len(lines):
        return False
    m = re.match(rf"^(\s*{re.escape(key)}\s*:\s*)([^\s#{{\[][^#]*?)(\s*(#.*)?)$",
                 lines[lineno - 1])
    if not m:
        return False
    tail = m.group(3)
    if tail.strip():  # keep the comment's column where there is room
        comment = tail.lstrip()
        width = len(m.group(2)) + len(tail) - len(comment)
        tail = " " * max(width - len(value), 1) + comment
    lines[lineno - 1] = m.group(1) + value + tail
    return True


def _indent(s: str) -> int:
    return len(s) - len(s.lstrip(" "))


def _key_line(lines: list[str], value_line: int | None, key: str) -> int | None:
    """0-based line of ``key:`` whose value starts on 1-based ``value_line`` (the loader
    records where a mapping's value begins, which is the key's own line or one after it)."""
    import re

    if value_line is None:
        return None
    pat = re.compile(rf"^\s*{re.escape(key)}\s*:")
    for i in range(min(value_line, len(lines)) - 1, -1, -1):
        if pat.match(lines[i]):
            return i
        if lines[i].strip() and not lines[i].lstrip().startswith("#") and i < value_line - 1:
            return None
    return None


def _block_end(lines: list[str], start: int) -> int:
    """0-based index one past the block that begins at 0-based line ``start``."""
    ind = _indent(lines[start])
    end = start + 1
    last = start + 1
    while end < len(lines):
        s = lines[end]
        if s.strip() and not s.lstrip().startswith("#"):
            if _indent(s) <= ind:
                break
            last = end + 1
        end += 1
    return last


def identified_provenance(spec, result: IdentResult, logs: list, holdout: float) -> dict:
    """The provenance block written with the identified spec (plain YAML types only)."""
    import datetime as _dt
    import platform

    from .. import __version__

    prm = spec.plant.params
    w = result.whiteness
    return {
        "identify": {
            "tool": "wncs",
            "tool_version": __version__,
            "time_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "method": result.method + f" (start: {result.arx['source']})",
            "model": "theta'' + a1 theta' + a2 theta = b1 u(t - L h), eq. (31), exact ZOH",
            "source_spec": str(spec.path.resolve()),
            "source_spec_sha256": spec.sha256,
            "logs": [{"file": str(Path(lg.path).resolve()), "sha256": lg.sha256,
                      "samples": int(lg.N), "resampled": bool(lg.resampled)} for lg in logs],
            "L": int(result.L),
            "L_estimated": bool(result.delay_estimated),
            "estimates": {k: {"value": float(getattr(result, k)),
                              "stderr": float(result.stderr[k]),
                              "ci95": [float(x) for x in result.ci95[k]]} for k in PARAMS},
            "nrmse_percent": float(result.nrmse_percent),
            "nrmse_on": result.nrmse_on,
            "holdout_fraction": float(holdout),
            "ljung_box_p": float(w["ljung_box_p"]),
            "residuals_white": bool(w["white"]),
            "cond": float(result.cond),
            "previous": {"a1": float(prm["a1"]), "a2": float(prm["a2"]),
                         "b1": float(prm["b1"]), "L": int(spec.plant.L)},
        }
    }


def _moved_paths(spec, out_dir: Path | None) -> dict[str, tuple[str, str]]:
    """Relative file paths of the spec (logs, network trace files) re-expressed relative to
    ``out_dir``, so the copy written there names the same files: field -> (old, new)."""
    import os

    moved: dict[str, tuple[str, str]] = {}
    if out_dir is None:
        return moved
    base = spec.path.parent.resolve()
    out_dir = out_dir.resolve()
    if base == out_dir:
        return moved
    fields = [(f"logs[{i}]", v) for i, v in enumerate(spec.raw.get("logs") or [])]
    net = spec.raw.get("network") or {}
    for i, nd in enumerate(net.get("nodes") or []):
        if isinstance(nd, dict) and isinstance(nd.get("trace"), dict):
            fields.append((f"network.nodes[{i}].trace.file", nd["trace"].get("file")))
    for f, v in fields:
        if isinstance(v, str) and not Path(v).is_absolute():
            moved[f] = (v, os.path.relpath(base / v, out_dir))
    return moved


def identified_spec_text(spec, result: IdentResult, prov: dict,
                         out_dir: Path | None = None) -> str:
    """The spec's text with plant.params a1, a2, b1, plant.L replaced and plant.provenance set.

    Relative paths (logs, network trace files) are rewritten relative to ``out_dir`` when the
    copy goes to another folder.

    Edits the original lines (comments and layout kept); falls back to a plain YAML dump of the
    edited document when the fields are not written one per line (flow style).
    """
    import yaml

    text = spec.path.read_text()
    lines = text.splitlines()
    ok = True
    for k in PARAMS:
        ok &= _replace_scalar(lines, spec.lines.get(f"plant.params.{k}"), k,
                              _fmt(getattr(result, k)))
    ok &= _replace_scalar(lines, spec.lines.get("plant.L"), "L", str(int(result.L)))
    # d_m defaults to L (the loop delay includes the plant's input delay): follow a new L
    d_raw = spec.raw.get("design") or {}
    move_dm = result.L != spec.plant.L and d_raw.get("d_m") == spec.plant.L
    if move_dm:
        ok &= _replace_scalar(lines, spec.lines.get("design.d_m"), "d_m", str(int(result.L)))
        rng = d_raw.get("d_M_range")
        if isinstance(rng, list) and len(rng) == 2 and rng[0] < result.L:
            ok = False  # a flow-style pair: rewrite through the YAML fallback below
    moved = _moved_paths(spec, out_dir)
    for f, (old, new) in moved.items():
        ln = spec.lines.get(f)
        if ln is not None and lines[ln - 1].count(old) == 1:
            lines[ln - 1] = lines[ln - 1].replace(old, new)
        else:
            ok = False
    i_plant = _key_line(lines, spec.lines.get("plant"), "plant")
    i_prov = _key_line(lines, spec.lines.get("plant.provenance"), "provenance")
    if "plant.provenance" in spec.lines and i_prov is None:
        ok = False
    if ok and i_plant is not None and _indent(lines[i_plant]) == 0:
        ind = _indent(lines[spec.lines["plant.h"] - 1]) if "plant.h" in spec.lines else 2
        dumped = yaml.safe_dump({"provenance": prov}, sort_keys=False,
                                default_flow_style=False, width=100)
        block = [" " * ind + s for s in dumped.rstrip("\n").splitlines()]
        if i_prov is not None:
            lines[i_prov:_block_end(lines, i_prov)] = block
        else:
            i_end = _block_end(lines, i_plant)
            lines[i_end:i_end] = block
        return "\n".join(lines) + "\n"
    raw = yaml.safe_load(text)
    for f, (_, new) in moved.items():
        if f.startswith("logs["):
            raw["logs"][int(f[5:-1])] = new
        else:
            raw["network"]["nodes"][int(f.split("[")[1].split("]")[0])]["trace"]["file"] = new
    raw["plant"]["params"].update({k: float(_fmt(getattr(result, k))) for k in PARAMS})
    raw["plant"]["L"] = int(result.L)
    raw["plant"]["provenance"] = prov
    if move_dm:
        raw["design"]["d_m"] = int(result.L)
        rng = raw["design"].get("d_M_range")
        if isinstance(rng, list) and len(rng) == 2 and rng[0] < result.L:
            raw["design"]["d_M_range"] = [int(result.L), max(int(rng[1]), int(result.L))]
    return yaml.safe_dump(raw, sort_keys=False, default_flow_style=False, width=100)


def write_identified_spec(spec, result: IdentResult, logs: list, out: str | Path,
                          holdout: float = 0.3) -> Path:
    """Write a copy of ``spec`` with the identified parameters (atomically) and check it loads
    with :func:`wncs_design.spec.loader.load_spec` with exactly the written values before it replaces
    ``out``."""
    from .._util.atomic import atomic_path
    from ..spec.loader import load_spec

    prov = identified_provenance(spec, result, logs, holdout)
    out = Path(out)
    text = identified_spec_text(spec, result, prov, out.parent)
    with atomic_path(out, suffix=".yaml") as tmp:
        tmp.write_text(text)
        try:
            back = load_spec(tmp)
        except SpecError as e:
            raise SpecError(f"the identified spec would not load: {e.message.replace(str(tmp), '')}",
                            file=str(out)) from None
        got = [back.plant.params[k] for k in PARAMS]
        want = [float(_fmt(getattr(result, k))) for k in PARAMS]
        if got != want or back.plant.L != result.L:
            raise SolverError(f"internal: written spec reads back {got}, L={back.plant.L}; "
                              f"expected {want}, L={result.L}")
        # the copy names the same log files as the source (resolved from its own folder)
        if [p.resolve() for p in back.logs] != [p.resolve() for p in spec.logs]:
            raise SolverError(f"internal: written spec names logs {back.logs}, expected "
                              f"{spec.logs}")
    return out

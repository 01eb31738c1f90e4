"""The joint model (31), theta'' + a1 theta' + a2 theta = b1 u(t - L), and its exact ZOH sampling.

State space A = [[0, 1], [-a2, -a1]], B = [0, b1]^T (x = [theta, theta_dot]), its exact ZOH
discretization (5), sampled simulation by a banded LAPACK solve, and the output-error residual
of the identification (:mod:`wncs_design.identify.fit`) with the variable-projection fit of b1
and the initial states for fixed (a1, a2).

Units: h [s], L [samples], a1 [1/s], a2 [1/s^2], b1 [1/s^2], u and theta [rad].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from ..errors import SolverError
from ..formats.iolog import Experiment

#: The parameters of (31), in the order of every parameter vector p.
PARAMS = ("a1", "a2", "b1")


# --------------------------------------------------------------------------------------------
# model (31) and its exact ZOH sampling
# --------------------------------------------------------------------------------------------


def joint_AB(a1: float, a2: float, b1: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous state space of (31) with x = [theta, theta_dot]: A (2, 2), B (2, 1)."""
    A = np.array([[0.0, 1.0], [-a2, -a1]])
    B = np.array([[0.0], [b1]])
    return A, B


def expm_squarings(p: np.ndarray, h: float) -> int:
    """Squarings s of the scaling-and-squaring exponential of [[A, B], [0, 0]] h so that
    ||M h|| / 2^s <= 0.25 around the parameters p = (a1, a2, b1) of (31), h [s]."""
    nrm = h * (1.0 + abs(p[0]) + abs(p[1]) + abs(p[2]))
    return max(2, int(math.ceil(math.log2(max(nrm, 1e-12) / 0.25))) + 2)


def joint_zoh(a1: float, a2: float, b1: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (5) of (31) at sample time h [s]: Ad (2, 2), Bd (2,).

    exp([[A, B], [0, 0]] h) by scaling-and-squaring of a 12-term Taylor series (the same
    algorithm as the symbolic casadi model; agrees with scipy's expm / plant.zoh to ~1e-15 and
    is ~10x faster for 3x3, which matters inside the fit loops).
    """
    M = np.array([[0.0, 1.0, 0.0], [-a2, -a1, b1], [0.0, 0.0, 0.0]]) * h
    sq = expm_squarings(np.array([a1, a2, b1]), h)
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

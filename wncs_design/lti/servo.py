"""Two-degree-of-freedom digital servo gains (Section III-A, Hagiwara et al.).

Control law (7): u[k] = F0 x[k] + H0 r + v[k], with v[k] = G zeta[k].

The integrator, derived from (12)-(13). Write the integral state as zeta[k] = w[k] + F1 x[k]
with the error integrator

    w[k+1] = w[k] + (r[k] - C_track x[k])                                   (runtime law)

Then zeta[k+1] = zeta[k] + F1 Bd (u[k] - F0 x[k] - H0 r), because F1 Bd H0 = -I by (10)-(11) and
F1 (Ad + Bd F0 - I) = C_track by (11). When the controller only has x[k - d] (and integrates the
delayed error, so its w is w[k - d]) it applies u[k] = F0 x[k-d] + G zeta[k-d] (+ H0 r), and with
r = 0 the closed loop of (x, zeta) is exactly (12)-(13):

    x[k+1]    = Ad x[k] + Bd F0 x[k-d] + Bd G zeta[k-d]
    zeta[k+1] = zeta[k] - F1 Bd F0 x[k] + F1 Bd F0 x[k-d] + F1 Bd G zeta[k-d],

whose companion form is Phi of (15). Without delay, zeta[k+1] = (I + F1 Bd G) zeta[k]: G is the
LQR gain of the scalar (q-dimensional) system zeta[k+1] = zeta[k] + (F1 Bd) v[k] under J2 (9).

Shapes: Ad (n, n), Bd (n, m), C_track (q, n), F0 (m, n), F1 (q, n), H0 (m, q), G (m, q).
The tracked-output count q must equal the input count m for H0 of (10) to exist.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from ..errors import InfeasibleError


@dataclass(frozen=True)
class ServoGains:
    """The servo gains: F0 (m, n), F1 (q, n), G (m, q), H0 (m, q)."""

    F0: np.ndarray
    F1: np.ndarray
    G: np.ndarray
    H0: np.ndarray


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K (m, n) minimizing sum x'Qx + u'Ru for u = -K x (DARE solution)."""
    A = np.atleast_2d(A)
    B = np.atleast_2d(B)
    try:
        P = solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise InfeasibleError(
            f"discrete Riccati equation has no stabilising solution ({e}); check that (A, B) is "
            "stabilisable and Q >= 0, R > 0"
        ) from None
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def lqr_F0(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Nominal F0 (m, n) minimizing J1 (8) on x[k+1] = Ad x + Bd u, with the paper's sign u = F0 x."""
    return -dlqr(Ad, Bd, Q, R)


def servo_F1_H0(
    Ad: np.ndarray, Bd: np.ndarray, C_track: np.ndarray, F0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F1 (q, n) of (11) and H0 (m, q) of (10):
    F1 = C (Ad + Bd F0 - I)^{-1},  H0 = -[C (Ad + Bd F0 - I)^{-1} Bd]^{-1}."""
    n = Ad.shape[0]
    M = Ad + Bd @ F0 - np.eye(n)
    try:
        F1 = np.linalg.solve(M.T, C_track.T).T
        H0 = -np.linalg.inv(F1 @ Bd)
    except np.linalg.LinAlgError:
        raise InfeasibleError(
            "Ad + Bd F0 - I or C (Ad + Bd F0 - I)^-1 Bd is singular: the closed loop has a pole "
            "at 1 or the tracked output has a transmission zero at 1; H0 (10) does not exist"
        ) from None
    return F1, H0


def lqr_G(Bd: np.ndarray, F1: np.ndarray, Omega: np.ndarray, Theta: np.ndarray) -> np.ndarray:
    """Nominal G (m, q) minimizing J2 (9) on zeta[k+1] = zeta[k] + (F1 Bd) v[k], v = G zeta."""
    q = F1.shape[0]
    return -dlqr(np.eye(q), F1 @ Bd, Omega, Theta)


def design_servo(plant, design, F0: np.ndarray | None = None) -> ServoGains:
    """All servo gains for a :class:`~wncs_design.lti.plant.Plant` and a design spec.

    F0 defaults to the nominal LQR gain of J1 (8) with the design's Q, R; G is the LQR gain of
    J2 (9) with Omega, Theta.
    """
    if plant.C_track.shape[0] != plant.m:
        raise InfeasibleError(
            f"the servo needs as many tracked outputs as inputs (got {plant.C_track.shape[0]} "
            f"tracked, {plant.m} inputs)"
        )
    if F0 is None:
        F0 = lqr_F0(plant.Ad, plant.Bd, design.Q, design.R)
    F1, H0 = servo_F1_H0(plant.Ad, plant.Bd, plant.C_track, F0)
    G = lqr_G(plant.Bd, F1, design.Omega, design.Theta)
    return ServoGains(F0=np.asarray(F0, float), F1=F1, G=G, H0=H0)

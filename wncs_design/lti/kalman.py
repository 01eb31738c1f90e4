"""Steady-state Kalman filter of eq. (16), in one-step predictor form:

    xhat[k+1] = Ad xhat[k] + Bd u[k] + K (Y[k] - C xhat[k]),

for x[k+1] = Ad x[k] + Bd u[k] + w[k], Y[k] = C x[k] + v[k], with E[w w'] = W (n, n) and
E[v v'] = V (p, p). K (n, p) = Ad P C' (C P C' + V)^{-1}, P the stabilising solution of the
filter Riccati equation P = Ad P Ad' - Ad P C' (C P C' + V)^{-1} C P Ad' + W.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from ..errors import InfeasibleError


def steady_state_kalman(
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, W: np.ndarray, V: np.ndarray
) -> np.ndarray:
    """Predictor-form steady-state Kalman gain K (n, p) of (16). ``Bd`` is accepted for the
    signature's symmetry with the model; the gain does not depend on it."""
    del Bd
    try:
        P = solve_discrete_are(Ad.T, C.T, W, V)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise InfeasibleError(
            f"filter Riccati equation has no stabilising solution ({e}); check that (C, Ad) is "
            "detectable, W >= 0 and V > 0"
        ) from None
    return Ad @ P @ C.T @ np.linalg.inv(C @ P @ C.T + V)


def observer_poles(Ad: np.ndarray, C: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Eigenvalues of the estimation-error dynamics Ad - K C (all inside the unit circle)."""
    return np.linalg.eigvals(Ad - K @ C)

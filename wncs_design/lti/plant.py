"""Plant models: the continuous LTI plant (1), its zero-order-hold discretization (5), the
pendulum-on-manipulator matrices (33)-(34), and the input-delay-augmented discrete model.

State convention for the paper's plant: x = [alpha, alpha_dot, theta, theta_dot] (rad, rad/s),
input u = joint-angle command (rad), sample time h in seconds, constant input delay L in samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class Plant:
    """A sampled LTI plant with a known constant input delay.

    Attributes
    ----------
    Ad, Bd : (n, n), (n, m) discrete matrices of (4)-(5).
    C : (p, n) measured outputs, one row per sensor node in the order of ``outputs``.
    C_track : (q, n) tracked outputs (theta for the paper), used by the servo (10)-(11).
    h : sample time [s].  L : known constant input delay [samples].
    A, B : continuous matrices of (1), or None when the plant was given in discrete form.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    C_track: np.ndarray
    h: float
    L: int
    A: np.ndarray | None = None
    B: np.ndarray | None = None
    states: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    tracked: tuple[str, ...] = ()
    params: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    @property
    def m(self) -> int:
        return self.Bd.shape[1]


def pendulum_manipulator_AB(
    m1: float, l1: float, J1: float, D: float, L0: float, a1: float, a2: float, b1: float,
    g: float = 9.81,
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous A (4, 4) and B (4, 1) of eq. (33)-(34), beta = J1 + m1 l1^2.

    SI units: m1 [kg], l1, L0 [m], J1 [kg m^2], D [kg m^2/s], g [m/s^2]; a1 [1/s], a2, b1 [1/s^2].
    """
    beta = J1 + m1 * l1**2
    c = m1 * L0 * l1 / beta
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [m1 * g * l1 / beta, -D / beta, c * a2, c * a1],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, -a2, -a1],
        ]
    )
    B = np.array([[0.0], [-c * b1], [0.0], [b1]])
    return A, B


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization (5): Ad = e^{Ah}, Bd = int_0^h e^{At} dt B.

    Computed exactly as the blocks of expm([[A, B], [0, 0]] h) (Van Loan).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * h)
    return E[:n, :n].copy(), E[:n, n:].copy()


def delay_augmented(Ad: np.ndarray, Bd: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """Input-delay-augmented model of x[k+1] = Ad x[k] + Bd u[k - L].

    State z[k] = [x[k], u[k-L], u[k-L+1], ..., u[k-1]] (n + L m); returns (Aa, Ba) with
    z[k+1] = Aa z[k] + Ba u[k]. For L = 0 returns (Ad, Bd).
    """
    n, m = Bd.shape
    if L == 0:
        return Ad.copy(), Bd.copy()
    N = n + L * m
    Aa = np.zeros((N, N))
    Aa[:n, :n] = Ad
    Aa[:n, n : n + m] = Bd
    for i in range(L - 1):
        r = n + i * m
        Aa[r : r + m, r + m : r + 2 * m] = np.eye(m)
    Ba = np.zeros((N, m))
    Ba[N - m :, :] = np.eye(m)
    return Aa, Ba

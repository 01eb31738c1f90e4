"""Coordinate balancing for the delay LMIs.

The pendulum plant (35) mixes states of very different scales (alpha_dot and theta_dot rows carry
entries ~3.5 against ~0.005 elsewhere). The criteria are invariant under a state similarity
x = T z (the LKF matrices transform by congruence, P_z = T' P_x T), so we solve and verify in
balanced coordinates z. T is diagonal with powers of two, so A_z = T^-1 A T and
A_d,z = T^-1 A_d T are computed EXACTLY in floating point: a certificate verified for (A_z, A_d,z)
is a certificate for (A, A_d), with no rounding introduced by the change of coordinates.
"""

from __future__ import annotations

import numpy as np


def balancing_scales(A: np.ndarray, A_d: np.ndarray) -> np.ndarray:
    """Diagonal scales s (n,), powers of two, that balance |A - I| + |A_d| (Parlett-Reinsch).

    Balancing A - I rather than A matters for sampled plants, whose A is close to I: the
    off-diagonal couplings, not the unit diagonal, carry the scale information.
    """
    A = np.asarray(A, dtype=float)
    A_d = np.asarray(A_d, dtype=float)
    n = A.shape[0]
    M = np.abs(A - np.eye(n)) + np.abs(A_d)
    M = M + 1e-300  # balancing skips all-zero rows/cols; keep scales defined
    s = gebal_scales(M)
    # keep exact powers of two (the balancing returns them; re-round defensively)
    return np.exp2(np.round(np.log2(s)))


def _nrm2(x: np.ndarray, amax: float) -> float:
    """2-norm of x (max |x_i| = amax), rescaled where the squares would under/overflow."""
    if 1e-150 < amax < 1e150:
        return float(np.sqrt(np.dot(x, x)))
    return 0.0 if amax == 0.0 else amax * float(np.sqrt(np.dot(x / amax, x / amax)))


def gebal_scales(M: np.ndarray) -> np.ndarray:
    """Scales (n,) of LAPACK's dgebal with job 'S' (scaling only, radix 2; what
    ``scipy.linalg.matrix_balance(M, permute=False)`` returns), in numpy: the certify path
    then does not import scipy.linalg (about 1 s of CPU at start-up). Same iteration as
    LAPACK 3.12 (2-norms of the column and row, factor 0.95, the under/overflow guards);
    equal to scipy's on every matrix of tests/test_lmi.py."""
    A = np.array(M, dtype=float, copy=True)
    n = A.shape[0]
    scale = np.ones(n)
    sfmin1 = np.finfo(float).tiny / np.finfo(float).eps
    sfmax1 = 1.0 / sfmin1
    sfmin2 = 2.0 * sfmin1
    sfmax2 = 1.0 / sfmin2
    noconv = True
    while noconv:
        noconv = False
        for i in range(n):
            ca = float(np.abs(A[:, i]).max())
            ra = float(np.abs(A[i, :]).max())
            c, r = _nrm2(A[:, i], ca), _nrm2(A[i, :], ra)
            if c == 0.0 or r == 0.0:
                continue
            g, f, s = r / 2.0, 1.0, c + r
            while c < g and max(f, c, ca) < sfmax2 and min(r, g, ra) > sfmin2:
                f, c, ca, r, g, ra = 2.0 * f, 2.0 * c, 2.0 * ca, r / 2.0, g / 2.0, ra / 2.0
            g = c / 2.0
            while g >= r and max(r, ra) < sfmax2 and min(f, c, g, ca) > sfmin2:
                f, c, g, ca, r, ra = f / 2.0, c / 2.0, g / 2.0, ca / 2.0, 2.0 * r, 2.0 * ra
            if c + r >= 0.95 * s:
                continue
            if f < 1.0 and scale[i] < 1.0 and f * scale[i] <= sfmin1:
                continue
            if f > 1.0 and scale[i] > 1.0 and scale[i] >= sfmax1 / f:
                continue
            scale[i] *= f
            noconv = True
            A[i, :] *= 1.0 / f
            A[:, i] *= f
    return scale


def to_balanced(A: np.ndarray, A_d: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T^-1 A T, T^-1 A_d T) with T = diag(s): exact for power-of-two s."""
    inv = 1.0 / s
    return inv[:, None] * A * s[None, :], inv[:, None] * A_d * s[None, :]


def matrices_to_original(V: dict[str, np.ndarray], s: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """LKF matrices back in the original coordinates: M_x = T^-T M_z T^-1 (blockwise for
    augmented variables whose size is a multiple of n)."""
    out = {}
    for k, M in V.items():
        r = M.shape[0] // n
        t = np.tile(1.0 / s, r)
        out[k] = t[:, None] * M * t[None, :]
    return out

"""Closed-loop matrices of the delayed two-DOF servo and their spectral radii.

- ``phi``: Phi of eq. (15), the servo loop (12)-(13) with a constant loop delay d.
- ``phi_pred``: Phi' of eq. (41), the same loop with dynamic state prediction over H samples,
  built from its defining recursions (39)-(40) (the matrix printed in the paper has typesetting
  slips, see ``phi_pred``).
- ``spectral_radius``: dense reference, max |eigvals|.
- ``rho_phi`` / ``rho_phi_pred`` / ``rho_phi_pred_many``: spectral radii by the structured
  method (default) or the dense reference.

Delay convention (checked against the paper's printed radii, see tests/test_spectra.py): d is the
whole loop delay in samples from a state measurement to the input acting on the plant, and it
*includes* the plant's constant input delay L = 5 (no separate L-augmentation of (Ad, Bd)).
With the exact ZOH (Ad, Bd) of specs/pendulum_manipulator.yaml and the printed F0, F1, G:
rho(Phi(30)) = 1.007721, rho(Phi(50)) = 1.017021, rho(Phi'(30, 16)) = 0.998640,
rho(Phi'(50, 23)) = 1.008147, i.e. the paper's 1.0077, 1.017, 0.9986, 1.0081 (F1 from (11)
gives the same to 1e-6). Counting d without L (matrix delay d + 5) gives 1.0121 at d = 30, and
the 4-decimal printed (35) gives 1.0075: neither reproduces the paper.

Shapes: Ad (n, n), Bd (n, m), F0 (m, n), F1 (q, n), G (m, q); z = [x; zeta] has N = n + q.
Phi and Phi' are ((d+1) N)-square, state ordered as in the paper:
xi = [x[k], x[k-1], ..., x[k-d], zeta[k], zeta[k-1], ..., zeta[k-d]].

Structured method. Both loops have the form z[k+1] = A0 z[k] + E sum_j C_j z[k-j] with
E = [Bd; F1 Bd] (N, m): every delayed term enters through the m plant inputs. Realising the
FIR part sum_j C_j z[k-j] with an m-wide delay line (observer form, s_j[k+1] = s_{j+1}[k] +
C_j z[k]) gives an (N + m d)-square matrix whose characteristic polynomial is that of Phi divided
by lambda^((N - m) d): the same nonzero eigenvalues, hence the same spectral radius, from a
matrix (N + m d) instead of N (d + 1) wide (85 instead of 405 for the paper at d = 80).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import InputError

__all__ = [
    "LoopTerms",
    "phi",
    "phi_pred",
    "phi_terms",
    "phi_pred_terms",
    "reduced_matrix",
    "dense_matrix",
    "spectral_radius",
    "rho_phi",
    "rho_phi_pred",
    "rho_phi_pred_many",
]

METHODS = ("structured", "dense")


def _as_gains(
    Ad, Bd, F0, F1, G
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate and reshape (Ad, Bd, F0, F1, G) to (n,n), (n,m), (m,n), (q,n), (m,q)."""
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    n = Ad.shape[0]
    if Ad.shape != (n, n):
        raise InputError(f"Ad must be square, got shape {Ad.shape}")
    Bd = np.asarray(Bd, dtype=float)
    Bd = Bd.reshape(n, -1) if Bd.ndim < 2 else Bd
    if Bd.shape[0] != n:
        raise InputError(f"Bd must have {n} rows (Ad is {n}x{n}), got shape {Bd.shape}")
    m = Bd.shape[1]
    F0 = np.asarray(F0, dtype=float)
    F0 = F0.reshape(m, n) if F0.ndim < 2 and F0.size == m * n else F0
    if F0.shape != (m, n):
        raise InputError(f"F0 must be ({m}, {n}) (m inputs x n states), got shape {F0.shape}")
    F1 = np.asarray(F1, dtype=float)
    F1 = F1.reshape(-1, n) if F1.ndim < 2 and F1.size % n == 0 else F1
    if F1.ndim != 2 or F1.shape[1] != n:
        raise InputError(f"F1 must be (q, {n}), got shape {F1.shape}")
    q = F1.shape[0]
    G = np.asarray(G, dtype=float)
    G = G.reshape(m, q) if G.ndim < 2 and G.size == m * q else G
    if G.shape != (m, q):
        raise InputError(f"G must be ({m}, {q}) (m inputs x q tracked outputs), got {G.shape}")
    for name, a in (("Ad", Ad), ("Bd", Bd), ("F0", F0), ("F1", F1), ("G", G)):
        if not np.all(np.isfinite(a)):
            raise InputError(f"{name} has non-finite entries")
    return Ad, Bd, F0, F1, G


def _check_delay(d: int, H: int | None = None) -> None:
    if int(d) != d or d < 0:
        raise InputError(f"delay d must be an integer >= 0 [samples], got {d!r}")
    if H is not None and (int(H) != H or H < 0 or H > d):
        raise InputError(f"horizon H must be an integer with 0 <= H <= d = {d}, got {H!r}")


class LoopTerms:
    """z[k+1] = A0 z[k] + E sum_{j in coeffs} C_j z[k-j]; z = [x; zeta] (N = n + q).

    A0 (N, N), E (N, m), coeffs {j: C_j (m, N)}, n (plant states), d (history length).
    """

    __slots__ = ("A0", "E", "coeffs", "n", "d")

    def __init__(self, A0: np.ndarray, E: np.ndarray, coeffs: dict[int, np.ndarray], n: int,
                 d: int) -> None:
        self.A0, self.E, self.coeffs, self.n, self.d = A0, E, coeffs, n, d


def _base(Ad, Bd, F0, F1, G):
    Ad, Bd, F0, F1, G = _as_gains(Ad, Bd, F0, F1, G)
    n, q = Ad.shape[0], F1.shape[0]
    E = np.vstack([Bd, F1 @ Bd])  # (N, m): how the input u enters [x; zeta]
    return Ad, Bd, F0, F1, G, n, q, E


def phi_terms(Ad, Bd, F0, F1, G, d: int) -> LoopTerms:
    """Terms of (12)-(13): A0 = Abar, and Bbar = E [F0, G] acting on z[k-d]."""
    _check_delay(d)
    Ad, Bd, F0, F1, G, n, q, E = _base(Ad, Bd, F0, F1, G)
    A0 = np.zeros((n + q, n + q))
    A0[:n, :n] = Ad
    A0[n:, :n] = -F1 @ Bd @ F0
    A0[n:, n:] = np.eye(q)
    return LoopTerms(A0, E, {int(d): np.hstack([F0, G])}, n, int(d))


def phi_pred_terms(Ad, Bd, F0, F1, G, d: int, H: int) -> LoopTerms:
    """Terms of (39)-(40) (d >= H >= 0), with P = F0 Ad^H:

    x[k+1]    = (Ad + Bd F0) x[k] + Bd P (x[k-d] - x[k-H]) + Bd G zeta[k-d]            (39)
    zeta[k+1] = zeta[k] + F1 Bd G zeta[k-d] - F1 Bd P (x[k-H] - x[k-d])                (40)

    i.e. A0 = diag(Ad + Bd F0, I), C_d = [P, G], C_H = -[P, 0]. (39) as printed reads
    "Bd F0 G zeta[k-d]"; Bd G is the only dimensionally consistent reading (v = G zeta enters as
    an input) and the one the printed Phi' uses.
    """
    _check_delay(d, H)
    Ad, Bd, F0, F1, G, n, q, E = _base(Ad, Bd, F0, F1, G)
    m = Bd.shape[1]
    P = F0 @ np.linalg.matrix_power(Ad, int(H))
    A0 = np.zeros((n + q, n + q))
    A0[:n, :n] = Ad + Bd @ F0
    A0[n:, n:] = np.eye(q)
    coeffs: dict[int, np.ndarray] = {int(d): np.hstack([P, G])}
    cH = -np.hstack([P, np.zeros((m, q))])
    coeffs[int(H)] = coeffs.get(int(H), 0) + cH
    return LoopTerms(A0, E, coeffs, n, int(d))


def dense_matrix(t: LoopTerms) -> np.ndarray:
    """The full ((d+1) N)-square block companion matrix, paper's state ordering (15)/(41)."""
    n, d = t.n, t.d
    N = t.A0.shape[0]
    q = N - n
    size = (d + 1) * N
    M = np.zeros((size, size))
    xo, zo = 0, (d + 1) * n  # offsets of the x-history and zeta-history

    def cols(j: int) -> tuple[slice, slice]:
        return slice(xo + j * n, xo + (j + 1) * n), slice(zo + j * q, zo + (j + 1) * q)

    rx, rz = cols(0)
    blocks = {0: t.A0.copy()}
    for j, C in t.coeffs.items():
        blocks[j] = blocks.get(j, 0) + t.E @ C
    for j, Bj in blocks.items():
        cx, cz = cols(j)
        M[rx, cx] += Bj[:n, :n]
        M[rx, cz] += Bj[:n, n:]
        M[rz, cx] += Bj[n:, :n]
        M[rz, cz] += Bj[n:, n:]
    for j in range(1, d + 1):  # shift rows: x[k-j+1] -> x[k-j], zeta likewise
        M[xo + j * n : xo + (j + 1) * n, xo + (j - 1) * n : xo + j * n] = np.eye(n)
        M[zo + j * q : zo + (j + 1) * q, zo + (j - 1) * q : zo + j * q] = np.eye(q)
    return M


def reduced_matrix(t: LoopTerms) -> np.ndarray:
    """(N + m D)-square realisation with the same nonzero spectrum (D = largest delay used).

    State [z[k]; s_1[k]; ...; s_D[k]] with s_j[k+1] = s_{j+1}[k] + C_j z[k] (s_{D+1} = 0), so
    s_1[k] = sum_{j>=1} C_j z[k-j] and z[k+1] = (A0 + E C_0) z[k] + E s_1[k].
    """
    N = t.A0.shape[0]
    m = t.E.shape[1]
    A0 = t.A0 + (t.E @ t.coeffs[0] if 0 in t.coeffs else 0.0)
    D = max([j for j in t.coeffs if j > 0], default=0)
    if D == 0:
        return np.array(A0, dtype=float)
    size = N + m * D
    M = np.zeros((size, size))
    M[:N, :N] = A0
    M[:N, N : N + m] = t.E
    for j, C in t.coeffs.items():
        if j > 0:
            M[N + (j - 1) * m : N + j * m, :N] += C
    for j in range(1, D):
        r = N + (j - 1) * m
        M[r : r + m, r + m : r + 2 * m] = np.eye(m)
    return M


def phi(Ad, Bd, F0, F1, G, d: int) -> np.ndarray:
    """Phi of eq. (15): ((d+1)(n+q))-square closed loop of (12)-(13) at loop delay d [samples].

    Block rows: x[k+1] = Ad x[k] + Bd F0 x[k-d] + Bd G zeta[k-d];
    zeta[k+1] = -F1 Bd F0 x[k] + zeta[k] + F1 Bd F0 x[k-d] + F1 Bd G zeta[k-d]; then shifts.
    d = 0 adds the delayed blocks onto the current ones.
    """
    return dense_matrix(phi_terms(Ad, Bd, F0, F1, G, d))


def phi_pred(Ad, Bd, F0, F1, G, d: int, H: int) -> np.ndarray:
    """Phi' of eq. (41) for loop delay d and prediction horizon H (0 <= H <= d), from (39)-(40).

    The matrix printed in the paper (near Table 2) has typesetting slips, corrected here:
    "-B_d - F_0 A_d^H" is -Bd F0 Ad^H (x[k-H] column), "-F_1 B_d - F_0 A_d^H" is
    -F1 Bd F0 Ad^H, the last zeta shift row has a spurious I in an x column, and xi' lists zeta
    down to zeta[k-d_M] where (40) needs zeta[k-d]. Phi'(d, 0) = Phi(d) exactly (tested).
    """
    return dense_matrix(phi_pred_terms(Ad, Bd, F0, F1, G, d, H))


def spectral_radius(M: np.ndarray) -> float:
    """Dense reference: max |lambda| over numpy.linalg.eigvals(M) (LAPACK geev, balanced)."""
    M = np.asarray(M, dtype=float)
    if M.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _rho(t: LoopTerms, method: str) -> float:
    if method == "structured":
        return spectral_radius(reduced_matrix(t))
    if method == "dense":
        return spectral_radius(dense_matrix(t))
    raise InputError(f"method must be one of {METHODS}, got {method!r}")


def rho_phi(Ad, Bd, F0, F1, G, d: int, method: str = "structured") -> float:
    """rho(Phi(d)) of eq. (15); method "structured" (delay-line realisation) or "dense"."""
    return _rho(phi_terms(Ad, Bd, F0, F1, G, d), method)


def rho_phi_pred(Ad, Bd, F0, F1, G, d: int, H: int, method: str = "structured") -> float:
    """rho(Phi'(d, H)) of eq. (41); method "structured" or "dense"."""
    return _rho(phi_pred_terms(Ad, Bd, F0, F1, G, d, H), method)


def rho_phi_pred_many(
    Ad, Bd, F0, F1, G, d: int, horizons: Iterable[int] | Sequence[int],
    method: str = "structured",
) -> np.ndarray:
    """rho(Phi'(d, H)) for each H in ``horizons``; NaN where H > d (no prediction model).

    Validates once and, for the structured method, fills one (N + m d) work matrix per H
    (only the C_H row block changes with H) with Ad^H built incrementally.
    """
    _check_delay(d)
    Ad, Bd, F0, F1, G = _as_gains(Ad, Bd, F0, F1, G)
    hs = [int(h) for h in horizons]
    out = np.full(len(hs), np.nan)
    if method != "structured":
        for i, h in enumerate(hs):
            if 0 <= h <= d:
                out[i] = rho_phi_pred(Ad, Bd, F0, F1, G, d, h, method)
        return out
    n, m, q = Ad.shape[0], Bd.shape[1], F1.shape[0]
    N = n + q
    E = np.vstack([Bd, F1 @ Bd])
    powers: dict[int, np.ndarray] = {}
    P = np.eye(n)
    for h in range(0, max([h for h in hs if 0 <= h <= d], default=-1) + 1):
        powers[h] = F0 @ P  # F0 Ad^h
        P = P @ Ad
    for i, h in enumerate(hs):
        if not 0 <= h <= d:
            continue
        Ph = powers[h]
        if d == 0:
            t = phi_pred_terms(Ad, Bd, F0, F1, G, d, h)
            out[i] = spectral_radius(reduced_matrix(t))
            continue
        M = np.zeros((N + m * d, N + m * d))
        M[:n, :n] = Ad + Bd @ F0
        M[n:N, n:N] = np.eye(q)
        M[:N, N : N + m] = E
        r = N + (d - 1) * m  # C_d row block: [P, G]
        M[r : r + m, :n] = Ph
        M[r : r + m, n:N] = G
        if h == 0:  # feedthrough: A0 - E [P, 0]
            M[:N, :n] -= E @ Ph
        else:
            rh = N + (h - 1) * m
            M[rh : rh + m, :n] -= Ph
        for j in range(1, d):
            a = N + (j - 1) * m
            M[a : a + m, a + m : a + 2 * m] = np.eye(m)
        out[i] = spectral_radius(M)
    return out

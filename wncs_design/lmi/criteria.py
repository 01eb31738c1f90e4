"""Delay-range stability criteria (LMIs) for x[k+1] = A x[k] + A_d x[k - d(k)], d(k) in [d_m, d_M].

For the loop of eq. (14): A = Ad (plant), A_d = Bd F0, and d(k) varies arbitrarily in [d_m, d_M]
(no bound on its rate). Each criterion is written ONCE as a block builder over a tiny backend
(numpy or cvxpy), so the solver's problem and the numpy re-verification (``verify.py``) are
assembled by the same formulas from the same matrices: the verification rebuilds every block in
float64 from the solver's variable values and checks its eigenvalues.

Every criterion reduces to a list of named symmetric blocks that must all be positive definite:
positivity of the Lyapunov-Krasovskii matrices, the reciprocally-convex coupling block, and
``-Phi(d)``. A and A_d are numeric (numpy) in both paths, so every term is (constant) @ (matrix
variable) @ (constant): the cvxpy canonicalisation stays linear in the block size. ``-Phi`` is
kept in its reduced size (4n for Jensen, 7n for Wirtinger) rather than Schur-expanded: an
interior-point solver's work per PSD cone grows like (N(N+1)/2)^3, so the 11n-size Schur form
cost about 15 times more per iteration for n = 4.

Criteria
--------
``jensen``
    Standard discrete LKF (x'Px, two single sums S1, S2, two double sums R1, R2 of
    y[i] = x[i+1] - x[i]) with the discrete Jensen summation inequality on each sum and the
    reciprocally convex combination lemma of Park, Ko and Jeong, "Reciprocally convex approach
    to stability of systems with time-varying delays", Automatica 47 (2011) 235-238, on the
    split of the delay-range sum at d(k). This is the "Jensen + RCC" reference condition that
    Seuret et al. (2015) compare against.
``wirtinger``
    Augmented LKF with xi[k] = [x[k]; sum_{k-d_m}^{k-1} x; sum_{k-d_M}^{k-d_m-1} x], the
    discrete Wirtinger-based summation inequality on each sum (two terms: the Jensen term plus
    3 (h+1)/(h-1) |Theta1|^2_R), and the reciprocally convex lemma on the delay-range split.
    Follows A. Seuret, F. Gouaisbaut, E. Fridman, "Stability of discrete-time systems with
    time-varying delays via a novel summation inequality", IEEE Trans. Automat. Control 60(10)
    (2015) 2740-2745 (Lemma 3 and Theorem 1); the same inequality is in L. V. Hien, H. Trinh /
    P. T. Nam, P. N. Pathirana, H. Trinh, "Discrete Wirtinger-based inequality and its
    application", J. Franklin Inst. 352 (2015) 1893-1905. The resulting Phi(d) is affine in d,
    so the two vertices d = d_m and d = d_M suffice.

Delay-range sums over a split segment of length h in {0, ..., d_M - d_m} use the factor 3
(a valid lower bound of 3 (h+1)/(h-1) for h >= 2; Theta1 = 0 for h <= 1), which keeps Phi(d)
affine in d. The fixed [k - d_m, k] segment uses the exact factor 3 (d_m+1)/(d_m-1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

CRITERIA = ("jensen", "wirtinger")
DEFAULT_CRITERION = "wirtinger"


@dataclass(frozen=True)
class VarSpec:
    """A symmetric (or full) matrix decision variable: name, shape, symmetric flag."""

    name: str
    shape: tuple[int, int]
    symmetric: bool = True


class NumpyBackend:
    """Matrix algebra on float64 arrays (the verification path)."""

    @staticmethod
    def bmat(rows: list[list[Any]]) -> np.ndarray:
        return np.block(rows)

    @staticmethod
    def vstack(items: list[Any]) -> np.ndarray:
        return np.vstack(items)

    @staticmethod
    def sym(M: Any) -> Any:
        return 0.5 * (M + M.T)

    @staticmethod
    def tr(M: Any) -> Any:
        return M.T


class BatchBackend:
    """Matrix algebra on stacks (k, r, c) of float64 matrices, the k-th of each operand in the
    k-th slot (constants (r, c) broadcast): ``analysis.linear_maps`` evaluates a criterion's
    blocks on every basis matrix in one pass; each slot's products are the ones the numpy
    backend computes for that matrix alone (tests/test_lmi.py compares the bits)."""

    def __init__(self, k: int) -> None:
        self.k = k

    def bmat(self, rows: list[list[Any]]) -> np.ndarray:
        return np.block([[np.broadcast_to(M, (self.k, *np.shape(M)[-2:])) for M in row]
                         for row in rows])

    @staticmethod
    def vstack(items: list[Any]) -> np.ndarray:
        return np.concatenate(items, axis=-2)

    @staticmethod
    def sym(M: Any) -> Any:
        return 0.5 * (M + np.swapaxes(M, -1, -2))

    @staticmethod
    def tr(M: Any) -> Any:
        return np.swapaxes(M, -1, -2)


class CvxpyBackend:
    """Matrix algebra on cvxpy expressions (the solver path); blocks via cp.bmat."""

    def __init__(self) -> None:
        import cvxpy as cp

        self.cp = cp

    def bmat(self, rows: list[list[Any]]) -> Any:
        return self.cp.bmat(rows)

    def vstack(self, items: list[Any]) -> Any:
        return self.cp.vstack(items)

    @staticmethod
    def sym(M: Any) -> Any:
        return 0.5 * (M + M.T)

    @staticmethod
    def tr(M: Any) -> Any:
        return M.T


def _sel(n: int, k: int, i: int) -> np.ndarray:
    """Selection matrix E_i (n, k n) picking the i-th n-block of the augmented vector zeta."""
    E = np.zeros((n, k * n))
    E[:, i * n : (i + 1) * n] = np.eye(n)
    return E


def variables(criterion: str, n: int, d_m: int) -> list[VarSpec]:
    """Decision variables of ``criterion`` for state dimension n and lower delay bound d_m."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")
    v = []
    if criterion == "jensen":
        v.append(VarSpec("P", (n, n)))
        x_dim = n
    else:
        x_dim = (3 if d_m > 0 else 2) * n
        v.append(VarSpec("P", (x_dim, x_dim)))
    if d_m > 0:
        v += [VarSpec("S1", (n, n)), VarSpec("R1", (n, n))]
    v += [VarSpec("S2", (n, n)), VarSpec("R2", (n, n))]
    xr = n if criterion == "jensen" else 2 * n
    v.append(VarSpec("X", (xr, xr), symmetric=False))
    return v


def is_strict(block_name: str) -> bool:
    """Blocks that carry the solver's margin t: the -Phi blocks. P, S, R and the reciprocally
    convex block are kept >= 0 by the solver; the verification shifts the LKF matrices by a
    small multiple of I (so they are strictly positive) and re-checks -Phi with the shifted
    matrices (``verify.verify_certificate``). Putting the margin on -Phi alone keeps t
    sensitive to the gain (a margin on P ties t to P's smallest eigenvalue, which F0 barely
    moves)."""
    return block_name.startswith("-Phi")


def positive_vars(criterion: str, n: int, d_m: int) -> list[str]:
    """Names of the variables that must be positive definite (the LKF matrices)."""
    return [v.name for v in variables(criterion, n, d_m) if v.symmetric]


def blocks(
    criterion: str,
    A: Any,
    A_d: Any,
    d_m: int,
    d_M: int,
    V: dict[str, Any],
    bk: Any,
) -> dict[str, Any]:
    """Named blocks that must all be positive definite for the certificate.

    ``A`` (n, n) is a numpy array; ``A_d`` (n, n) a numpy array or a cvxpy Parameter; ``V`` maps
    variable names (see :func:`variables`) to numpy arrays or cvxpy Variables; ``bk`` a backend.
    Requires 0 <= d_m < d_M. Returns {name: symmetric block}.
    """
    if not (0 <= d_m < d_M):
        raise ValueError(f"need 0 <= d_m < d_M, got d_m={d_m}, d_M={d_M}")
    if criterion == "jensen":
        return _blocks_jensen(A, A_d, d_m, d_M, V, bk)
    if criterion == "wirtinger":
        return _blocks_wirtinger(A, A_d, d_m, d_M, V, bk)
    raise ValueError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")


def _lkf_positivity(V: dict[str, Any], names: list[str]) -> dict[str, Any]:
    return {f"{k}>0": V[k] for k in names}


def _blocks_jensen(A, A_d, d1: int, d2: int, V, bk) -> dict[str, Any]:
    """Jensen + reciprocally convex (Park et al. 2011) blocks; zeta = [x, x_dm, x_d, x_dM]."""
    n = A.shape[0]
    if d1 == 0:  # x[k - d_m] = x[k]: drop it from zeta (a zero column would make -Phi singular)
        E0, Ed, E2 = (_sel(n, 3, i) for i in range(3))
        E1 = E0
    else:
        E0, E1, Ed, E2 = (_sel(n, 4, i) for i in range(4))
    d12 = d2 - d1
    I = np.eye(n)
    P, S2, R2, X = V["P"], V["S2"], V["R2"], V["X"]
    Hp = A @ E0 + A_d @ Ed  # x[k+1]
    Hy = (A - I) @ E0 + A_d @ Ed  # y[k] = x[k+1] - x[k]
    W = d12**2 * R2
    Psi = -E0.T @ P @ E0 - E2.T @ S2 @ E2 + E1.T @ S2 @ E1
    if d1 > 0:
        S1, R1 = V["S1"], V["R1"]
        W = W + d1**2 * R1
        Psi = Psi + E0.T @ S1 @ E0 - E1.T @ S1 @ E1
        T0 = E0 - E1
        Psi = Psi - T0.T @ R1 @ T0
    G1, G2 = E1 - Ed, Ed - E2
    Gam = np.vstack([G1, G2])
    RCC = bk.bmat([[R2, X], [bk.tr(X), R2]])
    Psi = Psi - Gam.T @ RCC @ Gam
    Phi = Psi + Hp.T @ P @ Hp + Hy.T @ W @ Hy
    out = _lkf_positivity(V, positive_vars("jensen", n, d1))
    out["RCC>=0"] = bk.sym(RCC)
    out["-Phi"] = bk.sym(-Phi)
    return out


def wirtinger_factor(h: int) -> float:
    """Coefficient of |Theta1|^2 in the discrete Wirtinger inequality (Seuret 2015, Lemma 3):
    3 (h+1)/(h-1) for a segment of h >= 2 steps; 0 for h <= 1 (Theta1 vanishes identically)."""
    return 3.0 * (h + 1) / (h - 1) if h >= 2 else 0.0


def _blocks_wirtinger(A, A_d, d1: int, d2: int, V, bk) -> dict[str, Any]:
    """Augmented Wirtinger (Seuret et al. 2015) blocks at the vertices d = d_m and d = d_M.

    zeta = [x, x_dm, x_d, x_dM, nu0, nu1, nu2] with nu0 = mean(x[k-d_m..k]),
    nu1 = mean(x[k-d..k-d_m]), nu2 = mean(x[k-d_M..k-d]) (endpoints included).
    """
    n = A.shape[0]
    if d1 == 0:
        # x[k - d_m] = nu0 = x[k]: drop both from zeta (zero columns would make -Phi singular)
        E0, Ed, E2, N1, N2 = (_sel(n, 5, i) for i in range(5))
        E1 = N0 = E0
    elif d1 == 1:
        # nu0 = (x[k] + x[k-1]) / 2 exactly; Theta1 = 0 gives no penalty on a free nu0
        E0, E1, Ed, E2, N1, N2 = (_sel(n, 6, i) for i in range(6))
        N0 = 0.5 * (E0 + E1)
    else:
        E0, E1, Ed, E2, N0, N1, N2 = (_sel(n, 7, i) for i in range(7))
    d12 = d2 - d1
    I = np.eye(n)
    P, S2, R2, X = V["P"], V["S2"], V["R2"], V["X"]
    Hy = (A - I) @ E0 + A_d @ Ed
    # xi[k+1] - xi[k] (independent of d) and xi[k] = G(d) zeta (affine in d)
    # xi uses window MEANS (sums / length) rather than sums: a congruence of P (same
    # feasibility) that keeps P's blocks on one scale for the solver
    c2, c3 = 1.0 / max(d1, 1), 1.0 / max(d12, 1)
    HD = np.vstack([Hy, c2 * (E0 - E1), c3 * (E1 - E2)] if d1 > 0 else [Hy, c3 * (E1 - E2)])

    def G(d: int) -> np.ndarray:
        g3 = (d - d1 + 1) * N1 + (d2 - d + 1) * N2 - E1 - Ed
        if d1 > 0:
            return np.vstack([E0, c2 * ((d1 + 1) * N0 - E0), c3 * g3])
        return np.vstack([E0, c3 * g3])

    W = d12**2 * R2
    Psi0 = -E2.T @ S2 @ E2 + E1.T @ S2 @ E1
    if d1 > 0:
        S1, R1 = V["S1"], V["R1"]
        W = W + d1**2 * R1
        Psi0 = Psi0 + E0.T @ S1 @ E0 - E1.T @ S1 @ E1
        T0 = E0 - E1
        T1 = E0 + E1 - 2 * N0
        Psi0 = Psi0 - T0.T @ R1 @ T0 - wirtinger_factor(d1) * (T1.T @ R1 @ T1)
    # delay-range segments [k-d, k-d_m] and [k-d_M, k-d]: Omega = [Th0_1; Th1_1; Th0_2; Th1_2]
    Om = np.vstack([E1 - Ed, E1 + Ed - 2 * N1, Ed - E2, Ed + E2 - 2 * N2])
    Z = np.zeros((n, n))
    Rt = bk.bmat([[R2, Z], [Z, 3.0 * R2]])
    RCC = bk.bmat([[Rt, X], [bk.tr(X), Rt]])
    Psi0 = Psi0 - Om.T @ RCC @ Om
    Psi0 = Psi0 + HD.T @ P @ HD + Hy.T @ W @ Hy
    out = _lkf_positivity(V, positive_vars("wirtinger", n, d1))
    out["RCC>=0"] = bk.sym(RCC)
    for tag, d in (("d_m", d1), ("d_M", d2)):
        cross = G(d).T @ P @ HD
        out[f"-Phi(d={tag})"] = bk.sym(-(Psi0 + cross + bk.tr(cross)))
    return out

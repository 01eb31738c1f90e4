"""Numpy re-verification of delay-LMI certificates, and the constant-delay necessary condition.

An SDP solver's answer is evidence, not proof. ``verify_certificate`` takes the solver's matrices,
symmetrises them, normalizes them so that the largest eigenvalue over the LKF matrices is 1,
rebuilds every block of the criterion in float64 with the numpy backend of ``criteria.blocks``
and requires, for each block M,

    lambda_min(M) >= delta(M) = MARGIN_ABS + 64 * size(M) * eps * ||M||_2   (-Phi blocks),
    lambda_min(M) >= 64 * size(M) * eps * ||M||_2                           (P, S, R, RCC),

i.e. a fixed absolute margin (the problem is normalized, so it is meaningful) plus a bound on
the eigenvalue rounding error of a symmetric eigensolver (|dlambda| <= c n eps ||M||). The
solver keeps P, S, R >= 0 (the margin t sits on -Phi only); before checking, the verification
shifts P, S1, S2, R1, R2 by ``shift`` * I, which makes those blocks strictly positive, and then
checks -Phi WITH the shifted matrices: the certificate verified is the shifted one.

The necessary condition: a certificate for d(k) in [d_m, d_M] implies that the closed loop with
any CONSTANT delay d in [d_m, d_M] is stable, i.e. the lifted matrix of
x[k+1] = A x[k] + A_d x[k-d] has spectral radius < 1. ``constant_delay_radius`` computes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import criteria

#: absolute eigenvalue margin required of every normalized block (see module docstring)
MARGIN_ABS = 1e-9


@dataclass
class Verification:
    """Result of a numpy re-verification.

    ok: every block passed; margin: min over blocks of lambda_min (normalized);
    min_slack: min over blocks of lambda_min - delta (>= 0 iff ok); blocks: per block
    {lambda_min, delta, size}; necessary_ok / constant_delay: the constant-delay check.
    """

    ok: bool
    margin: float
    min_slack: float
    blocks: dict[str, dict] = field(default_factory=dict)
    necessary_ok: bool = True
    constant_delay_max_radius: float = float("nan")
    scale: float = 1.0
    message: str = ""
    shift: float = 0.0
    equilibrated: bool = False

    def as_dict(self) -> dict:
        return {
            "ok": bool(self.ok),
            "margin": float(self.margin),
            "min_slack": float(self.min_slack),
            "margin_abs_required": MARGIN_ABS,
            "necessary_ok": bool(self.necessary_ok),
            "constant_delay_max_radius": float(self.constant_delay_max_radius),
            "normalization_scale": float(self.scale),
            "shift_S_R": float(self.shift),
            "equilibrated": bool(self.equilibrated),
            "message": self.message,
            "blocks": {k: dict(v) for k, v in self.blocks.items()},
        }


def default_shift(t: float, d_M: int) -> float:
    """Shift of S, R used by the verification: small against the solver margin t on -Phi (the
    R's enter -Phi with weights up to about d_M^2)."""
    return max(float(t), 0.0) / (1000.0 * (d_M + 1) ** 2)


def normalize(values: dict[str, np.ndarray], positive: list[str]) -> tuple[dict, float]:
    """Symmetrise the symmetric variables and divide all by the largest eigenvalue among the
    LKF matrices (every block is homogeneous of degree 1 in the variables)."""
    V = {}
    for k, M in values.items():
        M = np.asarray(M, dtype=float)
        V[k] = 0.5 * (M + M.T) if k in positive else M
    scale = max(float(np.linalg.eigvalsh(V[k]).max()) for k in positive)
    if not np.isfinite(scale) or scale <= 0:
        return V, float("nan")
    return {k: M / scale for k, M in V.items()}, scale


def verify_certificate(
    criterion: str,
    A: np.ndarray,
    A_d: np.ndarray,
    d_m: int,
    d_M: int,
    values: dict[str, np.ndarray],
    check_necessary: bool = True,
    shift: float = 0.0,
    block_scales: dict[str, np.ndarray] | None = None,
) -> Verification:
    """Re-verify an LMI certificate of (14) for d(k) in [d_m, d_M] in numpy, with a margin.

    Parameters
    ----------
    criterion : str
        ``"jensen"`` or ``"wirtinger"`` (``criteria.CRITERIA``).
    A : (n, n) ndarray
        The delay-free matrix the solver saw (balanced coordinates: exact similarity).
    A_d : (n, n) ndarray
        The delayed-state matrix (Bd F0, balanced).
    d_m, d_M : int
        The delay interval [samples].
    values : dict of str to ndarray
        The solver's variable values by name (``Certificate.values``).
    check_necessary : bool
        Also check the necessary constant-delay condition rho < 1 on [d_m, d_M].
    shift : float
        Added to the diagonal of the LKF blocks before the check.
    block_scales : dict of str to (N,) ndarray, optional
        The equilibration of each block (powers of two), see below.

    Returns
    -------
    Verification
        ``ok`` (every block positive definite with the required margin), ``margin``,
        ``slack`` and each block's smallest eigenvalue.

    Notes
    -----

    ``block_scales`` (equilibrated form, see ``analysis.equilibration``): {block: D (N,)} with
    power-of-two entries. Each block M is then checked as Y = D T' M T D (T: the 0/1 difference
    basis for P and -Phi, identity otherwise; D scaling is exact), which is positive definite
    iff M is (congruence); the rounding of T' M T is bounded and added to the required margin
    (``transform_block``). Every block is then strict (margin required on all), the
    normalization divides by the largest eigenvalue of the scaled LKF blocks, and the reported
    margin is relative: min_b lambda_min(D_b M_b D_b) / max_LKF lambda_max(D_b M_b D_b).
    """
    if block_scales is not None:
        return _verify_scaled(criterion, A, A_d, d_m, d_M, values, check_necessary,
                              block_scales)
    n = A.shape[0]
    positive = criteria.positive_vars(criterion, n, d_m)
    missing = [v.name for v in criteria.variables(criterion, n, d_m) if v.name not in values]
    if missing:
        return Verification(False, float("-inf"), float("-inf"), message=f"missing {missing}")
    V, scale = normalize(values, positive)
    if not np.isfinite(scale) or any(not np.all(np.isfinite(M)) for M in V.values()):
        return Verification(False, float("-inf"), float("-inf"), message="non-finite matrices")
    for k in ("P", "S1", "S2", "R1", "R2"):
        if k in V:
            V[k] = V[k] + shift * np.eye(V[k].shape[0])
    B = criteria.blocks(criterion, A, A_d, d_m, d_M, V, criteria.NumpyBackend())
    info: dict[str, dict] = {}
    margin = np.inf
    slack = np.inf
    eps = np.finfo(float).eps
    for name, M in B.items():
        M = np.asarray(M, dtype=float)
        lam = float(np.linalg.eigvalsh(M).min())
        strict = criteria.is_strict(name)
        delta = (MARGIN_ABS if strict else 0.0) + 64 * M.shape[0] * eps * float(
            np.linalg.norm(M, 2))
        info[name] = {"lambda_min": lam, "delta": delta, "size": int(M.shape[0]),
                      "strict": strict}
        if strict:
            margin = min(margin, lam)
        slack = min(slack, lam - delta) if strict else slack
        if not strict and lam <= delta:
            slack = min(slack, lam - delta)
    ok = bool(slack >= 0)
    msg = "all blocks positive definite with margin" if ok else "a block fails the margin"
    ver = Verification(ok, float(margin), float(slack), info, scale=scale, message=msg)
    ver.shift = float(shift)
    if check_necessary:
        _check_necessary(ver, A, A_d, d_m, d_M)
    return ver


def uses_difference_basis(block_name: str) -> bool:
    """Blocks over a stacked vector whose first n-segment is x[k] and whose other segments are
    close to x[k] for slow trajectories (P over xi, -Phi over zeta): these are checked in the
    difference basis of :func:`difference_basis`."""
    return block_name == "P>0" or block_name.startswith("-Phi")


def difference_basis(N: int, n: int) -> np.ndarray:
    """T (N, N) with z = T w, w = [z_0; z_1 - z_0; ...; z_k - z_0] (n-segments): unit lower
    block-triangular, entries 0/1, det 1. In w the near-collinear directions of a sampled
    slow system (x[k] ~ x[k-d] ~ window means) separate from the small differences, which the
    diagonal scaling then brings to one scale."""
    T = np.eye(N)
    for i in range(1, N // n):
        T[i * n : (i + 1) * n, :n] = np.eye(n)
    return T


def transform_block(name: str, M: np.ndarray, n: int, D: np.ndarray | None
                    ) -> tuple[np.ndarray, float]:
    """Equilibrated block Y = D T' M T D (T = difference basis where it applies, D diagonal of
    powers of two: exact) and a bound on the rounding error of T' M T in the 2-norm,
    err <= 2 N eps || D |T|' |M| |T| D ||_2 (each entry is a sum of at most N^2 products with
    0/1 weights). Y > 0 with lambda_min(Y) > err implies M > 0 (congruence, T, D nonsingular)."""
    M = np.asarray(M, dtype=float)
    N = M.shape[0]
    eps = np.finfo(float).eps
    if uses_difference_basis(name) and N > n:
        T = difference_basis(N, n)
        Y = T.T @ M @ T
        E = T.T @ np.abs(M) @ T  # T >= 0 elementwise: |T|' |M| |T|
        err_m = 2.0 * N * N * eps * E
    else:
        Y = M
        err_m = None
    if D is not None:
        Y = D[:, None] * Y * D[None, :]
        if err_m is not None:
            err_m = D[:, None] * err_m * D[None, :]
    err = float(np.linalg.norm(err_m, 2)) if err_m is not None else 0.0
    return 0.5 * (Y + Y.T), err


def _verify_scaled(criterion, A, A_d, d_m, d_M, values, check_necessary, block_scales
                   ) -> Verification:
    n = A.shape[0]
    positive = criteria.positive_vars(criterion, n, d_m)
    missing = [v.name for v in criteria.variables(criterion, n, d_m) if v.name not in values]
    if missing:
        return Verification(False, float("-inf"), float("-inf"), message=f"missing {missing}")
    V = {}
    for k, M in values.items():
        M = np.asarray(M, dtype=float)
        V[k] = 0.5 * (M + M.T) if k in positive else M
    if any(not np.all(np.isfinite(M)) for M in V.values()):
        return Verification(False, float("-inf"), float("-inf"), message="non-finite matrices")

    def scaled_blocks(V):
        B = criteria.blocks(criterion, A, A_d, d_m, d_M, V, criteria.NumpyBackend())
        return {name: transform_block(name, M, n, block_scales.get(name))
                for name, M in B.items()}

    Y = scaled_blocks(V)
    scale = max(float(np.linalg.eigvalsh(Y[f"{k}>0"][0]).max()) for k in positive)
    if not np.isfinite(scale) or scale <= 0:
        return Verification(False, float("-inf"), float("-inf"), message="LKF matrices not > 0")
    V = {k: M / scale for k, M in V.items()}
    Y = scaled_blocks(V)
    info: dict[str, dict] = {}
    margin = np.inf
    slack = np.inf
    eps = np.finfo(float).eps
    for name, (M, err) in Y.items():
        lam = float(np.linalg.eigvalsh(M).min())
        delta = MARGIN_ABS + err + 64 * M.shape[0] * eps * float(np.linalg.norm(M, 2))
        info[name] = {"lambda_min": lam, "delta": delta, "size": int(M.shape[0]),
                      "strict": True}
        margin = min(margin, lam)
        slack = min(slack, lam - delta)
    ok = bool(slack >= 0)
    msg = ("all equilibrated blocks positive definite with margin" if ok
           else "a block fails the margin")
    ver = Verification(ok, float(margin), float(slack), info, scale=scale, message=msg)
    ver.equilibrated = True
    if check_necessary:
        _check_necessary(ver, A, A_d, d_m, d_M)
    return ver


def lifted_matrix(A: np.ndarray, A_d: np.ndarray, d: int) -> np.ndarray:
    """Companion matrix (n(d+1), n(d+1)) of x[k+1] = A x[k] + A_d x[k-d] on
    [x[k]; x[k-1]; ...; x[k-d]]."""
    n = A.shape[0]
    N = n * (d + 1)
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, d * n : (d + 1) * n] += A_d
    if d > 0:
        M[n:, : d * n] = np.eye(d * n)
    return M


def constant_delay_radius(A: np.ndarray, A_d: np.ndarray, d: int) -> float:
    """Spectral radius of the closed loop with constant delay d (stable iff < 1): dense
    reference, max |eigvals| of the n(d+1) lifted matrix (:func:`lifted_matrix`)."""
    return float(np.abs(np.linalg.eigvals(lifted_matrix(A, A_d, d))).max())


def constant_delay_radius_poly(A: np.ndarray, A_d: np.ndarray, d: int) -> float:
    """Fast spectral radius for rank-one A_d = b f (single-input loops, eq. 14).

    det(zI - A - A_d z^-d) = a(z) - z^-d (a(z) - c(z)), a = det(zI - A), c = det(zI - A - A_d)
    (the determinant is affine in a rank-one perturbation), so the closed-loop poles are the
    roots of z^d a(z) - (a(z) - c(z)): degree n + d instead of an n(d+1) eigenproblem.
    Cross-checked against :func:`constant_delay_radius` in tests/test_lmi.py.
    """
    a = np.poly(A)
    c = np.poly(A + A_d)
    p = np.concatenate([a, np.zeros(d)])
    p[-len(a):] -= a - c
    return float(np.abs(np.roots(p)).max())


class ConstantDelayScan:
    """Spectral radii of x[k+1] = A x[k] + A_d x[k-d] for constant delays d, each computed
    once (memoized) by a structured realization.

    With A_d = U V' (rank r, from the SVD; r = 1 for a single-input loop A_d = Bd F0), the
    delay line s_j[k+1] = s_{j+1}[k], s_d[k+1] = V' x[k] (r wide) gives
    x[k+1] = A x[k] + U s_1[k] = A x[k] + A_d x[k-d]: an (n + r d)-square matrix with the same
    nonzero eigenvalues as the n(d+1) lifted matrix (its characteristic polynomial is
    lambda^((n-r) d) times smaller), as ``lti.spectra.reduced_matrix`` does for Phi (15).
    Rank one uses the degree-(n + d) polynomial of :func:`constant_delay_radius_poly`.
    Both are cross-checked against the dense lifted eigenvalues (tests/test_lmi.py).
    """

    def __init__(self, A: np.ndarray, A_d: np.ndarray) -> None:
        self.A = np.asarray(A, dtype=float)
        self.A_d = np.asarray(A_d, dtype=float)
        U, sv, Vt = np.linalg.svd(self.A_d)
        tol = max(self.A_d.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
        r = int(np.sum(sv > tol))
        self.U = U[:, :r] * sv[:r]          # (n, r)
        self.Vt = Vt[:r]                    # (r, n)
        self.rank = r
        self.radii: dict[int, float] = {}

    def _compute(self, d: int) -> float:
        n, r = self.A.shape[0], self.rank
        if d == 0 or r == 0:
            return float(np.abs(np.linalg.eigvals(self.A + self.A_d)).max())
        if r == 1:
            return constant_delay_radius_poly(self.A, self.A_d, d)
        N = n + r * d
        M = np.zeros((N, N))
        M[:n, :n] = self.A
        M[:n, n:n + r] = self.U
        for j in range(1, d):
            a = n + (j - 1) * r
            M[a:a + r, a + r:a + 2 * r] = np.eye(r)
        M[N - r:, :n] = self.Vt
        return float(np.abs(np.linalg.eigvals(M)).max())

    def radius(self, d: int) -> float:
        """rho of the loop with constant delay d (computed once)."""
        d = int(d)
        if d not in self.radii:
            self.radii[d] = self._compute(d)
        return self.radii[d]

    def first_unstable(self, d_lo: int, d_hi: int) -> int | None:
        """Smallest d in [d_lo, d_hi] with rho >= 1 (None if all are stable), scanning upward
        and stopping there: only the delays the caller's range needs."""
        for d in range(int(d_lo), int(d_hi) + 1):
            if self.radius(d) >= 1.0:
                return d
        return None

    def max_radius(self, d_lo: int, d_hi: int) -> float:
        """max of rho over constant d in [d_lo, d_hi]."""
        return max(self.radius(d) for d in range(int(d_lo), int(d_hi) + 1))


_SCANS: dict[bytes, ConstantDelayScan] = {}
_SCANS_MAX = 64


def constant_delay_scan(A: np.ndarray, A_d: np.ndarray) -> ConstantDelayScan:
    """The shared :class:`ConstantDelayScan` of (A, A_d) (keyed by their exact bytes), so that
    one command computes each delay once across criteria and searches. Holds the last
    ``_SCANS_MAX`` systems."""
    A = np.ascontiguousarray(A, dtype=float)
    A_d = np.ascontiguousarray(A_d, dtype=float)
    key = A.tobytes() + b"|" + A_d.tobytes() + repr(A.shape).encode()
    sc = _SCANS.get(key)
    if sc is None:
        if len(_SCANS) >= _SCANS_MAX:
            _SCANS.pop(next(iter(_SCANS)))
        sc = _SCANS[key] = ConstantDelayScan(A, A_d)
    return sc


def max_constant_delay_radius(A: np.ndarray, A_d: np.ndarray, d_lo: int, d_hi: int) -> float:
    """max over constant d in [d_lo, d_hi] of the closed-loop spectral radius (shared cache)."""
    return constant_delay_scan(A, A_d).max_radius(d_lo, d_hi)


def constant_delay_max_stable(
    A: np.ndarray, A_d: np.ndarray, d_m: int, d_cap: int = 200, shared: bool = False,
) -> int:
    """Largest D such that every constant delay d in [d_m, D] is stable; d_m - 1 if d_m itself is
    unstable; capped at d_cap (returns d_cap if all up to it are stable). Structured radii
    (:class:`ConstantDelayScan`). ``shared``: use (and fill) the shared per-system cache (a system analyzed
    repeatedly); otherwise a private scan (e.g. one candidate gain of a search)."""
    sc = constant_delay_scan(A, A_d) if shared else ConstantDelayScan(A, A_d)
    u = sc.first_unstable(d_m, d_cap)
    return d_cap if u is None else u - 1


def _check_necessary(ver: Verification, A: np.ndarray, A_d: np.ndarray, d_m: int,
                     d_M: int) -> None:
    """Record the necessary condition (rho < 1 for every constant delay in [d_m, d_M]) on
    ``ver``; a valid certificate implies it, so failing it marks the certificate wrong."""
    rho = max_constant_delay_radius(A, A_d, d_m, d_M)
    ver.constant_delay_max_radius = rho
    ver.necessary_ok = bool(rho < 1.0)
    if not ver.necessary_ok:
        ver.ok = False
        ver.message = f"necessary condition violated: constant-delay radius {rho:.6f} >= 1"

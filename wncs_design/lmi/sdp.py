"""The margin SDP of ``analysis.CertProblem`` handed to Clarabel directly (no cvxpy).

Each block constraint is already a sparse linear map of the decision vector (C_b, from
``analysis.linear_maps``), so the conic form is assembled in one step: for x = [v; t],
Clarabel's A x + s = b, s in K with, per block b of size N_b, the PSD triangle cone
s = svec(M_b(v) - t I) (strict) or svec(M_b(v)) (non-strict), svec the upper triangle in
column-major order with off-diagonals times sqrt(2) (Clarabel's convention), optionally
svec(I - M_b) (LKF <= I), one zero cone (the trace normalization) and t <= 1.
Measured on the 2-state benchmark (``benchmarks/bench_lmi.py --sdp``): cvxpy's
canonicalization took most of each solve there; on the paper plant the solve itself dominates.

Determinism: Clarabel has no randomization; its iterates are a function of the input bits,
the settings and the floating-point results of its linear algebra (the faer sparse LDL of the
KKT system, run here with ``max_threads = 1``, and the PSD-cone eigen-decompositions). It
makes no promise of identical results across builds or CPUs (different SIMD paths may round
differently), and the dense kernels (numpy's and the LAPACK Clarabel calls) round according to
the BLAS thread split: measured on the default spec, the synthesized F0, G, K and d_M are
bit-identical with OPENBLAS_NUM_THREADS=1 and 2 (tests/test_synth_determinism.py), while the
certificate's margins differ in the second digit (8.9e-7 against 1.0e-6, both verified).
"""

from __future__ import annotations

import numpy as np

_SQRT2 = float(np.sqrt(2.0))


def svec_rows(N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (i, j) of the upper triangle, column-major (Clarabel's svec order), and the
    weights (1 on the diagonal, sqrt(2) off it)."""
    ii, jj = [], []
    for j in range(N):
        for i in range(j + 1):
            ii.append(i)
            jj.append(j)
    ii, jj = np.array(ii), np.array(jj)
    w = np.where(ii == jj, 1.0, _SQRT2)
    return ii, jj, w


def svec_map(C: np.ndarray, N: int) -> np.ndarray:
    """Rows of svec(sym(M)) for vec(M) = C v (C: (N^2, nv), row-major vec)."""
    ii, jj, w = svec_rows(N)
    return (0.5 * w)[:, None] * (C[ii * N + jj] + C[jj * N + ii])


def smat(z: np.ndarray, N: int) -> np.ndarray:
    """Inverse of svec: the symmetric (N, N) matrix of a PSD-triangle cone vector."""
    ii, jj, w = svec_rows(N)
    Z = np.zeros((N, N))
    Z[ii, jj] = z / w
    Z[jj, ii] = z / w
    return Z


class CscMatrix:
    """A compressed-sparse-column matrix with the attributes Clarabel reads (those of
    ``scipy.sparse.csc_matrix``), built in numpy: the certify path does not import scipy.sparse
    (about 1 s of CPU at start-up)."""

    has_canonical_format = True
    has_sorted_indices = True
    format = "csc"

    def __init__(self, M: np.ndarray) -> None:
        M = np.asarray(M, dtype=float)
        self.shape = M.shape
        nz = M.T != 0                       # column-major: column j's rows in order
        _, rows = np.nonzero(nz)
        self.data = np.ascontiguousarray(M.T[nz])
        self.indices = rows.astype(np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64)
        self.nnz = int(self.data.size)


def status_name(st) -> str:
    """cvxpy's status names for Clarabel's statuses (what the rest of the code compares)."""
    s = str(st).split(".")[-1]
    return {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
            "PrimalInfeasible": "infeasible", "DualInfeasible": "unbounded",
            "AlmostPrimalInfeasible": "infeasible_inaccurate",
            "AlmostDualInfeasible": "unbounded_inaccurate"}.get(s, s.lower())


def solve_direct(blocks: list[tuple[str, int, np.ndarray, bool, bool]],
                 traces: list[tuple[np.ndarray, int]] | None, nv: int, solver: str = "CLARABEL"
                 ) -> tuple[str, float, np.ndarray | None, list[np.ndarray]]:
    """Maximize t s.t. each block (name, N, C, strict, upper_I): M(v) [- t I] >= 0 (and
    I - M >= 0 when upper_I), sum of the traces rows . v = total, t <= 1.

    solver: "CLARABEL" (its conic form, below) or "IPM" (``lmi.ipm``, the LMI form).
    Returns (status, t, v or None, duals Z_b of the block constraints (N, N))."""
    if solver == "IPM":
        return _solve_ipm(blocks, traces, nv)
    import clarabel

    rows, b, cones = [], [], []
    tcol = np.zeros((0, 1))
    sizes = []
    for _name, N, C, strict, _upper in blocks:
        S = svec_map(C, N)
        ii, jj, _ = svec_rows(N)
        eye = (ii == jj).astype(float)[:, None]
        rows.append(np.hstack([-S, eye if strict else np.zeros_like(eye)]))
        b.append(np.zeros(S.shape[0]))
        cones.append(clarabel.PSDTriangleConeT(N))
        sizes.append((N, S.shape[0]))
    for _name, N, C, _strict, upper in blocks:
        if upper:
            S = svec_map(C, N)
            ii, jj, _ = svec_rows(N)
            rows.append(np.hstack([S, np.zeros((S.shape[0], 1))]))
            b.append((ii == jj).astype(float))
            cones.append(clarabel.PSDTriangleConeT(N))
    if traces:
        tr = sum(r for r, _ in traces)
        rows.append(np.hstack([tr[None, :], np.zeros((1, 1))]))
        b.append(np.array([float(sum(N for _, N in traces))]))
        cones.append(clarabel.ZeroConeT(1))
    e = np.zeros((1, nv + 1))
    e[0, -1] = 1.0
    rows.append(e)
    b.append(np.array([1.0]))
    cones.append(clarabel.NonnegativeConeT(1))
    del tcol
    A = CscMatrix(np.vstack(rows))
    q = np.zeros(nv + 1)
    q[-1] = -1.0
    P = CscMatrix(np.zeros((nv + 1, nv + 1)))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # one thread: the factorization (faer) is then the same sequence of floating-point
    # operations on every machine and load (with 2 threads it is split by the thread count)
    settings.max_threads = 1
    sol = clarabel.DefaultSolver(P, q, A, np.concatenate(b), cones, settings).solve()
    status = status_name(sol.status)
    x = np.asarray(sol.x, dtype=float)
    if x.size != nv + 1 or not np.all(np.isfinite(x)):
        return status, float("nan"), None, []
    z = np.asarray(sol.z, dtype=float)
    duals, off = [], 0
    for N, m in sizes:
        duals.append(smat(z[off:off + m], N))
        off += m
    return status, float(x[-1]), x[:-1], duals


def _solve_ipm(blocks, traces, nv):
    """:func:`solve_direct` by ``lmi.ipm.solve_lmi``: y = [v; t], one LMI block per block
    constraint (F_i = sym(vec^-1 C e_i), -I on t when strict), one per LKF <= I, and t <= 1."""
    from .ipm import solve_lmi

    m = nv + 1
    F0, F, nblk = [], [], len(blocks)
    sym = []
    for _name, N, C, strict, _upper in blocks:
        f = np.zeros((m, N, N))
        Ci = C.T.reshape(nv, N, N)
        f[:nv] = 0.5 * (Ci + Ci.transpose(0, 2, 1))
        sym.append(f[:nv])
        if strict:
            f[nv] = -np.eye(N)
        F0.append(np.zeros((N, N)))
        F.append(f)
    for (_name, N, _C, _strict, upper), fs in zip(blocks, sym, strict=True):
        if upper:
            f = np.zeros((m, N, N))
            f[:nv] = -fs
            F0.append(np.eye(N))
            F.append(f)
    f = np.zeros((m, 1, 1))
    f[nv] = -1.0
    F0.append(np.ones((1, 1)))
    F.append(f)
    c = np.zeros(m)
    c[nv] = 1.0
    a, beta = None, 0.0
    if traces:
        a = np.zeros(m)
        a[:nv] = sum(r for r, _ in traces)
        beta = float(sum(N for _, N in traces))
    res = solve_lmi(F0, F, c, a, beta)
    if not np.all(np.isfinite(res.y)):
        return res.status, float("nan"), None, []
    return res.status, float(res.y[nv]), res.y[:nv], res.X[:nblk]

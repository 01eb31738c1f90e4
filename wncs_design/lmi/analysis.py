"""Step 1 (analysis): is x[k+1] = A x[k] + A_d x[k-d(k)], d(k) in [d_m, d_M], certified stable?

``CertProblem`` builds one small cvxpy problem maximizing a margin t. ``analyze`` solves it in
the EQUILIBRATED form: every block M_b of the criterion enters as Y_b = D_b T_b' M_b T_b D_b >=
t I, where T_b is the 0/1 difference basis for P and -Phi (x[k], x[k-d], window means are nearly
collinear for a sampled slow plant; in w = [x; z_i - x] they separate) and D_b a power-of-two
Jacobi scaling (D_ii = |Y_ii|^-1/2 at a previous solution); the decision vector is column-scaled
(powers of two) and the LKF blocks are normalized by their total trace (an equality, so t* < 0
when infeasible instead of t* = 0 at v = 0). Congruence preserves definiteness, so this is the
same LMI; ``verify`` checks exactly the equilibrated blocks in float64, with a bound on the
rounding of T' M T, and the reported margin is relative (blocks normalized to max eigenvalue 1
over the LKF blocks). Measured on the paper plant (LQR gain, [5, 25], wirtinger): the previous
plain form gave margin 2.5e-8 with Clarabel "optimal_inaccurate"; the equilibrated form gives
1.2e-6, "optimal" (one Jacobi re-solve, which ``analyze`` does when |t| < 1e-5).
t > 0 is only the solver's claim: ``verify.verify_certificate`` decides, in numpy. The default
solver is ``lmi.ipm`` (a dense primal-dual interior-point method on the Schur complement, this
package's own: 0.14 s against Clarabel's 0.39 s per SDP over the default synthesis, and
accurate to its tolerance on the unscaled problem); Clarabel, then SCS, are tried if it fails
or claims t > 0 with matrices that do not verify (statuses such as ``optimal_inaccurate`` are
kept, never taken at face value).

``max_certified_dM`` exploits monotonicity in d_M (a certificate for [d_m, D] covers every
smaller range): a bisection between the last certified value and the first constant-delay
unstable delay (a certificate cannot exist past it). The certificate returned is the verified
one at the reported d_M, whatever monotonicity assumption guided the search.
``max_certified_dM_all`` runs Jensen (small SDPs) first and starts the other criteria at its
d_M, bracketed by the constant-delay scan. Measured on the 2-state benchmark (d_m = 2, both
criteria): 21 SDPs instead of 26, the same 17 and 20.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SolverError
from . import criteria, scaling, sdp, verify
from .solvers import DEFAULT_SOLVERS, DIRECT_SOLVERS

_SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "CLARABEL": {},
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 5000},
}


@dataclass
class Certificate:
    """Outcome of one analysis for d(k) in [d_m, d_M] (balanced coordinates, scales ``s``).

    certified: the numpy verification passed; t: solver's margin; values: solver matrices
    (balanced coordinates); solver/status: which solver produced ``values``; attempts: every
    solver tried with its status; verification: the numpy check.
    """

    criterion: str
    d_m: int
    d_M: int
    certified: bool
    t: float
    solver: str
    status: str
    values: dict[str, np.ndarray] = field(default_factory=dict)
    verification: verify.Verification | None = None
    attempts: list[dict] = field(default_factory=list)
    scales: np.ndarray | None = None
    block_scales: dict[str, np.ndarray] | None = None

    @property
    def margin(self) -> float:
        return self.verification.margin if self.verification else float("nan")

    def summary(self) -> dict:
        return {
            "criterion": self.criterion,
            "d_m": self.d_m,
            "d_M": self.d_M,
            "certified": bool(self.certified),
            "margin": float(self.margin),
            "solver_margin_t": float(self.t),
            "solver": self.solver,
            "solver_status": self.status,
            "attempts": list(self.attempts),
            "verification": self.verification.as_dict() if self.verification else {},
        }


def linear_maps(
    criterion: str, A: np.ndarray, A_d: np.ndarray, d_m: int, d_M: int
) -> tuple[list[tuple[str, int, int]], dict[str, tuple[int, np.ndarray]]]:
    """Each block of ``criteria.blocks`` as a linear map of the stacked decision vector v.

    Every block is linear (homogeneous) in the LKF matrices, so evaluating the numpy builder on
    each basis matrix gives the exact coefficient matrix C_b (N_b^2, nv): vec(M_b) = C_b v.
    Returns (index, maps) where index[i] = (variable name, row, col) of v[i] (symmetric
    variables: one entry per i <= j) and maps[name] = (N_b, C_b).
    """
    specs = criteria.variables(criterion, A.shape[0], d_m)
    return linear_maps_batched(specs, lambda V, bk: criteria.blocks(criterion, A, A_d, d_m, d_M,
                                                                     V, bk))


def linear_maps_batched(specs, blocks_of: Callable[[dict, Any], dict]
                        ) -> tuple[list[tuple[str, int, int]], dict[str, tuple[int, np.ndarray]]]:
    """:func:`linear_maps_of` in one batched evaluation: ``blocks_of(V, bk)`` on stacks of every
    basis matrix with ``criteria.BatchBackend`` (the same products as one numpy evaluation per
    basis matrix, about 10 times faster; tests/test_lmi.py compares the bits)."""
    index = [(v.name, i, j) for v in specs for i in range(v.shape[0])
             for j in range(i if v.symmetric else 0, v.shape[1])]
    k = len(index)
    V = {v.name: np.zeros((k, *v.shape)) for v in specs}
    sym = {v.name: v.symmetric for v in specs}
    for col, (name, i, j) in enumerate(index):
        V[name][col, i, j] = 1.0
        if sym[name]:
            V[name][col, j, i] = 1.0
    B = blocks_of(V, criteria.BatchBackend(k))
    return index, {name: (M.shape[-1], np.ascontiguousarray(
        np.broadcast_to(M, (k, *M.shape[-2:])).reshape(k, -1).T)) for name, M in B.items()}


def linear_maps_of(specs, blocks_of: Callable[[dict], dict]
                   ) -> tuple[list[tuple[str, int, int]], dict[str, tuple[int, np.ndarray]]]:
    """The coefficient matrices of blocks linear in the variables ``specs``: ``blocks_of(V)``
    (numpy, {name: block}) evaluated on each basis matrix. Returns (index, {block: (N_b, C_b)})
    as :func:`linear_maps` (shared by the multi-delay criterion)."""
    zero = {v.name: np.zeros(v.shape) for v in specs}
    index: list[tuple[str, int, int]] = []
    cols: dict[str, list[np.ndarray]] = {}
    sizes: dict[str, int] = {}
    for v in specs:
        r, c = v.shape
        for i in range(r):
            for j in range(i if v.symmetric else 0, c):
                E = np.zeros(v.shape)
                E[i, j] = 1.0
                if v.symmetric:
                    E[j, i] = 1.0
                Vb = dict(zero)
                Vb[v.name] = E
                for name, M in blocks_of(Vb).items():
                    cols.setdefault(name, []).append(np.asarray(M).ravel())
                    sizes[name] = M.shape[0]
                index.append((v.name, i, j))
    return index, {k: (sizes[k], np.column_stack(c)) for k, c in cols.items()}


def unpack(index: list[tuple[str, int, int]], v: np.ndarray, criterion: str, n: int,
           d_m: int) -> dict[str, np.ndarray]:
    """Decision vector v -> {variable name: matrix} (inverse of ``linear_maps``' stacking)."""
    out = {s.name: np.zeros(s.shape) for s in criteria.variables(criterion, n, d_m)}
    sym = {s.name: s.symmetric for s in criteria.variables(criterion, n, d_m)}
    for (name, i, j), x in zip(index, v, strict=True):
        out[name][i, j] = x
        if sym[name]:
            out[name][j, i] = x
    return out


def equilibration(
    criterion: str, A: np.ndarray, A_d: np.ndarray, d_m: int, d_M: int,
    values: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """Jacobi (diagonal) equilibration of every block at a previous solution ``values``:
    D_b = diag(|M_b,ii|)^(-1/2), rounded to powers of two (so D M D is exact in float64) and
    floored at 1e-4 of the largest diagonal entry (a zero or tiny diagonal would blow D up).
    Returns {block name: D_b (N_b,)}."""
    B = criteria.blocks(criterion, A, A_d, d_m, d_M, values, criteria.NumpyBackend())
    out = {}
    n = A.shape[0]
    for name, M in B.items():
        Y, _ = verify.transform_block(name, M, n, None)
        dg = np.abs(np.diag(Y))
        top = float(dg.max()) if dg.size else 0.0
        if not np.isfinite(top) or top <= 0:
            out[name] = np.ones(dg.size)
            continue
        dg = np.maximum(dg, 1e-4 * top)
        out[name] = np.exp2(np.round(-0.5 * np.log2(dg)))
    return out


class CertProblem:
    """Margin-maximization SDP for one (criterion, A, A_d, d_m, d_M) with numeric matrices.

    Plain form (``block_scales=None``): maximize t s.t. the -Phi blocks (and P if
    ``margin_on_P``) >= t I, the other blocks >= 0, LKF matrices <= I, t <= 1.
    Equilibrated form (``block_scales`` from :func:`equilibration`): maximize t s.t.
    D_b M_b D_b >= t I for EVERY block, scaled LKF blocks <= I, t <= 1: the same feasible set
    (congruence), but all blocks on one scale, so the interior-point solve is accurate and t is
    a relative margin (``verify`` checks exactly this form).
    Each block is the linear map C_b v (``linear_maps``), assembled once; IPM and Clarabel get
    it directly (``sdp.solve_direct``), other solvers the same problem through cvxpy.
    """

    def __init__(
        self, criterion: str, A: np.ndarray, A_d: np.ndarray, d_m: int, d_M: int,
        margin_on_P: bool = True, block_scales: dict[str, np.ndarray] | None = None,
        maps: tuple | None = None,
    ) -> None:
        n = A.shape[0]
        self.criterion, self.n, self.d_m, self.d_M = criterion, n, d_m, d_M
        self.block_scales = block_scales
        self.index, maps = maps if maps is not None else linear_maps(criterion, A, A_d, d_m,
                                                                     d_M)
        self.maps = (self.index, maps)
        positive = set(criteria.positive_vars(criterion, n, d_m))
        self.block_names = list(maps)
        Cmats = {}
        for name, (N, C) in maps.items():
            if block_scales is not None:
                # columns of C are vec(M_b(e_i)); transform each like the verification does
                Tb = np.eye(N)
                if verify.uses_difference_basis(name) and N > n:
                    Tb = verify.difference_basis(N, n)
                Dv = block_scales.get(name, np.ones(N))
                Tb = Tb * Dv[None, :]
                # vec(Tb' M Tb) = kron(Tb', Tb') vec(M), as batched products (N^3 per column,
                # not N^4: 28 x 28 blocks)
                nv = C.shape[1]
                C = (Tb.T @ C.T.reshape(nv, N, N) @ Tb).reshape(nv, N * N).T
            Cmats[name] = (N, C)
        # variable scaling v = c * w (powers of two) so that every column of the stacked
        # constraint matrix has a norm near 1 (equilibrated form only)
        self.col_scale = np.ones(len(self.index))
        if block_scales is not None:
            norms = np.sqrt(sum((C**2).sum(axis=0) for _, C in Cmats.values()))
            norms = np.where(norms > 0, norms, 1.0)
            self.col_scale = np.exp2(np.round(-np.log2(norms)))
        # (name, N, C (N^2, nv), strict, LKF <= I) per block; traces: LKF blocks normalized by
        # their total trace (equilibrated form)
        self.data: list[tuple[str, int, np.ndarray, bool, bool]] = []
        self.traces: list[tuple[np.ndarray, int]] = []
        for name, (N, C) in Cmats.items():
            C = C * self.col_scale[None, :]
            tol = 1e-15 * float(np.abs(C).max()) if C.size else 0.0
            C = np.where(np.abs(C) > tol, C, 0.0)
            strict = (block_scales is not None or criteria.is_strict(name)
                      or (margin_on_P and name == "P>0"))
            lkf = name.endswith(">0") and name[:-2] in positive
            self.data.append((name, N, C, strict, lkf and block_scales is None))
            if lkf and block_scales is not None:
                self.traces.append((C[np.arange(N) * (N + 1)].sum(axis=0), N))
        self.duals: list[np.ndarray] = []
        self._cvx = None

    @property
    def problem(self):
        """The same SDP as a cvxpy Problem (built on first use: the SCS fallback)."""
        if self._cvx is None:
            self._cvx = self._build_cvxpy()
        return self._cvx

    def _build_cvxpy(self):
        import cvxpy as cp
        import scipy.sparse as sp

        self.v = cp.Variable(len(self.index), name="v")
        self.t = cp.Variable(name="t")
        cons, extra, traces = [], [], []
        for _name, N, C, strict, upper in self.data:
            M = cp.reshape(sp.csr_matrix(C) @ self.v, (N, N), order="C")
            M = 0.5 * (M + M.T)
            cons.append(M - self.t * np.eye(N) >> 0 if strict else M >> 0)
            if upper:
                extra.append(np.eye(N) - M >> 0)  # normalization: LKF matrices <= I
        for tr, N in self.traces:
            traces.append((tr @ self.v, N))
        if traces:
            # normalization by the total trace of the scaled LKF blocks (an equality): unlike
            # "<= I" it excludes v = 0, so t* < 0 when the LMI is infeasible and t* is a
            # continuous measure through 0 (the synthesis ascends it)
            extra.append(sum(tr for tr, _ in traces) == float(sum(N for _, N in traces)))
        # block constraints first (their duals are read in that order)
        cons += extra
        cons.append(self.t <= 1.0)
        return cp.Problem(cp.Maximize(self.t), cons)

    def solve(self, solver: str) -> tuple[str, float, dict]:
        """Solve; returns (status, t, values). Solver failures come back as status strings.
        IPM and CLARABEL are called directly (``sdp.solve_direct``), others through cvxpy;
        ``self.duals`` receives the block constraints' duals Z_b (N_b, N_b)."""
        import warnings

        if solver in DIRECT_SOLVERS:
            try:
                status, t, v, self.duals = sdp.solve_direct(self.data, self.traces,
                                                            len(self.index), solver)
            except Exception as e:  # noqa: BLE001 - a solver failure is an attempt's status
                return f"solver_error: {e}".splitlines()[0][:200], float("nan"), {}
            if v is None or not np.isfinite(t):
                return status, float("nan"), {}
            return status, t, unpack(self.index, self.col_scale * v, self.criterion, self.n,
                                     self.d_m)
        import cvxpy as cp

        problem = self.problem
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status is kept in the attempts and only the
                # numpy verification decides, so the warning would only be noise on stderr
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver, **_SOLVER_OPTS.get(solver, {}))
        except cp.error.SolverError as e:
            return f"solver_error: {e}".splitlines()[0][:200], float("nan"), {}
        status = str(problem.status)
        if self.t.value is None or self.v.value is None:
            return status, float("nan"), {}
        self.duals = [c.dual_value for c in problem.constraints[: len(self.block_names)]]
        vals = unpack(self.index, self.col_scale * np.asarray(self.v.value), self.criterion,
                      self.n, self.d_m)
        return status, float(self.t.value), vals


def analyze(
    A: np.ndarray,
    A_d: np.ndarray,
    d_m: int,
    d_M: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    solvers: tuple[str, ...] = DEFAULT_SOLVERS,
    balance: bool = True,
    check_necessary: bool = True,
    block_scales: dict[str, np.ndarray] | None = None,
    resume: list | None = None,
) -> Certificate:
    """Certify x[k+1] = A x[k] + A_d x[k-d(k)] for every d(k) in [d_m, d_M] (eq. 14).

    A, A_d: (n, n). Returns a Certificate; certified=True only if the numpy verification of the
    solver's matrices passed (see ``verify``). Tries ``solvers`` in order until one verifies.
    resume: a list: return at the first verified pass (a verdict, e.g. a bisection step) and
    append to ``resume`` a function that runs the remaining passes and returns the certificate
    ``analyze`` gives without it, bit for bit (the passes are the same computations).
    """
    A = np.asarray(A, dtype=float)
    A_d = np.asarray(A_d, dtype=float)
    if criterion not in criteria.CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; expected one of {criteria.CRITERIA}")
    n = A.shape[0]
    s = scaling.balancing_scales(A, A_d) if balance else np.ones(n)
    Az, Adz = scaling.to_balanced(A, A_d, s)
    if check_necessary and verify.max_constant_delay_radius(Az, Adz, d_m, d_M) >= 1.0:
        # no certificate can exist: skip the SDP
        return Certificate(criterion, d_m, d_M, False, float("nan"), "", "necessary condition fails",
                           attempts=[], scales=s)
    attempts: list[dict] = []
    maps = linear_maps(criterion, Az, Adz, d_m, d_M)
    job = (criterion, Az, Adz, d_m, d_M, solvers, s, attempts, maps)
    passes = _equilibrated_passes(*job, block_scales if block_scales is not None else {})
    best = None
    for best in passes:
        if resume is not None and best is not None and best.certified:
            resume.append(lambda first=best: _finish(first, job, check_necessary, passes))
            best.attempts = list(attempts)
            return best
    return _finish(best, job, check_necessary)


def _equilibrated_passes(criterion, Az, Adz, d_m, d_M, solvers, s, attempts, maps, scales):
    """The equilibrated form (difference basis, column scaling) with the caller's diagonal
    scales if any; if the solve is not accurate, or its margin is small (|t| < 1e-5: near the
    boundary of the criterion), re-equilibrate at its solution (Jacobi) and solve again (at most
    2 more, the second only when the first did not verify with a margin >= 1e-7). Yields the
    best certificate (verified first) after each pass that more passes follow, then the final
    best (None if every solver failed). Measured (paper plant, LQR gain, [5, 25]): margin
    5.5e-8 -> 1.4e-6, both "optimal"."""
    best: Certificate | None = None
    for pass_ in range(3):
        prob = CertProblem(criterion, Az, Adz, d_m, d_M, block_scales=scales, maps=maps)
        cert = _solve_verify(prob, criterion, Az, Adz, d_m, d_M, solvers, scales, s, attempts,
                             pass_)
        if cert is None:
            break
        if best is None or _better(cert, best):
            best = cert
        if not cert.values:
            break
        if cert.status == "optimal" and not (-1e-6 < cert.t < 1e-5):
            break  # accurate and clear-cut (certified with a margin, or clearly not)
        if pass_ >= 1 and cert.status == "optimal" and not cert.certified:
            break
        if pass_ >= 1 and cert.certified and cert.margin >= 1e-7:
            break  # re-equilibrated and verified with a margin 100x the required floor
        yield best
        scales = equilibration(criterion, Az, Adz, d_m, d_M, cert.values)
    yield best


def _finish(best: Certificate | None, job: tuple, check_necessary: bool,
            rest=None) -> Certificate:
    """After the equilibrated passes (``rest``: what is left of them, run first): the plain
    form near the boundary, the necessary condition's record, the attempts."""
    criterion, Az, Adz, d_m, d_M, solvers, s, attempts, maps = job
    for b in rest or ():          # the passes left: the last one's best is the result
        best = b
    if best is not None and not best.certified and np.isfinite(best.t) and best.t > -1e-4:
        # near the boundary the equilibrated solve can stop short of a certificate that the
        # plain form (margin on -Phi and P only, S/R/RCC >= 0, LKF <= I) finds: measured on
        # the paper plant, LQR gain, jensen [5, 18] (equilibrated t* = -3.8e-6 "optimal",
        # plain t = 1.0e-6, verified). Try the plain form, then re-equilibrate at its point.
        cert = _solve_verify(CertProblem(criterion, Az, Adz, d_m, d_M, maps=maps), criterion,
                             Az, Adz, d_m, d_M, solvers, None, s, attempts, 3)
        if cert is not None and cert.certified:
            best = cert
            sc = equilibration(criterion, Az, Adz, d_m, d_M, cert.values)
            cert2 = _solve_verify(CertProblem(criterion, Az, Adz, d_m, d_M, block_scales=sc,
                                              maps=maps), criterion, Az, Adz, d_m, d_M,
                                  solvers, sc, s, attempts, 4)
            if cert2 is not None and cert2.certified:
                best = cert2
    if best is not None and best.certified and check_necessary:
        ver = best.verification
        ver.constant_delay_max_radius = verify.max_constant_delay_radius(Az, Adz, d_m, d_M)
        ver.necessary_ok = ver.constant_delay_max_radius < 1.0
    if best is None:
        raise SolverError(
            f"every solver failed on the {criterion} LMI for d in [{d_m}, {d_M}] "
            f"({'; '.join(a['solver'] + ': ' + a['status'] for a in attempts)}); "
            "try another --solver or check the plant matrices for NaN/huge entries"
        )
    best.attempts = attempts
    return best


def _better(a: Certificate, b: Certificate) -> bool:
    """a preferred to b: verified first, then an accurate status, then the larger margin."""
    ka = (a.certified, a.status == "optimal", a.margin if np.isfinite(a.margin) else -np.inf)
    kb = (b.certified, b.status == "optimal", b.margin if np.isfinite(b.margin) else -np.inf)
    return ka > kb


def _solve_verify(prob: CertProblem, criterion: str, Az, Adz, d_m: int, d_M: int,
                  solvers: tuple[str, ...], scales, s, attempts: list[dict], pass_: int
                  ) -> Certificate | None:
    """Solve ``prob`` with ``solvers`` in order until one verifies; None if all failed."""
    best = None
    for solver in solvers:
        status, t, vals = prob.solve(solver)
        att = {"solver": solver, "status": status, "t": t, "pass": pass_,
               "equilibrated": scales is not None}
        attempts.append(att)
        if not vals:
            continue
        how = ({"shift": verify.default_shift(t, d_M)} if scales is None
               else {"block_scales": scales})
        ver = verify.verify_certificate(criterion, Az, Adz, d_m, d_M, vals,
                                        check_necessary=False, **how)
        att["verified"] = ver.ok
        att["margin"] = ver.margin
        cert = Certificate(criterion, d_m, d_M, ver.ok, t, solver, status, vals, ver, attempts,
                           s, scales)
        if best is None or _better(cert, best):
            best = cert
        if ver.ok:
            break
        # A solver that returned matrices with t <= 0 has answered "no certificate found";
        # that claims nothing, so it is recorded (status kept) without a fallback. A fallback
        # runs only when the solver failed, or claimed t > 0 but its matrices did not verify.
        if t <= 0:
            break
    return best


@dataclass
class MaxDelayResult:
    """Maximal certified d_M: ``d_M`` (None if not even d_m + 1), its certificate, the
    constant-delay bound (exact below ``constant_delay_scanned_to``, else a lower bound: the
    search scans only the delays it needs), and every analysis tried (d_M -> certified)."""

    criterion: str
    d_m: int
    d_M: int | None
    certificate: Certificate | None
    constant_delay_max_stable: int
    tried: dict[int, bool]
    #: the constant-delay scan went up to here: ``constant_delay_max_stable`` is exact when it
    #: is below this (an unstable delay was found), a lower bound when equal (all stable so far)
    constant_delay_scanned_to: int = -1

    def summary(self) -> dict:
        out = {
            "criterion": self.criterion,
            "d_m": self.d_m,
            "d_M": self.d_M,
            "certified": self.certificate is not None and self.certificate.certified,
            "constant_delay_max_stable": self.constant_delay_max_stable,
            "constant_delay_scanned_to": self.constant_delay_scanned_to,
            "tried": {str(k): v for k, v in sorted(self.tried.items())},
        }
        if self.certificate is not None:
            c = self.certificate.summary()
            out.update(margin=c["margin"], solver=c["solver"], solver_status=c["solver_status"])
        return out


def screen_margin(A: np.ndarray, A_d: np.ndarray, d_m: int, d_M: int,
                  criterion: str = "jensen", solver: str = DEFAULT_SOLVERS[0]) -> float:
    """The criterion's SDP margin t* from ONE equilibrated solve in balanced coordinates, no
    re-equilibration and no verification: a ranking score (e.g. for the LQR-weight scan), never
    a certificate. -inf when the solve fails. Measured on the paper plant's scan: 0.14 s per
    gain instead of 0.46 s for ``analyze``, with the same top-3 ranking."""
    A = np.asarray(A, dtype=float)
    A_d = np.asarray(A_d, dtype=float)
    s = scaling.balancing_scales(A, A_d)
    Az, Adz = scaling.to_balanced(A, A_d, s)
    _, t, vals = CertProblem(criterion, Az, Adz, d_m, d_M, block_scales={}).solve(solver)
    return float(t) if vals and np.isfinite(t) else float("-inf")


def max_certified_dM(
    A: np.ndarray,
    A_d: np.ndarray,
    d_m: int,
    criterion: str = criteria.DEFAULT_CRITERION,
    d_cap: int = 200,
    solvers: tuple[str, ...] = DEFAULT_SOLVERS,
    start: int | None = None,
    known: Certificate | None = None,
    from_top: bool = False,
    start_certifiable: bool = False,
) -> MaxDelayResult:
    """Largest d_M (<= d_cap) certified by ``criterion`` (monotone in d_M): gallop upward from
    the lower end (d_m + 1, d_m + 2, d_m + 4, ...) to the first uncertified value, then bisect.

    Every tested D is first pruned by the constant-delay necessary condition on [d_m, D] (no
    certificate exists past the first unstable constant delay), from the shared structured
    scan (``verify.constant_delay_scan``: each delay computed once per system and command, and
    only up to the largest D the search needs). ``start``: a d_M hint to test first (e.g. a
    previous result). ``known``: a verified certificate for this very (A, A_d, d_m, criterion)
    at some d_M, from :func:`analyze`: the search starts above it instead of solving it again.
    From a ``start`` or ``known`` value lo that certifies, the constant delays are scanned to
    2 lo + 2 and the first test is the midpoint between lo and the first unstable one (or
    2 lo + 2): a bisection from the start instead of a gallop by 1, 2, 4, ...
    ``from_top``: first scan the constant-delay bound cmax (to d_cap) and gallop down from it
    (cmax, cmax - 1, cmax - 3, cmax - 7, ...) to the first certified value, then bisect: 2-4
    SDPs instead of ~6 when the answer is near the bound (a good gain).
    ``start_certifiable``: the ``start`` hint is taken as certifiable without an SDP (Jensen's
    d_M for the Wirtinger criterion, which holds wherever Jensen+RCC does: Seuret et al. 2015)
    and the search brackets from it; only a verified certificate is ever returned: when the
    answer is the hint itself it is solved then, and if it fails the search restarts below it.
    """
    A = np.asarray(A, dtype=float)
    A_d = np.asarray(A_d, dtype=float)
    scan = verify.constant_delay_scan(A, A_d)
    tried: dict[int, bool] = {}
    certs: dict[int, Certificate] = {}
    polish: dict[int, list] = {}    # D -> the rest of its passes (``analyze(resume=...)``)
    # hi: first D known not certifiable; unstable: first unstable constant delay found
    state = {"hi": d_cap + 1, "scanned": d_m - 1, "unstable": d_cap + 1}

    def necessary(D: int) -> bool:
        """All constant delays in [d_m, D] stable (extends the scan to D, at most d_cap)."""
        D = min(D, d_cap)
        if D > state["scanned"]:
            u = scan.first_unstable(max(d_m, state["scanned"] + 1), D)
            state["scanned"] = D if u is None else u
            if u is not None:
                state["hi"] = min(state["hi"], u)
                state["unstable"] = u
        return D < state["unstable"]

    def result(d_M: int | None, cert: Certificate | None) -> MaxDelayResult:
        u = state["unstable"]
        cmax = u - 1 if u <= d_cap else min(state["scanned"], d_cap)
        r = MaxDelayResult(criterion, d_m, d_M, cert, int(cmax), tried)
        r.constant_delay_scanned_to = int(min(state["scanned"], d_cap))
        return r

    def test(D: int) -> bool:
        if not necessary(D):
            return False
        more: list = []     # a verdict is enough here; the answer's certificate is polished
        c = analyze(A, A_d, d_m, D, criterion, solvers, check_necessary=False, resume=more)
        tried[D] = c.certified
        if c.certified:
            certs[D] = c
            polish[D] = more
        else:
            state["hi"] = min(state["hi"], D)
        return c.certified

    lo = d_m  # invariant: lo certified (or = d_m), hi not certifiable
    if not necessary(d_m + 1):
        return result(None, None)
    if (known is not None and known.certified and known.criterion == criterion
            and known.d_m == d_m and d_m < known.d_M <= d_cap and necessary(known.d_M)):
        lo = known.d_M
        tried[lo] = True
        certs[lo] = known
    elif start is not None and d_m < start <= d_cap:
        if start_certifiable and necessary(start):
            lo = start                          # bracketing only: not in ``tried``, not solved
        elif test(start):
            lo = start
    if from_top and lo == d_m:
        necessary(d_cap)
        top, i = state["unstable"] - 1, 0
        while (D := top - (2**i - 1)) > d_m:    # top, top - 1, top - 3, top - 7, ...
            if test(D):
                lo = D
                break
            i += 1
    step = 1
    if lo > d_m and not from_top:
        # lo from a hint (start, known): bracket the answer by the first unstable constant
        # delay up to 2 lo + 2 (cheap, structured) and take its midpoint first, instead of
        # galloping lo + 1, lo + 2, ... (each an SDP)
        reach = min(d_cap, 2 * lo + 2)
        necessary(reach)
        step = max(1, (min(state["hi"], reach + 1) - lo) // 2)
    if lo == d_m:
        if not test(d_m + 1):
            return result(None, None)
        lo = d_m + 1
    while lo + step < state["hi"]:              # gallop up: lo + 1, lo + 2, lo + 4, ...
        if not test(lo + step):
            break
        lo, step = lo + step, 2 * step
    while state["hi"] - lo > 1:
        mid = (lo + state["hi"]) // 2
        if test(mid):
            lo = mid
    if lo not in certs and not test(lo):        # the hint taken as certifiable was not
        r = max_certified_dM(A, A_d, d_m, criterion, d_cap=lo - 1, solvers=solvers)
        r.tried = {**tried, **r.tried}
        return r
    cert = certs[lo] = polish[lo][0]() if polish.get(lo) else certs[lo]
    cert.verification.constant_delay_max_radius = scan.max_radius(d_m, lo)
    cert.verification.necessary_ok = cert.verification.constant_delay_max_radius < 1.0
    return result(lo, cert)


def max_certified_dM_all(
    A: np.ndarray,
    A_d: np.ndarray,
    d_m: int,
    which: tuple[str, ...] = criteria.CRITERIA,
    d_cap: int = 200,
    solvers: tuple[str, ...] = DEFAULT_SOLVERS,
) -> dict[str, MaxDelayResult]:
    """:func:`max_certified_dM` for each criterion in ``which`` ({criterion: result}, in the
    order of ``which``). Jensen's SDPs are the small ones, so it runs first and its d_M is the
    ``start`` hint of the others (a hint only: a hint that does not certify costs one SDP and
    the search goes on below it); the constant-delay scan is shared (one per system)."""
    out: dict[str, MaxDelayResult] = {}
    hint = None
    for c in sorted(which, key=lambda c: c != "jensen"):
        out[c] = max_certified_dM(A, A_d, d_m, c, d_cap=d_cap, solvers=solvers, start=hint,
                                  start_certifiable=hint is not None and c == "wirtinger")
        if c == "jensen" and out[c].d_M is not None:
            hint = out[c].d_M
    return {c: out[c] for c in which}

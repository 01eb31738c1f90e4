"""A dense primal-dual interior-point method for the small margin SDPs of this package.

The problem (the dual, "LMI" form, with one linear equality)::

    maximize  c^T y   s.t.   S_b(y) = F0_b + sum_i y_i F_{b,i} >= 0  (b = 1..B),   a^T y = beta

for a few dense symmetric blocks (N_b up to a few dozen) and m up to a few hundred variables:
the criteria of ``lmi.criteria`` and ``lmi.multidelay``. The equality (the trace normalization of
``analysis.CertProblem``) is eliminated, y = y0 + Nz with N an orthonormal basis of a's
complement; z is free.

Method: infeasible-start path following with the Nesterov-Todd direction and Mehrotra's
predictor-corrector (Todd, Toh and Tutuncu, "On the Nesterov-Todd direction in semidefinite
programming", SIAM J. Optim. 8, 1998; the scaled form of Vandenberghe's cvxopt). Each
iteration solves the m x m Schur complement system

    M dz = r,   M_ij = sum_b tr(F_{b,i} W_b F_{b,j} W_b),   W_b S_b W_b = X_b,

formed as the Gram matrix of the packed upper triangles of G_b^T F_{b,i} G_b (W_b = G_b G_b^T),
so positive semidefinite by construction. Why not Clarabel alone: it factors the
(m + sum N_b(N_b+1)/2)-sized KKT system of the conic form, whose PSD blocks are dense; on the
Wirtinger criterion of the paper plant (m = 182, blocks up to 28) that is 1,251 rows and about
35 ms per iteration, against about 8 ms per iteration here (half of it forming M): 0.14 s
against 0.39 s per SDP over the default synthesis (``benchmarks/bench_lmi.py --synth``). And
Clarabel stops at its tolerances on its internally scaled problem: on the SDPs of the paper
plant's LQR analysis its "optimal" t* was up to 2e-4 below the optimum (``bench_lmi.py --sdp``
prints one case: t* = 1.5e-7 against 1.1e-6 here). Here the stop is on the unscaled residuals
and gap (``TOL``).

An answer is evidence, not proof: every caller re-verifies the matrices in numpy
(``lmi.verify``), and falls back to Clarabel when this method fails.

Determinism: no randomization; the budget is ``MAX_ITERS`` iterations (a count); the iterations
run on one BLAS thread whatever the process's setting (``_util.threads``), so the result is a
function of the input bits and of the numpy/OpenBLAS build (its SIMD kernels may round
differently on another CPU).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._util.threads import single_blas_thread

#: stop when the relative primal and dual residuals and the relative gap are all below TOL
TOL = 1e-8
#: "optimal_inaccurate" when the iterations stop (budget or a failed factorization) with all
#: three below this
TOL_INACCURATE = 1e-6
#: iteration budget (15-27 are used on this package's SDPs)
MAX_ITERS = 100
#: fraction of the step to the boundary of the cone
STEP = 0.95
#: factors on SDPT3's starting scales (Toh, Todd, Tutuncu 1999), chosen on this package's margin
#: SDPs (the 2-state benchmark and the paper plant, both criteria): 342 iterations over 19 of
#: them against 397 with SDPT3's own (factors 1, 1), none over 27
INIT_X, INIT_S = 0.01, 0.3
#: variables per chunk when forming the Schur complement
CHUNK = 48


@dataclass
class LmiResult:
    """What :func:`solve_lmi` returns: a status (cvxpy's names: "optimal",
    "optimal_inaccurate", "max_iters", "numerical_error"), y (m,), the primal (dual multiplier)
    matrices X_b (N_b, N_b) of the blocks, and the final relative residuals and gap."""

    status: str
    y: np.ndarray
    X: list[np.ndarray]
    iters: int
    pinf: float
    dinf: float
    gap: float


def solve_lmi(F0: list[np.ndarray], F: list[np.ndarray], c: np.ndarray,
              a: np.ndarray | None = None, beta: float = 0.0) -> LmiResult:
    """Maximize c^T y s.t. F0_b + sum_i y_i F_b[i] >= 0 for every block b and a^T y = beta.

    Parameters
    ----------
    F0 : list of (N_b, N_b) symmetric arrays
    F : list of (m, N_b, N_b) arrays, F_b[i] symmetric
    c : (m,)
    a : (m,) or None
        The equality's row (none when None).
    beta : float

    Returns
    -------
    LmiResult
        ``y`` is the last iterate (strictly inside the cone up to the dual residual) whatever
        the status; statuses, never exceptions, report a failure.
    """
    c = np.asarray(c, dtype=float)
    m = c.size
    if not (np.all(np.isfinite(c)) and all(np.all(np.isfinite(f)) for f in [*F0, *F])
            and (a is None or np.all(np.isfinite(a))) and np.isfinite(beta)):
        return LmiResult("numerical_error", np.full(m, np.nan), [], 0, np.inf, np.inf, np.inf)
    y0 = np.zeros(m)
    basis = None
    if a is not None and np.any(a):
        a = np.asarray(a, dtype=float)
        y0 = a * (beta / float(a @ a))
        q, _ = np.linalg.qr(np.hstack([a[:, None], np.eye(m)]))
        basis = q[:, 1:m]                     # orthonormal basis of the complement of a
        F0 = [f0 + np.tensordot(y0, f, axes=(0, 0)) for f0, f in zip(F0, F, strict=True)]
        F = [np.tensordot(basis, f, axes=(0, 0)) for f in F]
        c = basis.T @ c
    with single_blas_thread():    # these sizes run slower on OpenBLAS's pool (2 cores: 1.2x)
        res = _solve(F0, F, c)
    y = y0 + (basis @ res.y if basis is not None else res.y)
    return LmiResult(res.status, y, res.X, res.iters, res.pinf, res.dinf, res.gap)


def _solve(F0: list[np.ndarray], F: list[np.ndarray], c: np.ndarray) -> LmiResult:
    """:func:`solve_lmi` without the equality. The standard form: S = C - sum z_i A_i with
    A_i = -F_i, C = F0; its dual: minimize <C, X> s.t. <A_i, X> = c_i, X >= 0."""
    m = c.size
    sizes = [f0.shape[0] for f0 in F0]
    ntot = float(sum(sizes))
    Fv = [f.reshape(m, -1) for f in F]
    norm_a = max([1.0] + [float(np.sqrt((f * f).sum(axis=1)).max(initial=0.0)) for f in Fv])
    norm_c = max([1.0] + [float(np.linalg.norm(f0)) for f0 in F0])
    # the start X0 = xi I, S0 = eta I: SDPT3's scales times INIT_X, INIT_S
    xi = INIT_X * max(10.0, np.sqrt(ntot), norm_a)
    eta = INIT_S * max(10.0, np.sqrt(ntot), norm_c, norm_a)
    X = [xi * np.eye(n) for n in sizes]
    S = [eta * np.eye(n) for n in sizes]
    z = np.zeros(m)
    nc = 1.0 + float(np.linalg.norm(c))
    nC = 1.0 + float(np.sqrt(sum((f0 * f0).sum() for f0 in F0)))
    status, it = "max_iters", 0
    pinf = dinf = gap_rel = np.inf
    best = (np.inf, z, X, 0, pinf, dinf, gap_rel)
    for it in range(MAX_ITERS + 1):
        Rp = c + sum(fv @ x.ravel() for fv, x in zip(Fv, X, strict=True))
        Rd = [f0 + (z @ fv).reshape(n, n) - s for f0, fv, s, n in zip(F0, Fv, S, sizes, strict=True)]
        gap = sum(float(np.vdot(x, s)) for x, s in zip(X, S, strict=True))
        pobj = sum(float(np.vdot(f0, x)) for f0, x in zip(F0, X, strict=True))
        dobj = float(c @ z)
        pinf = float(np.linalg.norm(Rp)) / nc
        dinf = float(np.sqrt(sum((r * r).sum() for r in Rd))) / nC
        gap_rel = abs(pobj - dobj) / (1.0 + abs(pobj) + abs(dobj))
        merit = max(pinf, dinf, gap_rel)
        if merit < best[0]:
            best = (merit, z.copy(), [x.copy() for x in X], it, pinf, dinf, gap_rel)
        if merit < TOL:
            status = "optimal"
            break
        if it == MAX_ITERS or (merit > 10.0 * best[0] and best[0] < TOL_INACCURATE):
            break           # the budget, or rounding has taken over: the best iterate stands
        try:
            G, lam, W, M = _scaling(X, S, F, sizes, m)
            L = np.linalg.inv(_cholesky(M))
        except np.linalg.LinAlgError:
            status = "numerical_error"
            break
        newton = _Newton(Rp, Rd, G, W, L, Fv, sizes)
        mu = gap / ntot
        dz, dXt, dSt = newton.direction(_rc(lam, 0.0, None))           # predictor
        scales = _step_scales(lam)
        ap, ad = _step(scales, dXt), _step(scales, dSt)
        g_aff = sum(float(np.vdot(np.diag(d) + ap * dx, np.diag(d) + ad * ds))
                    for d, dx, ds in zip(lam, dXt, dSt, strict=True))
        sigma = min(1.0, (g_aff / gap) ** 3)
        corr = [0.5 * (dx @ ds + ds @ dx) for dx, ds in zip(dXt, dSt, strict=True)]
        dz, dXt, dSt = newton.direction(_rc(lam, sigma * mu, corr))    # corrector
        ap, ad = _step(scales, dXt), _step(scales, dSt)
        for b, n in enumerate(sizes):
            g = G[b]
            xn = X[b] + ap * (g @ dXt[b] @ g.T)
            X[b] = 0.5 * (xn + xn.T)
            sn = S[b] + ad * (Rd[b] + (dz @ Fv[b]).reshape(n, n))
            S[b] = 0.5 * (sn + sn.T)
        z = z + ad * dz
    if status != "optimal":
        _, z, X, it, pinf, dinf, gap_rel = best
        if best[0] < TOL_INACCURATE:
            status = "optimal_inaccurate"
    return LmiResult(status, z, X, it, pinf, dinf, gap_rel)


class _Newton:
    """The Newton system of one iteration (residuals Rp, Rd; scaling G, W; the Cholesky
    factor L of the Schur complement), solved for several complementarity right-hand sides."""

    def __init__(self, Rp, Rd, G, W, L, Fv, sizes) -> None:
        self.Rp, self.G, self.L, self.Fv, self.sizes = Rp, G, L, Fv, sizes
        self.WRW = [w @ r @ w for w, r in zip(W, Rd, strict=True)]
        self.Rdt = [g.T @ r @ g for g, r in zip(G, Rd, strict=True)]      # G^T Rd G

    def direction(self, Rct):
        """(dz, dX~, dS~) for the scaled complementarity right-hand sides Rct (dX~ + dS~ =
        Rct): M dz = Rp + A(W Rd W - G Rct G^T) with A(Y)_i = -<F_i, Y>, dS = Rd + sum dz_i
        F_i, dS~ = G^T dS G, dX~ = Rct - dS~."""
        rhs = self.Rp.copy()
        for fv, g, r, wrw in zip(self.Fv, self.G, Rct, self.WRW, strict=True):
            rhs += fv @ (g @ r @ g.T - wrw).ravel()
        dz = _cho_solve(self.L, rhs)
        dSt = [d0 + g.T @ (dz @ fv).reshape(n, n) @ g
               for d0, g, fv, n in zip(self.Rdt, self.G, self.Fv, self.sizes, strict=True)]
        return dz, [r - d for r, d in zip(Rct, dSt, strict=True)], dSt


def _scaling(X, S, F, sizes, m):
    """NT scaling per block (G^T S G = diag(lam) = G^{-1} X G^{-T}, W = G G^T) and the Schur
    complement M = sum_b [tr(F_i W F_j W)]_ij = sum_b [<G^T F_i G, G^T F_j G>]_ij, formed as
    the Gram matrix of the packed upper triangles (positive semidefinite by construction).
    G^T F_i G is formed CHUNK variables at a time, so that the products stay in cache."""
    nb = len(sizes)
    G, lam, W = [None] * nb, [None] * nb, [None] * nb
    for blocks in _groups(sizes):              # the factorizations, stacked per block size
        lx = np.linalg.cholesky(np.stack([X[b] for b in blocks]))
        ls = np.linalg.cholesky(np.stack([S[b] for b in blocks]))
        _, d, vt = np.linalg.svd(ls.transpose(0, 2, 1) @ lx)
        g = lx @ (vt.transpose(0, 2, 1) / np.sqrt(d)[:, None, :])
        w = g @ g.transpose(0, 2, 1)
        for j, b in enumerate(blocks):
            G[b], lam[b], W[b] = g[j], d[j], w[j]
    M = np.zeros((m, m))
    for g, f, n in zip(G, F, sizes, strict=True):
        idx, wt = _packing(n)
        p = np.empty((m, idx.size))
        for i in range(0, m, CHUNK):
            fc = f[i:i + CHUNK]
            k = fc.shape[0]
            t = (fc.reshape(k * n, n) @ g).reshape(k, n, n).transpose(0, 2, 1)
            t = t.reshape(k * n, n) @ g                     # (F_i G)^T G = G^T F_i G
            p[i:i + k] = t.reshape(k, n * n)[:, idx] * wt
        M += p @ p.T
    return G, lam, W, M


_GROUPS: dict[tuple, list] = {}


def _groups(sizes) -> list[list[int]]:
    """The block indices grouped by block size (numpy's linear algebra takes stacks)."""
    key = tuple(sizes)
    if key not in _GROUPS:
        out: dict[int, list[int]] = {}
        for b, n in enumerate(sizes):
            out.setdefault(n, []).append(b)
        _GROUPS[key] = list(out.values())
    return _GROUPS[key]


_PACK: dict[int, tuple] = {}


def _packing(n: int):
    """Flat indices of the upper triangle of an (n, n) matrix and the weights (1, sqrt 2) that
    make the dot product of packed vectors the trace inner product."""
    if n not in _PACK:
        iu, ju = np.triu_indices(n)
        _PACK[n] = (iu * n + ju, np.where(iu == ju, 1.0, np.sqrt(2.0)))
    return _PACK[n]


def _cholesky(M: np.ndarray) -> np.ndarray:
    """Cholesky factor of the Schur complement; near the optimum M is ill-conditioned (its
    condition grows like 1/mu^2) and may lose definiteness to rounding: then the factor of
    M + delta diag(M), delta = 1e-14, 1e-12, 1e-10 (a damped Newton step; the iterates stay
    interior, only the direction is perturbed)."""
    if not np.all(np.isfinite(M)):
        raise np.linalg.LinAlgError("Schur complement not finite")
    try:
        return np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        pass
    d = np.diag(M).copy()
    for delta in (1e-14, 1e-12, 1e-10):
        try:
            return np.linalg.cholesky(M + np.diag(delta * d + delta * d.max()))
        except np.linalg.LinAlgError:
            continue
    raise np.linalg.LinAlgError("Schur complement not positive definite")


def _cho_solve(Li: np.ndarray, r: np.ndarray) -> np.ndarray:
    """M^{-1} r = L^-T L^-1 r from Li = L^-1 (M = L L^T; one inverse per iteration for its
    two solves, numpy only: scipy.linalg's import alone costs about 0.2 s)."""
    return Li.T @ (Li @ r)


def _rc(lam, sigma_mu: float, corr):
    """Scaled complementarity right-hand sides: (lam_i + lam_j)/2 (dX~ + dS~)_ij =
    sigma mu delta_ij - lam_i^2 delta_ij - corr_ij (Mehrotra's second-order term corr)."""
    out = []
    for b, d in enumerate(lam):
        r = -corr[b] if corr is not None else np.zeros((d.size, d.size))
        r[np.diag_indices(d.size)] += sigma_mu - d * d
        out.append(r / (0.5 * (d[:, None] + d[None, :])))
    return out


def _step_scales(lam) -> list[tuple[list[int], np.ndarray]]:
    """Per group of equal-size blocks: the block indices and the stacked 1/sqrt(lam)."""
    return [(blocks, 1.0 / np.sqrt(np.stack([lam[b] for b in blocks])))
            for blocks in _groups([d.size for d in lam])]


def _step(scales, dirs) -> float:
    """STEP x the largest step keeping diag(lam) + alpha D >= 0 for every block, at most 1
    (``scales``: :func:`_step_scales`)."""
    e = np.inf
    for blocks, s in scales:
        D = np.stack([dirs[b] for b in blocks])
        e = min(e, float(np.linalg.eigvalsh(s[:, :, None] * D * s[:, None, :])[:, 0].min()))
    return min(1.0, STEP * (-1.0 / e)) if e < 0 else 1.0

"""The SDP of ``multidelay``: its equilibrated margin problem handed to ``lmi.ipm`` or Clarabel
directly (``lmi.sdp.solve_direct``; IPM falls back to Clarabel when it returns no point or an
unconverged one; other solvers through cvxpy), and the power-of-two Jacobi scalings of its
blocks."""

from __future__ import annotations

import numpy as np

from .solvers import DIRECT_SOLVERS


def unpack(index, v, specs) -> dict[str, np.ndarray]:
    """Decision vector v -> {variable name: matrix} (the order of ``index``)."""
    out = {s.name: np.zeros(s.shape) for s in specs}
    sym = {s.name: s.symmetric for s in specs}
    for (name, i, j), x in zip(index, v, strict=True):
        out[name][i, j] = x
        if sym[name]:
            out[name][j, i] = x
    return out


def jacobi(Bl: dict) -> dict[str, np.ndarray]:
    """Power-of-two Jacobi scales of each block (cf. ``analysis.equilibration``)."""
    out = {}
    for name, M in Bl.items():
        dg = np.abs(np.diag(np.asarray(M, float)))
        top = float(dg.max()) if dg.size else 0.0
        if not np.isfinite(top) or top <= 0:
            out[name] = np.ones(dg.size)
            continue
        out[name] = np.exp2(np.round(-0.5 * np.log2(np.maximum(dg, 1e-4 * top))))
    return out


def solve(maps, block_scales, specs, positive, solver=DIRECT_SOLVERS[0]):
    """Maximize t s.t. D_b M_b(v) D_b >= t I for every block of ``maps`` (scaled by
    ``block_scales``; columns balanced by powers of two), the traces of the ``positive`` blocks
    summing to their total size, t <= 1. -> (status, t, {variable: matrix} or {})."""
    import warnings

    index, bmaps = maps
    positive = set(positive)
    Cm = {}
    for name, (N, C) in bmaps.items():
        D = block_scales.get(name, np.ones(N))
        Cm[name] = (N, C * np.kron(D, D)[:, None])
    norms = np.sqrt(sum((C**2).sum(axis=0) for _, C in Cm.values()))
    col = np.exp2(np.round(-np.log2(np.where(norms > 0, norms, 1.0))))
    if solver in DIRECT_SOLVERS:   # the problem handed to the solver directly (no cvxpy)
        from .sdp import solve_direct

        blks, trs = [], []
        for name, (N, C) in Cm.items():
            C = C * col[None, :]
            tol = 1e-15 * float(np.abs(C).max()) if C.size else 0.0
            C = np.where(np.abs(C) > tol, C, 0.0)
            blks.append((name, N, C, True, False))
            if name in positive:
                trs.append((C[np.arange(N) * (N + 1)].sum(axis=0), N))
        # the first direct solver falls back to the others when it returns no converged point
        order = [solver] + ([s for s in DIRECT_SOLVERS if s != solver]
                            if solver == DIRECT_SOLVERS[0] else [])
        for name in order:
            status, t, x, _ = solve_direct(blks, trs, len(index), name)
            if x is not None and status.startswith("optimal"):
                break
        if x is None:
            return status, float("nan"), {}
        return status, t, unpack(index, col * x, specs)
    import cvxpy as cp
    import scipy.sparse as sp

    v = cp.Variable(len(index))
    t = cp.Variable()
    cons, traces = [], []
    for name, (N, C) in Cm.items():
        C = C * col[None, :]
        tol = 1e-15 * float(np.abs(C).max()) if C.size else 0.0
        M = cp.reshape(sp.csr_matrix(np.where(np.abs(C) > tol, C, 0.0)) @ v, (N, N), order="C")
        M = 0.5 * (M + M.T)
        cons.append(M - t * np.eye(N) >> 0)
        if name in positive:
            traces.append((cp.trace(M), N))
    cons.append(sum(tr for tr, _ in traces) == float(sum(N for _, N in traces)))
    cons.append(t <= 1.0)
    prob = cp.Problem(cp.Maximize(t), cons)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
    except cp.error.SolverError as e:
        return f"solver_error: {e}".splitlines()[0][:200], float("nan"), {}
    if v.value is None or t.value is None:
        return str(prob.status), float("nan"), {}
    return str(prob.status), float(t.value), unpack(index, col * np.asarray(v.value), specs)

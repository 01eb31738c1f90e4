"""The package's interior-point method (``lmi.ipm``, issue 16): analytic optima, agreement with
Clarabel on the criteria's own SDPs (and a feasible point at least as good), statuses instead
of exceptions, bit-identical repeats, and the fallback to Clarabel when it fails."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.lmi import analysis, ipm, scaling, sdp

EX_A = np.array([[0.8, 0.0], [0.05, 0.9]])
EX_AD = np.array([[-0.1, 0.0], [-0.2, -0.1]])


def test_two_by_two_analytic_optimum():
    """max t s.t. [[1, t], [t, 1]] >= 0: t* = 1 (eigenvalues 1 +- t)."""
    F = np.array([[[0.0, 1.0], [1.0, 0.0]]])
    r = ipm.solve_lmi([np.eye(2)], [F], np.array([1.0]))
    assert r.status == "optimal"
    assert r.y[0] == pytest.approx(1.0, abs=1e-7)


def test_smallest_eigenvalue_with_an_equality():
    """max t s.t. A + diag(y) - t I >= 0, sum(y) = 0: the optimum spreads y so that every
    diagonal entry of A + diag(y) is equal when A is diagonal, t* = mean(diag A); and with
    y fixed at 0 by the equality alone (one variable), t* = lambda_min(A)."""
    d = np.array([3.0, -1.0, 0.5, 2.0])
    n = d.size
    F = np.zeros((n + 1, n, n))
    for i in range(n):
        F[i, i, i] = 1.0
    F[n] = -np.eye(n)
    a = np.r_[np.ones(n), 0.0]
    r = ipm.solve_lmi([np.diag(d)], [F], np.r_[np.zeros(n), 1.0], a, 0.0)
    assert r.status == "optimal"
    assert r.y[n] == pytest.approx(d.mean(), abs=1e-7)
    assert abs(r.y[:n].sum()) < 1e-9                       # the equality holds exactly
    rng = np.random.default_rng(3)
    B = rng.standard_normal((5, 5))
    A = B + B.T
    r = ipm.solve_lmi([A], [-np.eye(5)[None]], np.array([1.0]))
    assert r.y[0] == pytest.approx(np.linalg.eigvalsh(A)[0], abs=1e-7)


def _cert_problems():
    """The margin SDPs analyze solves on the 2-state benchmark (both criteria, equilibrated
    and plain forms) at a certified and an uncertified d_M."""
    s = scaling.balancing_scales(EX_A, EX_AD)
    Az, Adz = scaling.to_balanced(EX_A, EX_AD, s)
    out = []
    for crit, d_M in (("jensen", 17), ("jensen", 19), ("wirtinger", 20), ("wirtinger", 23)):
        out.append(analysis.CertProblem(crit, Az, Adz, 2, d_M, block_scales={}))
        out.append(analysis.CertProblem(crit, Az, Adz, 2, d_M))
    return out


@pytest.mark.parametrize("k", range(8))
def test_agrees_with_clarabel_and_its_point_is_feasible(k):
    """On the criteria's SDPs: the IPM's point satisfies every block (numpy eigenvalues, no
    solver's word), the trace equality and t <= 1; its t* is at least Clarabel's less 1e-7
    (both solve the same problem; the IPM stops on the unscaled residuals), and within 1e-5
    of it."""
    prob = _cert_problems()[k]
    nv = len(prob.index)
    st_i, t_i, v_i, duals = sdp.solve_direct(prob.data, prob.traces, nv, "IPM")
    st_c, t_c, _, _ = sdp.solve_direct(prob.data, prob.traces, nv, "CLARABEL")
    assert st_i == "optimal" and st_c.startswith("optimal")
    assert t_i >= t_c - 1e-7 and abs(t_i - t_c) < 1e-5
    assert t_i <= 1.0 + 1e-12
    for (_name, N, C, strict, upper), Z in zip(prob.data, duals, strict=True):
        M = (C @ v_i).reshape(N, N)
        M = 0.5 * (M + M.T)
        assert np.linalg.eigvalsh(M - (t_i if strict else 0.0) * np.eye(N))[0] > -1e-8
        if upper:
            assert np.linalg.eigvalsh(np.eye(N) - M)[0] > -1e-8
        assert np.linalg.eigvalsh(0.5 * (Z + Z.T))[0] > -1e-8     # a PSD multiplier
    if prob.traces:
        tr = sum(r for r, _ in prob.traces) @ v_i
        assert tr == pytest.approx(float(sum(N for _, N in prob.traces)), rel=1e-10)


def test_same_bits_twice():
    prob = _cert_problems()[4]
    a = sdp.solve_direct(prob.data, prob.traces, len(prob.index), "IPM")
    b = sdp.solve_direct(prob.data, prob.traces, len(prob.index), "IPM")
    assert a[1] == b[1] and np.array_equal(a[2], b[2])


def test_bad_data_gives_a_status_not_an_exception():
    F = np.array([[[np.nan, 1.0], [1.0, 0.0]]])
    r = ipm.solve_lmi([np.eye(2)], [F], np.array([1.0]))
    assert r.status in ("numerical_error", "max_iters")
    r = ipm.solve_lmi([-np.eye(2)], [np.zeros((1, 2, 2))], np.array([1.0]))   # infeasible
    assert r.status != "optimal"


def test_analyze_falls_back_to_clarabel_when_the_ipm_fails(monkeypatch):
    monkeypatch.setattr(sdp, "_solve_ipm", lambda *_a: ("numerical_error", float("nan"), None, []))
    cert = analysis.analyze(EX_A, EX_AD, 2, 20, "wirtinger")
    assert cert.certified and cert.solver == "CLARABEL"
    assert cert.attempts[0]["solver"] == "IPM" and cert.attempts[0]["status"] == "numerical_error"


def test_literature_figures_with_the_ipm_alone():
    """The benchmark's maximal d_M (Jensen 17, Wirtinger 20 at d_m = 2) with IPM as the only
    solver: the figures do not come from a fallback."""
    res = analysis.max_certified_dM_all(EX_A, EX_AD, 2, ("jensen", "wirtinger"),
                                        solvers=("IPM",))
    assert {k: r.d_M for k, r in res.items()} == {"jensen": 17, "wirtinger": 20}
    assert all(r.certificate.solver == "IPM" for r in res.values())


def test_spec_names_the_synthesis_solvers(tmp_path):
    from test_specs import GOOD

    from wncs_design.design.synthesis import spec_solvers
    from wncs_design.errors import SpecError
    from wncs_design.spec.loader import default_spec_path, load_spec

    assert spec_solvers(load_spec(default_spec_path()).design) == ("IPM", "CLARABEL", "SCS")
    p = tmp_path / "s.yaml"
    p.write_text(GOOD)
    assert spec_solvers(load_spec(p).design) == ("IPM", "CLARABEL", "SCS")   # names none
    p.write_text(GOOD + "  solver: {name: scs}\n")
    assert spec_solvers(load_spec(p).design) == ("SCS", "IPM", "CLARABEL")
    p.write_text(GOOD + "  solver: {name: clarabel, fallback: SCS}\n")
    assert spec_solvers(load_spec(p).design) == ("CLARABEL", "SCS", "IPM")
    p.write_text(GOOD + "  solver: {name: 3}\n")
    with pytest.raises(SpecError, match=r"design\.solver\.name"):
        load_spec(p)


@pytest.mark.parametrize("seed", range(12))
def test_random_lmis_against_cvxpy_clarabel(seed):
    """Random bounded LMIs (blocks of 1 to 9 rows, the box |y_i| <= 1 as 1 x 1 blocks, with
    and without an equality): the optimum agrees with cvxpy + Clarabel's to 1e-6 (relative),
    and the IPM's point is feasible by numpy's eigenvalues."""
    import cvxpy as cp

    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 9))
    F0, F = [], []
    for n in rng.integers(1, 10, size=int(rng.integers(1, 4))):
        B = rng.standard_normal((m, n, n))
        F.append(0.5 * (B + B.transpose(0, 2, 1)))
        F0.append(float(n) * np.eye(n))                  # y = 0 strictly feasible
    for i in range(m):                                   # 1 + y_i >= 0, 1 - y_i >= 0
        for sgn in (1.0, -1.0):
            f = np.zeros((m, 1, 1))
            f[i] = sgn
            F0.append(np.ones((1, 1)))
            F.append(f)
    c = rng.standard_normal(m)
    a = rng.standard_normal(m) if seed % 2 else None
    beta = 0.1 * float(rng.standard_normal()) if a is not None else 0.0
    r = ipm.solve_lmi(F0, F, c, a, beta)
    assert r.status == "optimal"
    y = cp.Variable(m)
    cons = [sum(y[i] * f[i] for i in range(m)) + f0 >> 0 for f0, f in zip(F0, F, strict=True)
            if f0.shape[0] > 1]
    cons += [f0[0, 0] + sum(y[i] * f[i, 0, 0] for i in range(m)) >= 0
             for f0, f in zip(F0, F, strict=True) if f0.shape[0] == 1]
    if a is not None:
        cons.append(a @ y == beta)
    prob = cp.Problem(cp.Maximize(c @ y), cons)
    prob.solve(solver="CLARABEL")
    assert prob.status == "optimal"
    assert float(c @ r.y) == pytest.approx(prob.value, rel=1e-6, abs=1e-7)
    for f0, f in zip(F0, F, strict=True):
        S = f0 + np.tensordot(r.y, f, axes=(0, 0))
        assert np.linalg.eigvalsh(S)[0] > -1e-8
    if a is not None:
        assert float(a @ r.y) == pytest.approx(beta, abs=1e-12)

"""Tests of wncs_design.lmi: summation inequalities, criteria, verification, synthesis.

Reference systems
- EX1: x[k+1] = A x[k] + A_d x[k-d(k)], A = [[0.8, 0], [0.05, 0.9]], A_d = [[-0.1, 0],
  [-0.2, -0.1]]: the standard discrete benchmark (Gao & Chen 2007; Seuret, Gouaisbaut, Fridman,
  IEEE TAC 60(10) 2015, Example 1; Nam, Pathirana, Trinh, J. Franklin Inst. 352 (2015)).
  The published maximal-d_M tables could NOT be retrieved in this environment (no access to the
  papers; the search tools returned no table), so these tests do not assert the published
  numbers. Measured here (equilibrated SDP, all Clarabel "optimal"), d_m = 2/6/10/20:
  jensen 17/18/20/27, wirtinger 20/21/23/29 (the recalled Wirtinger row of Seuret et al. 2015
  is 20/21/23/30: the last entry, if that memory is right, is one short here; unverified).
  The tests assert what can be justified independently:
  Jensen <= Wirtinger (the Wirtinger
  inequality contains the Jensen term), monotonicity in d_M, brute-force constant-delay
  stability as an upper bound, delay-independent scalar cases, and rejection of tampered
  certificates.
- The paper plant (35) with the LQR gain Q = diag(10, 1, 10, 1), R = 1000 (issue 3): certified
  for d in [5, 25] by the augmented Wirtinger criterion (slow test).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from wncs_design.lmi import analysis, criteria, scaling, verify

EX1_A = np.array([[0.8, 0.0], [0.05, 0.9]])
EX1_AD = np.array([[-0.1, 0.0], [-0.2, -0.1]])

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


# ------------------------------------------------------------------ summation inequalities
def _wirtinger_gap(x: np.ndarray, R: np.ndarray) -> float:
    """lhs - rhs of the discrete Wirtinger inequality (Seuret et al. 2015, Lemma 3) for a
    sequence x[0..h] (rows): sum y'Ry >= (1/h)(T0'R T0 + 3 (h+1)/(h-1) T1'R T1)."""
    h = x.shape[0] - 1
    y = np.diff(x, axis=0)
    lhs = float(np.einsum("ij,jk,ik->", y, R, y))
    T0 = x[-1] - x[0]
    T1 = x[-1] + x[0] - 2.0 / (h + 1) * x.sum(axis=0)
    rhs = (T0 @ R @ T0 + criteria.wirtinger_factor(h) * (T1 @ R @ T1)) / h
    return lhs - rhs


def test_discrete_wirtinger_inequality_holds_and_is_tight():
    rng = np.random.default_rng(0)
    for h in (1, 2, 3, 5, 10, 25):
        for _ in range(200):
            n = 2
            L = rng.normal(size=(n, n))
            R = L @ L.T + 1e-3 * np.eye(n)
            x = rng.normal(size=(h + 1, n)).cumsum(axis=0)
            # 1e-9 relative: float64 round-off on sums of ~h terms of O(1..100)
            assert _wirtinger_gap(x, R) >= -1e-9 * (1 + np.abs(x).max() ** 2)
    # equality for sequences that are affine in i (the Jensen and Legendre-1 terms are exact)
    x = np.outer(np.arange(8.0), [1.0, -2.0]) + 3.0
    assert abs(_wirtinger_gap(x, np.eye(2))) < 1e-10
    # quadratic sequences (y affine in i) give equality as well: so the factor 3(h+1)/(h-1)
    # cannot be increased, while Jensen's bound alone leaves a strictly positive gap there
    h = 6
    x = (np.arange(h + 1.0) ** 2)[:, None]
    assert abs(_wirtinger_gap(x, np.eye(1))) < 1e-9
    y = np.diff(x, axis=0)
    assert float((y**2).sum()) - float((x[-1] - x[0]) @ (x[-1] - x[0])) / h > 1.0


# ------------------------------------------------------------------ criteria on benchmarks
def test_blocks_are_symmetric_and_linear_in_variables():
    n, d_m, d_M = 2, 2, 7
    rng = np.random.default_rng(1)
    for crit in criteria.CRITERIA:
        specs = criteria.variables(crit, n, d_m)
        V1 = {v.name: rng.normal(size=v.shape) for v in specs}
        V2 = {v.name: rng.normal(size=v.shape) for v in specs}
        for V in (V1, V2):
            for v in specs:
                if v.symmetric:
                    V[v.name] = V[v.name] + V[v.name].T
        bk = criteria.NumpyBackend()
        B1 = criteria.blocks(crit, EX1_A, EX1_AD, d_m, d_M, V1, bk)
        B2 = criteria.blocks(crit, EX1_A, EX1_AD, d_m, d_M, V2, bk)
        V3 = {k: 2.0 * V1[k] - 3.0 * V2[k] for k in V1}
        B3 = criteria.blocks(crit, EX1_A, EX1_AD, d_m, d_M, V3, bk)
        for k in B1:
            np.testing.assert_allclose(B1[k], B1[k].T, atol=1e-12)
            np.testing.assert_allclose(B3[k], 2.0 * B1[k] - 3.0 * B2[k], atol=1e-10)


def _numpy_blocks(crit, A, A_d, d_m, d_M):
    bk = criteria.NumpyBackend()
    return lambda V: criteria.blocks(crit, A, A_d, d_m, d_M, V, bk)


def test_batched_linear_maps_equal_per_basis_evaluation_bit_for_bit():
    # analysis.linear_maps evaluates every basis matrix in one batched pass (BatchBackend);
    # the generic linear_maps_of evaluates them one by one with the numpy backend: same bits
    rng = np.random.default_rng(8)
    systems = [(EX1_A, EX1_AD)] + [(np.eye(3) + 0.1 * rng.normal(size=(3, 3)),
                                    0.05 * rng.normal(size=(3, 3))) for _ in range(2)]
    for A, A_d in systems:
        for crit in criteria.CRITERIA:
            for d_m, d_M in ((0, 3), (1, 2), (2, 9), (5, 25)):
                i1, m1 = analysis.linear_maps(crit, A, A_d, d_m, d_M)
                specs = criteria.variables(crit, A.shape[0], d_m)
                i2, m2 = analysis.linear_maps_of(specs, _numpy_blocks(crit, A, A_d, d_m, d_M))
                assert i1 == i2 and list(m1) == list(m2)
                for name in m1:
                    assert m1[name][0] == m2[name][0]
                    np.testing.assert_array_equal(m1[name][1], m2[name][1])


def test_ex1_jensen_below_wirtinger_and_monotone():
    d_m = 2
    rj = analysis.max_certified_dM(EX1_A, EX1_AD, d_m, "jensen", d_cap=40)
    rw = analysis.max_certified_dM(EX1_A, EX1_AD, d_m, "wirtinger", d_cap=40, start=rj.d_M)
    assert rj.d_M is not None and rw.d_M is not None
    # Wirtinger adds a nonnegative term to Jensen's bound and an augmented LKF: never worse
    assert rw.d_M >= rj.d_M
    # and markedly less conservative on this benchmark (measured: jensen 17, wirtinger 20)
    assert rw.d_M >= rj.d_M + 3
    assert rj.certificate.certified and rw.certificate.certified
    assert rj.certificate.verification.necessary_ok
    # maximality: the value just above was tested and not certified
    assert rj.tried.get(rj.d_M + 1) is False


def test_all_criteria_search_with_hint_gives_the_plain_results():
    # max_certified_dM_all (what `wncs certify` runs): Jensen first, its d_M the Wirtinger
    # search's start, the answer bracketed by the constant-delay scan; a search order only:
    # the same maximal d_M as each criterion's plain search (EX1: 17 and 20), with fewer SDPs
    both = analysis.max_certified_dM_all(EX1_A, EX1_AD, 2, ("wirtinger", "jensen"), d_cap=200)
    assert list(both) == ["wirtinger", "jensen"]
    assert both["jensen"].d_M == 17 and both["wirtinger"].d_M == 20
    plain = analysis.max_certified_dM(EX1_A, EX1_AD, 2, "wirtinger", d_cap=200)
    assert plain.d_M == 20 and len(both["wirtinger"].tried) < len(plain.tried)
    assert both["wirtinger"].tried[20] and both["wirtinger"].tried[21] is False
    assert both["wirtinger"].certificate.certified
    # a hint above the answer (not certified) costs one SDP and the search goes on below it
    high = analysis.max_certified_dM(EX1_A, EX1_AD, 2, "jensen", d_cap=200, start=30)
    assert high.d_M == 17 and high.tried[30] is False


def test_hint_taken_as_certifiable_is_never_claimed_unverified():
    # max_certified_dM_all takes Jensen's d_M as certifiable by Wirtinger (no SDP at the hint):
    # the hint is not in `tried` unless solved, the answer is the plain search's; a hint taken
    # as certifiable that is not (here 22 > 20) is solved when the search ends on it, fails,
    # and the search restarts below it: the same verified d_M
    both = analysis.max_certified_dM_all(EX1_A, EX1_AD, 2, d_cap=200)
    assert both["wirtinger"].d_M == 20 and 17 not in both["wirtinger"].tried
    wrong = analysis.max_certified_dM(EX1_A, EX1_AD, 2, "wirtinger", d_cap=200, start=22,
                                      start_certifiable=True)
    assert wrong.d_M == 20 and wrong.tried[22] is False and wrong.tried[20] is True
    assert wrong.certificate.certified and wrong.certificate.d_M == 20


def test_verdict_first_then_polish_is_the_full_analysis_bit_for_bit():
    # a bisection step needs a verdict only: analyze(resume=...) returns at the first verified
    # pass; the returned resume function runs the remaining passes, and the certificate it gives
    # is the full analysis's (paper plant, LQR gain, wirtinger [5, 25]: pass 0 verifies with
    # t = 1.5e-7, the Jacobi re-solve raises it to 6.7e-6)
    from wncs_design.lti.servo import lqr_F0
    from wncs_design.spec.loader import default_spec_path, load_spec

    spec = load_spec(default_spec_path())
    pl = spec.plant.build()
    A, A_d = pl.Ad, pl.Bd @ lqr_F0(pl.Ad, pl.Bd, spec.design.Q, spec.design.R)
    full = analysis.analyze(A, A_d, 5, 25, "wirtinger")
    more: list = []
    quick = analysis.analyze(A, A_d, 5, 25, "wirtinger", resume=more)
    assert quick.certified and len(quick.attempts) == 1 and len(more) == 1
    polished = more[0]()
    assert polished.certified and len(polished.attempts) == len(full.attempts) > 1
    assert polished.t == full.t and polished.margin == full.margin > quick.margin
    for k in full.values:
        assert polished.values[k].tobytes() == full.values[k].tobytes(), k


def test_scalar_wirtinger_not_below_jensen():
    # |a| + |b| < 1: stable for every delay sequence, yet neither functional proves it for
    # long ranges (the d12^2 R2 weight on y must be dominated; no S-term at x[k-d(k)]).
    # Measured: jensen 4, wirtinger 6 for d_m = 1. Asserted: both certify a range, Wirtinger
    # at least as far as Jensen.
    A = np.array([[0.5]])
    A_d = np.array([[0.3]])
    rj = analysis.max_certified_dM(A, A_d, 1, "jensen", d_cap=30)
    rw = analysis.max_certified_dM(A, A_d, 1, "wirtinger", d_cap=30, start=rj.d_M)
    assert rj.d_M is not None and rw.d_M is not None
    assert rw.d_M >= rj.d_M


def test_constant_delay_bound_caps_certificate():
    # x[k+1] = x[k] - 0.25 x[k-d]: stable for constant d up to a finite bound only
    A = np.array([[1.0]])
    A_d = np.array([[-0.25]])
    cmax = verify.constant_delay_max_stable(A, A_d, 0, 100)
    assert 0 < cmax < 100
    assert verify.constant_delay_max_stable(A, A_d, 0, 100) == cmax
    for crit in criteria.CRITERIA:
        r = analysis.max_certified_dM(A, A_d, 0, crit, d_cap=100)
        assert r.d_M is not None and r.d_M <= cmax
        assert r.constant_delay_max_stable == cmax


def test_tampered_certificate_is_rejected():
    c = analysis.analyze(EX1_A, EX1_AD, 2, 8, "wirtinger")
    assert c.certified
    Az, Adz = scaling.to_balanced(EX1_A, EX1_AD, c.scales)
    bs = c.block_scales
    assert bs is not None and c.verification.equilibrated
    good = verify.verify_certificate("wirtinger", Az, Adz, 2, 8, c.values, block_scales=bs)
    assert good.ok and good.margin > 0
    bad = dict(c.values)
    bad["P"] = -bad["P"]
    v = verify.verify_certificate("wirtinger", Az, Adz, 2, 8, bad, block_scales=bs)
    assert not v.ok and v.min_slack < 0
    # a certificate for a range that is not constant-delay stable fails the necessary check
    v2 = verify.verify_certificate("wirtinger", Az, 3.0 * Adz, 2, 8, c.values, block_scales=bs)
    assert not v2.ok


def test_balancing_is_exact_power_of_two():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4)) * np.array([1e-3, 1, 1e2, 10])[None, :]
    A_d = rng.normal(size=(4, 4))
    s = scaling.balancing_scales(A, A_d)
    assert np.all(np.log2(s) == np.round(np.log2(s)))
    Az, Adz = scaling.to_balanced(A, A_d, s)
    # exact: undoing the scaling gives back the same bits
    np.testing.assert_array_equal(s[:, None] * Az / s[None, :], A)


def test_numpy_balancing_matches_lapack_gebal():
    # scaling.gebal_scales (numpy, so that `wncs certify` does not import scipy.linalg) against
    # LAPACK's dgebal through scipy, bit for bit: random nonnegative matrices over 24 binades
    # with zeros (padded by 1e-300 as balancing_scales does), and the paper plant's alpha F0
    from scipy.linalg import matrix_balance

    from wncs_design.lti.servo import lqr_F0
    from wncs_design.spec.loader import default_spec_path, load_spec

    rng = np.random.default_rng(21)
    for _ in range(500):
        n = int(rng.integers(2, 9))
        M = (np.abs(rng.normal(size=(n, n))) * np.exp2(rng.integers(-12, 12, (n, n)))
             * (rng.random((n, n)) < 0.7)) + 1e-300
        _, (s, _) = matrix_balance(M, permute=False, separate=True)
        np.testing.assert_array_equal(scaling.gebal_scales(M), s)
    spec = load_spec(default_spec_path())
    p = spec.plant.build()
    F = lqr_F0(p.Ad, p.Bd, spec.design.Q, spec.design.R)
    for a in np.arange(0.05, 1.3, 0.05):
        M = np.abs(p.Ad - np.eye(4)) + np.abs(p.Bd @ (a * F)) + 1e-300
        _, (s, _) = matrix_balance(M, permute=False, separate=True)
        np.testing.assert_array_equal(scaling.gebal_scales(M), s)


def test_solver_claim_without_verification_is_not_certified(monkeypatch):
    # the solver's word is evidence only: the backend's solve returns status "optimal", a clear
    # t > 0, and matrices perturbed slightly (P shifted so that its smallest eigenvalue is
    # -1e-4 of its largest: no longer a Lyapunov matrix); the numpy verification must refuse
    clean = analysis.analyze(EX1_A, EX1_AD, 2, 20, "wirtinger", solvers=("CLARABEL",))
    assert clean.certified          # control: the same problem certifies without tampering
    real = analysis.CertProblem.solve
    claims = []

    def tampered(self, solver):
        status, t, vals = real(self, solver)
        if vals:
            lam = np.linalg.eigvalsh(vals["P"])
            vals["P"] = vals["P"] - (lam[0] + 1e-4 * lam[-1]) * np.eye(vals["P"].shape[0])
            status, t = "optimal", abs(t) + 1e-3
        claims.append((status, t))
        return status, t, vals

    monkeypatch.setattr(analysis.CertProblem, "solve", tampered)
    c = analysis.analyze(EX1_A, EX1_AD, 2, 20, "wirtinger", solvers=("CLARABEL",))
    assert claims and all(st == "optimal" and t > 0 for st, t in claims)
    assert not c.certified and not c.verification.ok
    assert c.status == "optimal" and c.t > 0
    r = analysis.max_certified_dM(EX1_A, EX1_AD, 2, "wirtinger", d_cap=30,
                                  solvers=("CLARABEL",))
    assert r.d_M is None and r.certificate is None


def test_structured_constant_delay_radius_matches_dense():
    # delay-line realization (rank r of A_d) and rank-one polynomial against dense eigenvalues
    # of the n(d+1) lifted matrix, over random systems, ranks and delays
    rng = np.random.default_rng(11)
    for trial in range(40):
        n = int(rng.integers(1, 5))
        r = int(rng.integers(1, n + 1))
        A = rng.normal(size=(n, n)) * 0.6 / np.sqrt(n)
        A_d = rng.normal(size=(n, r)) @ rng.normal(size=(r, n)) * 0.3 / n
        sc = verify.ConstantDelayScan(A, A_d)
        assert sc.rank == r
        for d in (0, 1, 2, 5, int(rng.integers(3, 40))):
            dense = verify.constant_delay_radius(A, A_d, d)
            assert abs(sc.radius(d) - dense) < 1e-8 * max(1.0, dense), (trial, n, r, d)
    # the shared cache: one object per system, each delay computed once
    s1 = verify.constant_delay_scan(EX1_A, EX1_AD)
    assert verify.constant_delay_scan(EX1_A.copy(), EX1_AD.copy()) is s1
    s1.radius(7)
    assert 7 in s1.radii


def test_search_scans_only_what_it_needs():
    # EX1 is stable for every constant delay (rho -> 1 from below): the search must not scan
    # to the cap, and says so (constant_delay_scanned_to)
    r = analysis.max_certified_dM(EX1_A, EX1_AD, 2, "jensen", d_cap=200)
    assert r.d_M == 17
    assert r.constant_delay_scanned_to < 60
    assert r.constant_delay_max_stable == r.constant_delay_scanned_to


def test_constant_delay_poly_matches_lifted():
    rng = np.random.default_rng(4)
    A = np.eye(3) + 0.05 * rng.normal(size=(3, 3))
    b = rng.normal(size=(3, 1))
    f = 0.05 * rng.normal(size=(1, 3))
    for d in (0, 1, 4, 12):
        assert abs(verify.constant_delay_radius_poly(A, b @ f, d)
                   - verify.constant_delay_radius(A, b @ f, d)) < 1e-7


# ------------------------------------------------------------------ the paper plant (slow)
@pytest.mark.slow
def test_paper_plant_lqr_gain_certified_to_25():
    from wncs_design.lti.servo import lqr_F0
    from wncs_design.spec.loader import default_spec_path, load_spec

    spec = load_spec(default_spec_path())
    p = spec.plant.build()
    F0 = lqr_F0(p.Ad, p.Bd, np.diag([10.0, 1, 10, 1]), np.array([[1000.0]]))
    c = analysis.analyze(p.Ad, p.Bd @ F0, 5, 25, "wirtinger")  # issue 3: [5, 25]
    assert c.certified and c.verification.necessary_ok
    # equilibrated SDP: an accurate solve, and a relative margin (measured 1.2e-6; the former
    # plain form gave 2.5e-8 with "optimal_inaccurate") well above the 1e-9 + rounding required
    assert c.status == "optimal" and c.verification.equilibrated
    assert c.margin > 1e-7
    # constant delays: stable up to 28, unstable at 29 (issue 3)
    assert verify.constant_delay_max_stable(p.Ad, p.Bd @ F0, 5, 60) == 28


def test_static_gain_stable_for_constant_delays_past_40():
    """Measured counterpoint to issue 3's "no static feedback stabilises constant delays >= 40":
    this F0 (found by minimizing the worst constant-delay spectral radius over d in [5, 38],
    Nelder-Mead) keeps every constant delay in [5, 42] stable on the spec plant (lifted
    eigenvalues). It is NOT certified for time-varying delays (see the issue-3 report)."""
    from wncs_design.spec.loader import default_spec_path, load_spec

    p = load_spec(default_spec_path()).plant.build()
    F0 = np.array([[1.32778815, 0.2553921, 1.43396189, 0.48729858]])
    assert verify.constant_delay_max_stable(p.Ad, p.Bd @ F0, 5, 60) == 42
    # radius at 42 is 0.99897: the 1e-3 distance to 1 is far above eigenvalue round-off
    assert verify.constant_delay_radius(p.Ad, p.Bd @ F0, 42) < 0.9995


# ------------------------------------------------------------------ equilibrated SDP, synthesis
def test_equilibrated_margin_negative_when_infeasible():
    # the trace normalization excludes v = 0: beyond the certified range t* is clearly < 0
    # (with the former "<= I" normalization t* -> 0 there and carried no information)
    c = analysis.analyze(EX1_A, EX1_AD, 2, 40, "jensen", check_necessary=False)
    assert not c.certified
    assert c.t < -1e-6 and c.status == "optimal"


def test_margin_gradient_matches_finite_differences():
    # dt*/dF from the SDP duals (envelope theorem) against central differences of t*;
    # EX1 written as A_d = B F with B = I, at a range near its Jensen limit
    from wncs_design.design import synthesis

    B = np.eye(2)
    F = EX1_AD.copy()
    t, g, vals, st = synthesis.margin_and_gradient("jensen", EX1_A, B, F, 2, 14)
    assert st == "optimal" and np.isfinite(t)
    for idx in ((0, 0), (1, 0)):
        h = 1e-4
        Fp, Fm = F.copy(), F.copy()
        Fp[idx] += h
        Fm[idx] -= h
        tp = synthesis.margin_and_gradient("jensen", EX1_A, B, Fp, 2, 14)[0]
        tm = synthesis.margin_and_gradient("jensen", EX1_A, B, Fm, 2, 14)[0]
        fd = (tp - tm) / (2 * h)
        # t* is piecewise smooth; 10 % + 1e-6 absorbs solver tolerance (1e-8 on t over 2e-4)
        assert abs(g[idx] - fd) <= 0.1 * abs(fd) + 1e-4, (idx, g[idx], fd)


def test_ex1_wirtinger_table_regression():
    """EX1, d_m = 2 and 10: the Wirtinger d_M measured with the equilibrated SDP (20, 23, both
    Clarabel "optimal"), kept as floors so a numerics change cannot silently lose range; the
    constant-delay bound is the independent ceiling. (The published table of Seuret et al.
    2015 could not be retrieved here; the previous author recalled 20 and 23 for these d_m.)"""
    for d_m, floor in ((2, 20), (10, 23)):
        r = analysis.max_certified_dM(EX1_A, EX1_AD, d_m, "wirtinger", d_cap=60, start=floor)
        assert r.d_M is not None and floor <= r.d_M <= r.constant_delay_max_stable
        assert r.certificate.status == "optimal" and r.certificate.margin > 1e-7


def test_nelder_mead_improvement_is_verified_afresh():
    # sampled double integrator with a gentle LQR gain: certified (Jensen) for d in [1, 21],
    # constant delays stable to 22; smaller gains tolerate longer delays, so the margin-driven
    # search must raise the certified d_M, and every gain it reports must verify from scratch
    from wncs_design.design import synthesis

    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    F = synthesis.lqr_gain(A, B, np.eye(2), np.array([[100.0]]))
    r0 = analysis.max_certified_dM(A, B @ F, 1, "jensen", d_cap=40)
    assert r0.d_M == 21  # measured; the constant-delay bound 22 caps it from above
    F2, D, hist = synthesis.improve_nelder_mead(A, B, F, 1, r0.d_M, "jensen", max_evals=60)
    assert D > r0.d_M and 0 < len(hist) <= 60        # the budget is a count of margin SDPs
    c = analysis.analyze(A, B @ F2, 1, D, "jensen")
    assert c.certified and c.verification.necessary_ok and c.status == "optimal"


def test_quadratic_maps_exact():
    # the blocks are quadratic in A_d = B F: the interpolated maps equal a direct rebuild
    # (1e-13 relative: sums of a few float64 products)
    from wncs_design.design import synthesis

    rng = np.random.default_rng(5)
    A = np.eye(3) + 0.05 * rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 1))
    F = rng.normal(size=(1, 3))
    qm = synthesis.QuadraticMaps("wirtinger", A, B, F, 2, 9)
    F2 = F * np.exp(0.5 * rng.normal(size=F.shape))
    _, M = qm(F2)
    _, E = analysis.linear_maps("wirtinger", A, B @ F2, 2, 9)
    for b in E:
        assert np.abs(M[b][1] - E[b][1]).max() <= 1e-13 * np.abs(E[b][1]).max()


@pytest.mark.slow
def test_paper_plant_synthesised_gain_certified_to_34():
    """The gain found by the Nelder-Mead synthesis on the paper plant (from the LQR gain,
    certified to 25: 29 after ~510 s, then continued to 34 in ~420 s; benchmarks/bench_lmi.py
    --synth) is certified for d in [5, 34] by the augmented Wirtinger criterion, beyond the
    issue's goal of 30; constant delays are stable up to 36 (radius at 37 >= 1)."""
    from wncs_design.spec.loader import default_spec_path, load_spec

    p = load_spec(default_spec_path()).plant.build()
    F0 = np.array([[1.0758405734715384, 0.21080393993832527, 1.3524800588249544,
                    0.4207820031922791]])
    c = analysis.analyze(p.Ad, p.Bd @ F0, 5, 34, "wirtinger")
    assert c.certified and c.verification.necessary_ok and c.status == "optimal"
    assert c.margin > 1e-7  # measured 2.1e-6 (relative, equilibrated blocks)
    assert verify.constant_delay_max_stable(p.Ad, p.Bd @ F0, 5, 60) == 36


def test_from_top_and_known_give_the_bisection_result():
    # galloping down from the constant-delay bound and starting from a known certificate are
    # search orders only: the maximal certified d_M is the plain bisection's (Jensen: cheap SDPs)
    from wncs_design.design import synthesis

    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    F = synthesis.lqr_gain(A, B, np.eye(2), np.array([[100.0]]))
    plain = analysis.max_certified_dM(A, B @ F, 1, "jensen", d_cap=40)
    top = analysis.max_certified_dM(A, B @ F, 1, "jensen", d_cap=40, from_top=True)
    assert plain.d_M == top.d_M == 21
    assert max(top.tried) == top.constant_delay_max_stable == 22   # started at the bound
    assert len(top.tried) < len(plain.tried)
    c = analysis.analyze(A, B @ F, 1, 15, "jensen")
    known = analysis.max_certified_dM(A, B @ F, 1, "jensen", d_cap=40, known=c)
    assert known.d_M == 21 and 15 in known.tried and min(known.tried) == 15
    assert known.certificate.certified and known.certificate.verification.necessary_ok
    # a certificate of another criterion is not taken as known: the same search as without it
    other = analysis.max_certified_dM(A, B @ F, 1, "wirtinger", d_cap=40, known=c)
    plain_w = analysis.max_certified_dM(A, B @ F, 1, "wirtinger", d_cap=40)
    assert other.tried == plain_w.tried and other.d_M == plain_w.d_M


def test_scale_search_prunes_by_bound_and_guard():
    # the double integrator again: smaller gains tolerate more delay; the search must raise the
    # certified d_M, test only gains whose constant-delay bound beats the best, and honour the
    # time-constant guard (nothing slower than allowed is ever analyzed or returned)
    from wncs_design.design import synthesis

    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    F = synthesis.lqr_gain(A, B, np.eye(2), np.array([[100.0]]))
    tc0 = synthesis.nominal_time_constant(A, B, F)
    Fb, D, rows, res = synthesis.scale_search(A, B, F, 1, 21, "jensen",
                                              alphas=(1.0, 0.8, 0.6, 0.4), d_cap=80,
                                              max_time_constant=3 * tc0)
    assert D > 21 and res is not None and res.d_M == D and res.certificate.certified
    a = next(r.alpha for r in rows if r.d_M == D)
    np.testing.assert_allclose(Fb, a * F)
    assert synthesis.nominal_time_constant(A, B, Fb) <= 3 * tc0
    for r in rows:
        if r.time_constant > 3 * tc0:
            assert not r.tested and r.d_M is None          # the guard excluded it
        if r.tested:
            assert r.constant_delay_max_stable > 21         # pruned by the bound otherwise
    # a guard tighter than every scaled gain but alpha = 1 leaves the input gain unchanged
    Fs, Ds, rows2, res2 = synthesis.scale_search(A, B, F, 1, 21, "jensen", alphas=(1.0, 0.6),
                                                 d_cap=80, max_time_constant=1.01 * tc0)
    assert Ds == 21 and res2 is None and Fs is F


@pytest.mark.slow
def test_paper_plant_scale_search_certifies_34():
    # issue 3's goal d_M >= 30: 0.625 x the spec's LQR gain (delay-free time constant 0.91 s,
    # within the default guard of 5 x the LQR gain's 0.22 s) is certified for d in [5, 34]
    from wncs_design.design import synthesis
    from wncs_design.spec.loader import default_spec_path, load_spec

    spec = load_spec(default_spec_path())
    p = spec.plant.build()
    F = synthesis.lqr_gain(p.Ad, p.Bd, spec.design.Q, spec.design.R)
    tc = synthesis.nominal_time_constant(p.Ad, p.Bd, F)
    assert tc * p.h == pytest.approx(0.2226, abs=1e-4)
    Fb, D, rows, res = synthesis.scale_search(p.Ad, p.Bd, F, 5, 25, "wirtinger",
                                              alphas=(1.0, 0.65, 0.625, 0.6),
                                              max_time_constant=5 * tc)
    assert D == 34 and res.certificate.status == "optimal" and res.certificate.margin > 1e-7
    np.testing.assert_allclose(Fb, 0.625 * F)
    excluded = next(r for r in rows if r.alpha == 0.6)
    assert excluded.time_constant > 5 * tc and not excluded.tested


def test_screen_margin_ranks_but_does_not_certify():
    # the scan's one-solve score: positive inside the certified range, negative past the
    # constant-delay bound (no LKF exists there), and it agrees with analyze's margin sign
    from wncs_design.design import synthesis

    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    F = synthesis.lqr_gain(A, B, np.eye(2), np.array([[100.0]]))
    inside = analysis.screen_margin(A, B @ F, 1, 15, "jensen")
    past = analysis.screen_margin(A, B @ F, 1, 23, "jensen")
    assert inside > 0 > past
    assert analysis.analyze(A, B @ F, 1, 15, "jensen").certified

"""Tests of wncs_design.lmi.multidelay: the several-delay criterion and its numpy check.

Single-delay reduction: with one delay and C_1 = I the blocks are those of ``criteria.blocks``
(compared entry by entry) and the maximal certified d_M on the 2-state benchmark
(EX1 of tests/test_lmi.py, d_m = 2) is today's: Jensen 17, Wirtinger 20.
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.lmi import criteria
from wncs_design.lmi import multidelay as md

EX1_A = np.array([[0.8, 0.0], [0.05, 0.9]])
EX1_AD = np.array([[-0.1, 0.0], [-0.2, -0.1]])


def _single(A, A_d, lo, hi):
    return md.MultiDelaySystem(A, (md.Delay(A_d, np.eye(A.shape[0]), lo, hi, "x"),))


@pytest.mark.parametrize("crit", ["jensen", "wirtinger"])
@pytest.mark.parametrize("lo,hi", [(0, 5), (1, 5), (2, 7), (3, 4)])
def test_single_delay_blocks_equal_criteria(crit, lo, hi):
    rng = np.random.default_rng(lo * 10 + hi)
    specs = criteria.variables(crit, 2, lo)
    V = {v.name: rng.normal(size=v.shape) for v in specs}
    for v in specs:
        if v.symmetric:
            V[v.name] = V[v.name] + V[v.name].T
    Vm = {(k if k == "P" else f"{k}_0"): M for k, M in V.items()}
    bk = criteria.NumpyBackend()
    b1 = criteria.blocks(crit, EX1_A, EX1_AD, lo, hi, V, bk)
    b2 = md.blocks(crit, _single(EX1_A, EX1_AD, lo, hi), Vm, bk)
    pairs = ([("-Phi", "-Phi")] if crit == "jensen" else
             [("-Phi(d=d_m)", f"-Phi(tau={lo})"), ("-Phi(d=d_M)", f"-Phi(tau={hi})")])
    pairs.append(("RCC>=0", "RCC_0>=0"))
    for a, b in pairs:
        np.testing.assert_allclose(b2[b], b1[a], rtol=0, atol=1e-12)
    assert sorted(k for k in b2 if k.startswith("-Phi")) == sorted(p[1] for p in pairs[:-1])


@pytest.mark.parametrize("crit,expected", [("jensen", 17), ("wirtinger", 20)])
def test_single_delay_reduction_benchmark_dM(crit, expected):
    # check just around the expected value (monotone in d_M): certified at d_M, not at d_M + 1
    for hi, ok in ((expected, True), (expected + 1, False)):
        c = md.analyze(_single(EX1_A, EX1_AD, 2, hi), crit)
        assert c.certified is ok, (hi, c.margin, c.status)
    c = md.analyze(_single(EX1_A, EX1_AD, 2, expected - 4), crit)
    assert c.certified and c.margin > 0


def test_two_delays_and_tampering():
    # x[k+1] = A x + b1 c1 x[k - t1] + b2 c2 x[k - t2]: scalar channels, different bands
    A = np.array([[0.9, 0.1], [0.0, 0.8]])
    d1 = md.Delay(np.array([[0.0], [-0.05]]), np.array([[1.0, 0.0]]), 1, 4, "a")
    d2 = md.Delay(np.array([[-0.05], [0.0]]), np.array([[0.0, 1.0]]), 2, 6, "b")
    sys = md.MultiDelaySystem(A, (d1, d2))
    assert len(md.vertices(sys)) == 4
    c = md.analyze(sys, "wirtinger")
    assert c.certified and c.necessary_ok and c.vertex_max_radius < 1
    again = md.verify_multidelay("wirtinger", sys, c.values, c.block_scales, c.sz, c.sv)
    assert again.certified and abs(again.margin - c.margin) < 1e-12
    bad = dict(c.values)
    bad["P"] = -bad["P"]
    assert not md.verify_multidelay("wirtinger", sys, bad, c.block_scales, c.sz, c.sv).certified
    # the same matrices do not certify a system with a stronger delayed feedback
    strong = md.MultiDelaySystem(A, (md.Delay(20 * d1.B, d1.C, 1, 4), d2))
    assert not md.verify_multidelay("wirtinger", strong, c.values, c.block_scales, c.sz,
                                    c.sv).certified


def test_unstable_corner_is_never_certified():
    # constant delay 12 destabilises x[k+1] = x[k] - 0.25 x[k - d] (cf. test_lmi): no
    # certificate may cover it, whatever the solver says
    sys = md.MultiDelaySystem(np.array([[1.0]]), (md.Delay(np.array([[-0.25]]),
                                                             np.array([[1.0]]), 0, 12),))
    c = md.analyze(sys, "jensen")
    assert not c.certified and not c.necessary_ok


def _two_delays():
    A = np.array([[0.9, 0.1], [0.0, 0.8]])
    d1 = md.Delay(np.array([[0.0], [-0.05]]), np.array([[1.0, 0.0]]), 1, 4, "a")
    d2 = md.Delay(np.array([[-0.05], [0.0]]), np.array([[0.0, 1.0]]), 2, 6, "b")
    d3 = md.Delay(np.array([[0.02], [0.01]]), np.array([[0.5, 0.5]]), 0, 3, "c")
    return md.MultiDelaySystem(A, (d1, d2, d3))


def test_robust_block_bounds_every_vertex_block():
    # Young's inequality, as robust_blocks uses it: with the robust block [[Xr, B], [B', Lam]],
    # every vertex block -Phi(tau) >= Xr - B Lam^-1 B' for ANY matrices and lam > 0 (this
    # fails if the affine decomposition of Phi(tau) about the box's middle is wrong)
    sys = _two_delays()
    bk = criteria.NumpyBackend()
    rng = np.random.default_rng(7)
    specs = md.robust_variables("wirtinger", sys)
    for _ in range(3):
        V = {v.name: rng.normal(size=v.shape) for v in specs}
        V = {k: (M + M.T if v.symmetric else M) for (k, M), v in zip(V.items(), specs, strict=True)}
        for k in V:
            if k.startswith("lam_"):
                V[k] = np.abs(V[k]) + 0.1
        Rb = md.robust_blocks("wirtinger", sys, V, bk)["-Phi(robust)"]
        N = Rb.shape[0] - 3
        S = Rb[:N, :N] - Rb[:N, N:] @ np.linalg.solve(Rb[N:, N:], Rb[N:, :N])
        vb = md.blocks("wirtinger", sys, {k: v for k, v in V.items() if not k.startswith("lam")},
                       bk)
        phis = [M for k, M in vb.items() if k.startswith("-Phi(tau=")]
        assert len(phis) == 8
        for M in phis:
            gap = np.linalg.eigvalsh(M - S).min()
            assert gap >= -1e-9 * np.abs(M).max(), gap
            # exactly: -Phi(tau) - S = sum_j (sqrt(lam_j) a_j - delta_j b_j / sqrt(lam_j))(..)',
            # of rank <= 3 (one per varying delay)
            ev = np.linalg.eigvalsh(M - S)
            assert (ev > 1e-9 * np.abs(ev).max()).sum() <= 3


@pytest.mark.parametrize("mode", ["robust", "exact"])
def test_robust_and_exact_modes_certify_and_verify_the_vertices(mode):
    sys = _two_delays()
    c = md.analyze(sys, "wirtinger", mode=mode)
    assert c.certified and c.margin > 0 and ("robust" in c.status) == (mode == "robust")
    # what is stored re-checks on the vertex blocks, with no solver
    again = md.verify_multidelay("wirtinger", sys, c.values, c.block_scales, c.sz, c.sv)
    assert again.certified and not any(k.startswith("lam_") for k in c.values)
    with pytest.raises(ValueError, match="mode"):
        md.analyze(sys, "wirtinger", mode="fast")


@pytest.mark.parametrize("crit, robust", [("jensen", False), ("wirtinger_fixed", False),
                                          ("wirtinger", False), ("wirtinger", True)])
def test_batched_linear_maps_are_the_per_basis_maps_bit_for_bit(crit, robust):
    """The SDP's coefficient matrices, built in one batched evaluation (criteria.BatchBackend),
    equal those of one numpy evaluation per basis matrix: three delays (lo 0, 1 and 2; a
    two-row signal), vertex and robust blocks."""
    from wncs_design.lmi.analysis import linear_maps_batched, linear_maps_of

    rng = np.random.default_rng(0)
    nz = 7
    sys = md.MultiDelaySystem(0.3 * rng.standard_normal((nz, nz)), tuple(
        md.Delay(rng.standard_normal((nz, r)), rng.standard_normal((r, nz)), lo, hi, nm)
        for r, lo, hi, nm in ((1, 1, 4, "a"), (1, 2, 5, "b"), (2, 0, 3, "c"))))
    f = md.robust_blocks if robust else md.blocks
    specs = (md.robust_variables if robust else md.variables)(crit, sys)
    bk = criteria.NumpyBackend()
    i1, m1 = linear_maps_of(specs, lambda V: f(crit, sys, V, bk))
    i2, m2 = linear_maps_batched(specs, lambda V, b: f(crit, sys, V, b))
    assert i1 == i2 and list(m1) == list(m2)
    for k in m1:
        assert m1[k][0] == m2[k][0] and np.array_equal(m1[k][1], m2[k][1]), k


def test_buffered_matrix_has_the_lifted_matrix_spectral_radius():
    """The corner radius (necessary condition) on the buffered realization against the dense
    eigenvalues of the whole-state lifted matrix: several delays, a two-row signal, zero delay,
    random systems on both sides of radius 1."""
    rng = np.random.default_rng(4)
    radii = []
    nz = 6
    for trial in range(12):
        sys = md.MultiDelaySystem(rng.uniform(0.1, 0.5) * rng.standard_normal((nz, nz)) / 2.5,
                                  tuple(md.Delay(0.12 * rng.standard_normal((nz, r)),
                                                 rng.standard_normal((r, nz)), 0, 9, nm)
                                        for r, nm in ((1, "a"), (2, "b"), (1, "c"))))
        taus = tuple(int(t) for t in rng.integers(0, 10, 3))
        if trial == 0:
            taus = (0, 0, 0)
        full = float(np.abs(np.linalg.eigvals(md.lifted_matrix(sys, taus))).max())
        small = md.buffered_matrix(sys, taus)
        assert small.shape[0] == nz + 1 * taus[0] + 2 * taus[1] + 1 * taus[2]
        rho = float(np.abs(np.linalg.eigvals(small)).max())
        assert rho == pytest.approx(full, rel=1e-9, abs=1e-12), (taus, rho, full)
        md._RADIUS.clear()
        assert md.corner_radius(sys, taus) == rho
        radii.append(rho)
    assert min(radii) < 0.95 and max(radii) > 1.0

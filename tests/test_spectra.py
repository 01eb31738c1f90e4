"""Tests of wncs_design.lti.spectra: Phi (15), Phi' (41), dense vs structured spectral radii.

Reference values: Section V-E of the paper (rho(Phi(30)) = 1.0077, rho(Phi(50)) = 1.017,
rho(Phi'(30, 16)) = 0.9986, rho(Phi'(50, 23)) = 1.0081), gains of Section V-B, plant (33)-(35).
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design._util.executor import single_threaded_blas
from wncs_design.errors import InputError
from wncs_design.lti import spectra
from wncs_design.lti.plant import pendulum_manipulator_AB, zoh

# Section V-B gains, as printed.
F0 = np.array([[1.9624, 0.3927, 2.4459, 0.7679]])
F1 = np.array([[-53.643, -10.832, -92.426, -22.881]])
G = np.array([[-0.002]])
C_TRACK = np.array([[0.0, 0.0, 1.0, 0.0]])
# (35) as printed (4 decimals).
AD_PRINTED = np.array(
    [[1.0003, 0.0050, 0.0091, 0.0009], [0.1238, 1.0003, 3.5527, 0.3547],
     [0, 0, 0.9957, 0.0046], [0, 0, -1.6559, 0.8347]]
)
BD_PRINTED = np.array([[-0.0091], [-3.5527], [0.0043], [1.6559]])


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Dense eigvals of ~400-square matrices: multithreaded OpenBLAS on the shared 2-core
    machine was measured 20x slower than one thread."""
    with single_threaded_blas():
        yield


@pytest.fixture(scope="module")
def plant(paper_plant):
    """(Ad, Bd): exact ZOH (h = 5 ms) of (33)-(34) with specs/pendulum_manipulator.yaml's
    parameters (J1 = 6.6008e-3, g = 9.80665: they reproduce (35) and the printed F1 by (11))."""
    return paper_plant.Ad, paper_plant.Bd


@pytest.fixture(scope="module")
def plant_contract():
    """(Ad, Bd) from the contract's parameter set (J1 = 6.601e-3, g = 9.81)."""
    A, B = pendulum_manipulator_AB(0.224, 0.297, 6.601e-3, 0.0, 0.85, 35.18, 361.7, 361.7)
    return zoh(A, B, 0.005)


def _printed(x: float, printed: str) -> bool:
    """x rounds to the printed decimal string (half an ulp of the last printed digit)."""
    decimals = len(printed.split(".")[1])
    return abs(x - float(printed)) <= 0.5 * 10.0**-decimals


# --- the paper's four numbers, and the convention that reproduces them ---------------------

PAPER_RADII = [(30, None, "1.0077"), (50, None, "1.017"), (30, 16, "0.9986"), (50, 23, "1.0081")]


def _radius(Ad, Bd, F1_, d, H, method="structured"):
    if H is None:
        return spectra.rho_phi(Ad, Bd, F0, F1_, G, d, method=method)
    return spectra.rho_phi_pred(Ad, Bd, F0, F1_, G, d, H, method=method)


@pytest.mark.parametrize("d,H,printed", PAPER_RADII)
@pytest.mark.parametrize("method", ["structured", "dense"])
def test_paper_radii(plant, d, H, printed, method):
    """Section V-E with the printed gains, d including L, the exact (Ad, Bd) of the spec."""
    rho = _radius(*plant, F1, d, H, method)
    assert _printed(rho, printed), (d, H, rho, printed)


@pytest.mark.parametrize("d,H,printed", PAPER_RADII)
def test_paper_radii_with_F1_from_eq11(plant, d, H, printed):
    """F1 recomputed by (11) from the printed F0 reproduces them too (it matches the printed F1
    to its 5 digits with the spec's g = 9.80665)."""
    Ad, Bd = plant
    F1_11 = C_TRACK @ np.linalg.inv(Ad + Bd @ F0 - np.eye(4))
    np.testing.assert_allclose(F1_11, F1, atol=6e-4)  # the printed F1's last digit
    assert _printed(_radius(Ad, Bd, F1_11, d, H), printed)


@pytest.mark.parametrize("d,H,printed", PAPER_RADII)
def test_paper_radii_contract_parameters(plant_contract, d, H, printed):
    """The contract's parameter set (g = 9.81, J1 = 6.601e-3) with the printed F1 also rounds
    to the printed values (rho(Phi'(50, 23)) = 1.0081497, at the rounding edge)."""
    assert _printed(_radius(*plant_contract, F1, d, H), printed)


def test_paper_radii_six_decimals(plant):
    """The values this convention gives (reported); 1e-6 is the precision quoted."""
    got = [_radius(*plant, F1, d, H) for d, H, _ in PAPER_RADII]
    np.testing.assert_allclose(got, [1.007721, 1.017021, 0.998640, 1.008147], atol=1e-6)


def test_convention_evidence_alternatives_fail(plant, plant_contract):
    """Why d includes L and why the exact (Ad, Bd) are used: the alternatives miss the paper.

    - d excluding L (matrix delay d + 5): rho(Phi(35)) = 1.0121, not 1.0077; and
      rho(Phi'(35, 16)) = 1.0027 / rho(Phi'(35, 21)) = 0.9991, not 0.9986;
    - the 4-decimal printed (35): rho(Phi(30)) = 1.0075, not 1.0077;
    - contract parameters with F1 recomputed by (11) (g = 9.81 gives F1[3] = -22.873, not the
      printed -22.881): rho(Phi'(50, 23)) = 1.0081502, which rounds to 1.0082.
    """
    Ad, Bd = plant
    assert not _printed(spectra.rho_phi(Ad, Bd, F0, F1, G, 30 + 5), "1.0077")
    for H in (16, 16 + 5):
        assert not _printed(spectra.rho_phi_pred(Ad, Bd, F0, F1, G, 30 + 5, H), "0.9986")
    assert not _printed(spectra.rho_phi(AD_PRINTED, BD_PRINTED, F0, F1, G, 30), "1.0077")
    Ac, Bc = plant_contract
    F1_c = C_TRACK @ np.linalg.inv(Ac + Bc @ F0 - np.eye(4))  # eq. (11)
    assert not _printed(spectra.rho_phi_pred(Ac, Bc, F0, F1_c, G, 50, 23), "1.0081")


def test_dM_is_stable(plant):
    """Section V-B: d_M = 17 is the LMI tolerance, so Phi(17) must be Schur with G = -0.002."""
    Ad, Bd = plant
    assert spectra.rho_phi(Ad, Bd, F0, F1, G, 17) < 1.0


# --- structure of Phi and Phi' --------------------------------------------------------------

def _simulate_phi_step(Ad, Bd, F0, F1, G, d, X, Z):
    """One step of (12)-(13) written directly: X[j] = x[k-j], Z[j] = zeta[k-j]."""
    x1 = Ad @ X[0] + Bd @ F0 @ X[d] + Bd @ G @ Z[d]
    z1 = -F1 @ Bd @ F0 @ X[0] + Z[0] + F1 @ Bd @ F0 @ X[d] + F1 @ Bd @ G @ Z[d]
    return [x1] + X[:-1], [z1] + Z[:-1]


def _simulate_pred_step(Ad, Bd, F0, F1, G, d, H, X, Z):
    """One step of (39)-(40) written directly (with Bd G zeta[k-d], see phi_pred_terms)."""
    P = F0 @ np.linalg.matrix_power(Ad, H)
    x1 = (Ad + Bd @ F0) @ X[0] + Bd @ P @ X[d] - Bd @ P @ X[H] + Bd @ G @ Z[d]
    z1 = Z[0] + F1 @ Bd @ G @ Z[d] - F1 @ Bd @ P @ (X[H] - X[d])
    return [x1] + X[:-1], [z1] + Z[:-1]


def _random_system(rng, n, m, q):
    Ad = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    Bd = rng.standard_normal((n, m))
    F0 = -0.3 * rng.standard_normal((m, n))
    F1 = rng.standard_normal((q, n))
    G = 0.01 * rng.standard_normal((m, q))
    return Ad, Bd, F0, F1, G


@pytest.mark.parametrize("n,m,q,d,H", [(4, 1, 1, 7, 3), (3, 2, 2, 5, 0), (5, 2, 1, 6, 6),
                                       (2, 1, 2, 0, 0), (4, 3, 2, 4, 1)])
def test_matrices_match_recursions(n, m, q, d, H):
    """Phi xi and Phi' xi' equal one step of the paper's recursions, in the paper's ordering."""
    rng = np.random.default_rng(n * 100 + m * 10 + q + d)
    Ad, Bd, F0, F1, G = _random_system(rng, n, m, q)
    X = [rng.standard_normal((n, 1)) for _ in range(d + 1)]
    Z = [rng.standard_normal((q, 1)) for _ in range(d + 1)]
    xi = np.vstack(X + Z)
    for M, step in (
        (spectra.phi(Ad, Bd, F0, F1, G, d), _simulate_phi_step(Ad, Bd, F0, F1, G, d, X, Z)),
        (spectra.phi_pred(Ad, Bd, F0, F1, G, d, H),
         _simulate_pred_step(Ad, Bd, F0, F1, G, d, H, X, Z)),
    ):
        assert M.shape == ((d + 1) * (n + q),) * 2
        np.testing.assert_allclose(M @ xi, np.vstack(step[0] + step[1]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("d", [0, 1, 9, 30])
def test_phi_pred_H0_is_phi(plant, d):
    """With no prediction (H = 0), (39)-(40) reduce to (12)-(13): Phi'(d, 0) = Phi(d)."""
    Ad, Bd = plant
    np.testing.assert_allclose(
        spectra.phi_pred(Ad, Bd, F0, F1, G, d, 0), spectra.phi(Ad, Bd, F0, F1, G, d),
        rtol=0, atol=1e-14,
    )


def test_phi_zero_delay_spectrum(plant):
    """Phi(0) is block triangular: eig(Ad + Bd F0) and 1 + F1 Bd G."""
    Ad, Bd = plant
    ev = np.sort_complex(np.linalg.eigvals(spectra.phi(Ad, Bd, F0, F1, G, 0)))
    ref = np.sort_complex(np.r_[np.linalg.eigvals(Ad + Bd @ F0), 1 + (F1 @ Bd @ G).ravel()])
    np.testing.assert_allclose(ev, ref, atol=1e-12)


@pytest.mark.parametrize("n,m,q,d,H", [(4, 1, 1, 6, 3), (3, 2, 2, 5, 2), (4, 2, 1, 4, 4)])
def test_reduced_spectrum_is_nonzero_dense_spectrum(n, m, q, d, H):
    """The delay-line realisation has the dense spectrum minus (N - m) d zeros."""
    rng = np.random.default_rng(7 + d)
    Ad, Bd, F0, F1, G = _random_system(rng, n, m, q)
    t = spectra.phi_pred_terms(Ad, Bd, F0, F1, G, d, H)
    red = np.linalg.eigvals(spectra.reduced_matrix(t))
    den = np.linalg.eigvals(spectra.dense_matrix(t))
    assert spectra.reduced_matrix(t).shape[0] == n + q + m * d
    # The dense matrix has (N - m) d extra zero eigenvalues in Jordan chains, which geev returns
    # smeared to ~eps^(1/d) (< 0.01 for d <= 6); compare the eigenvalues away from zero.
    cut = 0.1
    assert np.sum(np.abs(den) < cut) == np.sum(np.abs(red) < cut) + (n + q - m) * d
    big_r = red[np.abs(red) >= cut]
    big_d = den[np.abs(den) >= cut]
    assert len(big_r) == len(big_d)
    # tolerance: simple eigenvalues of a small companion-like matrix, conditioned <~1e4
    dist = np.abs(big_r[:, None] - big_d[None, :]).min(axis=1)
    assert dist.max() < 1e-9


def test_many_horizons_nan_beyond_d(plant):
    Ad, Bd = plant
    r = spectra.rho_phi_pred_many(Ad, Bd, F0, F1, G, 3, [0, 2, 3, 4, 10])
    assert np.isnan(r[3:]).all() and np.isfinite(r[:3]).all()
    assert r[0] == pytest.approx(spectra.rho_phi(Ad, Bd, F0, F1, G, 3), abs=1e-14)


# --- structured vs dense agreement ----------------------------------------------------------
# Acceptance: agree to 1e-9 over d = 1..80, all H <= d. Fast tests: Phi at d = 1..40 and every
# 6th d beyond, Phi' at every (d, H) up to d = 20. Slow tests: Phi at every d = 1..80, Phi' at
# every d = 21..80 with 4 horizons each. The complete (d, H) grid costs minutes of dense eigvals
# on 2 cores; benchmarks/bench_spectra.py --agree runs it.
AGREE = 1e-9


def _phi_worst(Ad, Bd, ds) -> float:
    return max(
        abs(spectra.rho_phi(Ad, Bd, F0, F1, G, d)
            - spectra.rho_phi(Ad, Bd, F0, F1, G, d, method="dense"))
        for d in ds
    )


def test_structured_matches_dense_phi_sampled_d(plant):
    assert _phi_worst(*plant, list(range(1, 41)) + list(range(44, 81, 6))) < AGREE


@pytest.mark.slow
def test_structured_matches_dense_phi_all_d(plant):
    assert _phi_worst(*plant, range(1, 81)) < AGREE


def test_structured_matches_dense_pred_grid_to_20(plant):
    Ad, Bd = plant
    worst = 0.0
    for d in range(1, 21):
        for H in range(0, d + 1):
            a = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H)
            b = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H, method="dense")
            worst = max(worst, abs(a - b))
    assert worst < AGREE


@pytest.mark.slow
def test_structured_matches_dense_pred_large_d(plant):
    Ad, Bd = plant
    rng = np.random.default_rng(0)
    worst = 0.0
    for d in range(21, 81):
        for H in {0, d, int(rng.integers(1, d)), int(rng.integers(1, d))}:
            a = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H)
            b = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H, method="dense")
            worst = max(worst, abs(a - b))
    assert worst < AGREE


@pytest.mark.parametrize("m,q", [(2, 1), (2, 2), (1, 3)])
def test_structured_matches_dense_multi_input(m, q):
    rng = np.random.default_rng(m + 10 * q)
    Ad, Bd, F0, F1, G = _random_system(rng, 4, m, q)
    for d in (1, 4, 11):
        for H in (0, 1, d // 2, d):
            a = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H)
            b = spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H, method="dense")
            assert abs(a - b) < AGREE * max(1.0, b)
        # the sweep's row path (one work matrix per H) gives the same radii
        many = spectra.rho_phi_pred_many(Ad, Bd, F0, F1, G, d, range(d + 2))
        one = [spectra.rho_phi_pred(Ad, Bd, F0, F1, G, d, H) for H in range(d + 1)]
        np.testing.assert_allclose(many[:-1], one, rtol=0, atol=1e-12)
        assert np.isnan(many[-1])


# --- bad input ------------------------------------------------------------------------------

def test_bad_inputs(plant):
    Ad, Bd = plant
    with pytest.raises(InputError, match="horizon H"):
        spectra.phi_pred(Ad, Bd, F0, F1, G, 5, 6)
    with pytest.raises(InputError, match="delay d"):
        spectra.phi(Ad, Bd, F0, F1, G, -1)
    with pytest.raises(InputError, match="F0 must be"):
        spectra.phi(Ad, Bd, F0[:, :3], F1, G, 2)
    with pytest.raises(InputError, match="G must be"):
        spectra.phi(Ad, Bd, F0, F1, np.ones((2, 2)), 2)
    with pytest.raises(InputError, match="method"):
        spectra.rho_phi(Ad, Bd, F0, F1, G, 2, method="arnoldi")
    with pytest.raises(InputError, match="non-finite"):
        spectra.phi(Ad, Bd, F0 * np.nan, F1, G, 2)

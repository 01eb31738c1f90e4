"""Plant model: eq. (33)-(35), the ZOH discretization (5) and the delay-augmented model."""

import control
import numpy as np
import pytest
from conftest import PAPER_AD, PAPER_BD
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from wncs_design.lti.plant import delay_augmented, pendulum_manipulator_AB, zoh


def test_default_spec_reproduces_eq35_to_printed_decimals(paper_plant):
    # eq. (35) is printed to 4 decimals: every entry must round to the printed value
    assert np.abs(paper_plant.Ad - PAPER_AD).max() <= 0.5e-4
    assert np.abs(paper_plant.Bd - PAPER_BD).max() <= 0.5e-4
    assert paper_plant.h == 0.005 and paper_plant.L == 5


def test_table1_as_printed_does_not_reproduce_eq35():
    # the inconsistency the default spec resolves: l1 = 0.594 misses Ad[1,2] by ~1.4
    A, B = pendulum_manipulator_AB(0.224, 0.594, 6.6e-3, 0.0, 0.85, 35.18, 361.7, 361.7, 9.81)
    Ad, _ = zoh(A, B, 0.005)
    assert abs(Ad[1, 2] - PAPER_AD[1, 2]) > 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zoh_matches_control_c2d_and_integration(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    h = 0.05
    Ad, Bd = zoh(A, B, h)
    sysd = control.c2d(control.ss(A, B, np.eye(3), np.zeros((3, 2))), h, method="zoh")
    assert np.allclose(Ad, sysd.A, atol=1e-12) and np.allclose(Bd, sysd.B, atol=1e-12)
    # independent check: Bd = int_0^h e^{At} dt B by quadrature of the matrix ODE
    sol = solve_ivp(lambda t, _y: (expm(A * t) @ B).ravel(), (0, h), np.zeros(6), rtol=1e-11,
                    atol=1e-13)
    assert np.allclose(sol.y[:, -1].reshape(3, 2), Bd, atol=1e-9)


def test_physical_spec_with_other_numbers(tmp_path):
    from wncs_design.spec.loader import load_spec

    spec = tmp_path / "p.yaml"
    spec.write_text("""
plant:
  type: pendulum_manipulator
  h: 0.01
  L: 2
  params: {m1: 0.3, l1: 0.25, J1: 0.004, D: 0.001, L0: 0.5, a1: 20.0, a2: 150.0, b1: 140.0}
""")
    p = load_spec(spec).plant.build()
    beta = 0.004 + 0.3 * 0.25**2
    A = np.array([[0, 1, 0, 0],
                  [0.3 * 9.81 * 0.25 / beta, -0.001 / beta, 0.3 * 0.5 * 0.25 * 150 / beta,
                   0.3 * 0.5 * 0.25 * 20 / beta],
                  [0, 0, 0, 1], [0, 0, -150, -20]])
    B = np.array([[0], [-0.3 * 0.5 * 0.25 * 140 / beta], [0], [140]])
    M = expm(np.block([[A, B], [np.zeros((1, 5))]]) * 0.01)
    assert np.allclose(p.Ad, M[:4, :4], atol=1e-12) and np.allclose(p.Bd, M[:4, 4:], atol=1e-12)
    assert p.L == 2


def test_generic_state_space_spec(tmp_path):
    from wncs_design.spec.loader import load_spec

    spec = tmp_path / "ss.yaml"
    spec.write_text("""
plant:
  type: state_space
  domain: continuous
  h: 0.1
  L: 1
  A: [[0, 1], [2, -1]]
  B: [[0], [1]]
  C: [[1, 0]]
""")
    p = load_spec(spec).plant.build()
    sysd = control.c2d(control.ss([[0, 1], [2, -1]], [[0], [1]], [[1, 0]], [[0]]), 0.1)
    assert np.allclose(p.Ad, sysd.A, atol=1e-12) and np.allclose(p.Bd, sysd.B, atol=1e-12)
    assert np.array_equal(p.C_track, p.C)


def test_delay_augmented_model_reproduces_delayed_response():
    rng = np.random.default_rng(3)
    Ad = rng.normal(size=(3, 3)) * 0.4
    Bd = rng.normal(size=(3, 1))
    L = 4
    Aa, Ba = delay_augmented(Ad, Bd, L)
    u = rng.normal(size=30)
    x = np.zeros(3)
    z = np.zeros(3 + L)
    for k in range(30):
        x = Ad @ x + Bd[:, 0] * (u[k - L] if k >= L else 0.0)
        z = Aa @ z + Ba[:, 0] * u[k]
        assert np.allclose(z[:3], x, atol=1e-12)
    assert delay_augmented(Ad, Bd, 0)[0].shape == (3, 3)

"""Two-DOF servo gains (Section III-A): H0 (10), F1 (11), G of J2 (9), and the integrator law."""

import numpy as np
from conftest import PAPER_F0, PAPER_F1, PAPER_G, PAPER_H0

from wncs_design.lti.servo import lqr_F0, lqr_G, servo_F1_H0


def test_paper_F0_gives_paper_F1_and_H0(paper_plant):
    F1, H0 = servo_F1_H0(paper_plant.Ad, paper_plant.Bd, paper_plant.C_track, PAPER_F0)
    # F1 printed to 3 decimals, H0 to 4 decimals (Section V-B)
    assert np.abs(F1 - PAPER_F1).max() <= 0.5e-3
    assert np.abs(H0 - PAPER_H0).max() <= 0.5e-4


def test_H0_gives_unit_dc_gain_and_F1_identity(paper_plant):
    p = paper_plant
    F1, H0 = servo_F1_H0(p.Ad, p.Bd, p.C_track, PAPER_F0)
    Acl = p.Ad + p.Bd @ PAPER_F0
    # steady state of x[k+1] = Acl x + Bd H0 r must give y = r
    x_inf = np.linalg.solve(np.eye(4) - Acl, p.Bd @ H0)
    assert np.allclose(p.C_track @ x_inf, 1.0, atol=1e-10)
    assert np.allclose(F1 @ p.Bd @ H0, -1.0, atol=1e-10)  # used by the integrator derivation
    assert np.allclose(F1 @ (Acl - np.eye(4)), p.C_track, atol=1e-9)


def test_default_weights_give_paper_G(paper_spec, paper_plant):
    p = paper_plant
    F1, _ = servo_F1_H0(p.Ad, p.Bd, p.C_track, PAPER_F0)
    G = lqr_G(p.Bd, F1, paper_spec.design.Omega, paper_spec.design.Theta)
    assert np.abs(G - PAPER_G).max() <= 0.5e-4  # printed to 3 decimals
    # the nominal zeta loop is stable
    assert abs(1 + (F1 @ p.Bd @ G).item()) < 1


def test_lqr_F0_matches_python_control(paper_spec, paper_plant):
    import control

    F0 = lqr_F0(paper_plant.Ad, paper_plant.Bd, paper_spec.design.Q, paper_spec.design.R)
    K, _, _ = control.dlqr(paper_plant.Ad, paper_plant.Bd, paper_spec.design.Q, paper_spec.design.R)
    assert np.allclose(F0, -K, rtol=1e-8)
    assert np.abs(np.linalg.eigvals(paper_plant.Ad + paper_plant.Bd @ F0)).max() < 1


def _simulate_runtime_law(p, F0, F1, G, H0, d, r, steps, x0):
    """Runtime law with a constant loop delay d: the controller sees x[k-d], integrates the
    delayed tracking error w[k+1] = w[k] + r - C_track x[k-d], and applies
    u = F0 x[k-d] + H0 r + G (w + F1 x[k-d]) at once (the delay is all on the measurement)."""
    xs = [x0.copy()]
    w = np.zeros(1)
    for k in range(steps):
        xm = xs[max(k - d, 0)] if k - d >= 0 else np.zeros(4)
        u = F0 @ xm + H0 @ r + G @ (w + F1 @ xm)
        w = w + r - p.C_track @ xm
        xs.append(p.Ad @ xs[-1] + p.Bd @ u)
    return np.array(xs)


def test_runtime_integrator_closes_the_loop_of_eq_12_13(paper_plant):
    """With r = 0 the runtime law above and the algebraic model (12)-(13) give the same
    trajectory; with r != 0 the servo tracks r without steady-state error."""
    p = paper_plant
    F1, H0 = servo_F1_H0(p.Ad, p.Bd, p.C_track, PAPER_F0)
    G = PAPER_G
    d = 3
    x0 = np.array([0.02, 0.0, 0.01, 0.0])
    xs = _simulate_runtime_law(p, PAPER_F0, F1, G, H0, d, np.zeros(1), 300, x0)
    # (12)-(13): xbar = [x; zeta], zeta = w + F1 x with w[0] = 0 and x[k<0] = 0 (zeta[k<0] = 0)
    Abar = np.block([[p.Ad, np.zeros((4, 1))], [-F1 @ p.Bd @ PAPER_F0, np.eye(1)]])
    Bbar = np.block([[p.Bd @ PAPER_F0, p.Bd @ G], [F1 @ p.Bd @ PAPER_F0, F1 @ p.Bd @ G]])
    xb = [np.concatenate([x0, F1 @ x0])]
    for k in range(300):
        past = xb[k - d] if k - d >= 0 else np.zeros(5)
        xb.append(Abar @ xb[-1] + Bbar @ past)
    xb = np.array(xb)
    # the algebraic model's zeta[k - d] for k < d uses zeta(<0) = 0 but the runtime's w(0) = 0
    # with x(<0) = 0 as well, so both start identically
    assert np.allclose(xs, xb[:, :4], atol=1e-10)
    # tracking: r = 0.05 rad, no delay
    xs = _simulate_runtime_law(p, PAPER_F0, F1, G, H0, 0, np.array([0.05]), 6000, np.zeros(4))
    assert abs(xs[-1, 2] - 0.05) < 1e-4

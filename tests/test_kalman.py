"""Steady-state Kalman filter (16)."""

import numpy as np
from conftest import PAPER_K

from wncs_design.lti.kalman import observer_poles, steady_state_kalman


def test_default_noise_reproduces_paper_K(paper_spec, paper_plant):
    p = paper_plant
    K = steady_state_kalman(p.Ad, p.Bd, p.C, paper_spec.design.kalman_W, paper_spec.design.kalman_V)
    # The paper prints K to 4 decimals but not its noise covariances; W = 1000 Bd Bd', V = I
    # (our reconstruction) matches every entry to within 2 units of the 4th decimal.
    assert np.abs(K - PAPER_K).max() < 2.5e-4
    assert np.abs(observer_poles(p.Ad, p.C, K)).max() < 1


def test_kalman_gain_matches_iterated_riccati(paper_plant):
    p = paper_plant
    W = 1e-3 * np.eye(4)
    V = np.diag([1e-4, 3e-4])
    K = steady_state_kalman(p.Ad, p.Bd, p.C, W, V)
    P = np.eye(4)
    for _ in range(20000):  # fixed-point iteration of the filter Riccati equation
        S = p.C @ P @ p.C.T + V
        Kp = p.Ad @ P @ p.C.T @ np.linalg.inv(S)
        P = p.Ad @ P @ p.Ad.T - Kp @ S @ Kp.T + W
    assert np.allclose(K, Kp, rtol=1e-6, atol=1e-9)

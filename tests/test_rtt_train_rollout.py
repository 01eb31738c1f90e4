"""GRU training on the H-step target through the rollout, asymmetric loss, robust scaling."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.rtt.series import RttSeries, split_index


def _series(n=420, seed=0):
    rng = np.random.default_rng(seed)
    x = 5.0 * rng.integers(2, 6, size=n).astype(float)
    x[::97] = 500.0                                       # outliers (a loss held 0.5 s)
    return RttSeries(x, 0.005, "syn", "rtt2")


def test_rollout_training_validation_loss_is_the_numpy_rollout_error():
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, _window_targets, train_node
    from wncs_design.runtime.gru_rollout import rollout_reference

    s = _series()
    H, tau = 3, 8
    cfg = TrainConfig(hidden=6, tau=tau, epochs=2, patience=5, rollout=H, under_weight=3.0,
                      max_val_windows=None, clip=None, seed=1)
    m = train_node([s], cfg, progress=False)
    tr = m.training
    assert tr["rollout"] == H and "through the rollout" in tr["loss"] and tr["device"] == "cpu"
    # robust scaling: the median and 1.4826 MAD (at least h), not moved by the 500 ms outliers
    sp = split_index(len(s.x_ms), 0.8)
    med = np.median(s.x_ms[:sp])
    assert m.offset_ms == med
    assert m.scale_ms == max(1.4826 * np.median(np.abs(s.x_ms[:sp] - med)), 5.0)
    # independent computation: the literal rollout of the trained weights on every validation
    # window, error of y_GRU[k+H] against x[t+H], under-predictions weighted 3
    z = m.to_scaled(s.x_ms)
    L = m.params.n_lags
    e2 = []
    for t in _window_targets(tau, L, sp, len(z) - H):
        y = rollout_reference(m.params, z[t - tau - L + 1:t], H, tau)[-1]
        e = y - z[t + H]
        e2.append(3.0 * e * e if e < 0 else e * e)
    best = tr["history_val_mse"][tr["best_epoch"] - 1]
    assert best == pytest.approx(np.mean(e2), rel=1e-4)     # torch float32 vs numpy float64


def test_clipping_bounds_the_training_inputs():
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, train_node

    s = _series()
    a = train_node([s], TrainConfig(hidden=4, tau=8, epochs=1, clip=2.0, seed=0), progress=False)
    b = train_node([s], TrainConfig(hidden=4, tau=8, epochs=1, clip=None, seed=0), progress=False)
    assert a.training["clip"] == 2.0 and b.training["clip"] == "none"
    assert not np.allclose(a.params.W_r, b.params.W_r)    # the outliers did reach b's gradient

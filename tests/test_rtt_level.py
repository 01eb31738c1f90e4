"""GRU inputs relative to a running level (issue 20): the transform, the runtime's streaming
of it against a literal reference, the predictor file (/3), and training that stays in range
on an RTT level its training data lacked."""

from __future__ import annotations

import math
from dataclasses import replace

import h5py
import numpy as np
import pytest

from wncs_design.errors import DataError
from wncs_design.formats.predictor import (
    SCHEMA,
    SCHEMA_LEVEL,
    GruParams,
    NodeModel,
    read_predictor,
    relative_to_level,
    write_predictor,
)
from wncs_design.rtt.series import RttSeries, split_index
from wncs_design.runtime.gru import GruPredictor
from wncs_design.runtime.gru_rollout import rollout_reference


def _loop_level(x, a):
    """z[t] = x[t] - l[t], l[0] = x[0], l[t+1] = l[t] + a z[t], literally."""
    z, lv = np.empty(len(x)), x[0]
    for t, v in enumerate(x):
        z[t] = v - lv
        lv = lv + a * z[t]
    return z


@pytest.mark.parametrize("a", [0.0, 0.05, 0.3, 1.0])
def test_relative_to_level_is_the_recursion(a):
    x = np.random.default_rng(3).normal(20.0, 5.0, 300)
    x[100:140] += 300.0
    z = relative_to_level(x, a)
    ref = x if a == 0.0 else _loop_level(x, a)
    np.testing.assert_allclose(z, ref, rtol=0, atol=1e-10)
    if a == 1.0:
        assert np.array_equal(z[1:], np.diff(x)) and z[0] == 0.0


def _model(a, clip=3.0, tau=10, hidden=5, seed=2):
    return NodeModel("rtt2", GruParams.random(hidden, seed=seed), tau=tau, offset_ms=0.4,
                     scale_ms=6.0, level_alpha=a, input_clip=clip)


@pytest.mark.parametrize("a", [1.0, 0.25])
def test_runtime_streams_the_level_relative_rollout_of_a_literal_reference(a):
    """GruPredictor (numpy float64 and the default float32 engine) against an independent
    literal computation: z by the recursion (held-last for NaN), scaled and clipped, the literal
    Section IV-B rollout of the last tau + L - 1 inputs, and the level carried through the
    predicted z; also a level 15 times the first one."""
    m, H = _model(a), 4
    rng = np.random.default_rng(5)
    x = 20.0 + 5.0 * rng.integers(0, 4, 160).astype(float)
    x[60:100] += 280.0                                   # a level shift
    x[[30, 31, 120]] = np.nan                            # lost samples: the previous one held
    held = x.copy()
    for t in range(1, len(held)):
        if not math.isfinite(held[t]):
            held[t] = held[t - 1]
    z = _loop_level(held, a)
    zs = np.clip((z - m.offset_ms) / m.scale_ms, -m.input_clip, m.input_clip)
    lv_next = held - z + a * z                           # l[t+1]
    L = m.params.n_lags
    p64 = GruPredictor([m], horizon=H, smooth=False, floor=None, dtype=np.float64, engine="numpy")
    p32 = GruPredictor([m], horizon=H, smooth=False, floor=None)
    worst32 = 0.0
    for t in range(len(x)):
        p64.update(x[t])
        p32.update(x[t])
        if t < m.tau + L:
            continue
        yz = m.offset_ms + m.scale_ms * rollout_reference(m.params, zs[t - m.tau - L + 2:t + 1],
                                                          H, m.tau)
        ref, lv = np.empty(H + 1), lv_next[t]
        for j in range(H + 1):
            ref[j] = lv + yz[j]
            lv += a * yz[j]
        np.testing.assert_allclose(p64.last_rollout_ms[0], ref, rtol=0, atol=1e-9)
        worst32 = max(worst32, float(np.max(np.abs(p32.last_rollout_ms[0] - ref))))
    assert worst32 < 1e-3          # float32 arithmetic, ~1e-6 scaled units at scale 6 ms


def test_level_nodes_write_schema_3_and_read_back(tmp_path):
    fixed, rel = tmp_path / "fixed.h5", tmp_path / "rel.h5"
    write_predictor(fixed, [_model(0.0, clip=None)])
    write_predictor(rel, [replace(_model(0.0, clip=None), name="rtt1"), _model(0.5)])
    with h5py.File(fixed, "r") as f:
        assert f.attrs["schema"] == SCHEMA and "input_level_alpha" not in f["nodes/rtt2"].attrs
    with h5py.File(rel, "r") as f:
        assert f.attrs["schema"] == SCHEMA_LEVEL
    pf = read_predictor(rel)
    assert [n.level_alpha for n in pf.nodes] == [0.0, 0.5]
    assert [n.input_clip for n in pf.nodes] == [None, 3.0]
    assert read_predictor(fixed).nodes[0].level_alpha == 0.0


@pytest.mark.parametrize("edit, field", [
    (lambda f: f.attrs.__setitem__("schema", SCHEMA), "input_level_alpha"),
    (lambda f: f["nodes/rtt2"].attrs.__setitem__("input_level_alpha", 1.5), "input_level_alpha"),
    (lambda f: f["nodes/rtt2"].attrs.__setitem__("input_level_alpha", "x"), "nodes/rtt2"),
    (lambda f: f["nodes/rtt2"].attrs.__setitem__("input_clip", -1.0), "input_clip"),
    (lambda f: f["nodes/rtt2"].attrs.__delitem__("input_level_alpha"), "input_clip"),
])
def test_bad_level_attributes_are_located_errors(tmp_path, edit, field):
    p = tmp_path / "rel.h5"
    write_predictor(p, [_model(1.0)])
    with h5py.File(p, "r+") as f:
        edit(f)
    with pytest.raises(DataError) as e:
        read_predictor(p)
    assert field in str(e.value) and str(p) in str(e.value)


def _shift_series(n=3000, seed=0):
    """AR(1) jitter around 20 ms; the last 20 % sits 280 ms higher (a level training lacks)."""
    rng = np.random.default_rng(seed)
    e = np.zeros(n)
    for t in range(1, n):
        e[t] = 0.7 * e[t - 1] + rng.normal(0.0, 2.0)
    x = 20.0 + e
    x[split_index(n, 0.8) + 50:] += 280.0
    return RttSeries(x, 0.005, "syn", "rtt2")


def test_level_relative_gru_stays_in_range_on_a_level_training_lacked():
    """Trained on the first 80 % (all near 20 ms), scored on the 300 ms part: the fixed-offset
    GRU's inputs are 50+ scales out and its predictions stay near the training level; the
    differenced one (a = 1) follows the level (its RMSE stays within 2 of the jitter's)."""
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, train_node

    s = _shift_series()
    sp = split_index(len(s.x_ms), 0.8)
    rmse = {}
    for a in (0.0, 1.0):
        cfg = TrainConfig(hidden=8, tau=12, epochs=3, patience=3, max_train_windows=1024,
                          seed=0, threads=1, level_alpha=a)
        m = train_node([s], cfg, progress=False)
        assert m.level_alpha == a and m.training["level_alpha"] == a
        p = GruPredictor([m], horizon=2, smooth=False, floor=None)
        y = np.array([p.rollout_ms(v)[0, -1] for v in s.x_ms])
        t = np.arange(sp + 100, len(s.x_ms) - 3)
        rmse[a] = float(np.sqrt(np.mean((y[t] - s.x_ms[t + 3]) ** 2)))
    assert rmse[1.0] < 2.0 * np.std(np.diff(s.x_ms[:sp])) * 2.0
    assert rmse[0.0] > 10.0 * rmse[1.0]


def test_rollout_loss_with_a_running_level_is_the_runtime_rtt_error():
    """With a = 1 the training's validation loss (rollout H) equals the mean squared H-step
    RTT error of the runtime predictor over the same windows (float32 vs float64)."""
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, _window_targets, train_node

    s = _shift_series(n=600, seed=1)
    H, tau = 3, 8
    cfg = TrainConfig(hidden=6, tau=tau, epochs=2, patience=5, rollout=H, max_val_windows=None,
                      clip=None, seed=1, level_alpha=1.0)
    m = train_node([s], cfg, progress=False)
    sp = split_index(len(s.x_ms), 0.8)
    p = GruPredictor([m], horizon=H, smooth=False, floor=None, dtype=np.float64, engine="numpy")
    y = np.array([p.rollout_ms(v)[0, -1] for v in s.x_ms])
    # the window with target index t (its newest input x[t-1]) predicts x[t + H]
    t = _window_targets(tau, m.params.n_lags, sp, len(s.x_ms) - H)
    e = (y[t - 1] - s.x_ms[t + H]) / m.scale_ms
    best = m.training["history_val_mse"][m.training["best_epoch"] - 1]
    assert best == pytest.approx(float(np.mean(e * e)), rel=1e-4)


def test_smoother_of_a_level_node_acts_on_the_change_from_the_level():
    """(27)-(29) by hand on d = y_GRU[k+H] - l[k+1]: yhat = l[k+1] + smoothed d. After a level
    shift the smoothed prediction is at the new level at once (the paper's smoother on the RTT
    itself would take ~20 ticks, its gain being ~1/21 at r = 0.05, q = 20)."""
    m, H = _model(1.0), 3
    x = np.r_[np.full(40, 20.0), np.full(40, 300.0)] + np.tile([0.0, 5.0], 40)
    raw = GruPredictor([m], horizon=H, smooth=False, floor=None)
    sm = GruPredictor([m], horizon=H, floor=None)
    yhat, p, r, q = None, 0.0, sm.r, sm.q
    for t, v in enumerate(x):
        raw.update(v)
        sm.update(v)
        d = raw.last_rollout_ms[0, -1] - x[t]          # a = 1: l[k+1] is the newest sample
        if yhat is None:
            yhat = d
        else:
            K = (p + r) / (p + r + q)
            yhat, p = yhat + K * (d - yhat), (1.0 - K) * (p + r)
        assert sm.last_smoothed_ms[0] == pytest.approx(x[t] + yhat, abs=1e-9)
    assert abs(sm.last_smoothed_ms[0] - 300.0) < 30.0



def test_continued_training_keeps_the_running_level_and_scaling():
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, train_node

    s = _shift_series(n=600, seed=2)
    cfg = TrainConfig(hidden=4, tau=8, epochs=1, seed=0, level_alpha=0.5, clip=3.0)
    m1 = train_node([s], cfg, progress=False)
    m2 = train_node([s], TrainConfig(hidden=9, epochs=1, seed=1), init=m1, progress=False)
    assert (m2.level_alpha, m2.input_clip, m2.params.hidden) == (0.5, 3.0, 4)
    assert (m2.offset_ms, m2.scale_ms) == (m1.offset_ms, m1.scale_ms)
    assert m2.training["level_alpha"] == 0.5

"""The running-loop model (lti.loop) against the runtime Controller it is built from.

The runtime ``Controller`` steps a noise-free linear plant over random per-packet delays (late
packets overtaken by newer ones, held by eq. (3)); the model, fed the delays each channel saw,
must reproduce the plant state, the filter estimate and the commands to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.formats.gainfile import read_gains
from wncs_design.lti import loop
from wncs_design.runtime.controller import Controller
from wncs_design.runtime.predictor import ConstantPredictor

BASE = "tests/data/baseline_default.h5"


def _random_delays(rng, steps, hi1, hi2, jumpy=True):
    """Per send tick: command delay, per-node uplink delays, poll delays. Jumpy sequences
    (random in [0, hi]) make packets overtake each other, so hold-last (3) acts."""
    def seq(hi):
        if jumpy:
            return rng.integers(0, hi + 1, steps)
        return np.clip(np.cumsum(rng.integers(-1, 2, steps)) + hi // 2, 0, hi)
    q1 = seq(hi1)
    ca = q1 // 2
    sc = [q1 - ca, seq(hi2)]
    cs = [np.zeros(steps, dtype=int), rng.integers(0, 3, steps)]
    return ca, sc, cs


def _compare(gs, ctrl, model, rng, steps=400, hi1=18, hi2=22, jumpy=True):
    ca, sc, cs = _random_delays(rng, steps, hi1, hi2, jumpy)
    kick = 60   # zero until every node has been heard (the model starts from z = 0 history)
    dist = np.zeros((steps, gs.n))
    dist[kick] = rng.normal(size=gs.n) * np.array([0.02, 0.1, 0.02, 0.1])
    dist[kick + 50: kick + 60] = rng.normal(size=(10, gs.n)) * 1e-3
    run = loop.run_runtime_loop(ctrl, gs.Ad, gs.Bd, gs.L, ca, sc, cs, steps, disturbance=dist)
    # late packets really were held: some ages grow by one per tick past a packet's own delay
    assert np.any(np.diff(run.taus["y1"]) == 1)
    Z = model.simulate(run.taus, steps, dist)
    p = model.parts
    scale = max(1.0, float(np.abs(run.X).max()))
    np.testing.assert_allclose(Z[:, p["x"]], run.X, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(Z[:-1, p["xhat"]], run.Xhat, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose((model.Fu @ Z[:-1].T).T, run.U, rtol=0,
                               atol=1e-9 * max(1.0, float(np.abs(run.U).max())))
    assert float(np.abs(run.X[kick + 1:]).max()) > 1e-3  # a non-trivial trajectory
    return run


@pytest.mark.parametrize("jumpy", [True, False])
def test_law_a_model_reproduces_runtime(jumpy):
    gs = read_gains(BASE)
    rng = np.random.default_rng(11 if jumpy else 12)
    model = loop.loop_model(gs, "A")
    assert model.nz == 2 * gs.n + 1
    _compare(gs, Controller(gs, [], "A"), model, rng, jumpy=jumpy)


def test_law_a_constant_filter_delay():
    gs = read_gains(BASE)
    for kd in (0, 3):
        model = loop.loop_model(gs, "A", kalman_input_delay=kd)
        ctrl = Controller(gs, [], "A", kalman_input_delay=kd)
        _compare(gs, ctrl, model, np.random.default_rng(20 + kd), steps=300)


@pytest.mark.parametrize("law,H", [("B", 7), ("C", 12)])
def test_prediction_laws_fixed_horizon(law, H):
    gs = read_gains(BASE)
    model = loop.loop_model(gs, law, horizon=H)
    assert model.horizon == max(H, gs.L) and model.nz == 2 * gs.n + 1 + model.horizon
    ctrl = Controller(gs, [ConstantPredictor(H), ConstantPredictor(H)], law)
    _compare(gs, ctrl, model, np.random.default_rng(30 + H), steps=300)


def test_model_detects_a_wrong_channel():
    # the comparison can fail: dropping the integrator's measured input breaks the equality
    gs = read_gains(BASE)
    model = loop.loop_model(gs, "A")
    c0 = model.channel("y0")
    bad = loop.LoopModel(model.law, model.A0,
                         [loop.DelayChannel("y0", c0.B * np.r_[np.ones(2 * gs.n), 0.0][:, None],
                                            c0.C)] + model.channels[1:],
                         model.Fu, model.parts, facts=model.facts)
    with pytest.raises(AssertionError):
        _compare(gs, Controller(gs, [], "A"), bad, np.random.default_rng(11))


def test_channel_bands_follow_split_rule():
    gs = read_gains(BASE)
    m = loop.loop_model(gs, "A")
    b = loop.channel_bands(m, [3, 2], [14, 20])
    assert b == {"y0": (2, 7), "u_plant": (gs.L + 1, gs.L + 7), "u_filter": (gs.L + 2, gs.L + 7),
                 "y1": (2, 20)}
    # constant round trips: the ages the runtime sees match the bands' single points
    steps, q1, q2 = 200, 13, 9
    ca = np.full(steps, q1 // 2)
    sc = [np.full(steps, q1 - q1 // 2), np.full(steps, q2)]
    cs = [np.zeros(steps, int), np.zeros(steps, int)]
    run = loop.run_runtime_loop(Controller(gs, [], "A"), gs.Ad, gs.Bd, gs.L, ca, sc, cs, steps)
    bq = loop.channel_bands(m, [q1, q2], [q1, q2])
    for name, (lo, hi) in bq.items():
        assert lo == hi and np.all(run.taus[name][100:] == lo), name


def test_time_varying_round_trips_stay_in_the_channel_bands():
    # every packet's round trip random in [a_i, b_i] (no loss): after start-up every age the
    # runtime sees lies in the band channel_bands derives (hold-last keeps them there)
    gs = read_gains(BASE)
    m = loop.loop_model(gs, "A")
    rng = np.random.default_rng(5)
    steps = 2000
    for (a1, b1), (a2, b2) in (((1, 9), (1, 9)), ((4, 20), (2, 13)), ((7, 8), (0, 30))):
        q1 = rng.integers(a1, b1 + 1, steps)
        q2 = rng.integers(a2, b2 + 1, steps)
        ca = q1 // 2
        sc = [q1 - ca, q2]
        cs = [np.zeros(steps, int), np.zeros(steps, int)]
        run = loop.run_runtime_loop(Controller(gs, [], "A"), gs.Ad, gs.Bd, gs.L, ca, sc, cs,
                                    steps)
        bands = loop.channel_bands(m, [a1, a2], [b1, b2])
        for name, (lo, hi) in bands.items():
            t = run.taus[name][100:]
            assert t.min() >= lo and t.max() <= hi, (name, t.min(), t.max(), lo, hi)

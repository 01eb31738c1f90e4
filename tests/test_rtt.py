"""RTT predictor, numpy side: cell (21)-(25), rollout (IV-B), smoother (27)-(30), files, baselines."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from wncs_design.errors import DataError
from wncs_design.formats.predictor import NodeModel, default_predictor_path, read_predictor, write_predictor
from wncs_design.rtt.baselines import LinearAR, MarkovChain, persistence, srtt_rfc6298
from wncs_design.runtime.gru import GruPredictor
from wncs_design.runtime.gru_cell import GruParams, gru_step, gru_window, gru_window_batch, lag_matrix
from wncs_design.runtime.gru_rollout import (
    CompiledRollout,
    FastRollout,
    compiled_available,
    rollout_reference,
)
from wncs_design.runtime.smoother import KalmanSmoother, round_to_samples, smooth_sequence, steady_state_gain


def _sig(a):
    return 1.0 / (1.0 + np.exp(-a))


# ----------------------------------------------------------------------------- cell (21)-(25)
def test_cell_scalar_matches_hand_computation_reset_before_matmul():
    # hidden = 1, one lag: every quantity of (21)-(24) by hand, with exp-based sigmoid
    p = GruParams(W_r=[[0.3]], W_z=[[-0.7]], W_h=[[1.1]], U_r=[[0.5]], U_z=[[0.9]],
                  U_h=[[-1.3]], b_r=[0.1], b_z=[-0.2], b_h=[0.05], V=[2.0], c=0.5)
    R, hp = np.array([0.8]), np.array([0.4])
    r = _sig(0.3 * 0.8 + 0.5 * 0.4 + 0.1)
    z = _sig(-0.7 * 0.8 + 0.9 * 0.4 - 0.2)
    ht = np.tanh(1.1 * 0.8 + (-1.3) * (r * 0.4) + 0.05)      # reset BEFORE U_h (23)
    h = z * 0.4 + (1 - z) * ht
    got = gru_step(p, R, hp)
    assert got[0] == pytest.approx(h, abs=1e-15)   # same formula, only rounding differs
    # PyTorch/Keras reset-after form r * (U_h h) gives a different number here
    ht_after = np.tanh(1.1 * 0.8 + r * (-1.3 * 0.4) + 0.05)
    assert abs(ht_after - ht) < 1e-15  # with no recurrent bias and hidden = 1 they coincide
    p2 = GruParams(W_r=[[0.3], [0.2]], W_z=[[-0.7], [0.1]], W_h=[[1.1], [-0.4]],
                   U_r=[[0.5, -0.6], [0.3, 0.8]], U_z=[[0.9, 0.1], [-0.2, 0.4]],
                   U_h=[[-1.3, 0.7], [0.6, 1.2]], b_r=[0.1, 0.0], b_z=[-0.2, 0.3],
                   b_h=[0.05, -0.1], V=[2.0, -1.0], c=0.5)
    hp2 = np.array([0.4, -0.9])
    r2 = _sig(p2.W_r @ R + p2.U_r @ hp2 + p2.b_r)
    before = np.tanh(p2.W_h @ R + p2.U_h @ (r2 * hp2) + p2.b_h)
    after = np.tanh(p2.W_h @ R + r2 * (p2.U_h @ hp2) + p2.b_h)
    z2 = _sig(p2.W_z @ R + p2.U_z @ hp2 + p2.b_z)
    np.testing.assert_allclose(gru_step(p2, R, hp2), z2 * hp2 + (1 - z2) * before, atol=1e-15)
    assert np.max(np.abs(before - after)) > 1e-2  # the two cells really differ (n > 1)


def test_fused_batch_window_equals_literal_window():
    p = GruParams.random(24, seed=3, scale=2.0)
    X = np.random.default_rng(1).standard_normal((7, 30, 5))
    ref = np.array([gru_window(p, Xi) for Xi in X])
    # fused gates + row-vector matmuls: same maths, summation order differs -> 1e-13
    np.testing.assert_allclose(gru_window_batch(p, X), ref, atol=1e-13, rtol=0)


def test_lag_matrix_newest_first():
    R = lag_matrix(np.arange(8.0), 5)
    assert R.shape == (4, 5)
    np.testing.assert_array_equal(R[0], [4, 3, 2, 1, 0])     # R[5] = x[4..0]
    np.testing.assert_array_equal(R[-1], [7, 6, 5, 4, 3])    # input after the end


# ----------------------------------------------------------------------------- rollout IV-B
def _stream_vs_reference(params, tau, H, x, check_every=1, dtype=np.float64, compiled=False):
    fr = (CompiledRollout(params, tau=tau, horizon=H) if compiled
          else FastRollout(params, tau=tau, horizon=H, dtype=dtype))
    L = params[0].n_lags
    hist = [[x[0, m]] * (tau + L - 1) for m in range(len(params))]
    worst = 0.0
    for k in range(len(x)):
        y = fr.step(x[k])
        if k > 0:
            for m in range(len(params)):
                hist[m].append(x[k, m])
        if k % check_every == 0:
            for m, p in enumerate(params):
                ref = rollout_reference(p, np.array(hist[m][-(tau + L - 1):]), H, tau)
                worst = max(worst, float(np.max(np.abs(ref - y[m]))))
    return worst


def _shipped_vs_reference(**kw):
    """Worst rollout error of the shipped predictor on 80 ticks of 10-145 ms RTTs."""
    pf = read_predictor(default_predictor_path())
    xs = np.stack([m.to_scaled(5.0 * np.random.default_rng(m.node).integers(2, 30, 80))
                   for m in pf.nodes], axis=1)
    return _stream_vs_reference([m.params for m in pf.nodes], 50, 7, xs, check_every=9, **kw)


def test_fast_rollout_equals_literal_reference_small():
    ps = [GruParams.random(16, seed=1, scale=2.5), GruParams.random(16, seed=2, scale=2.5)]
    x = np.random.default_rng(0).standard_normal((40, 2)) * 2.0
    # exact reuse: only BLAS summation order differs from the literal loop
    assert _stream_vs_reference(ps, tau=12, H=4, x=x) < 1e-12


def test_fast_rollout_equals_reference_paper_settings():
    ps = [GruParams.random(120, seed=4, scale=2.0), GruParams.random(120, seed=5, scale=2.0)]
    x = np.random.default_rng(2).standard_normal((60, 2))
    assert _stream_vs_reference(ps, tau=50, H=7, x=x, check_every=29) < 1e-12


def test_fast_rollout_float32_within_1e6_of_reference():
    # float32 arithmetic (the runtime default): 50-step windows of 120-unit GRUs; measured
    # worst case ~2e-7 (random, weights x2) and ~6e-7 (shipped model), scaled units
    ps = [GruParams.random(120, seed=4, scale=2.0), GruParams.random(120, seed=5, scale=2.0)]
    x = np.random.default_rng(2).standard_normal((60, 2))
    assert _stream_vs_reference(ps, tau=50, H=7, x=x, check_every=7, dtype=np.float32) < 1e-6
    if default_predictor_path().exists():
        assert _shipped_vs_reference(dtype=np.float32) < 1e-6
    with pytest.raises(ValueError, match="dtype"):
        FastRollout(ps, dtype=np.float16)


def _need_compiled():
    # CI sets WNCS_REQUIRE_COMPILED=1: there the kernel must have been built, never skipped
    if not compiled_available():
        if os.environ.get("WNCS_REQUIRE_COMPILED"):
            pytest.fail("wncs_design.runtime._gru was not built (setup.py, needs a C compiler)")
        pytest.skip("compiled rollout not built (no C compiler at install)")


def test_compiled_rollout_within_1e6_of_reference():
    # the compiled float32 kernel (_gru.c): the same algorithm as FastRollout; its e^x-based
    # sigma and tanh are within ~1e-7 of libm, so the same 1e-6 bound as numpy float32 holds
    # (measured ~2e-7 on random 120-unit weights x2); hidden 16 exercises the padding to 64
    _need_compiled()
    ps = [GruParams.random(120, seed=4, scale=2.0), GruParams.random(120, seed=5, scale=2.0)]
    x = np.random.default_rng(2).standard_normal((60, 2))
    assert _stream_vs_reference(ps, tau=50, H=7, x=x, check_every=7, compiled=True) < 1e-6
    small = [GruParams.random(16, seed=1, scale=2.5), GruParams.random(16, seed=2, scale=2.5),
             GruParams.random(16, seed=3, scale=2.5)]
    x3 = np.random.default_rng(0).standard_normal((40, 3)) * 2.0
    assert _stream_vs_reference(small, tau=12, H=4, x=x3, compiled=True) < 1e-6
    one = [GruParams.random(85, seed=6)]          # Table 2's middle size, H = 0 (no tail)
    assert _stream_vs_reference(one, tau=20, H=0, x=x[:30, :1], compiled=True) < 1e-6
    # H = tau - 1: the first predicted step leaves the products of every chain but the fresh
    # one for the next tick (none left to compute); 40 ticks wrap the ring of 8 five times
    assert _stream_vs_reference(small[:2], tau=8, H=7, x=x3[:, :2], compiled=True) < 1e-6
    if default_predictor_path().exists():
        assert _shipped_vs_reference(compiled=True) < 1e-6


def test_compiled_and_numpy_engines_give_the_same_horizons():
    _need_compiled()
    from wncs_design.network.generate import generate
    from wncs_design.rtt.series import series_from_trace

    tr = generate("wifi-2.4ghz", 10.0, seed=5)
    x = np.stack([series_from_trace(tr, node).x_ms for node in (1, 2)], axis=1)
    pc, pn = GruPredictor.from_default(), GruPredictor.from_default(engine="numpy")
    assert (pc.engine, pn.engine) == ("compiled", "numpy")
    Hc = np.array([pc.update(v) for v in x])
    Hn = np.array([pn.update(v) for v in x])
    np.testing.assert_array_equal(Hc, Hn)
    pc.reset()                                   # reset restarts the compiled state too
    np.testing.assert_array_equal(np.array([pc.update(v) for v in x[:300]]), Hc[:300])
    # prepare() between ticks (the real-time split) changes nothing, bit for bit
    pc.reset()
    pn.reset()
    for v in x[:300]:
        a, b = pc.update(v), pn.update(v)
        pc.prepare()
        pn.prepare()                             # numpy: a no-op
        np.testing.assert_array_equal(a, b)
    ps = [GruParams.random(120, seed=4, scale=2.0), GruParams.random(120, seed=5, scale=2.0)]
    xr = np.random.default_rng(9).standard_normal((120, 2))
    for tau, H in ((50, 7), (8, 7), (8, 0)):
        c1, c2 = CompiledRollout(ps, tau=tau, horizon=H), CompiledRollout(ps, tau=tau, horizon=H)
        for k, v in enumerate(xr):
            y1, y2 = c1.step(v), c2.step(v)
            if k % 3:
                c2.prepare()
            np.testing.assert_array_equal(y1, y2)
    # the kernel's buffers start on a cache line (64-byte vector loads, see _gru.c)
    assert all(a.ctypes.data % 64 == 0 for a in (c1._W, c1._S, c1._scratch))
    with pytest.raises(ValueError, match="engine"):
        GruPredictor.from_default(engine="fortran")
    with pytest.raises(ValueError, match="float32"):
        GruPredictor.from_default(engine="compiled", dtype=np.float64)


def test_rollout_reference_feeds_prediction_back_as_newest_lag():
    p = GruParams.random(8, seed=7)
    buf = np.random.default_rng(3).standard_normal(10 + 4)
    y = rollout_reference(p, buf, horizon=2, tau=10)
    assert y[0] == pytest.approx(gru_window(p, lag_matrix(buf, 5)))
    seq1 = np.append(buf, y[0])[-14:]
    assert y[1] == pytest.approx(gru_window(p, lag_matrix(seq1, 5)))
    seq2 = np.append(seq1, y[1])[-14:]
    assert y[2] == pytest.approx(gru_window(p, lag_matrix(seq2, 5)))


# ----------------------------------------------------------------------------- smoother
def test_smoother_steady_state_and_recursion():
    # fixed point of (27)/(29) with r = 0.05, q = 20: P^2 - rP - rq = 0, P = 1.02531 -> K = 0.0487656
    assert steady_state_gain() == pytest.approx(0.0487656, abs=1e-7)
    ks = KalmanSmoother(1)
    y = np.random.default_rng(0).standard_normal(400) * 10 + 20
    out = np.array([ks.update(v)[0] for v in y])
    # independent loop of (27)-(29)
    p, yh, ref = 0.0, y[0], [y[0]]
    for v in y[1:]:
        K = (p + 0.05) / (p + 0.05 + 20.0)
        yh = yh + K * (v - yh)
        p = (1 - K) * (p + 0.05)
        ref.append(yh)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
    assert (p + 0.05) / (p + 0.05 + 20) == pytest.approx(steady_state_gain(), rel=1e-9)
    np.testing.assert_allclose(smooth_sequence(y), ref, atol=1e-12)


def test_round_half_up_and_floor():
    np.testing.assert_array_equal(round_to_samples([12.4, 12.5, 27.6, 0.0], 5.0),
                                  [5, 5, 6, 5])         # floor at 5 (Section V-C)
    np.testing.assert_array_equal(round_to_samples([12.4, 12.5, 27.4], 5.0, floor=None),
                                  [2, 3, 5])


# ----------------------------------------------------------------------------- files
def _model(hidden=6, tau=8, seed=0, name="rtt2"):
    return NodeModel(name=name, params=GruParams.random(hidden, seed=seed), tau=tau,
                     offset_ms=10.0, scale_ms=20.0, node=2, training={"epochs_run": 3})


def test_predictor_file_roundtrip_and_errors(tmp_path):
    f = tmp_path / "p.h5"
    write_predictor(f, [_model(name="rtt1"), _model(seed=1)], {"tool": "test"})
    pf = read_predictor(f)
    assert [m.name for m in pf.nodes] == ["rtt1", "rtt2"]
    assert pf.provenance["tool"] == "test"
    np.testing.assert_array_equal(pf.nodes[1].params.U_h, _model(seed=1).params.U_h)
    assert pf.nodes[1].tau == 8 and pf.nodes[1].scale_ms == 20.0
    assert pf.nodes[0].training["epochs_run"] == 3
    with h5py.File(f, "a") as h:
        h.attrs["schema"] = "other/9"
    with pytest.raises(DataError, match="schema"):
        read_predictor(f)
    write_predictor(f, [_model()])
    with h5py.File(f, "a") as h:
        del h["nodes/rtt2/U_z"]
    with pytest.raises(DataError, match=r"p\.h5.*nodes/rtt2.*U_z"):
        read_predictor(f)
    write_predictor(f, [_model()])
    with h5py.File(f, "a") as h:
        h["nodes/rtt2/V"][0] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        read_predictor(f)
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(DataError, match="junk.h5"):
        read_predictor(tmp_path / "junk.h5")


# ----------------------------------------------------------------------------- streaming API
def test_rtt_predictor_stream_matches_reference_and_api():
    m = _model(hidden=10, tau=12)
    pred = GruPredictor([m], horizon=3, dtype=np.float64)
    x = np.abs(np.random.default_rng(5).standard_normal(30)) * 30 + 10
    hist = [x[0]] * 16
    ks = KalmanSmoother(1)
    for k, v in enumerate(x):
        H = pred.update(v)
        if k:
            hist.append(v)
        ref = m.to_ms(rollout_reference(m.params, m.to_scaled(np.array(hist[-16:])), 3, 12))
        np.testing.assert_allclose(pred.last_rollout_ms[0], ref, atol=1e-10)
        yh = ks.update(ref[-1])
        assert isinstance(H, int) and H == max(5, int(np.floor(yh[0] / 5.0 + 0.5)))
    # NaN holds the previous sample; reset gives a fresh, repeatable run
    a = pred.update(np.nan)
    pred.reset()
    b = [pred.update(v) for v in x]
    pred.reset()
    assert b == [pred.update(v) for v in x]
    assert isinstance(a, int)


def test_float32_predictor_gives_float64_horizons_on_a_long_trace():
    # what the controller consumes is the rounded horizon (30): float32 (default) and float64
    # give the same one at every tick of a 2000-tick preset trace with the shipped predictor
    path = default_predictor_path()
    if not path.exists():
        pytest.skip(f"shipped predictor {path} not built")
    from wncs_design.network.generate import generate
    from wncs_design.rtt.series import series_from_trace

    tr = generate("wifi-5ghz", 10.0, seed=3)
    x = np.stack([series_from_trace(tr, node).x_ms for node in (1, 2)], axis=1)
    p32, p64 = GruPredictor.from_default(), GruPredictor.from_default(dtype=np.float64)
    assert p32.dtype == np.float32
    H32 = np.array([p32.update(v) for v in x])
    H64 = np.array([p64.update(v) for v in x])
    np.testing.assert_array_equal(H32, H64)
    assert len(np.unique(H64)) > 1                     # the trace does move the horizon


def test_two_node_predictor_returns_array():
    pred = GruPredictor([_model(name="rtt1"), _model(seed=3)], horizon=7)
    H = pred.update([15.0, 10.0])
    assert H.shape == (2,) and H.dtype == np.int64 and np.all(H >= 5)


def test_shipped_default_predictor_loads():
    path = default_predictor_path()
    if not path.exists():
        pytest.skip(f"shipped predictor {path} not built")
    assert path.stat().st_size < 1_000_000
    pred = GruPredictor.from_default()
    assert pred.n_nodes == 2
    H = [pred.update([10.0, 10.0]) for _ in range(60)]
    assert np.all(np.array(H) >= 5)


# ----------------------------------------------------------------------------- baselines
def test_srtt_is_rfc6298_recursion():
    x = np.random.default_rng(0).uniform(5, 50, 100)
    s, ref = x[0], []
    for v in x:
        s = 0.875 * s + 0.125 * v
        ref.append(s)
    ref[0] = x[0]  # RFC 6298 (2.2): first SRTT = R; (2.3) thereafter
    s = x[0]
    ref = [x[0]]
    for v in x[1:]:
        s = 0.875 * s + 0.125 * v
        ref.append(s)
    np.testing.assert_allclose(srtt_rfc6298(x, 8), ref, atol=1e-12)
    np.testing.assert_array_equal(persistence(x, 8), x)


def test_linear_ar_recovers_coefficients_and_rolls_out():
    rng = np.random.default_rng(1)
    a = np.array([0.5, 0.2, -0.1, 0.05, 0.1])
    x = np.zeros(20000)
    for t in range(5, len(x)):
        x[t] = 1.0 + a @ x[t - 5:t][::-1] + 0.1 * rng.standard_normal()
    ar = LinearAR(5).fit(x)
    np.testing.assert_allclose(ar.coef[1:], a, atol=0.02)  # 20000 samples, noise 0.1
    pred = ar.predict(x, 2)
    t = 100
    y1 = ar.coef[0] + ar.coef[1:] @ x[t - 4:t + 1][::-1]
    y2 = ar.coef[0] + ar.coef[1:] @ np.r_[y1, x[t - 3:t + 1][::-1]]
    assert pred[t] == pytest.approx(y2, abs=1e-12)


def test_markov_chain_deterministic_cycle():
    x = np.tile([5.0, 10.0, 15.0], 200)                  # states 1 -> 2 -> 3 -> 1
    mc = MarkovChain(5.0, max_state=5, prior=1e-9).fit(x)
    np.testing.assert_allclose(mc.predict(np.array([5.0, 10.0]), 2), [15.0, 5.0], atol=1e-6)


# ----------------------------------------------------------------------------- evaluation
def test_evaluate_series_alignment_and_metrics():
    from wncs_design.rtt.evaluate import evaluate_series, gru_predictions, metrics
    from wncs_design.rtt.series import RttSeries

    rng = np.random.default_rng(4)
    x = 5.0 * rng.integers(2, 6, size=400).astype(float)
    m = _model(hidden=6, tau=8)
    H = 3
    g = gru_predictions(m, x, 0, H)
    t = 150      # raw rollout at tick t is the literal reference on the last tau + 4 samples
    ref = m.to_ms(rollout_reference(m.params, m.to_scaled(x[t - 11:t + 1]), H, 8))[-1]
    # the runtime path, float32 by default: 1e-6 in scaled units = 2e-5 ms at scale_ms = 20
    assert g["gru"][t] == pytest.approx(ref, abs=2e-5)
    res = evaluate_series([m], RttSeries(x, 0.005, "syn", "rtt2"), horizon=H,
                          train_fraction=0.5, warmup=100)
    tt = np.arange(200, 400 - (H + 1))
    e = x[tt] - x[tt + H + 1]           # persistence error, by hand
    assert res["methods"]["persistence"]["rmse_ms"] == pytest.approx(np.sqrt(np.mean(e ** 2)))
    assert metrics(np.array([3.0, -4.0]))["rmse_ms"] == pytest.approx(np.sqrt(12.5))
    assert res["ticks_scored"] == tt.size

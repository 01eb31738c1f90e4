"""Runtime AR / Markov / RFC 6298 / persistence predictors: equal to the offline baselines, files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from wncs_design.errors import DataError
from wncs_design.formats.predictor import BaselineModel, read_predictor, write_predictor
from wncs_design.rtt.baselines import LinearAR, MarkovChain, persistence, srtt_rfc6298
from wncs_design.runtime.baselines import (
    ArPredictor,
    HoldPredictor,
    MarkovPredictor,
    NodeSetPredictor,
    SrttPredictor,
    from_predictor_file,
)
from wncs_design.runtime.predictor import RttPredictor, load_predictor


def _trace_series(node=1, seconds=20.0, seed=7):
    from wncs_design.network.generate import generate
    from wncs_design.rtt.series import series_from_trace

    return series_from_trace(generate("wifi-2.4ghz", seconds, seed=seed), node).x_ms


def _stream(pred, x):
    H, y = [], []
    for v in x:
        H.append(pred.update(v))
        y.append(pred.last_prediction_ms)
    return np.array(H), np.array(y)


@pytest.mark.parametrize("horizon", [0, 3, 7])
def test_runtime_equals_offline_baselines_on_a_trace(horizon):
    x = _trace_series()
    lead, fit_end = horizon + 1, int(0.8 * len(x))
    ar = LinearAR(5).fit(x[:fit_end])
    mc = MarkovChain(5.0).fit(x[:fit_end])
    kw = {"horizon": horizon, "floor": None}     # no floor: the horizons below 5 samples count
    cases = [(ArPredictor(ar.coef, **kw), ar.predict(x, lead), 4),
             (MarkovPredictor(mc.P, mc.mean, 5.0, **kw), mc.predict(x, lead), 0),
             (SrttPredictor(1 / 8, **kw), srtt_rfc6298(x, lead), 0),
             (HoldPredictor(**kw), persistence(x, lead), 0)]
    for pred, ref, skip in cases:
        assert isinstance(pred, RttPredictor)
        H, y = _stream(pred, x)
        np.testing.assert_allclose(y[skip:], ref[skip:], atol=1e-9, rtol=0)
        np.testing.assert_array_equal(H, np.floor(y / 5.0 + 0.5).astype(int))
        assert np.ptp(y[skip:]) > 1e-3              # the trace moves the prediction
        pred.reset()
        H2, _ = _stream(pred, x[:200])
        np.testing.assert_array_equal(H2, H[:200])   # reset: a fresh, repeatable run


def test_predictor_file_with_baseline_nodes_roundtrip_and_loads(tmp_path):
    x = _trace_series()
    ar = LinearAR(5).fit(x)
    mc = MarkovChain(5.0).fit(x)
    f = tmp_path / "p.h5"
    write_predictor(f, [ar.to_model("rtt1", node=1, training={"fit": "test"}),
                        mc.to_model("rtt2", node=2)], {"tool": "test"})
    pf = read_predictor(f)
    assert pf.kinds == ["ar", "markov"] and pf.nodes[0].training["fit"] == "test"
    np.testing.assert_array_equal(pf.nodes[0].arrays["coef"], ar.coef)
    pred = load_predictor(str(f), 0.005)
    assert isinstance(pred, NodeSetPredictor) and pred.n_nodes == 2
    H = pred.update([x[0], x[0]])
    assert H.shape == (2,) and H.dtype == np.int64 and np.all(H >= 5)    # the default floor
    one = from_predictor_file(pf, ["rtt2"])
    assert isinstance(one, MarkovPredictor)
    with h5py.File(f, "a") as h:
        h["nodes/rtt2/P"][0, 0] += 0.5
    with pytest.raises(DataError, match=r"p\.h5.*nodes/rtt2/P.*row-stochastic"):
        read_predictor(f)
    with h5py.File(f, "a") as h:
        h["nodes/rtt2"].attrs["kind"] = "lstm"
    with pytest.raises(DataError, match="kind"):
        read_predictor(f)
    with pytest.raises(DataError, match="alpha"):
        BaselineModel("n", "rfc6298", attrs={"alpha": 0.0})


def test_gru_file_of_schema_1_still_loads(tmp_path):
    from wncs_design.formats.predictor import GruParams, NodeModel
    from wncs_design.runtime.gru import GruPredictor

    f = tmp_path / "g.h5"
    write_predictor(f, [NodeModel("rtt2", GruParams.random(4), tau=10, scale_ms=10.0)])
    with h5py.File(f, "a") as h:      # what a version-1 writer left: no kind attribute
        h.attrs["schema"] = "wncs-predictor/1"
        del h["nodes/rtt2"].attrs["kind"]
    pf = read_predictor(f)
    assert pf.kinds == ["gru"]
    assert isinstance(load_predictor(str(f), 0.005), GruPredictor)


def test_shipped_schema_1_predictor_loads_through_load_predictor():
    from wncs_design.formats.predictor import default_predictor_path
    from wncs_design.runtime.gru import GruPredictor

    if not default_predictor_path().exists():
        pytest.skip("no shipped predictor in this tree")
    with h5py.File(default_predictor_path(), "r") as h:
        schema = h.attrs["schema"]
    pred = load_predictor("gru", 0.005)
    assert isinstance(pred, GruPredictor) and pred.n_nodes == 2
    assert read_predictor(default_predictor_path()).kinds == ["gru", "gru"]
    assert schema in ("wncs-predictor/1", "wncs-predictor/2")


def test_law_c_runs_on_a_baseline_predictor_file(tmp_path, paper_gains_file):
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.network.generate import generate
    from wncs_design.rtt.series import series_from_trace
    from wncs_design.sim.simulate import LinkDelays, run_simulation

    gs = read_gains(paper_gains_file)
    tr = generate("wifi-5ghz", 4.0, seed=2)
    f = tmp_path / "mc.h5"
    write_predictor(f, [MarkovChain(5.0).fit(series_from_trace(tr, i).x_ms).to_model(f"rtt{i}", node=i)
                        for i in (1, 2)])
    d = LinkDelays.from_trace(tr, gs.h, "uplink", nnodes=2)
    res = run_simulation(gs, d, ["C", "C:persistence"], seed=1, predictors=str(f))
    assert set(res.runs) == {"C", "C:persistence"}
    H = res.runs["C"].Hhat
    assert np.isfinite(H).sum() > 100 and np.all(H[np.isfinite(H)] >= 5)   # floored (30)


def test_a_predictor_file_the_runtime_cannot_run_is_a_data_error(tmp_path):
    """A GRU file whose input window tau is not longer than the horizon reads fine, but the
    runtime cannot roll it out: load_predictor says so as a located DataError (found by the
    predictor fuzz test), not a plain ValueError."""
    import dataclasses

    from wncs_design.errors import DataError
    from wncs_design.formats.predictor import default_predictor_path, read_predictor, write_predictor
    from wncs_design.runtime.predictor import load_predictor

    pf = read_predictor(default_predictor_path())
    short = [dataclasses.replace(n, tau=3) for n in pf.nodes]
    p = tmp_path / "short.h5"
    write_predictor(p, short)
    with pytest.raises(DataError, match="runtime cannot use it"):
        load_predictor(str(p), 0.005)

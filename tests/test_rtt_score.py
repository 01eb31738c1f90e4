"""Control-relevant score of RTT predictors: rates of exact, under- and over-predicted horizons (30)."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.rtt.evaluate import evaluate_series, format_report, horizon_rates, score
from wncs_design.rtt.series import RttSeries


def test_horizon_rates_hand_made():
    h = 5.0
    target = np.array([30.0, 30.0, 30.0, 30.0, 40.0, 10.0, 20.0, 50.0, 50.0, 50.0])
    # samples, half-up: 27.4 -> 5, 27.5 -> 6, 32.4 -> 6, 36 -> 7, 39 -> 8, 3 -> 1 (floor 5),
    # 26 -> 5 (target 20 -> 4, floor 5), 44 -> 9, 55 -> 11; NaN is not counted
    pred = np.array([27.4, 27.5, 32.4, 36.0, 39.0, 3.0, 26.0, 44.0, 55.0, np.nan])
    r = horizon_rates(pred, target, h, floor=5)
    # H^: 5 6 6 7 8 5 5 9 11 -; H: 6 6 6 6 8 5 5 10 10 -  -> exact 5, under 2, over 2 of 9
    assert r["n"] == 9
    assert r["exact"] == pytest.approx(5 / 9) and r["under"] == pytest.approx(2 / 9)
    assert r["over"] == pytest.approx(2 / 9)
    r0 = horizon_rates(pred, target, h, floor=None)
    # without the floor: 3 -> 1 < 2 (under), 26 -> 5 > 4 (over)
    assert r0["under"] == pytest.approx(3 / 9) and r0["over"] == pytest.approx(3 / 9)
    s = score(pred, target, h)
    assert s["h_under"] == r["under"] and s["n"] == 9
    assert s["rmse_ms"] == pytest.approx(np.sqrt(np.nanmean((pred - target) ** 2)))


def test_evaluate_reports_rates_of_persistence_on_a_known_series():
    # period-2 series 10, 40 ms: the lead-8 target equals the present sample -> persistence exact;
    # the RFC 6298 SRTT settles at 24/26 ms (5 samples): exact on 10 ms (floor 5), under on 40 (8)
    x = np.tile([10.0, 40.0], 300)
    from wncs_design.formats.predictor import GruParams, NodeModel

    m = NodeModel(name="rtt2", params=GruParams.random(4, seed=1), tau=10, offset_ms=25.0,
                  scale_ms=15.0)
    res = evaluate_series([m], RttSeries(x, 0.005, "syn", "rtt2"), horizon=7, train_fraction=0.5,
                          warmup=50)
    p = res["methods"]["persistence"]
    assert p["h_exact"] == 1.0 and p["h_under"] == 0.0 and p["rmse_ms"] == 0.0
    s = res["methods"]["rfc6298_srtt"]
    assert s["h_under"] == pytest.approx(0.5, abs=0.01) and s["h_exact"] == pytest.approx(0.5, abs=0.01)
    txt = format_report({"nodes": [res]})
    assert "H under" in txt and "floored at 5" in txt

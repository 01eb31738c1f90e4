"""Closed-loop Monte Carlo per RTT predictor (law C on the same traces): intervals and the command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wncs_design.sim.montecarlo import monte_carlo_predictors, t_interval, wilson_interval


def test_t_interval_by_hand():
    m, lo, hi = t_interval([1.0, 2.0, 3.0, float("inf")])     # inf (diverged) is left out
    half = 4.302652729911275 / np.sqrt(3.0)                   # t(0.975, 2) * s / sqrt(n), s = 1
    assert m == 2.0 and lo == pytest.approx(2.0 - half) and hi == pytest.approx(2.0 + half)
    assert np.isnan(t_interval([5.0])[1])


def test_predictors_share_traces_and_intervals(paper_gains_file):
    from wncs_design.formats.gainfile import read_gains

    gs = read_gains(paper_gains_file)
    res = monte_carlo_predictors(gs, {"persistence": "persistence", "oracle": "oracle"}, "C",
                                 ["severe"], 3, seed=4, duration_s=5.0, workers=1)
    t = res["table"]["severe"]
    for label in ("persistence", "oracle"):
        v = t[label]
        assert v["runs"] == 3
        assert v["ci95"] == list(wilson_interval(v["stable"], 3))
        runs = [o["runs"][f"C:{label}"] for o in res["monte_carlo"]["runs"]]
        rms = [r[res["rms_key"]] for r in runs if r["stable"]]
        assert v["rms_runs"] == len(rms)
        if rms:
            assert v["rms_tracking_mean"] == pytest.approx(np.mean(rms))
    d = t["persistence"]["rms_minus_persistence"]
    assert d["mean"] == 0.0 or d["runs"] == 0                 # paired with itself
    both = [o["runs"] for o in res["monte_carlo"]["runs"]
            if o["runs"]["C:oracle"]["stable"] and o["runs"]["C:persistence"]["stable"]]
    diff = [r["C:oracle"][res["rms_key"]] - r["C:persistence"][res["rms_key"]] for r in both]
    assert t["oracle"]["rms_minus_persistence"]["runs"] == len(diff)
    if diff:
        assert t["oracle"]["rms_minus_persistence"]["mean"] == pytest.approx(np.mean(diff))
    # one simulation per trace: both predictors saw the same trace (same peak, same seed)
    assert len(res["monte_carlo"]["runs"]) == 3


def test_cli_closed_loop_fits_and_runs(paper_gains_file, capsys):
    from test_rtt_train import _wncs

    r = _wncs(capsys, "rtt", "closed-loop", str(paper_gains_file), "--predictors",
              "ar,persistence", "--severities", "mild", "--runs", "2", "--fit-runs", "1",
              "--duration", "5", "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert set(res["table"]["mild"]) == {"ar", "persistence"}
    assert res["predictors"]["ar"].startswith("ar fitted on 1 generated")
    assert 0.0 <= res["table"]["mild"]["ar"]["p_stable"] <= 1.0

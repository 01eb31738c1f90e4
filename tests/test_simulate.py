"""Closed-loop simulation (Section V-C/V-D), RUN.h5 (wncs-run/1), Monte Carlo, `wncs simulate`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from test_runtime import paper_gains  # tests/ is on sys.path (rootdir-relative import)

from wncs_design.errors import DataError
from wncs_design.formats.run import read_run, write_run
from wncs_design.sim.montecarlo import make_trace, monte_carlo, wilson_interval
from wncs_design.sim.simulate import LinkDelays, reference_profile, run_simulation


def test_reference_profile_is_pm5_deg_with_ramps():
    r = reference_profile(int(40 / 0.005), 0.005) * 180 / math.pi
    assert r[0] == 0 and abs(r.max() - 5) < 1e-12 and abs(r.min() + 5) < 1e-12
    assert np.max(np.abs(np.diff(r))) <= 10 / (2 / 0.005) + 1e-12  # 10 deg over a 2 s ramp


def test_delays_from_trace_split():
    q1 = np.array([2, 3, 5, np.nan])
    q2 = np.array([3, 40, 2, 2])
    d = LinkDelays.from_samples(q1, q2, "uplink")
    assert list(d.ca) == [1, 1, 2, -1] and list(d.sc1) == [1, 2, 3, -1]
    assert list(d.cs2) == [0, 0, 0, 0] and list(d.sc2) == [3, 40, 2, 2]
    h = LinkDelays.from_samples(q1, q2, "half")
    assert list(h.cs2 + h.sc2) == [3, 40, 2, 2] and list(h.sc2) == [2, 20, 1, 1]


def test_calm_links_all_controllers_agree_and_stay_within_a_few_degrees():
    """Section V-D: with RTTs of 2-3 samples the three controllers behave alike."""
    gs = paper_gains()
    tr = make_trace("calm", 3, 12.0, gs.h, 0.0)
    d = LinkDelays.from_trace(tr, gs.h)
    res = run_simulation(gs, d, ["A", "B", "C", "D"], seed=3)
    s = res.summary()
    for c in "ABCD":
        assert s[c]["stable"], c
        assert s[c]["max_abs_alpha_deg"] < 3.0, (c, s[c])  # "within a few degrees"
    rms = [s[c]["rms_tracking_deg"] for c in "ABC"]
    assert max(rms) < 1.5 * min(rms)  # "agree closely": within 50 % of each other


def test_divergence_is_reported_not_a_nan_crash():
    gs = paper_gains()
    d = LinkDelays.constant(2000, ca=20, sc1=20, cs2=0, sc2=40)  # far beyond d_M = 17
    res = run_simulation(gs, d, ["A"], seed=0)
    s = res.summary()["A"]
    assert s["stable"] is False and 0 < s["diverged_at_s"] < 10
    assert s["rms_tracking_deg"] == float("inf")
    assert math.isfinite(s["max_abs_alpha_deg"]) and s["max_abs_alpha_deg"] <= 31


def test_run_file_round_trip(tmp_path):
    gs = paper_gains()
    d = LinkDelays.constant(400, 1, 1, 0, 2)
    res = run_simulation(gs, d, ["A", "C"], seed=1)
    p = write_run(tmp_path / "run.h5", res)
    r = read_run(p)
    assert r["attrs"]["schema"] == "wncs-run/1" and r["attrs"]["controllers"] == ["A", "C"]
    np.testing.assert_array_equal(r["controllers"]["C"]["x"], res.runs["C"].x)
    assert r["controllers"]["A"]["attrs"]["stable"] == res.runs["A"].stable
    assert list(r["delays"]["sc2"][:3]) == [2, 2, 2]


def test_read_run_rejects_other_files(tmp_path):
    import h5py

    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = "wncs-gains/1"
    with pytest.raises(DataError, match="schema"):
        read_run(p)
    with pytest.raises(DataError, match="no such file"):
        read_run(tmp_path / "missing.h5")


def test_wilson_interval_reference_values():
    # Wilson (1927) 95 %: 9/10 -> (0.5958, 0.9821); 0/10 -> (0, 0.2775); 50/100 -> (0.4038, 0.5962)
    for (k, n), ref in (((9, 10), (0.5958, 0.9821)), ((0, 10), (0.0, 0.2775)),
                        ((50, 100), (0.4038, 0.5962))):
        lo, hi = wilson_interval(k, n)
        assert abs(lo - ref[0]) < 1e-4 and abs(hi - ref[1]) < 1e-4


@pytest.mark.slow
def test_monte_carlo_local_pool_and_dask_agree():
    from dask.distributed import LocalCluster

    gs = paper_gains()
    kw = dict(severities=["severe"], runs=2, controllers=["A", "D"], duration_s=5.0,
              start_s=2.0, progress=False)
    local = monte_carlo(gs, workers=1, **kw)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cl:
        remote = monte_carlo(gs, scheduler=cl.scheduler_address, **kw)
    assert local["table"] == remote["table"]
    t = local["table"]["severe"]
    assert t["A"]["runs"] == 2 and 0 <= t["A"]["ci95"][0] <= t["A"]["p_stable"]


# ------------------------------------------------------------------ CLI


@pytest.fixture()
def files(tmp_path):
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.network.traces import write_trace

    g = tmp_path / "gains.h5"
    write_gains(g, paper_gains())
    t = tmp_path / "trace.csv"
    write_trace(t, make_trace("moderate", 5, 6.0, 0.005, 2.0))
    return g, t


def test_cli_simulate_json_and_outputs(files, tmp_path):
    from wncs_cli.main import cli

    g, t = files
    out, fig = tmp_path / "run.h5", tmp_path / "fig.png"
    r = CliRunner().invoke(cli, ["simulate", str(g), "--trace", str(t), "--controllers",
                                 "A,C,D", "--duration", "6", "--predictors", "persistence",
                                 "-o", str(out), "--plot", str(fig),
                                 "--json"])
    assert r.exit_code == 0, r.output
    js = json.loads(r.output)
    assert set(js) == {"A", "C", "D"}
    for v in js.values():
        assert {"stable", "rms_tracking_deg", "max_abs_alpha_deg", "max_abs_u"} <= set(v)
    assert read_run(out)["attrs"]["n_ticks"] == 1200 and fig.stat().st_size > 10_000


def test_cli_bad_trace_is_one_line_error(files, tmp_path, capsys):
    from wncs_cli.main import main

    g, _ = files
    bad = tmp_path / "bad.csv"
    bad.write_text("t,rtt1\n0,abc\n")
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(g), "--trace", str(bad)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "bad.csv" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_shared_predictor_called_once_per_tick_and_same_result():
    """B and C see the same RTTs on one trace: one predictor update per tick serves both, and
    the runs equal those with a private predictor per controller."""
    from wncs_design.runtime import PersistencePredictor

    calls = []

    class Counting(PersistencePredictor):
        def update(self, rtt_ms):
            calls.append(rtt_ms)
            return super().update(rtt_ms)

    gs = paper_gains()
    tr = make_trace("moderate", 4, 5.0, gs.h, 2.0)
    d = LinkDelays.from_trace(tr, gs.h)
    fac = lambda: [Counting(gs.h), Counting(gs.h)]  # noqa: E731
    both = run_simulation(gs, d, ["B", "C"], seed=4, predictors=fac)
    ticks = max(int(np.isfinite(r.u).sum()) for r in both.runs.values())  # until the last stops
    assert len(calls) == 2 * ticks  # two nodes, once per tick (not once per controller)
    for law in ("B", "C"):
        alone = run_simulation(gs, d, [law], seed=4, predictors="persistence")
        np.testing.assert_array_equal(both.runs[law].u, alone.runs[law].u)

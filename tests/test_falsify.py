"""The falsifier of the running loop (wncs_design.sim.falsify, `wncs falsify`): it finds the
growth just outside law A's constant-delay limit of the default gains (14/14 samples, issue 14's
table), none inside a small band where the loop is stable, and runs on a real Dask cluster."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from wncs_cli.main import main

from wncs_design.errors import InputError
from wncs_design.formats.gainfile import read_gains
from wncs_design.sim.falsify import (
    FAMILIES,
    Problem,
    default_band,
    falsify,
    growth_rate,
    parse_band,
    run_candidate,
    switching_family,
)

GAINS = Path(__file__).parent / "data" / "baseline_default.h5"


@pytest.fixture(scope="module")
def gs():
    return read_gains(GAINS)


def _const(T, a, b):
    return np.full(T, a, dtype=np.int64), np.full(T, b, dtype=np.int64)


def test_growth_rate_of_a_known_exponential():
    k = np.arange(1000)
    # an oscillating norm with envelope exp(0.003 k): the max-envelope slope is 0.003
    norms = np.exp(0.003 * k) * (1.5 + np.cos(0.7 * k))
    rate, ratio = growth_rate(norms, 25)
    assert rate == pytest.approx(0.003, rel=0.05) and ratio > 1
    rate, _ = growth_rate(np.exp(-0.002 * k), 25)
    assert rate == pytest.approx(-0.002, rel=1e-6)
    over = np.exp(0.5 * k)
    over[100:] = np.nan  # overflowed: the rate up to the last finite value
    assert growth_rate(over, 25)[0] == pytest.approx(0.5, rel=1e-6)
    over[30:] = np.nan  # too short for two windows: the average rate from the start
    assert growth_rate(over, 25)[0] == pytest.approx(0.5 * 29 / 30, rel=1e-6)


def test_constant_limit_of_law_a_by_brute_force():
    """The issue's table: law A of the default gains of then (K of the spec's own filter) is
    stable at constant 13/13 and diverges at 14/14 (both links). The real Controller on the
    noise-free plant shows the same edge."""
    prob = Problem(read_gains(GAINS.with_name("baseline_spec_kalman.h5")), "A", 800, 0,
                   window=30)
    r13, _ = run_candidate(prob, _const(800, 13, 13))
    r14, ratio = run_candidate(prob, _const(800, 14, 14))
    assert r13 < 0 < r14 and ratio > 1


def test_finds_divergence_just_outside_the_constant_limit(gs):
    """Band [2, 14] on both links (it holds the constant 14/14 at its corner): it must grow."""
    res = falsify(gs, "A", ((2, 14), (2, 14)), horizon=600, families=("constant", "switching"),
                  max_constant=4, workers=2, progress=False)
    assert res.grows and res.worst.rate > 1e-3
    assert set(res.by_family) == {"constant", "switching"}
    s = res.summary()
    assert s["grows"] and s["worst"]["rate"] == res.worst.rate
    # the worst sequence reproduces when run again on its own
    prob = Problem(gs, "A", 600, 0, window=30)
    assert run_candidate(prob, (res.worst.q1, res.worst.q2))[0] == pytest.approx(res.worst.rate)


def test_no_growth_inside_a_stable_band(gs):
    """Band [2, 4] on both links: every constant pair, switching between the extremes,
    sawtooths, random walks and the greedy search all decay (brute force over this band)."""
    res = falsify(gs, "A", ((2, 4), (2, 4)), horizon=400, random_walks=2, iterations=1, batch=4,
                  workers=2, progress=False)
    assert set(res.by_family) == set(FAMILIES)
    assert not res.grows and res.worst.rate < 0, res.summary()
    assert res.evaluated >= 9 + 20  # the 9 constant pairs and the switching patterns at least
    assert all(v < 0 for v in res.by_family.values())


def test_families_stay_inside_the_band():
    band = ((3, 9), (0, 5))
    for c in switching_family(band, 300):
        assert c.q1.min() >= 3 and c.q1.max() <= 9 and c.q2.min() >= 0 and c.q2.max() <= 5


def test_dask_local_cluster_gives_the_local_result(gs):
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    try:
        kw = dict(horizon=300, families=("constant", "optimizer"), iterations=1, batch=2,
                  progress=False)
        band = ((13, 14), (14, 14))
        rd = falsify(gs, "A", band, scheduler=cluster.scheduler_address, **kw)
    finally:
        cluster.close()
    rl = falsify(gs, "A", band, workers=1, **kw)
    assert rd.worst.rate == rl.worst.rate and rd.by_family == rl.by_family
    assert rd.grows


def test_bad_bands_and_laws(gs):
    assert parse_band("3:7", "--rtt1") == (3, 7) and parse_band("5", "x") == (5, 5)
    for bad in ("7:3", "a:b", "-1:4", "1:2:3"):
        with pytest.raises(InputError, match="--rtt1"):
            parse_band(bad, "--rtt1")
    with pytest.raises(InputError, match="law"):
        falsify(gs, "E", ((2, 4), (2, 4)))
    with pytest.raises(InputError, match="allowed"):
        falsify(gs, "A", ((2, 4), (2, 4)), families=("zigzag",))


def test_cli_json_and_errors(capsys):
    with pytest.raises(SystemExit) as e:
        main(["falsify", str(GAINS), "--rtt1", "14:14", "--horizon", "300", "--iterations",
              "0", "--workers", "1", "--json"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    d = json.loads(out)
    assert d["law"] == "A" and d["rtt1"] == [14, 14] and d["rtt2"] == [14, 14] and d["grows"]
    assert d["worst"]["runs"][0][:2] == [14, 14] and math.isfinite(d["worst_rate"])
    assert sum(n for *_, n in d["worst"]["runs"]) == 300  # the whole sequence, run-length coded
    with pytest.raises(SystemExit) as e:
        main(["falsify", str(GAINS), "--rtt1", "9:2"])
    assert e.value.code == 2 and "--rtt1" in capsys.readouterr().err


def test_default_band_is_the_certified_box_else_idealised(gs):
    box = {"certified": True, "rtt_min_samples": np.array([2, 3]),
           "rtt_max_samples": np.array([4, 9])}
    band, src = default_band(gs.replace(running_loop={"A": box}), "A")
    assert band == ((2, 4), (3, 9)) and "certified running loop" in src
    band, src = default_band(gs.replace(running_loop={"A": {**box, "certified": False}}), "A")
    assert band == ((gs.d_m, gs.d_M), (gs.d_m, gs.d_M)) and "idealised (14)" in src

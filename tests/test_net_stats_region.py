"""`wncs net stats TRACE --gains GAINS`: the share of a trace inside the certified running-loop
box and the longest excursion (network.stats.region_stats), on synthetic traces whose answer is
known by construction."""

from __future__ import annotations

import json

import numpy as np
import pytest
from wncs_cli.main import main

from wncs_design.formats.gainfile import GainSet, write_gains
from wncs_design.lmi import running_loop as rl
from wncs_design.network.stats import region_stats
from wncs_design.network.traces import Trace, write_trace

H = 0.005
R = 3  # the square box certified below for the tiny loop (rtt in [1, 3])


def _trace(q1, q2, indexing="receive") -> Trace:
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    # RTT exactly q h [ms]: eq. (2) gives q back (ceil with its 1e-6 guard)
    return Trace(np.arange(q1.size) * H, np.c_[q1, q2] * 1000 * H, ["rtt1", "rtt2"], H,
                 {"indexing": indexing})


def _known():
    """1000 ticks: q = R everywhere (inside, at the edge) except ticks 100..129 at R + 1 on
    link 1 (30 outside), 500..509 at 0 on link 2 (below rtt_min = 1: 10 outside), a lost
    receive-indexed sample at 800 (age R + 1: 1 outside)."""
    q1, q2 = np.full(1000, R, float), np.full(1000, R, float)
    q1[100:130] = R + 1
    q2[500:510] = 0
    q1[800] = np.nan
    return q1, q2


def test_known_fraction_and_longest_excursion():
    s = region_stats(_trace(*_known()), [1, 1], [R, R])
    assert s["outside_ticks"] == 41 and s["excursions"] == 3
    assert s["inside_fraction"] == pytest.approx(959 / 1000)
    ex = s["longest_excursion"]
    assert (ex["samples"], ex["start_tick"], ex["max_age_samples"][0]) == (30, 100, R + 1)
    assert ex["ms"] == pytest.approx(150.0) and ex["start_s"] == pytest.approx(0.5)
    # off by one either way changes the answer: the box's edges are where they should be
    wide = region_stats(_trace(*_known()), [1, 1], [R + 1, R + 1])
    assert wide["outside_ticks"] == 10
    narrow = region_stats(_trace(*_known()), [1, 1], [R - 1, R - 1])
    assert narrow["outside_ticks"] == 1000 and narrow["inside_fraction"] == 0.0
    low = region_stats(_trace(*_known()), [0, 0], [R, R])
    assert low["outside_ticks"] == 31


def test_send_indexed_loss_shows_as_a_ramp():
    # send-indexed: packets 200..204 lost, the held age ramps R, R+1, ... until packet 205
    # arrives at tick 205 + R: ticks 205 .. 205 + R - 1 see ages R + 1 .. R + 5 > R
    q1, q2 = np.full(600, R, float), np.full(600, R, float)
    q1[200:205] = np.nan
    s = region_stats(_trace(q1, q2, "send"), [1, 1], [R, R])
    assert s["outside_ticks"] == 5 and s["longest_excursion"]["max_age_samples"][0] == R + 5


def tiny() -> GainSet:
    return GainSet(Ad=np.array([[0.9, 0.05], [0.0, 0.8]]), Bd=np.array([[0.1], [0.1]]),
                   C=np.eye(2), C_track=np.array([[1.0, 0.0]]), F0=np.array([[-1.0, -0.5]]),
                   F1=np.array([[0.2, 0.0]]), G=np.array([[0.1]]), H0=np.array([[0.0]]),
                   K=0.3 * np.eye(2), h=H, L=1, d_m=0, d_M=0)


def test_cli_text_json_and_unverified(tmp_path, capsys):
    gs = tiny()
    c = rl.certify_box(gs, "A", [1, 1], [R, R], "jensen")
    assert c.certified
    reg = rl.Region("A", True, [1, 1], box=[R, R], certificate=c, criterion="jensen")
    entry = rl.certificate_entry(reg, H)
    g = write_gains(tmp_path / "g.h5", gs.replace(running_loop={"A": entry}))
    tr = write_trace(tmp_path / "t.h5", _trace(*_known()))

    def run(*args):
        with pytest.raises(SystemExit) as e:
            main([str(a) for a in args])
        return e.value.code, capsys.readouterr().out

    code, out = run("net", "stats", tr, "--gains", g, "--json")
    assert code == 0
    row = json.loads(out)["certified_region"][0]
    assert row["law"] == "A" and row["outside_ticks"] == 41
    assert row["longest_excursion"]["samples"] == 30
    code, out = run("net", "stats", tr, "--gains", g)
    assert code == 0 and "95.90 % of ticks inside" in out and "30 samples (150 ms)" in out
    # a tampered certificate is not re-verified: no region claimed
    bad = dict(entry)
    bad["matrices"] = {k: -v if k == "P" else v for k, v in entry["matrices"].items()}
    g2 = write_gains(tmp_path / "bad.h5", gs.replace(running_loop={"A": bad}))
    code, out = run("net", "stats", tr, "--gains", g2, "--law", "A")
    assert code == 0 and "no certified region" in out and "% of ticks" not in out

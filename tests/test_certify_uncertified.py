"""`wncs certify GAINS` for laws with no running-loop certificate (issue 14, item 7): an
explicit "not certified" with the falsifier's worst case (sim.falsify.worst_case) in the band
it states, in text, --json and the gain file's entry."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wncs_design.formats.gainfile import GainSet, read_gains, write_gains
from wncs_design.sim.falsify import Problem, run_candidate, worst_case

WNCS = [sys.executable, "-c", "from wncs_cli.main import main; main()"]
GAINS = Path(__file__).parent / "data" / "baseline_default.h5"


def test_worst_case_of_law_b_grows_on_the_idealised_band():
    # the table: law B of the default gains diverges at constant 14/14; the band the
    # file claims for (14), [5, 36], holds such sequences: the small budget must find growth
    gs = read_gains(GAINS)
    wc = worst_case(gs, "B", workers=2)
    assert wc["rtt1"] == [gs.d_m, gs.d_M] and "idealised (14)" in wc["band_source"]
    assert wc["grows"] and wc["worst_growth"] > 1e-3
    # the reported growth is the real Controller's: replaying the worst sequence gives it back
    runs = wc["worst_sequence"]["runs"]
    assert wc["worst_sequence"]["n_runs"] == len(runs) == 1  # a constant pair
    q1, q2 = (np.full(wc["horizon"], runs[0][i], dtype=np.int64) for i in (0, 1))
    prob = Problem(gs, "B", wc["horizon"], 0, window=max(25, 2 * gs.d_M + 2))
    assert run_candidate(prob, (q1, q2))[0] == pytest.approx(wc["worst_growth"])


def test_worst_case_in_a_stable_band_finds_no_growth():
    gs = read_gains(GAINS)
    wc = worst_case(gs, "A", ((2, 4), (2, 4)), workers=1)
    assert wc["band_source"] == "given" and not wc["grows"] and wc["worst_growth"] < 0


def test_cli_uncertified_law_has_the_falsifier_worst_case(tmp_path: Path):
    gs = GainSet(Ad=np.array([[0.9, 0.05], [0.0, 0.8]]), Bd=np.array([[0.1], [0.1]]),
                 C=np.eye(2), C_track=np.array([[1.0, 0.0]]), F0=np.array([[-1.0, -0.5]]),
                 F1=np.array([[0.2, 0.0]]), G=np.array([[0.1]]), H0=np.array([[0.0]]),
                 K=0.3 * np.eye(2), h=0.005, L=1, d_m=1, d_M=3)
    g = write_gains(tmp_path / "tiny.h5", gs)
    out = tmp_path / "cert.h5"
    r = subprocess.run([*WNCS, "certify", str(g), "--law", "D", "--criterion", "jensen",
                        "--json", "-o", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)["laws"][0]
    assert d["law"] == "D" and d["certified"] is False and d["rtt1_max_samples"] is None
    assert d["falsifier"]["rtt1"] == [1, 3] and d["falsifier"]["evaluated"] >= 9
    assert np.isfinite(d["worst_growth"]) and d["worst_sequence"]["runs"]
    e = read_gains(out).running_loop["D"]
    assert not e["certified"] and float(e["falsify_worst_rate"]) == pytest.approx(d["worst_growth"])
    r = subprocess.run([*WNCS, "certify", str(g), "--law", "D", "--criterion", "jensen"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "law D: not certified" in r.stdout and "falsifier (runtime Controller, rtt1 1:3" in r.stdout
    r = subprocess.run([*WNCS, "certify", str(g), "--law", "D", "--criterion", "jensen",
                        "--no-falsify", "--json"], capture_output=True, text=True, timeout=600)
    assert "worst_growth" not in json.loads(r.stdout)["laws"][0]

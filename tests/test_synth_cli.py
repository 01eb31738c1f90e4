"""CLI tests of ``wncs certify`` and ``wncs synth-lmi`` (fast paths only)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

WNCS = [sys.executable, "-c", "from wncs_cli.main import main; main()"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*WNCS, *args], capture_output=True, text=True, timeout=300)


EX1 = """\
# Gao & Chen 2007 / Seuret et al. 2015 Example 1
A: [[0.8, 0.0], [0.05, 0.9]]
A_d: [[-0.1, 0.0], [-0.2, -0.1]]
d_m: 2
d_M_max: 12
"""


def test_certify_delayspec_json(tmp_path: Path):
    f = tmp_path / "ex1.yaml"
    f.write_text(EX1)
    r = run("certify", str(f), "--criterion", "jensen", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["d_m"] == 2
    (row,) = out["criteria"]
    assert row["criterion"] == "jensen" and row["certified"] is True
    assert 3 <= row["d_M"] <= 12 and row["margin"] > 0


def test_certify_bad_input_one_line_exit_2(tmp_path: Path):
    f = tmp_path / "bad.yaml"
    f.write_text("A: [[1, 0], [0, 1]]\nA_d: [[0.1, 0]]\nd_m: 2\n")
    r = run("certify", str(f))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert "A_d" in r.stderr and "bad.yaml" in r.stderr and "Traceback" not in r.stderr
    f.write_text("A: [[1]]\nA_d: [[0.1]]\nd_m: -1\n")
    r = run("certify", str(f))
    assert r.returncode == 2 and "d_m" in r.stderr


def test_synth_lmi_infeasible_exit_1_and_no_file(tmp_path: Path):
    # constant delays >= 40 cannot be stabilised by any static feedback (issue 3): d_m = 45
    out = tmp_path / "g.h5"
    spec = Path(__file__).resolve().parents[1] / "specs" / "pendulum_manipulator.yaml"
    r = run("synth-lmi", str(spec), "--dm", "45", "-o", str(out), "--quiet")
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stderr.startswith("error:") and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.slow
def test_certify_gain_file_paper_F0(tmp_path: Path):
    root = Path(__file__).resolve().parents[1]
    g = tmp_path / "paper.h5"
    r = run("gains", "import", str(root / "specs" / "paper_gains.yaml"), "-o", str(g))
    assert r.returncode == 0, r.stderr
    # --law D: no running-loop search here (law A's is measured in benchmarks/bench_loop.py)
    r = run("certify", str(g), "--criterion", "jensen", "--law", "D", "--json")
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(r.stdout)["criteria"]
    # measured: the paper's F0 is certified for d in [5, 11] by Jensen+RCC and [5, 14] by the
    # augmented Wirtinger criterion, below the printed d_M = 17 (see the issue-3 report)
    assert row["certified"] and 5 < row["d_M"] <= row["constant_delay_max_stable"]

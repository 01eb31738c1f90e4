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


@pytest.mark.slow
def test_synth_is_synth_lmi_then_tune_g_then_kalman(tmp_path: Path, paper_spec):
    """`wncs synth` (the design stage in one command) writes the gains that `wncs synth-lmi`
    followed by `wncs tune-g` give, with the steady-state Kalman gain K of (16) of the spec.
    Cheap options: no LQR scan, no gain-scale search, no improvement (the spec's LQR gain is
    analyzed by bisection)."""
    import numpy as np
    from click.testing import CliRunner
    from wncs_cli.main import cli

    from wncs_design.formats.gainfile import read_gains
    from wncs_design.lti.kalman import steady_state_kalman

    spec = str(Path(__file__).resolve().parents[1] / "specs" / "pendulum_manipulator.yaml")
    cheap = ["--no-scan", "--no-scale", "--max-iters", "0", "--quiet"]
    runner = CliRunner()
    r = runner.invoke(cli, ["synth", spec, *cheap, "-o", str(tmp_path / "g.h5"), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    r = runner.invoke(cli, ["synth-lmi", spec, *cheap, "-o", str(tmp_path / "a.h5")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["tune-g", str(tmp_path / "a.h5"), "-o", str(tmp_path / "b.h5")])
    assert r.exit_code == 0, r.output
    g, b = read_gains(tmp_path / "g.h5"), read_gains(tmp_path / "b.h5")
    assert g.d_M == b.d_M == out["d_M"] and out["certified"] and g.certificate["certified"]
    np.testing.assert_array_equal(g.F0, b.F0)
    np.testing.assert_allclose(g.G, b.G, rtol=0, atol=1e-12)
    # the spec deploys law T (deployment.kalman: margin by default): K is the Kalman gain of
    # (16) for (beta W, V), beta the one recorded, chosen for law T's certified input margin
    beta = g.provenance["kalman"]["law_t_choice"]["beta"]
    K = steady_state_kalman(g.Ad, g.Bd, g.C, beta * paper_spec.design.kalman_W,
                            paper_spec.design.kalman_V)
    np.testing.assert_allclose(g.K, K, rtol=1e-12, atol=1e-14)
    assert {"tune_g", "kalman"} <= set(g.provenance)
    assert g.tuning["bracket"] is not None and out["rho"] < 1.0

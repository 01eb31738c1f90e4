"""`wncs run`: the stages with their manifest, a rerun that skips unchanged stages, and reruns of
exactly the stages downstream of a change.

Cheap options keep it fast: the pipeline starts from the paper's printed gains (--gains, which
replaces the LMI synthesis: the synthesis itself is tested by tests/test_lmi*.py and its run
time is reported by benchmarks), d_M = 14 (certified), a sweep on d = 0..20, a 2 s simulation
with the persistence predictor.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from wncs_design.formats.gainfile import read_gains, write_gains
from wncs_design.pipeline import run as pipeline
from wncs_design.pipeline.run import STAGES, Options, run_pipeline


@pytest.fixture(scope="module")
def setup(paper_gains_file, default_spec_file, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    gp = tmp / "start.h5"
    write_gains(gp, read_gains(paper_gains_file).replace(d_M=14))
    spec = tmp / "spec.yaml"
    shutil.copyfile(default_spec_file, spec)
    text = spec.read_text().replace("min_d_M: 17", "min_d_M: 14")
    assert "min_d_M: 14" in text
    # the predictor stage: persistence is forced below; its closed loop kept small
    spec.write_text(text + "\nrtt:\n  closed_loop_runs: 1\n  closed_loop_duration: 4\n")
    opts = Options(gains=str(gp), delays="0:20", duration_s=2.0, predictors="persistence",
                   solvers=("CLARABEL",), workers=1, progress=False)
    out = tmp / "out"
    first = run_pipeline(spec, out, options=opts)
    return {"spec": spec, "out": out, "opts": opts, "first": first}


def _status(res) -> dict[str, str]:
    return {r.name: r.status for r in res.records}


def test_first_run_does_every_stage(setup):
    res, out = setup["first"], setup["out"]
    st = _status(res)
    assert st["identify"] == "not needed"  # the default spec names no logs
    assert all(st[s] == "done" for s in STAGES[1:]), st
    for f in ("gains_lmi.h5", "gains_tuned.h5", "gains.h5", "sweep.h5", "predictor.json",
              "trace.h5", "run.h5", "check.json", "check.xml", "report.html", "report.pdf",
              "manifest.json"):
        assert (out / f).is_file(), f
    # the forced predictor: no selection, no predictor file; the simulation and report use it
    assert not (out / "predictor.h5").exists()
    pred = json.loads((out / "predictor.json").read_text())
    assert pred["mode"] == "forced" and pred["use"] == "persistence"
    assert pred["closed_loop"]["ran"] and pred["closed_loop"]["settings"]["runs"] == 1
    man = json.loads((out / "manifest.json").read_text())
    assert man["schema"] == "wncs-pipeline/1"
    for s in STAGES[1:]:
        rec = man["stages"][s]
        assert rec["status"] == "done" and rec["wall_s"] >= 0
        assert rec["inputs"]["code"] and rec["outputs"]
    assert man["stages"]["report"]["facts"]["margins_ok"] is True
    assert man["stages"]["simulate"]["facts"]["predictors"] == "persistence"
    assert man["stages"]["report"]["facts"]["sections"]["predictor"] is True
    html = (out / "report.html").read_text()
    assert "RTT predictor" in html and "forced by simulation.predictors" in html
    chk = json.loads((out / "check.json").read_text())
    assert chk["ok"] and chk["margins"]["d_M"] == 14
    # the final gain file: tuned G, K of (16) recomputed from the spec, provenance of each stage
    gs = read_gains(out / "gains.h5")
    assert {"tune_g", "kalman", "pipeline_synth"} <= set(gs.provenance)
    assert gs.tuning["d"] == 14 and gs.tuning["stable"]


def test_rerun_with_nothing_changed_skips_everything(setup):
    before = {p.name: p.stat().st_mtime_ns for p in setup["out"].iterdir()}
    res = run_pipeline(setup["spec"], setup["out"], options=setup["opts"])
    st = _status(res)
    assert all(st[s] == "skipped" for s in STAGES[1:]), st
    after = {p.name: p.stat().st_mtime_ns for p in setup["out"].iterdir()}
    changed = {k for k in after if after[k] != before.get(k)}
    assert changed == {"manifest.json"}
    assert "0 stage(s) ran" in res.summary_line()


@pytest.mark.slow  # subprocesses: a fresh interpreter imports cvxpy and compiles the SDP
def test_cli_run_rerun_without_torch_and_bad_spec(wncs, setup, tmp_path):
    o = setup["opts"]
    args = ["run", str(setup["spec"]), "-o", str(setup["out"]), "--gains", o.gains, "--delays",
            o.delays, "--duration", str(o.duration_s), "--predictors", o.predictors,
            "--solver", "CLARABEL", "--workers", "1"]
    # the README's main job must work on a fresh clone without torch: block its import
    # (a meta-path finder that refuses it: sys.modules['torch'] = None would confuse scipy)
    code = ("import sys\n"
            "class NoTorch:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'torch':\n"
            "            raise ImportError('torch is blocked by the test')\n"
            "sys.meta_path.insert(0, NoTorch())\n"
            "from wncs_cli.main import main\n"
            f"main({args!r})\n")
    # bring the manifest up to date with the source as it is now (in this shared tree other
    # modules may be edited while the tests run; the code hash is cached per process)
    pipeline.clear_code_cache()
    run_pipeline(setup["spec"], setup["out"], options=o)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("unchanged, skipped") == len(STAGES) - 1
    assert "0 stage(s) ran" in r.stdout and "margins hold" in r.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  type: pendulum_manipulator\n  h: -1\n")
    r = wncs("run", bad, "-o", tmp_path / "o")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and str(bad) in r.stderr


def test_change_reruns_only_downstream(setup):
    spec = setup["spec"]
    # the requirements feed only the report
    spec.write_text(spec.read_text().replace("max_rho: 1.0", "max_rho: 0.9999"))
    st = _status(run_pipeline(spec, setup["out"], options=setup["opts"]))
    assert st["report"] == "done"
    assert all(st[s] == "skipped" for s in ("synth", "tune", "kalman", "analyze", "predictor",
                                            "simulate"))
    # a deleted output reruns its stage; its unchanged content leaves the rest skipped
    (setup["out"] / "sweep.h5").unlink()
    opts = setup["opts"]
    st = _status(run_pipeline(spec, setup["out"], options=opts, only="analyze"))
    assert st["analyze"] == "done" and st["report"] == "not run"
    assert all(st[s] == "skipped" for s in ("synth", "tune", "kalman"))


def test_forced_stage_and_bad_stage_name(setup):
    from wncs_design.errors import InputError

    st = _status(run_pipeline(setup["spec"], setup["out"], options=setup["opts"],
                              force=("kalman",), only="kalman"))
    assert st["kalman"] == "done" and st["tune"] == "skipped"
    with pytest.raises(InputError, match="unknown stage 'synthh'"):
        run_pipeline(setup["spec"], setup["out"], options=setup["opts"], force=("synthh",))


# ----------------------------------------------------------------------------- the stage table
def test_stage_table_is_consistent():
    """Every stage's code modules exist, its function resolves, and each OUTDIR file it reads is
    written by an earlier stage (the table is what the manifest hashes: a typo would silently
    hash nothing)."""
    import importlib.util

    from wncs_design.pipeline import stages

    assert STAGES == stages.NAMES == tuple(s.name for s in stages.STAGES)
    written: set[str] = set()
    for st in stages.STAGES:
        assert callable(st.resolve()), st.name
        for mod in st.code:
            assert importlib.util.find_spec(mod) is not None, (st.name, mod)
        for key, src in st.inputs.items():
            if src in ("spec", "design_spec", "logs", "traces") or src.startswith("option:"):
                continue
            assert src.rstrip("?") in written, (st.name, key, src)
        assert set(st.options) <= set(Options.__dataclass_fields__), st.name
        written |= set(st.outputs)


def test_cli_and_pipeline_share_stage_defaults():
    """`wncs analyze` and `wncs run` sweep the same delays by default (they had drifted: 1:60
    against 0:60), and `wncs tune-g`'s scan is the stage's."""
    from wncs_cli.analyze import analyze_cmd, tune_g_cmd

    from wncs_design.pipeline import stages

    default = {p.name: p.default for p in analyze_cmd.params}
    assert default["delays"] == stages.DEFAULT_DELAYS == stages.stage("analyze").options["delays"]
    assert Options().get("delays", "analyze") == stages.DEFAULT_DELAYS
    assert {p.name: p.default for p in tune_g_cmd.params}["n_scan"] == stages.DEFAULT_N_SCAN


def test_tune_bracket_fallback(paper_gains_file, paper_spec):
    """One fallback for the G bracket (CLI and pipeline): the spec's, else the gain file's
    previous tuning bracket, else the default."""
    from wncs_design.pipeline.stages import DEFAULT_G_BRACKET, tune_bracket

    gs = read_gains(paper_gains_file)
    assert tune_bracket(paper_spec, gs) == tuple(paper_spec.design.G_bracket)
    assert tune_bracket(None, gs.replace(tuning={"bracket": [-0.2, 0.3]})) == (-0.2, 0.3)
    assert tune_bracket(None, gs.replace(tuning={})) == DEFAULT_G_BRACKET


def test_run_solver_option_reaches_the_synthesis(default_spec_file, tmp_path, monkeypatch):
    """`wncs run --solver SCS` hands SCS to every SDP of the synthesis (it used to be dropped,
    so the synthesis always ran CLARABEL first). The solver entry is replaced by a recorder
    that fails every solve, so the synthesis stops at once and fails the stage."""
    from click.testing import CliRunner
    from wncs_cli.main import cli

    from wncs_design.lmi import analysis

    used: list[str] = []

    def fake_solve(_self, solver):
        used.append(solver)
        return "solver_error: recorded by the test", float("nan"), {}

    monkeypatch.setattr(analysis.CertProblem, "solve", fake_solve)
    r = CliRunner().invoke(cli, ["run", str(default_spec_file), "-o", str(tmp_path / "out"),
                                 "--only", "synth", "--solver", "scs", "--no-progress"])
    assert r.exit_code != 0
    assert used and set(used) == {"SCS"}, used
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["stages"]["synth"]["status"] == "failed"
    assert "SCS" in manifest["stages"]["synth"]["message"]

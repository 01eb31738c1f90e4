"""The console entry point: --help everywhere, --version, JSON output, and clean bad-input errors."""

import json

import click
import numpy as np
import pytest
from conftest import PAPER_AD, PAPER_BD, SPECS
from wncs_cli.main import cli, main


def _run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def _all_commands(group, prefix=()):
    for name, cmd in group.commands.items():
        yield (*prefix, name)
        if isinstance(cmd, click.Group):
            yield from _all_commands(cmd, (*prefix, name))


def test_version_and_help_on_every_command(capsys):
    code, out, _ = _run(capsys, "--version")
    assert code == 0 and "wncs, version" in out
    names = list(_all_commands(cli))
    assert {("plant",), ("gains", "import"), ("gains", "show")} <= set(names)
    for path in names:
        code, out, _ = _run(capsys, *path, "--help")
        assert code == 0 and "Usage:" in out, path


def test_plant_json_reproduces_eq35(capsys):
    code, out, _ = _run(capsys, "plant", SPECS / "pendulum_manipulator.yaml", "--json")
    d = json.loads(out)
    assert code == 0 and d["h"] == 0.005 and d["L"] == 5
    assert np.abs(np.array(d["Ad"]) - PAPER_AD).max() <= 0.5e-4
    assert np.abs(np.array(d["Bd"]) - PAPER_BD).max() <= 0.5e-4


def test_gains_import_and_show(capsys, tmp_path):
    out_file = tmp_path / "paper.h5"
    code, _, _ = _run(capsys, "gains", "import", SPECS / "paper_gains.yaml", "-o", out_file)
    assert code == 0
    code, out, _ = _run(capsys, "gains", "show", out_file, "--json")
    d = json.loads(out)
    assert code == 0 and d["d_M"] == 17 and d["G"] == [[-0.002]]


def _bad(tmp_path, kind):
    p = tmp_path / ("bad.h5" if kind in ("foreign_h5", "garbage_h5") else "bad.yaml")
    text = (SPECS / "pendulum_manipulator.yaml").read_text()
    if kind == "malformed":
        p.write_text("plant: [unclosed\n")
    elif kind == "unknown_key":
        p.write_text(text.replace("  d_m: 5", "  dm: 5"))
    elif kind == "missing_field":
        p.write_text(text.replace("  h: 0.005", "  # h removed"))
    elif kind == "shape":
        p.write_text(text.replace("Q: [10, 1, 10, 1]", "Q: [10, 1]"))
    elif kind == "non_finite":
        p.write_text(text.replace("R: 1000", "R: .inf"))
    elif kind == "missing_file":
        p = tmp_path / "nope.yaml"
    elif kind == "garbage_h5":
        p.write_bytes(b"junk" * 100)
    elif kind == "foreign_h5":
        import h5py

        with h5py.File(p, "w") as f:
            f["x"] = 1
    return p


@pytest.mark.parametrize("kind,cmd", [
    ("malformed", "plant"), ("unknown_key", "plant"), ("missing_field", "plant"),
    ("shape", "design"), ("non_finite", "design"), ("missing_file", "plant"),
    ("garbage_h5", "show"), ("foreign_h5", "show"),
])
def test_bad_input_one_line_exit_2(capsys, tmp_path, kind, cmd):
    p = _bad(tmp_path, kind)
    argv = {"plant": ["plant", p], "design": ["design", p, "-o", tmp_path / "o.h5"],
            "show": ["gains", "show", p]}[cmd]
    code, out, err = _run(capsys, *argv)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(p) in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


def test_debug_shows_traceback(tmp_path):
    from conftest import run_wncs

    p = _bad(tmp_path, "unknown_key")
    r = run_wncs("--debug", "plant", p)
    assert r.returncode != 0 and "Traceback" in r.stderr
    r = run_wncs("plant", p)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "did you mean" in r.stderr


def test_shared_options_defined_once():
    """--json, -o/--output, --duration, --seed, --h, --solver, --criterion, --scheduler,
    --workers, --progress and --quiet are defined only in cli/options.py (the command modules
    used to repeat them and drift); criterion choices are the library's."""
    import re
    from pathlib import Path

    import wncs_cli

    from wncs_design.lmi.criteria import CRITERIA

    pat = re.compile(r'click\.option\([^)]*"(--json|--output|--duration|--seed|--h|--solver|'
                     r'--criterion|--scheduler|--workers|--progress/--no-progress|--quiet)"')
    for f in sorted(Path(wncs_cli.__path__[0]).glob("*.py")):
        if f.name != "options.py":
            assert not pat.search(f.read_text()), f"{f.name} defines a shared option again"

    def params(c):
        for sub in getattr(c, "commands", {}).values():
            yield from params(sub)
        yield from ((c.name, p) for p in c.params)

    seen = 0
    for name, p in params(cli):
        if "--criterion" in getattr(p, "opts", ()):
            assert tuple(p.type.choices) == CRITERIA, name
            seen += 1
        if "--solver" in getattr(p, "opts", ()):
            assert p.name == "solvers", name
    assert seen >= 4   # synth, synth-lmi, certify, check


def test_show_versions(capsys, monkeypatch):
    """`wncs --show-versions` names the installed versions and solvers, and runs the compiled
    GRU rollout once against the numpy rollout (a wrong kernel is reported as not running)."""
    import cvxpy
    from wncs_cli import versions as ver

    from wncs_design import __version__
    from wncs_design.runtime import gru_rollout

    code, out, _ = _run(capsys, "--show-versions")
    assert code == 0
    lines = dict(line.split(":", 1) for line in out.strip().splitlines())
    assert lines["wncs"].strip() == __version__ and lines["numpy"].strip() == np.__version__
    assert lines["cvxpy_solvers"].strip() == ", ".join(sorted(cvxpy.installed_solvers()))
    assert "casadi_ipopt" in lines and "torch" in lines and "distributed" in lines
    built = gru_rollout.compiled_available()
    assert lines["gru_rollout_compiled"].strip().startswith("built, runs" if built else "not built")
    if built:
        real = gru_rollout.CompiledRollout.step
        monkeypatch.setattr(gru_rollout.CompiledRollout, "step",
                            lambda self, x: real(self, x) + 1e-3)
        assert ver._compiled_rollout()["runs"] is False
    monkeypatch.setattr(ver, "_version", lambda dist: None if dist == "torch" else "1")
    assert "torch:                not installed" in ver.format_versions(ver.versions())


def test_help_summaries_are_whole_sentences(capsys):
    """`wncs --help` (and each group's) shows every command's first sentence, never click's
    summary cut at "eq." or "Fig." (issue 15, item 7)."""
    from wncs_cli.main import ABBREVIATIONS, summary

    assert summary("Run eq. (14) on Fig. 8 data (e.g. a trace). More.") == \
        "Run eq. (14) on Fig. 8 data (e.g. a trace)."
    assert summary("The real-time loop of Fig. 8: " + "x " * 60 + ".") == "The real-time loop of Fig. 8."
    groups = [()] + [p for p in _all_commands(cli) if isinstance(_cmd(p), click.Group)]
    seen = 0
    for g in groups:
        code, out, _ = _run(capsys, *g, "--help")
        assert code == 0
        table = " ".join(out.split("Commands:", 1)[1].split())
        grp = _cmd(g) if g else cli
        for name, cmd in grp.commands.items():
            s = cmd.get_short_help_str()
            assert s == summary(cmd.help) and s in table, (g, name, s)
            last = s.rstrip(".").rsplit(" ", 1)[-1].lstrip("(").lower()
            assert not s.endswith("...") and last not in ABBREVIATIONS, (g, name, s)
            seen += 1
    assert seen >= 25


def _cmd(path):
    c = cli
    for p in path:
        c = c.commands[p]
    return c


def test_synth_lmi_says_when_d_M_is_capped_by_the_search_range(tmp_path, capsys):
    """A d_M at d_M_range's upper end is reported as capped, never as 'stable up to' the cap;
    a progress line claiming more says that the result stops at the cap."""
    from wncs_design.pipeline.stages import capped_note, honest_progress

    spec = tmp_path / "dc.yaml"
    spec.write_text((SPECS / "examples" / "dc_motor.yaml").read_text()
                    .replace("d_M_range: [2, 20]", "d_M_range: [2, 4]"))
    code, out, err = _run(capsys, "synth-lmi", spec, "--no-scan", "--no-scale", "--max-iters", "0",
                          "-o", tmp_path / "g.h5")
    assert code == 0, err
    assert "certified d in [1, 4]" in out and "capped by d_M_range" in out
    assert "stable up to" not in out and "none beyond the cap was scanned" in out
    assert all(int(d) <= 4 for d in __import__("re").findall(r"d_M=(\d+)", err))
    lines = []
    say = honest_progress(lines.append, 20)
    say("improve (Nelder-Mead): certified d_M=22 after 10 SDPs")
    say("gain scale 0.4: certified d_M=20")
    assert "capped at d_M = 20" in lines[0] and lines[1] == "gain scale 0.4: certified d_M=20"
    assert capped_note({"d_M_cap": 20, "d_m": 1, "constant_delay_max_stable": 9}, 7) == \
        "constant delays stable up to 9"


def test_output_folders_only_the_last_is_created(tmp_path, capsys, paper_gains_file):
    """`simulate -o` says what it wrote; a missing folder is created only when its parent
    exists, else a one-line error (exit 2) and nothing is created."""
    from wncs_design.network.traces import Trace, write_trace

    t = tmp_path / "t.csv"
    write_trace(t, Trace(0.005 * np.arange(200), np.full((200, 2), 10.0), ["rtt1", "rtt2"],
                         0.005, {}))
    code, out, err = _run(capsys, "simulate", paper_gains_file, "--trace", t, "--controllers", "A",
                          "--predictors", "persistence", "-o", tmp_path / "new" / "run.h5")
    assert code == 0, err
    assert f"wrote {tmp_path / 'new' / 'run.h5'} (RUN.h5, wncs-run/1): 1 run(s) (A), 200 ticks" in out
    deep = tmp_path / "typo" / "deeper" / "run.h5"
    code, out, err = _run(capsys, "simulate", paper_gains_file, "--trace", t, "--controllers", "A",
                          "--predictors", "persistence", "-o", deep)
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "its parent" in err and str(tmp_path / "typo") in err
    assert not (tmp_path / "typo").exists()
    code, _, err = _run(capsys, "run", "--only", "synth", "-o", tmp_path / "typo2" / "out")
    assert code == 2 and "its parent" in err and not (tmp_path / "typo2").exists()


def test_gains_show_prints_names_units_nodes_limits(capsys, tmp_path):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.spec.loader import load_spec

    g = write_gains(tmp_path / "g.h5", nominal_gainset(load_spec(SPECS / "examples" / "three_tanks.yaml")))
    code, out, _ = _run(capsys, "gains", "show", g)
    assert code == 0
    assert "inputs: q1 [m3/s], q2 [m3/s]" in out and "nodes: node 0: h1, h3; node 1: h2" in out
    assert "u_max: 2, 2" in out and "u_rate: none" in out and "plant_kind: state_space" in out
    code, out, _ = _run(capsys, "gains", "show", g, "--json")
    assert json.loads(out)["signals"]["outputs"] == "h1 [m], h2 [m], h3 [m]"

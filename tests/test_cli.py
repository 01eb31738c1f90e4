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

"""specs/examples/: every gallery plant goes through `wncs synth-lmi` (short budget: no scan,
no gain-scale search, no improvement) and `wncs run`; the report is written and the loop is
stable on a calm generated trace (issue 15)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

GALLERY = sorted((Path(__file__).parents[1] / "specs" / "examples").glob("*.yaml"))
SHORT_SYNTH = ["--no-scan", "--no-scale", "--max-iters", "0", "--quiet"]
SHORT_RUN = ["--delays", "0:15", "--horizons", "0:5", "--no-progress"]


def test_gallery_has_three_plants_unlike_the_pendulum():
    from wncs_design.spec.loader import load_spec

    specs = [load_spec(p) for p in GALLERY]
    assert len(specs) >= 3 and all(s.plant.kind != "pendulum_manipulator" for s in specs)
    shapes = {(s.plant.Bd.shape[1], s.plant.C.shape[0]) for s in specs}
    assert (1, 1) in shapes and any(m == 2 for m, _ in shapes)
    unstable = [s for s in specs if (abs(__import__("numpy").linalg.eigvals(s.plant.Ad)) > 1).any()]
    assert unstable, "an open-loop unstable plant"


@pytest.mark.slow
@pytest.mark.parametrize("spec", GALLERY, ids=[p.stem for p in GALLERY])
def test_wncs_run_on_gallery_plant(spec, tmp_path):
    from wncs_cli.main import cli

    from wncs_design.formats.run import read_run
    from wncs_design.network.traces import write_trace
    from wncs_design.sim.montecarlo import make_trace
    from wncs_design.sim.setup import setup_from_spec
    from wncs_design.sim.simulate import simulate
    from wncs_design.spec.loader import load_spec

    r = CliRunner()
    g = tmp_path / "lmi.h5"
    res = r.invoke(cli, ["synth-lmi", str(spec), "-o", str(g)] + SHORT_SYNTH)
    assert res.exit_code == 0, res.output
    out = tmp_path / "run"
    res = r.invoke(cli, ["run", str(spec), "--gains", str(g), "-o", str(out)] + SHORT_RUN)
    assert res.exit_code == 0, res.output
    assert (out / "report.html").stat().st_size > 1000
    run = read_run(out / "run.h5")
    assert run["controllers"]
    # a calm generated trace (no congestion episode) on the final gains: stable
    s = load_spec(spec)
    su = setup_from_spec(s)
    t = tmp_path / "calm.csv"
    write_trace(t, make_trace("calm", 1, 6.0, s.plant.h, 0.0))
    calm = simulate(str(out / "gains.h5"), str(t), ["A", "C"], seed=1, predictors="persistence",
                    setup=su)
    for name, v in calm.summary().items():
        assert v["stable"], (spec.stem, name, json.dumps(v, default=str))


def test_nominal_gains_d_M_equal_d_m_give_a_clean_result(tmp_path):
    """Nominal gains (d_M = d_m: no interval) crashed analysis.check in lmi.criteria ("need
    d_m < d_M"); now: not certified, "no delay range certified", no SDP, `wncs check` exit 1."""
    from wncs_cli.main import cli

    from wncs_design.analysis.check import NO_RANGE, certify, run_check
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.spec.loader import load_spec

    spec = GALLERY[0]
    gs = nominal_gainset(load_spec(spec))
    assert gs.d_M == gs.d_m
    c = certify(gs)
    assert not c.certified and c.status == NO_RANGE and not c.values
    g = write_gains(tmp_path / "nominal.h5", gs)
    res = run_check(g, requirements=load_spec(spec).requirements)
    assert not res.ok and [i.name for i in res.failed] == ["d_M"]
    assert "no delay range certified" in res.failed[0].message
    r = CliRunner().invoke(cli, ["check", str(g), "--spec", str(spec)])
    assert r.exit_code == 1 and "Traceback" not in r.output and "no delay range certified" in r.output


# ----------------------------------------------------------------------------- acceptance sweep
def _wncs(capsys, *argv) -> tuple[int, str, str]:
    """Run the console entry point in-process (its own error handling: one-line errors); an
    exception that escapes it fails the test with its traceback."""
    from wncs_cli.main import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def sweep_commands(spec: Path, d: Path) -> list[tuple[str, ...]]:
    """Every command that takes a spec, or a file made from one, on ``spec`` with tiny budgets
    (one synthesized gain file, G tuned, reused downstream as `wncs run` would; `wncs hil` is
    left out: it is tested on its own)."""
    from wncs_design.formats.predictor import default_predictor_path
    from wncs_design.spec.loader import load_spec

    lmi, g, s, t, r = d / "lmi.h5", d / "tuned.h5", d / "sweep.h5", d / "trace.h5", d / "run.h5"
    seconds = f"{max(2.0, 150 * load_spec(spec).plant.h):g}"  # `net fit` needs 100 packets
    short = ("--no-scan", "--no-scale", "--max-iters", "0", "--quiet")
    return [
        ("spec", spec), ("plant", spec), ("plant", spec, "--json"),
        ("design", spec, "-o", d / "nominal.h5"),
        ("synth-lmi", spec, "-o", lmi, *short),
        ("tune-g", lmi, "--scan", "11", "-o", g),
        ("synth", spec, *short, "-o", d / "synth.h5"),
        ("gains", "show", g),
        ("analyze", g, "--delays", "0:8", "--horizons", "0:3", "--workers", "1",
         "--no-progress", "-o", s),
        ("net", "generate", spec, "--duration", seconds, "-o", t),
        ("net", "stats", t), ("net", "netem", spec), ("net", "fit", t),
        ("simulate", g, "--trace", t, "--spec", spec, "--controllers", "A,B,C,D",
         "--predictors", "persistence", "-o", r),
        ("simulate", g, "--runs", "1", "--severities", "calm", "--duration", "1",
         "--predictors", "persistence", "--workers", "1", "--spec", spec),
        ("check", g, "--spec", spec, "--solver", "CLARABEL"),
        ("certify", g, "--law", "A", "--tradeoff-points", "0", "--loop-criterion", "jensen",
         "-o", d / "cert.h5"),
        ("verify", d / "cert.h5"),
        ("falsify", g, "--horizon", "200", "--iterations", "1", "--batch", "2", "--workers", "1"),
        ("rtt", "evaluate", default_predictor_path(), t, "--horizon", "2"),
        ("report", g, s, r, "-o", d / "report", "--solver", "CLARABEL"),
    ]


#: exit status 1 as a verdict, not a failure: a margin that does not hold, nothing certified
VERDICTS = {"check": "FAIL", "verify": "not certified"}


@pytest.mark.slow
@pytest.mark.parametrize("spec", GALLERY, ids=[p.stem for p in GALLERY])
def test_every_command_on_every_gallery_plant(spec, tmp_path, capsys):
    """Issue 15's acceptance: every command runs on every gallery plant with no traceback
    (exit 0, or 1 with the verdict of `wncs check` / `wncs verify`: a margin that fails or a
    region not certified is a result, a traceback never is)."""
    failed = []
    for argv in sweep_commands(spec, tmp_path):
        code, out, err = _wncs(capsys, *argv)
        ok = code == 0 or (code == 1 and argv[0] in VERDICTS and VERDICTS[argv[0]] in out)
        if not ok or "Traceback" in out + err:
            failed.append((" ".join(map(str, argv)), code, err.strip()[-300:]))
    assert not failed, failed
    code, out, err = _wncs(capsys, "init", "state_space", "-o", tmp_path / "new.yaml")
    assert code == 0 and _wncs(capsys, "spec", tmp_path / "new.yaml")[0] == 0


@pytest.mark.parametrize("old,new,expected", [
    ("  domain: continuous\n", "", "missing required field 'domain' (one of 'continuous', 'discrete')"),
    ("type: state_space", "type: statespace", "expected one of 'pendulum_manipulator', 'state_space'"),
    ("  u_max: 24", "  u_max: lots", "plant.u_max: expected a number or a list of 1 numbers"),
    ("  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]\n", "", "missing required field 'A' (the (n, n)"),
    ("units: {angle: rad,", "units: {angl: rad,", "signals are ['angle', 'current', 'speed', 'voltage']"),
    # sections read only by later stages: `wncs spec` and `wncs run` check them up front
    ("type: trapezoid", "type: square", "simulation.reference[0].type: expected one of step, ramp"),
    ("  noise: [0.001]", "  noise: [0.001, 2]", "simulation.noise: expected a number or a list of 1"),
    ("preset: wifi-5ghz", "preset: wifi-9ghz", "expected one of ['wifi-2.4ghz', 'wifi-5ghz']"),
])
def test_bad_gallery_spec_is_one_located_line_with_allowed_values(tmp_path, capsys, old, new,
                                                                   expected):
    text = (GALLERY[0].parent / "dc_motor.yaml").read_text()
    assert old in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(old, new))
    for argv in (("spec", bad), ("run", bad, "-o", tmp_path / "out", "--no-progress")):
        code, out, err = _wncs(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1, (argv, err)
        assert err.startswith(f"error: {bad}:") and expected in err and "Traceback" not in err
    assert not (tmp_path / "out" / "gains.h5").exists()


def test_constant_delay_stability_at_the_curve_cap_says_so():
    from types import SimpleNamespace

    from wncs_design.analysis.check import stable_to

    assert stable_to(SimpleNamespace(max_stable_delay=12, d_cap=60)) == \
        "constant-delay stability up to d = 12"
    capped = stable_to(SimpleNamespace(max_stable_delay=60, d_cap=60))
    assert "up to" not in capped and "end of the computed range" in capped


def test_lqr_scan_takes_the_spec_R_of_a_two_input_plant():
    """The LQR-weight scan scales the spec's whole R (m, m): on the two-input three tanks it
    once built a 1 x 1 R and the default synthesis stopped with a Riccati error. At the spec's
    own weights the scan's gain is the spec's LQR gain; for m = 1 the scaled R is exactly
    [[r]] (the pendulum's gains are unchanged)."""
    import numpy as np

    from wncs_design.design.search import default_grid, lqr_scan, scan_R
    from wncs_design.lti.servo import lqr_F0
    from wncs_design.spec.loader import load_spec

    s = load_spec(GALLERY[[p.stem for p in GALLERY].index("three_tanks")])
    Ad, Bd, Q, R = s.plant.Ad, s.plant.Bd, s.design.Q, s.design.R
    assert Bd.shape[1] == 2 and np.atleast_2d(R).shape == (2, 2)
    entries = lqr_scan(Ad, Bd, s.design.d_m, Q, R, analyse_top=0)
    assert entries and all(e.F0.shape == (2, Ad.shape[0]) for e in entries)
    qs, rs = default_grid(Q, R)
    mine = [e for e in entries if e.q == qs[4] and e.r == rs[1]]   # x1 on both groups, x1 R
    assert len(mine) == 1
    np.testing.assert_array_equal(mine[0].F0, lqr_F0(Ad, Bd, np.diag(qs[4]), np.atleast_2d(R)))
    assert scan_R(np.array([[1000.0]]), 1000.0 / 3).tobytes() == np.array([[1000.0 / 3]]).tobytes()


@pytest.mark.slow
def test_default_synthesis_of_the_two_input_plant(tmp_path):
    """`wncs synth-lmi` with its default budget (scan, gain-scale search, improvement) on the
    two-input three tanks: certified (measured d_M = 20, as with budgets 1 and 3)."""
    from wncs_cli.main import cli

    from wncs_design.formats.gainfile import read_gains

    g = tmp_path / "tt.h5"
    res = CliRunner().invoke(cli, ["synth-lmi", str(GALLERY[[p.stem for p in GALLERY].index(
        "three_tanks")]), "-o", str(g), "--quiet"])
    assert res.exit_code == 0, res.output
    gs = read_gains(g)
    assert gs.F0.shape[0] == 2 and gs.certificate["certified"] and gs.d_M > gs.d_m

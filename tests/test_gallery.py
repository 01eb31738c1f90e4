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

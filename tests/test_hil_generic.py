"""`wncs hil` for plants other than the paper's (issue 15): a 1-output plant on one node, a
2-input plant with 2 nodes (one carrying two outputs), the controller process restarted on the
latter, and the CLI with a gallery spec. Short real-time runs on loopback, calm traces; judged
on function (stable, the setup's names and limits, packets through every relay), not timing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wncs_design.sim.montecarlo import make_trace

GALLERY = Path(__file__).parents[1] / "specs" / "examples"


def _gallery(name: str):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.sim.setup import setup_from_spec
    from wncs_design.spec.loader import load_spec

    spec = load_spec(GALLERY / f"{name}.yaml")
    return nominal_gainset(spec), setup_from_spec(spec)


@pytest.mark.network
@pytest.mark.slow
def test_hil_one_output_plant_on_one_node():
    """dc_motor: 3 states, 1 input, the angle on node 0 with the actuator; one relay, no
    sensor node, the spec's names and units in the summary; the trapezoid is tracked as in
    `wncs simulate` on the same trace and seed."""
    from wncs_design.sim.hil import run_hil
    from wncs_design.sim.simulate import simulate

    gs, su = _gallery("dc_motor")
    tr = make_trace("calm", 1, 6.0, gs.h, 0.0)
    r = run_hil(gs, tr, "C", 3.0, seed=1, setup=su)
    n = r["ticks"]
    assert n == 300 and r["nodes"] == [[0]] and len(r["relays"]) == 1 and r["sensors"] == {}
    st = next(iter(r["relays"].values()))
    assert st["forwarded"] > 250 and st["returned"] > 250
    s = r["summary"]
    assert s["stable"], s
    assert {"rms_tracking_rad", "max_abs_angle_rad", "max_abs_voltage_V"} <= set(s)
    assert r["x"].shape == (n, 3) and r["u"].shape == (n,)
    assert np.abs(r["u"]).max() <= 24 + 1e-9          # the spec's saturation
    sim = simulate(gs, tr, ["C"], duration_s=3.0, seed=1, setup=su,
                   predictors="persistence").summary()["C"]
    # the same loop as the simulator's up to the real-time timing: same figures within 20 %
    for key in ("rms_tracking_rad", "max_abs_angle_rad"):
        assert s[key] == pytest.approx(sim[key], rel=0.2), (key, s[key], sim[key])


@pytest.mark.network
@pytest.mark.slow
def test_hil_two_inputs_two_nodes_and_a_controller_restart(tmp_path):
    """three_tanks: 2 inputs, node 0 (pumps) carrying h1 and h3, node 1 carrying h2, each on
    its own relay; the controller process killed (SIGKILL) at 2.5 s, a new process resumes
    from its log: stable, both levels track, the logs complete, the summary counts it."""
    from wncs_design.sim.hil import parse_faults, run_hil

    gs, su = _gallery("three_tanks")
    h = gs.h
    tr = make_trace("calm", 3, 12.0, h, 0.0)
    faults = parse_faults(["restart_controller:2.5-2.7"], h)
    assert faults == {"restart_controller": (50, 54)}
    r = run_hil(gs, tr, "C", 6.0, seed=1, setup=su, faults=faults, log_dir=str(tmp_path))
    n = r["ticks"]
    assert n == 120 and r["nodes"] == [[0, 2], [1]] and len(r["relays"]) == 2
    assert set(r["sensors"]) == {1} and r["sensors"][1]["malformed"] == 0
    s = r["summary"]
    assert s["stable"], s
    assert {"rms_tracking_h1_m", "rms_tracking_h2_m", "max_abs_h3_m", "max_abs_q2_m3_per_s"} <= set(s)
    assert r["u"].shape == (n, 2) and np.abs(r["u"]).max() <= 2 + 1e-9
    y = r["x"] @ np.asarray(gs.C_track).T
    assert abs(y[-1, 0] - 0.5) < 0.05, y[-1]          # the step on h1 is reached
    # the restart: a new process, from the last logged tick; the resume tick T_RESUME (54)
    # or the clock's next tick if the successor was later
    fs, c = r["faults"], r["controller"]
    assert fs["controller_restarts"] == 1 and r["killed_pids"]["controller"] != r["pid"]
    assert c["restored_tick"] == 49 and c["first_tick"] >= 54
    assert fs["controller_down_ticks"] == c["first_tick"] - 50 == c["replayed_ticks"]
    recs = [json.loads(x) for x in (tmp_path / "controller.jsonl").read_text().splitlines()]
    assert [x["k"] for x in recs] == list(range(n))
    assert [x["k"] for x in recs if not x.get("sent", True)] == list(range(50, c["first_tick"]))
    assert len((tmp_path / "plant.csv").read_text().splitlines()) == n + 1
    rows = (tmp_path / "sensor2.csv").read_text().splitlines()[1:]
    assert [int(x.split(",")[0]) for x in rows] == list(range(n))


@pytest.mark.network
@pytest.mark.slow
def test_hil_cli_with_a_gallery_spec(tmp_path, capsys):
    from wncs_cli.main import main

    from wncs_design.formats.gainfile import write_gains
    from wncs_design.network.traces import write_trace

    gs, _ = _gallery("maglev")
    write_gains(tmp_path / "g.h5", gs)
    write_trace(tmp_path / "t.csv", make_trace("calm", 1, 4.0, gs.h, 0.0))
    try:
        main(["hil", str(tmp_path / "g.h5"), "--trace", str(tmp_path / "t.csv"), "--spec",
              str(GALLERY / "maglev.yaml"), "--duration", "1.5", "--law", "A"])
    except SystemExit as e:
        assert e.code in (0, None)
    out = capsys.readouterr().out
    assert "hil A: stable" in out and "max |gap|" in out and "simulate A: stable" in out, out
    assert "alpha" not in out and "deg" not in out, out

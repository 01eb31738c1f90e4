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


def test_framing_of_several_inputs_and_rows():
    from wncs_design.errors import DataError
    from wncs_design.runtime import packets
    from wncs_design.sim.hil_nodes import (
        SensorState,
        decode_command,
        decode_measurement,
        encode_command,
        encode_measurement,
    )

    b = encode_command(7, [0.5, -1.25])
    assert len(b) == 18 and decode_command(b, 2)[0] == 7
    assert decode_command(b, 2)[1].tolist() == [0.5, -1.25]
    assert encode_command(7, [0.5]) == packets.encode_command(7, 0.5)   # m = 1: the plain packet
    a = decode_measurement(encode_measurement(1, 3, [0.25, 2.0], 9))
    assert (a.node, a.ts, a.value, a.sample) == (1, 3, [0.25, 2.0], 9)
    assert decode_measurement(encode_measurement(0, 3, [0.25], 9)).value == 0.25
    mixed = encode_measurement(1, 3, [0.25], 9) + encode_measurement(1, 4, [2.0], 9)
    for bad, rows in ((b"", None), (b"Y" * 15, None), (mixed, None),
                      (encode_measurement(1, 3, [0.25, 2.0], 9), 1)):
        with pytest.raises(DataError):
            decode_measurement(bad, rows)
    with pytest.raises(DataError):
        decode_command(b[:9] + packets.encode_command(8, 1.0), 2)
    st = SensorState(rows=2)
    st.on_datagram(encode_measurement(9, 0, [1.0], 4), ("127.0.0.1", 1))     # one row short
    st.on_datagram(encode_measurement(9, 0, [1.0, 2.0], 5), ("127.0.0.1", 1))
    assert st.malformed == 1 and st.values.tolist() == [1.0, 2.0] and st.a_tick == 5


def test_read_log_tail_cuts_a_line_the_kill_interrupted(tmp_path):
    from wncs_design.sim.hil_faults import read_log_tail

    p = tmp_path / "c.jsonl"
    p.write_bytes(b"".join(b'{"k": %d}\n' % k for k in range(100)) + b'{"k": 100, "u": [0.')
    lines, cut = read_log_tail(str(p), 1 << 20)
    assert cut == len(b'{"k": 100, "u": [0.') and len(lines) == 100 and lines[-1] == b'{"k": 99}'
    assert p.read_bytes().endswith(b'{"k": 99}\n')               # cut off the file
    lines, cut = read_log_tail(str(p), 40)                        # a tail: the first, cut, dropped
    assert cut == 0 and lines[-1] == b'{"k": 99}' and all(ln.startswith(b'{"k"') for ln in lines)


def test_a_resumed_controller_continues_as_the_killed_one_would(tmp_path):
    """Drive the three-tank Controller 60 ticks through a loop with delays, logging as the hil
    controller process does; a fresh Controller resumed from the log (no gap) then gives the
    same commands as the original on the same arrivals, tick for tick; with a gap of 5 ticks it
    replays them with u held (logged ``sent: false``)."""
    import json

    from wncs_design.runtime.controller import Arrival
    from wncs_design.sim.hil_ctrl import LOG_NAME, _auth_state, hold_ticks, make_controller, resume
    from wncs_design.sim.hil_faults import checkpoint
    from wncs_design.sim.hil_nodes import Log
    from wncs_design.sim.setup import reference_matrix

    gs, su = _gallery("three_tanks")
    rows = [list(r) for r in su.node_rows]
    cfg = {"gains": gs, "law": "C", "predictors": "persistence", "h": gs.h, "node_rows": rows,
           "options": {"u_min": su.u_min, "u_max": su.u_max}}
    n = 80
    ref = reference_matrix(su, n, gs.h)
    Ad, Bd, C = np.asarray(gs.Ad), np.asarray(gs.Bd), np.asarray(gs.C)
    x, X, U = np.zeros(3), [], []
    ctrl = make_controller(cfg)
    log = Log(str(tmp_path), LOG_NAME)

    def arrivals(k):   # node 0 two ticks old, node 1 three ticks old
        out = []
        for i, d in ((0, 2), (1, 3)):
            if k - d >= 0:
                out.append(Arrival(i, k - d, (C @ X[k - d])[rows[i]].tolist(), k - d))
        return out

    for k in range(n):
        X.append(x.copy())
        u = ctrl.step(k, arrivals(k), ref[k])
        ctrl.prepare_next()
        U.append(u)
        if k < 60:
            log.write(json.dumps({"k": k, "u": u.tolist(), "rtt": ctrl.rtt[:2],
                                  "ckpt": checkpoint(ctrl), "auth": _auth_state(None)}))
        x = Ad @ x + Bd @ (U[k - 1] if k >= 1 else np.zeros(2))
    log.close()
    new = make_controller(cfg)
    info = resume(new, None, str(tmp_path / LOG_NAME))
    assert info["restored_tick"] == 59 and info["log_cut_bytes"] == 0
    for k in range(60, n):
        assert np.allclose(new.step(k, arrivals(k), ref[k]), U[k], rtol=0, atol=1e-12), k
        new.prepare_next()
    gap = make_controller(cfg)
    resume(gap, None, str(tmp_path / LOG_NAME))
    log = Log(str(tmp_path), LOG_NAME)
    assert hold_ticks(gap, 60, 65, ref, log) == 5
    log.close()
    tail = [json.loads(x) for x in (tmp_path / LOG_NAME).read_text().splitlines()[-5:]]
    assert [t["k"] for t in tail] == list(range(60, 65)) and not any(t["sent"] for t in tail)
    assert all(t["u"] == U[59].tolist() for t in tail) and gap.k == 64
    assert np.isfinite(gap.step(65, arrivals(65), ref[65])).all()

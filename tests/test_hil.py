"""`wncs hil`: the Fig. 8 loop (the paper's layout) as separate processes over UDP on 127.0.0.1
with two relays (other plants: tests/test_hil_generic.py).

Only function is asserted here (packets flow through both relays, the plant moves, the loop is
stable on calm links); the real-time figures (missed ticks, lateness) depend on the host's load
and are measured by a 60 s run, not in a unit test."""

from __future__ import annotations

import numpy as np
import pytest
from test_runtime import paper_gains

from wncs_design.sim.hil import HOST, run_hil
from wncs_design.sim.montecarlo import make_trace


@pytest.mark.network
@pytest.mark.slow
def test_hil_runs_over_loopback():
    # a wide certified box so that the runtime monitor's log column has both values
    box = {"certified": True, "rtt_min_samples": [0, 0], "rtt_max_samples": [100, 100]}
    gs = paper_gains().replace(running_loop={"C": box})
    tr = make_trace("calm", 2, 8.0, gs.h, 0.0)
    r = run_hil(gs, tr, "C", 2.0, seed=2)
    assert HOST == "127.0.0.1"
    assert r["ticks"] == 400 and len(r["relays"]) == 2 and r["nodes"] == [[0], [1]]
    assert set(r["sensors"]) == {1} and r["sensors"][1]["malformed"] == 0
    for st in r["relays"].values():
        assert st["forwarded"] > 300 and st["returned"] > 300  # most ticks made the round trip
    assert r["summary"]["stable"] and 0 < r["summary"]["max_abs_alpha_deg"] < 5
    assert np.isfinite(r["lateness_us"]["p50"]) and r["missed_pct"] <= 100
    # the attribution of missed ticks: a subset; wake-up lateness is part of the lateness
    assert 0 <= r["missed_woke_late"] <= r["missed_ticks"]
    assert r["wake_late_us"]["max"] <= r["lateness_us"]["max"]
    assert r["host_steal_pct"] is None or 0 <= r["host_steal_pct"] <= 100
    # the runtime monitor's log: per-tick flag and its counters agree; outside at start-up only
    ins = r["inside_region"]
    assert ins.shape == (400,) and not ins[0] and ins.sum() > 300
    mo = r["monitor"]
    assert mo["region_certified"] and mo["ticks_outside"] == 400 - int(ins.sum())
    assert mo["time_outside_s"] == pytest.approx(mo["ticks_outside"] * gs.h)


KEY = b"a shared key for the hil tests"


@pytest.mark.network
@pytest.mark.slow
def test_hil_with_key_is_stable_and_drops_nothing():
    gs = paper_gains()
    tr = make_trace("calm", 2, 8.0, gs.h, 0.0)
    r = run_hil(gs, tr, "C", 2.0, seed=2, key=KEY)
    assert r["summary"]["stable"] and r["summary"]["max_abs_alpha_deg"] < 5
    for who in ("controller", "plant", "node1"):
        c = r["auth"][who]
        assert c["ok"] > 300 and sum(v for k, v in c.items() if k != "ok") == 0, (who, c)
    assert r["faults"]["auth_dropped"] == dict.fromkeys(
        ("bad_tag", "unknown_node", "replay", "wrong_address"), 0)


@pytest.mark.network
@pytest.mark.slow
def test_hil_fault_injection_with_the_shipped_gru(tmp_path):
    """Loss, duplication, reordering, replayed and forged datagrams at both relays, Sensor2
    killed (SIGKILL) and restarted, the controller process killed (SIGKILL) and a new OS
    process resuming from its log, on the GRU predictor a deployment uses: the loop stays
    stable, every injected duplicate/replay/forgery is dropped and counted (the replays after
    the restart too: the anti-replay window comes from the log), every log is complete up to
    its process's end. Judged on counts, not timing."""
    import json
    import os

    from wncs_design.formats.predictor import default_predictor_path
    from wncs_design.sim.hil import parse_faults

    gs = paper_gains()
    h = gs.h
    tr = make_trace("calm", 2, 8.0, h, 0.0)
    faults = parse_faults(["loss:0.3-0.4", "duplicate:0.5-0.6", "reorder:0.7-0.8",
                           "replay:0.9-1.0", "forge:1.1-1.2", "kill_node:1.4-1.6",
                           "restart_controller:2.4", "replay:2.8-2.85"], h)
    assert faults["kill_node"] == (280, 320) and faults["restart_controller"] == (480, 481)
    r = run_hil(gs, tr, "C", 3.0, seed=2, key=KEY, faults=faults, log_dir=str(tmp_path),
                predictors=str(default_predictor_path()))
    n = r["ticks"]
    assert r["summary"]["stable"], r["summary"]
    fs = r["faults"]
    inj = fs["injected"]
    assert set(inj) == {"loss", "duplicate", "reorder", "replay", "forge"}
    assert all(v > 0 for v in inj.values()), inj
    assert fs["node_restarts"] == 1 and fs["controller_restarts"] == 1
    d = fs["auth_dropped"]
    assert d["unknown_node"] == 0 and d["wrong_address"] == 0 and d["bad_tag"] > 0
    # every copy the relays added (duplicate, replay, forgery) reached an endpoint and was dropped
    # there (the killed Sensor2's drops come from its log's last line)
    assert (sum(d.values()) + fs["killed_node_auth_dropped"]
            == inj["duplicate"] + inj["replay"] + inj["forge"]), (d, inj, fs)
    # the controller: a new OS process (the killed one's pid is not this run's reporter)
    # resumed from the killed one's last logged tick, after a gap it replayed with u held
    c = r["controller"]
    killed = r["killed_pids"]["controller"]
    assert killed != r["pid"] and r["pid"] != os.getpid()
    assert 475 <= c["restored_tick"] <= 480 and c["log_cut_bytes"] >= 0
    assert c["first_tick"] == c["restored_tick"] + 1 + c["replayed_ticks"] < n - 50
    assert fs["controller_down_ticks"] == c["replayed_ticks"] >= 1
    # logs: complete to the end of each process (flushed per tick)
    rows = (tmp_path / "sensor2.csv").read_text().splitlines()[1:]
    ks = [int(x.split(",")[0]) for x in rows]
    first = r["sensors"][1]["first_tick"]
    pre = ks[:ks.index(first)]              # the killed instance: every tick until the kill
    assert pre == list(range(len(pre))) and 200 < len(pre) <= 282 and 320 <= first < n
    assert ks[len(pre):] == list(range(first, n))
    assert len((tmp_path / "plant.csv").read_text().splitlines()) == n + 1
    recs = [json.loads(x) for x in (tmp_path / "controller.jsonl").read_text().splitlines()]
    assert [x["k"] for x in recs] == list(range(n))        # killed + successor, no gap
    held = [x["k"] for x in recs if not x.get("sent", True)]
    assert held == list(range(c["restored_tick"] + 1, c["first_tick"]))
    # the commands of the held ticks are the last one sent before the kill
    assert all(recs[k]["u"] == recs[c["restored_tick"]]["u"] for k in held)
    assert np.isfinite(r["u"]).all() and np.isnan(r["late_us"][held]).all()


def test_parse_faults_and_cli_errors(tmp_path, monkeypatch, capsys):
    from wncs_cli.main import main

    from wncs_design.errors import InputError
    from wncs_design.sim.hil import parse_faults

    f = parse_faults(["loss:0.1-0.2", "loss:0.5-0.6", "restart_controller:1"], 0.005)
    assert f == {"loss": [(20, 40), (100, 120)], "restart_controller": (200, 201)}
    assert parse_faults(["restart_controller:1-1.5"], 0.005) == {"restart_controller": (200, 300)}
    for bad in ("loss:0.2-0.1", "jam:0-1", "kill_node:1", "restart_controller:x", "forge",
                "restart_controller:1-0.5"):
        with pytest.raises(InputError, match="--fault"):
            parse_faults([bad], 0.005)
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.network.traces import write_trace

    gs = paper_gains()
    write_gains(tmp_path / "g.h5", gs)
    write_trace(tmp_path / "t.csv", make_trace("calm", 2, 1.0, gs.h, 0.0))
    monkeypatch.delenv("WNCS_ABSENT_KEY", raising=False)
    for args, msg in ((["--fault", "jam:0-1"], "--fault"),
                      (["--key-env", "WNCS_ABSENT_KEY"], "WNCS_ABSENT_KEY")):
        with pytest.raises(SystemExit) as e:
            main(["hil", str(tmp_path / "g.h5"), "--trace", str(tmp_path / "t.csv"), *args])
        assert e.value.code == 2 and msg in capsys.readouterr().err

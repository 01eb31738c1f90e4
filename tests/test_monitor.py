"""The runtime monitor of the certified RTT region (wncs_design.runtime.monitor, issue 14 item 6):
Controller.step driven through a delay excursion, its counters against a brute-force account of
the data's ages, the RUN.h5 columns, the actions (alarm, hold, switch), the spec key and the
report line, and a gain file without a certified region."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from wncs_design.errors import SpecError
from wncs_design.formats.gainfile import read_gains
from wncs_design.formats.run import read_run, write_run
from wncs_design.runtime.controller import Controller
from wncs_design.runtime.monitor import Monitor
from wncs_design.sim.simulate import LinkDelays, run_simulation, simulate_loops

GAINS = Path(__file__).parent / "data" / "baseline_default.h5"
REGION = {"certified": True, "rtt_min_samples": [1, 1], "rtt_max_samples": [4, 5]}


@pytest.fixture(scope="module")
def gs():
    return read_gains(GAINS).replace(running_loop={"A": REGION})


def _excursion(T=400, k0=150, k1=190):
    """Round trips 3/3, then 12 on link 1 and 9 on link 2 for send ticks k0..k1-1, then 3/3."""
    q1, q2 = np.full(T, 3), np.full(T, 3)
    q1[k0:k1], q2[k0:k1] = 12, 9
    return q1, q2


def _expected_inside(d: LinkDelays, region: dict) -> np.ndarray:
    """Brute force of the simulator's packet exchange: per tick k, the newest sample that has
    arrived on each link, the timestamp it echoes, and whether k - ts is inside the region
    (bounds + 1: the echo is one tick older than the packet's send tick)."""
    T = d.n
    ok = np.ones(T, dtype=bool)
    for link, (down, up) in enumerate(((d.ca, d.sc1), (d.cs2, d.sc2))):
        # the newest command (link 1) or poll (link 2) the node holds when it samples at s:
        # sent at j, delivered at the end of tick j + down[j], so held from tick j + down[j] + 1
        held = np.full(T + 1, -1)
        for j in range(T):
            if down[j] >= 0 and j + down[j] + 1 <= T:
                held[j + down[j] + 1] = max(held[j + down[j] + 1], j)
        held = np.maximum.accumulate(held)
        # the newest sample arrived by tick k (hold-last: newest by sample) and its echo
        newest = np.full(T, -1)
        for s in range(T):
            if up[s] >= 0 and held[s] >= 0 and s + up[s] < T:
                newest[s + up[s]] = max(newest[s + up[s]], s)
        newest = np.maximum.accumulate(newest)
        ts = np.where(newest >= 0, held[np.maximum(newest, 0)], -1)
        age = np.arange(T) - ts
        lo = region["rtt_min_samples"][link] + 1
        hi = region["rtt_max_samples"][link] + 1
        ok &= (ts >= 0) & (lo <= age) & (age <= hi)
    return ok


def _runs(flags: np.ndarray) -> int:
    best = cur = 0
    for f in flags:
        cur = 0 if f else cur + 1
        best = max(best, cur)
    return best


def _loop(gs, q1, q2, **kw):
    d = LinkDelays.from_samples(q1, q2)
    T = d.n
    ctrl = Controller(gs, [], "A", **kw)
    lp = simulate_loops({"c": ctrl}, gs.Ad, gs.Bd, gs.C, gs.L, d, np.zeros(T), np.zeros(T),
                        diverge_deg=1e9, x0=np.array([0.02, 0.0, 0.0, 0.0]))["c"]
    return ctrl, lp, d


def test_monitor_counts_an_excursion(gs):
    q1, q2 = _excursion()
    ctrl, lp, d = _loop(gs, q1, q2)
    want = _expected_inside(d, REGION)
    got = lp.INSIDE.astype(bool)
    assert np.array_equal(got, want)
    st = ctrl.state
    assert st["region_certified"] and st["monitor_action"] == "alarm"
    assert st["ticks_outside"] == int((~want).sum()) and st["longest_excursion"] == _runs(want)
    assert st["inside_region"] and st["excursion"] == 0  # back inside at the end
    # the excursion: the startup (no data yet) and the late packets around k0..k1
    assert not want[:4].any() and want[100:150].all() and not want[165:190].any()
    assert st["longest_excursion"] >= 25


def test_monitor_counters_through_step():
    """Monitor.check alone: ages per node against the region (+1 offset)."""
    m = Monitor(REGION, 2)
    ages = [(3, 3), (5, 6), (6, 6), (7, 2), (2, 2), (1, 2), (4, 4)]
    flags = [m.check(k, [k - a, k - b]) for k, (a, b) in enumerate(ages, start=10)]
    assert flags == [True, True, False, False, True, False, True]
    assert m.ticks_outside == 3 and m.longest == 2 and m.excursion == 0
    assert not m.check(20, [-1, 15])  # no packet yet from node 0: outside
    m3 = Monitor({"certified": True, "rtt_min_samples": [0, 0, 2], "rtt_max_samples": [3, 3, 3]},
                 3)  # the general path (other than two nodes)
    assert m3.check(10, [9, 7, 6]) and not m3.check(11, [9, 7, 9]) and not m3.check(12, [7, 9, 8])
    assert m3.ticks_outside == 2 and m3.longest == 2


def test_alarm_changes_nothing_hold_repeats_switch_changes_law(gs):
    q1, q2 = _excursion()
    _, base, _ = _loop(gs.replace(running_loop={}), q1, q2)
    _, alarm, _ = _loop(gs, q1, q2)
    assert np.array_equal(base.U, alarm.U)  # alarm only: the commands are the same
    ctrl, hold, _ = _loop(gs, q1, q2, monitor="hold")
    out = ~hold.INSIDE.astype(bool)
    ks = np.flatnonzero(out[1:]) + 1
    assert np.all(hold.U[ks] == hold.U[ks - 1])  # held while outside
    first = int(np.flatnonzero(out[50:])[0]) + 50
    assert np.array_equal(hold.U[:first], alarm.U[:first]) and hold.U[first] != alarm.U[first]
    sw, swl, _ = _loop(gs, q1, q2, monitor="switch", monitor_law="D")
    assert np.array_equal(swl.U[:first], alarm.U[:first]) and swl.U[first] != alarm.U[first]
    assert sw.state["law_active"] == "A"
    with pytest.raises(ValueError, match="monitor_law"):
        Controller(gs, [], "A", monitor="switch")
    with pytest.raises(ValueError, match="alarm, hold, switch"):
        Controller(gs, [], "A", monitor="panic")


def test_without_a_certified_region_never_inside(gs):
    q1, q2 = _excursion(T=200)
    for rl in ({}, {"A": {**REGION, "certified": False}}, {"A": {**REGION,
                                                                 "rtt_max_samples": [4]}}):
        ctrl, lp, _ = _loop(gs.replace(running_loop=rl), q1, q2, monitor="hold")
        st = ctrl.state
        assert not st["region_certified"] and "region" in st["region_reason"]
        assert not lp.INSIDE.any() and st["ticks_outside"] == 200 and not st["inside_region"]
    # "hold" without a region is never taken: the loop runs as with alarm
    _, alarm, _ = _loop(gs.replace(running_loop={}), q1, q2)
    assert np.array_equal(lp.U, alarm.U)


def test_run_h5_columns_and_report_line(gs, tmp_path):
    from wncs_design.report.build import section_summary

    q1, q2 = _excursion()
    d = LinkDelays.from_samples(q1, q2)
    res = run_simulation(gs, d, ("A", "D"), noise_deg=0.0)
    want = _expected_inside(d, REGION)
    p = write_run(tmp_path / "run.h5", res)
    run = read_run(p)
    a = run["controllers"]["A"]
    assert np.array_equal(a["inside_region"].astype(bool), want)
    assert a["attrs"]["region_certified"] and a["attrs"]["ticks_outside"] == int((~want).sum())
    assert a["attrs"]["longest_excursion"] == _runs(want)
    assert a["attrs"]["time_outside_s"] == pytest.approx((~want).sum() * gs.h)
    dd = run["controllers"]["D"]  # no region for law D in this gain file
    assert not dd["attrs"]["region_certified"] and not dd["inside_region"].any()
    run["label"] = "excursion"
    chk = SimpleNamespace(items=[], ok=True, failed=[])
    sec = section_summary(chk, [run], None)
    rows = {r[0]: r[-1] for r in sec.tables[0].rows}
    assert "outside the certified running-loop region" in rows[
        "simulation excursion: controller A"]
    assert "longest excursion" in rows["simulation excursion: controller A"]
    assert "no certified running-loop region" in rows["simulation excursion: controller D"]


def test_spec_monitor_key(tmp_path):
    from wncs_design.spec.loader import default_spec_path, load_spec

    base = default_spec_path().read_text()
    assert load_spec(default_spec_path()).monitor == {"action": "alarm", "law": None}
    p = tmp_path / "s.yaml"
    p.write_text(base + "\nmonitor:\n  action: switch\n  law: D\n")
    assert load_spec(p).monitor == {"action": "switch", "law": "D"}
    p.write_text(base + "\nmonitor:\n  action: panic\n")
    with pytest.raises(SpecError, match=r"s\.yaml:\d+: monitor\.action: .*alarm, hold, switch"):
        load_spec(p)
    p.write_text(base + "\nmonitor:\n  action: switch\n")
    with pytest.raises(SpecError, match=r"monitor: action 'switch' needs law: one of A, B, C, D"):
        load_spec(p)
    p.write_text(base + "\nmonitor:\n  action: hold\n  law: C\n")
    with pytest.raises(SpecError, match=r"monitor\.law: law is only used with action 'switch'"):
        load_spec(p)


def test_cli_simulate_monitor_option(tmp_path, capsys):
    from wncs_cli.main import main

    from wncs_design.formats.gainfile import write_gains
    from wncs_design.network.traces import Trace, write_trace

    g = tmp_path / "g.h5"
    write_gains(g, read_gains(GAINS).replace(running_loop={"A": REGION}))
    t = tmp_path / "t.csv"
    q = np.full((400, 2), 15.0)  # 3 samples of 5 ms on both links ...
    q[150:190, 0] = 60.0         # ... and an excursion to 12 on link 1
    write_trace(t, Trace(0.005 * np.arange(400), q, ["rtt1", "rtt2"], 0.005, {}))
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(g), "--trace", str(t), "--controllers", "A,D", "--monitor",
              "switch:D"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    line = {ln.split()[0]: ln for ln in out.splitlines()}
    assert "outside the certified region" in line["A"] and "no certified region" in line["D"]
    for bad in ("switch", "panic", "hold:C", "switch:E"):
        with pytest.raises(SystemExit) as e:
            main(["simulate", str(g), "--trace", str(t), "--monitor", bad])
        assert e.value.code == 2 and "--monitor" in capsys.readouterr().err

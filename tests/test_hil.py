"""`wncs hil`: the Fig. 8 loop as separate processes over UDP on 127.0.0.1 with two relays.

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
    assert r["ticks"] == 400 and len(r["relays"]) == 2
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

"""Benchmark: accuracy of `wncs measure` through `wncs net relay` on loopback (issue 6).

Runs follower, relay and leader (threads of one process, SCHED_FIFO when permitted) for a
severe RTT2 congestion episode trace at h = 5 ms and prints how far the measured RTT per packet
is from the relay's scheduled delay: quantiles, share of packets off by > 1 ms, and the host's
select() wake-up latency (the floor of any user-space real-time relay), plus generator and
fitter throughput.

    .venv/bin/python benchmarks/bench_network_relay.py [--seconds 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import select
import socket
import sys
import threading
import time

import numpy as np

from wncs_design.network.fit import fit_trace
from wncs_design.network.generate import generate
from wncs_design.network.measure import Follower, Leader
from wncs_design.network.models import episode_trace
from wncs_design.network.netspec import preset_network
from wncs_design.network.relay import Relay

LO, H = "127.0.0.1", 0.005


def wake_latency_ms(n: int = 300) -> np.ndarray:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out = []
    for _ in range(n):
        t = time.perf_counter()
        select.select([s], [], [], 0.002)
        out.append((time.perf_counter() - t - 0.002) * 1e3)
    s.close()
    return np.array(out)


def one_run(seconds: float, seed: int) -> dict:
    tr0 = episode_trace("severe", duration_s=seconds, start_s=0.5, episode_s=1.0, loss=True,
                        seed=seed)
    sched = tr0.column("rtt2")
    sys.setswitchinterval(0.0002)
    f = Follower((LO, 0), idle_s=None, duration_s=seconds + 30)
    r = Relay((LO, 0), f.addr, sched, h=H, duration_s=seconds + 30, keep_log=True)
    ths = [threading.Thread(target=f.run, args=(True,), daemon=True),
           threading.Thread(target=r.run, args=(True,), daemon=True)]
    for t in ths:
        t.start()
    tr = Leader(r.addr, h=H, count=sched.size, bind=(LO, 0), drain_s=0.6).run(
        realtime_prio=True)
    f.stop()
    r.stop()
    for t in ths:
        t.join(3)
    m = tr.column("rtt1")
    ok = np.isfinite(sched)
    err = m[ok] - sched[ok]
    # the relay's own lateness per forwarded packet (count index = packet counter here)
    late = np.full(sched.size, np.nan)
    for direction, k, _delay, lt in r.stats.log:
        if direction == "fwd" and np.isfinite(_delay) and k < sched.size:
            late[k] = lt
    rest = (m - sched - late)[ok]
    rest = rest[np.isfinite(rest)]
    return {"n": int(ok.sum()), "loss_match": bool(np.array_equal(np.isnan(m), ~ok)),
            "err_ms": np.quantile(err, [0.0, 0.5, 0.99, 1.0]).round(3).tolist(),
            "off_1ms_pct": round(100 * float(np.mean(np.abs(err) > 1.0)), 2),
            "relay_late_max_ms": round(r.stats.late_max_ms, 2),
            "relay_late_over_1ms_pct": round(100 * float(np.nanmean(late[ok] > 1.0)), 2),
            "err_minus_relay_late_ms": np.quantile(rest, [0.5, 0.99]).round(3).tolist(),
            "realtime": tr.meta["realtime"], "kernel_stamps": tr.meta["kernel_stamps"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    with open("/proc/loadavg") as fh:
        print("loadavg:", fh.read().split()[:3])
    w = wake_latency_ms()
    print(f"select() 2 ms wake-up lateness [ms]: p50 {np.median(w):.3f} "
          f"p99 {np.quantile(w, 0.99):.3f} max {w.max():.3f}")
    for i in range(a.repeats):
        print("relay+measure run", i, one_run(a.seconds, i))
    t = time.perf_counter()
    g = generate(preset_network(seed=1), 3600.0, H)
    t1 = time.perf_counter()
    fit_trace(g)
    t2 = time.perf_counter()
    print(f"generate 1 h x 2 nodes at 5 ms: {t1 - t:.2f} s; fit both columns: {t2 - t1:.2f} s")


if __name__ == "__main__":
    main()

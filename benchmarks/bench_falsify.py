"""Benchmark: the default search of `wncs falsify` (families + greedy search, 1200-tick
sequences) on the default run's gains (tests/data/baseline_default.h5), law A, on the local
process pool. Target < 60 s.

    .venv/bin/python benchmarks/bench_falsify.py [--rtt1 LO:HI --rtt2 LO:HI] [--repeat N]
        [--compare]

Measured (2-core VM, load average 12-15 from other jobs), band [5, 36] on both links (the
gain file's d_m..d_M, idealised (14)): early stop (default) 105-110 sequences, 98.7-99.6 s
wall, 22.5-26.1 s CPU; without it 113-143 s wall, 26.0-28.1 s CPU: the < 60 s wall target is
NOT met under that load (the CPU, about 12-13 s per core, would meet it on an idle machine).
Idle (load average 1.0, this benchmark alone), 2 runs: 110 sequences, 8.0 and 6.8 s wall,
15.4 and 12.8 s CPU, worst rate +0.0227/sample: met.

--compare also runs the search with the early stop off (sim.falsify.STOP_GROWTH = inf: every
candidate runs its whole horizon, as before the early stop), alternating with the default, so
both are timed under the same load.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from wncs_design.formats.gainfile import read_gains  # noqa: E402
from wncs_design.sim import falsify as fmod  # noqa: E402
from wncs_design.sim.falsify import falsify, parse_band  # noqa: E402

GAINS = Path(__file__).resolve().parent.parent / "tests" / "data" / "baseline_default.h5"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--law", default="A")
    ap.add_argument("--rtt1", default=None)
    ap.add_argument("--rtt2", default=None)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--compare", action="store_true")
    a = ap.parse_args()
    gs = read_gains(GAINS)
    band = None
    if a.rtt1:
        b1 = parse_band(a.rtt1, "--rtt1")
        band = (b1, parse_band(a.rtt2, "--rtt2") if a.rtt2 else b1)
    cpu = lambda: sum(resource.getrusage(w).ru_utime + resource.getrusage(w).ru_stime  # noqa: E731
                      for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    stops = {"early stop (default)": fmod.STOP_GROWTH}
    if a.compare:
        stops["no early stop"] = float("inf")
    times: dict[str, list[float]] = {k: [] for k in stops}
    cpus: dict[str, list[float]] = {k: [] for k in stops}
    res = {}
    for _ in range(a.repeat):
        for name, stop in stops.items():
            fmod.STOP_GROWTH = stop
            t0, c0 = time.perf_counter(), cpu()
            res[name] = falsify(gs, a.law, band, progress=False)
            times[name].append(time.perf_counter() - t0)
            cpus[name].append(cpu() - c0)
    for name in stops:
        s = res[name].summary()
        dt = max(times[name])
        print(f"[{name}] falsify law {a.law}, rtt1 {s['rtt1']}, rtt2 {s['rtt2']} "
              f"({s['band_source']}): {s['evaluated']} sequences x {s['horizon']} ticks, wall "
              f"{', '.join(f'{t:.1f}' for t in times[name])} s "
              f"({'met' if dt < 60 else 'NOT met'}: target < 60 s); CPU (this process and the "
              f"pool's workers) {', '.join(f'{c:.1f}' for c in cpus[name])} s; worst rate "
              f"{s['worst_rate']:+.3g}/sample [{s['worst']['family']}: {s['worst']['desc']}]")
    print(f"{os.cpu_count()} CPUs; the wall time depends on the machine's load; load average at "
          f"end: {os.getloadavg()}")


if __name__ == "__main__":
    main()

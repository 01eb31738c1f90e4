"""Benchmark: the default search of `wncs falsify` (families + greedy search, 1200-tick
sequences) on the default run's gains (tests/data/baseline_default.h5), law A, on the local
process pool. Target < 60 s.

    .venv/bin/python benchmarks/bench_falsify.py [--rtt1 LO:HI --rtt2 LO:HI] [--repeat N]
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
from wncs_design.sim.falsify import falsify, parse_band  # noqa: E402

GAINS = Path(__file__).resolve().parent.parent / "tests" / "data" / "baseline_default.h5"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--law", default="A")
    ap.add_argument("--rtt1", default=None)
    ap.add_argument("--rtt2", default=None)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    gs = read_gains(GAINS)
    band = None
    if a.rtt1:
        b1 = parse_band(a.rtt1, "--rtt1")
        band = (b1, parse_band(a.rtt2, "--rtt2") if a.rtt2 else b1)
    times, cpus = [], []
    cpu = lambda: sum(resource.getrusage(w).ru_utime + resource.getrusage(w).ru_stime  # noqa: E731
                      for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    for _ in range(a.repeat):
        t0, c0 = time.perf_counter(), cpu()
        res = falsify(gs, a.law, band, progress=False)
        times.append(time.perf_counter() - t0)
        cpus.append(cpu() - c0)
    s = res.summary()
    dt = max(times)
    print(f"falsify law {a.law}, rtt1 {s['rtt1']}, rtt2 {s['rtt2']} ({s['band_source']}): "
          f"{s['evaluated']} sequences x {s['horizon']} ticks, wall "
          f"{', '.join(f'{t:.1f}' for t in times)} s ({'met' if dt < 60 else 'NOT met'}: "
          f"target < 60 s); worst rate {s['worst_rate']:+.3g}/sample "
          f"[{s['worst']['family']}: {s['worst']['desc']}]")
    print(f"CPU time (this process and the pool's workers): {', '.join(f'{c:.1f}' for c in cpus)} s"
          f" on {os.cpu_count()} CPUs; the wall time depends on the machine's load")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()

"""Benchmark: a 60 s closed-loop simulation (12,000 ticks at h = 5 ms) of three controllers
(A, B, C) side by side on one trace with a severe Sensor2 congestion episode. Target < 20 s.

    .venv/bin/python benchmarks/bench_simulate.py [--predictors persistence|gru]
"""

from __future__ import annotations

import os

# One BLAS thread: a 5 ms control loop must not fan its 120x360 GRU products out over a pool
# (with the default pool on this 2-core machine a step takes ~100x longer). Set before numpy.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_runtime import paper_gains  # noqa: E402

from wncs_design.network.models import episode_trace  # noqa: E402
from wncs_design.sim.simulate import LinkDelays, run_simulation  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--predictors", default="persistence")
    ap.add_argument("--controllers", default="A,B,C")
    a = ap.parse_args()
    gs = paper_gains()
    tr = episode_trace("severe", duration_s=60.0, start_s=30.0, seed=1)
    d = LinkDelays.from_trace(tr, gs.h)
    ctrls = a.controllers.split(",")
    t0 = time.perf_counter()
    res = run_simulation(gs, d, ctrls, seed=1, predictors=a.predictors)
    dt = time.perf_counter() - t0
    print(f"60 s simulation, controllers {','.join(ctrls)}, predictors {a.predictors}: "
          f"{dt:.2f} s wall ({'met' if dt < 20 else 'NOT met'}: target < 20 s); "
          f"{1e6 * dt / (d.n * len(ctrls)):.1f} us per controller-tick")
    for n, s in res.summary().items():
        print(f"  {n}: stable={s['stable']} max|alpha|={s['max_abs_alpha_deg']:.2f} deg")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()

"""Benchmark: `wncs hil` with the controller process killed (SIGKILL) and a new process resuming
from its log: the ticks without a controller, the successor's time from the kill to serving
(log read + restore + predictor re-warm + replay), and the run's timing, over repeated runs.

    .venv/bin/python benchmarks/bench_hil.py [--runs 3] [--seconds 3] [--predictors gru]

The paper's pendulum (h = 5 ms) on a calm trace, law C, the restart at 2 s. Wall seconds of
each run beside the main process's CPU seconds (the node processes' CPU is theirs).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_runtime import paper_gains  # noqa: E402

from wncs_design.sim.hil import parse_faults, run_hil  # noqa: E402
from wncs_design.sim.montecarlo import make_trace  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--predictors", default="gru")
    a = ap.parse_args()
    gs = paper_gains()
    pred = a.predictors
    if pred == "gru":
        from wncs_design.formats.predictor import default_predictor_path

        pred = str(default_predictor_path())
    tr = make_trace("calm", 2, 2 * a.seconds, gs.h, 0.0)
    faults = parse_faults(["restart_controller:2.0"], gs.h)
    for i in range(a.runs):
        with tempfile.TemporaryDirectory() as d:
            t0, c0 = time.perf_counter(), time.process_time()
            r = run_hil(gs, tr, "C", a.seconds, seed=i, faults=faults, log_dir=d,
                        predictors=pred)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        c = r["controller"]
        print(f"run {i}: {'stable' if r['summary']['stable'] else 'DIVERGED'}, down "
              f"{r['faults']['controller_down_ticks']} ticks, kill->serving "
              f"{c.get('wake_to_resume_ms', float('nan')):.0f} ms (log read + restore + re-warm "
              f"{c.get('resume_ms', float('nan')):.0f} ms), missed {r['missed_ticks']}, lateness "
              f"p50/p99 {r['lateness_us']['p50']:.0f}/{r['lateness_us']['p99']:.0f} us, step "
              f"p50/p99 {r['step_us']['p50']:.0f}/{r['step_us']['p99']:.0f} us; "
              f"wall {wall:.1f} s, main CPU {cpu:.2f} s")


if __name__ == "__main__":
    main()

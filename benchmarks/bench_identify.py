"""Benchmark: identification of the joint model (31) from a 60 s log at 5 ms (12,000 samples).

Issue 5 target: under 5 s. Prints, per method, the median wall time of the whole
``identify`` call (ARX + Steiglitz-McBride start, output-error fit, standard errors, held-out
NRMSE, whiteness), the recovery errors and, separately, the delay search (--estimate-delay) and
the full CLI round trip (read CSV -> identify -> write the spec).

Run: .venv/bin/python benchmarks/bench_identify.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wncs_design.formats.iolog import Experiment, write_log_csv
from wncs_design.identify import fit as I
from wncs_design.identify.excite import gen_joint_log
from wncs_design.identify.joint import PARAMS

ROOT = Path(__file__).resolve().parents[1]
P = (35.18, 361.7, 361.7)  # Table 1
H, L = 0.005, 5


def _time(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    g = gen_joint_log(*P, H, L, duration=60.0, noise="0.5%", seed=0)
    e = Experiment(g.u, g.outputs["theta"], H, "bench")
    print(f"log: {e.N} samples (60 s at {H * 1e3:g} ms), PRBS, noise 0.5 % of range, L = {L}")
    for method in ("casadi", "scipy"):
        med, best, r = _time(lambda m=method: I.identify([e], L, method=m), args.repeat)
        err = [100 * (getattr(r, k) / v - 1) for k, v in zip(PARAMS, P, strict=True)]
        print(f"identify --method {method:6s}: median {med:.2f} s (best {best:.2f} s, "
              f"{args.repeat} runs)  errors % a1 {err[0]:+.3f} a2 {err[1]:+.3f} b1 {err[2]:+.3f}"
              f"  NRMSE {r.nrmse_percent:.2f} %  [{'PASS' if med < 5 else 'FAIL'} < 5 s]")
    med, best, r = _time(lambda: I.identify([e], None, estimate_delay=True, max_delay=30,
                                            method="scipy"), args.repeat)
    print(f"identify --estimate-delay --method scipy (L in 0..30): median "
          f"{med:.2f} s (best {best:.2f} s)  L = {r.L}")
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "run.csv"
        write_log_csv(log, g.t, g.u, g.outputs)
        cmd = [str(Path(sys.executable).parent / "wncs"), "identify", str(log), "--spec",
               str(ROOT / "specs" / "pendulum_manipulator.yaml"), "-o", str(Path(d) / "id.yaml")]
        med, best, _ = _time(lambda: subprocess.run(cmd, check=True, capture_output=True),
                             args.repeat)
        print(f"wncs identify CLI (process start, CSV read, fit, spec write): median {med:.2f} s"
              f" (best {best:.2f} s)")
    print(f"load average: {' '.join(f'{x:.1f}' for x in np.loadtxt('/proc/loadavg', usecols=(0, 1, 2)))}"
          " (2-core machine shared with other work)")


if __name__ == "__main__":
    main()

"""Benchmark: `wncs synth-lmi` (short budget: --no-scan --no-scale --max-iters 0) then `wncs run`
on every plant of specs/examples/, wall time of each printed. Target: none over 3 minutes.

    .venv/bin/python benchmarks/bench_gallery.py [--repeat N]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WNCS = str(Path(sys.executable).parent / "wncs")
TARGET_S = 180.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    worst = 0.0
    for spec in sorted((ROOT / "specs" / "examples").glob("*.yaml")):
        times = []
        for _ in range(a.repeat):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                g = f"{d}/lmi.h5"
                subprocess.run([WNCS, "synth-lmi", str(spec), "-o", g, "--no-scan", "--no-scale",
                                "--max-iters", "0", "--quiet"], check=True, capture_output=True)
                subprocess.run([WNCS, "run", str(spec), "--gains", g, "-o", f"{d}/run",
                                "--delays", "0:15", "--horizons", "0:5", "--no-progress"],
                               check=True, capture_output=True)
                times.append(time.perf_counter() - t0)
        worst = max(worst, max(times))
        print(f"{spec.stem:14s} synth-lmi + run: " + ", ".join(f"{t:.1f} s" for t in times))
    print(f"worst {worst:.1f} s (target < {TARGET_S:.0f} s): {'ok' if worst < TARGET_S else 'OVER'}")
    return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())

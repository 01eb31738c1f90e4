"""Benchmark: `wncs run` on every plant of specs/examples/, after a short `wncs synth-lmi`
(--no-scan --no-scale --max-iters 0) whose gain file it takes (--gains), wall and CPU seconds of
each printed (CPU: the child processes' user + system time, which a loaded machine inflates less
than the wall time). Target: no `wncs run` over 3 minutes of wall time.

    .venv/bin/python benchmarks/bench_gallery.py [--repeat N] [--plant NAME]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WNCS = str(Path(sys.executable).parent / "wncs")
TARGET_S = 180.0


def _timed(argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one command, which must succeed."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--plant", default=None, help="Only this gallery plant (file stem).")
    a = ap.parse_args()
    worst = 0.0
    for spec in sorted((ROOT / "specs" / "examples").glob("*.yaml")):
        if a.plant and spec.stem != a.plant:
            continue
        synth, run = [], []
        for _ in range(a.repeat):
            with tempfile.TemporaryDirectory() as d:
                g = f"{d}/lmi.h5"
                synth.append(_timed([WNCS, "synth-lmi", str(spec), "-o", g, "--no-scan",
                                     "--no-scale", "--max-iters", "0", "--quiet"]))
                run.append(_timed([WNCS, "run", str(spec), "--gains", g, "-o", f"{d}/run",
                                   "--delays", "0:15", "--horizons", "0:5", "--no-progress"]))
        worst = max(worst, max(w for w, _ in run))
        fmt = lambda ts: ", ".join(f"{w:.1f} s wall / {c:.1f} s CPU" for w, c in ts)  # noqa: E731
        print(f"{spec.stem:14s} wncs run: {fmt(run)}   (synth-lmi before it: {fmt(synth)})")
    print(f"worst wncs run {worst:.1f} s wall (target < {TARGET_S:.0f} s): "
          f"{'ok' if worst < TARGET_S else 'OVER'}")
    return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: certifying the running loop (lmi.running_loop) of one gain file, and the
single-delay reduction of lmi.multidelay.

Prints, for tests/data/baseline_default.h5 (the default run's gains) and law A: the certified
square box rtt1, rtt2 <= R [samples, ms] and the trade-off curve (Wirtinger per delay, each box's
LKF matrices found by the one-block robust SDP of lmi.multidelay, numpy-verified on the 2^J
vertex blocks), the corner (necessary) limit, every box tried, wall and CPU seconds, and the time
of the numpy-only re-check (`wncs verify`); then the single-delay figures on the 2-state
benchmark (d_m = 2: Jensen 17, Wirtinger 20, as lmi.criteria). Target: < 10 s per gain file.
Plain script: `.venv/bin/python benchmarks/bench_loop.py [--quick] [--boxes 4,5] [--mode M]
[--tradeoff-points N] [--compare 4,5]` (--quick: only the single-delay part; --boxes: these
square boxes only, no search; --mode: multidelay.MODES; --compare: the vertex SDP ("exact") and
the robust SDP on these boxes after the search, under the same load).
Timings on a shared 2-core machine are noisy; the load average is printed with them.

Measured (2-core VM shared with other jobs): the search certifies rtt1, rtt2 <= 4 samples
(20 ms, margin 2.8e-6), trade-off R2 = 2: R1 <= 9, R2 = 3: R1 <= 6, corners stable up to 9,
in 11 boxes (20 SDP solves): 49.1 s CPU, 89.9 s wall at load 6-9 (before the direct Clarabel
call, the skipped zero terms and the memoized corners: 51-54 s CPU, 252-363 s wall at load
11-17; with cvxpy and the vertex SDP one R = 4 analysis took 79 s CPU, 133 s wall, 2 passes of
16 blocks of size 31).
Idle VM (load ~1): the search 15.9-19.2 s wall serially, 10.7-11.9 s with the two trade-off
points on a 2-process pool (the same boxes and result; the trade-off points searched upward
from R since e5dd928, bisected up to the corner limit before); the whole `wncs certify GAINS`
(all laws, the falsifier's worst cases of B-D, the stored (14) certificate re-verified)
16.1-18.3 s wall, 23.5 s with --workers 1; on the three tanks' gains (2 inputs) 68 s (87 s
before the upward search). The robust form gives the vertex SDP's verdicts on the edge boxes
(R = 4 certified, margin 2.8e-6 against 2.4e-6; R = 5 not, t = -3.2e-7 against -4.9e-7).
Since the linear maps are built in one batched evaluation (``analysis.linear_maps_batched``,
bit-identical maps, 2.9 s to under 0.2 s of CPU for the 12 boxes): `wncs certify GAINS --law A
--no-idealised`, idle, 3 runs alternated with the commit before: 9.5-10.8 s wall against
10.5-12.3 s. The constant-delay corner radii (9 % of the CPU, dense eigenvalues of the
whole-state lifted matrix) are now taken on ``multidelay.buffered_matrix`` (only the delayed
signals buffered: 42 against 99 rows at the R = 9 corner): 3 more alternated pairs, 9.8-11.5 s
against 11.7-13.0 s (a slower hour of the host), the same output. The < 10 s target is met
only in some runs: the 19 Clarabel solves (about 0.5 s each) are most of the rest. The numpy re-check
takes 0.05-0.4 s. Single delay: 0.1-3.3 s for 2 SDPs.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import multidelay as md
from wncs_design.lmi import running_loop as rl

ROOT = Path(__file__).resolve().parents[1]
EX1_A = np.array([[0.8, 0.0], [0.05, 0.9]])
EX1_AD = np.array([[-0.1, 0.0], [-0.2, -0.1]])


def single_delay() -> None:
    for crit, dM in (("jensen", 17), ("wirtinger", 20)):
        t = time.perf_counter()
        ok = [md.analyze(md.MultiDelaySystem(EX1_A, (md.Delay(EX1_AD, np.eye(2), 2, d),)),
                         crit).certified for d in (dM, dM + 1)]
        print(f"single delay, EX1 d_m = 2, {crit}: certified at d_M = {dM}: {ok[0]}, at "
              f"{dM + 1}: {ok[1]}  ({time.perf_counter() - t:.1f} s for 2 SDPs)")


def _cpu() -> float:
    import resource

    return sum(resource.getrusage(w).ru_utime + resource.getrusage(w).ru_stime
               for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))


def loop_region(boxes: list[int] | None, tradeoff_points: int, mode: str,
                workers: int | None = None) -> None:
    gs = read_gains(ROOT / "tests" / "data" / "baseline_default.h5")
    h_ms = 1000.0 * gs.h
    if boxes:
        for R in boxes:
            t, c0 = time.perf_counter(), _cpu()
            c = rl.certify_box(gs, "A", [1, 1], [R, R], mode=mode)
            print(f"law A, rtt1, rtt2 in [1, {R}], {mode} SDP: certified {c.certified}, margin "
                  f"{c.margin:.3g}, solver t {c.t:.3g} ({c.status}); wall "
                  f"{time.perf_counter() - t:.1f} s, CPU {_cpu() - c0:.1f} s", flush=True)
        return
    t0, c0 = time.perf_counter(), _cpu()
    reg = rl.certified_region(gs, "A", tradeoff_points=tradeoff_points, mode=mode,
                              workers=workers)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    box = reg.box or [0, 0]
    pool = "serial" if workers == 1 else f"trade-off on a pool of {workers or 'CPUs'}"
    print(f"law A running loop ({mode} SDP per box, {pool}): certified {reg.certified}, rtt1, rtt2 <= "
          f"{box[0]} samples ({box[0] * h_ms:g} ms), margin "
          f"{reg.certificate.margin if reg.certificate else float('nan'):.3g}; trade-off "
          f"(R2, R1) {reg.tradeoff}; corners stable up to {reg.necessary_limit}; {len(reg.tried)} "
          f"boxes tried {reg.tried}; wall {wall:.1f} s, CPU {cpu:.1f} s "
          f"({'met' if wall < 10 else 'NOT met'}: target < 10 s)", flush=True)
    if reg.certified:
        e = rl.certificate_entry(reg, gs.h)
        t = time.perf_counter()
        chk = rl.verify_entry(gs, "A", e)
        print(f"numpy re-check: ok {chk.ok}, margin {chk.margin:.3g}; "
              f"{time.perf_counter() - t:.2f} s")


def main() -> None:
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    print(f"load average at start: {os.getloadavg()}")
    single_delay()
    if "--quick" not in sys.argv:
        arg = lambda k, d: sys.argv[sys.argv.index(k) + 1] if k in sys.argv else d  # noqa: E731
        boxes = [int(b) for b in arg("--boxes", "").split(",") if b]
        # before (serial) and after (the trade-off points on the local pool), in one run
        for w in ((None,) if boxes else (1, None)):
            loop_region(boxes or None, int(arg("--tradeoff-points", "2")), arg("--mode", "robust"),
                        w)
        if "--compare" in sys.argv:  # the vertex SDP (2^J blocks) on the edge boxes, same load
            box = [int(b) for b in arg("--compare", "4,5").split(",")]
            loop_region(box, 0, "exact")
            loop_region(box, 0, "robust")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()

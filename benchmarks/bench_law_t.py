"""Benchmark: certifying law T's running loop (lmi.law_t) for the default run's gains.

For tests/data/baseline_default.h5 and the RTT boxes R = 20, 50 (and 70 with --all): lags
(La, Ls) = runtime.lawt.lags_for_box(R, R), the size of A_T, rho(A_T), the separation error, the
Lyapunov steps K, the margin against the required one, and the wall and CPU seconds of the
certificate (``running_loop.certified_region(gs, "T")``) and of its numpy re-check
(``verify_entry``, what `wncs verify` runs), over ``--repeat`` runs (min-max); the certified
input margin (``lmi.law_t.input_margin``, part of the certificate since it was added) and the
kalman stage's choice of K for it (``design.kalman_margin``) at R = 20.
Target (issue 14): well under 10 s per gain file. Plain script:
`.venv/bin/python benchmarks/bench_law_t.py [--repeat 3] [--all]`.
Timings on a shared 2-core machine are noisy; the load average is printed with them.

Measured (2-core VM shared with ~7 jobs, load average ~18), 3 runs each: R = 20 (lags 10, 20;
nz 84, K = 1, margin 4.5e-9 against 1e-9 required): certify 0.04-0.06 s CPU (0.13-0.20 s
wall), verify 0.02-0.07 s CPU; R = 50 (lags 25, 50; nz 189, K = 8, margin 9.5e-9): certify
0.58-0.87 s CPU (1.8-3.0 s wall), verify 0.09-0.11 s CPU (0.27-0.34 s wall). Under 10 s.
Idle (load average 1.0), 3 runs: R = 20 certify 0.03-0.04 s CPU (0.02 s wall); R = 50 certify
0.22-0.26 s CPU (0.11-0.13 s wall), verify 0.02 s CPU.
With the input margin (2026-12-17, idle, load average 0.4-1.8, 3 runs; the baseline's K chosen
for it): R = 20 certify 0.40-0.55 s wall (+-17.78 %, lifted K = 1), verify 0.01-0.05 s; R = 50
certify 5.1-6.1 s wall (+-5.76 %, K = 32 after K = 1 and 8 fail), 7.4-8.7 s since eps = 1e-2
joined the regularisations tried (the gallery's maglev certifies with it), verify 0.06-0.10 s; the
kalman choice at R = 20: 9.6-10.8 s wall certifying all 19 candidates, 2.6-2.9 s scoring them
by the computed norm and certifying the best only.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import running_loop as rl
from wncs_design.runtime.lawt import lags_for_box

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> None:
    repeat = int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 3
    boxes = (20, 50, 70) if "--all" in argv else (20, 50)
    gs = read_gains(ROOT / "tests" / "data" / "baseline_default.h5")
    print(f"load average {os.getloadavg()[0]:.1f}; {repeat} runs per box")
    for R in boxes:
        lags = lags_for_box(R, R)
        walls, cpus, vwalls, vcpus = [], [], [], []
        for _ in range(repeat):
            w, c = time.perf_counter(), time.process_time()
            reg = rl.certified_region(gs, "T", lags=lags)
            walls.append(time.perf_counter() - w)
            cpus.append(time.process_time() - c)
            entry = rl.certificate_entry(reg, gs.h)
            w, c = time.perf_counter(), time.process_time()
            chk = rl.verify_entry(gs, "T", entry)
            vwalls.append(time.perf_counter() - w)
            vcpus.append(time.process_time() - c)
        t = reg.t_certificate
        print(f"R = {R} ({R * gs.h * 1000:g} ms), lags La = {lags[0]}, Ls = {lags[1]}: box "
              f"{reg.box}, certified {reg.certified}, re-verified {chk.ok}; nz = {t.nz}, "
              f"rho(A_T) = {t.rho:.9f}, separation error {t.separation_error:.2g}, K = {t.steps},"
              f" margin {t.margin:.3g} (required {t.required:.3g})")
        im = reg.input_margin
        print(f"  input margin (lmi.law_t.input_margin): +-{100 * im.margin:.2f} % certified, "
              f"||T_u||inf peak {im.gamma_peak:.5g} at {im.theta_peak:.3g} rad/sample, bound "
              f"{im.gamma:.5g}, lifted K = {im.steps}; re-verified {chk.input_margin is not None}")
        print(f"  certify (with the input margin): {min(cpus):.2f}-{max(cpus):.2f} s CPU, "
              f"{min(walls):.2f}-{max(walls):.2f} s wall; verify: {min(vcpus):.2f}-"
              f"{max(vcpus):.2f} s CPU, {min(vwalls):.2f}-{max(vwalls):.2f} s wall")
    # the kalman stage's choice of K for law T (design.kalman_margin, 19 evaluations) at R = 20
    from wncs_design.design.kalman_margin import choose_kalman_for_law_t
    from wncs_design.spec.loader import load_spec

    spec = load_spec(ROOT / "specs" / "pendulum_manipulator.yaml")
    walls = []
    for _ in range(repeat):
        w = time.perf_counter()
        c = choose_kalman_for_law_t(gs, spec.design.kalman_W, spec.design.kalman_V,
                                    lags_for_box(20, 20))
        walls.append(time.perf_counter() - w)
    print(f"kalman choice for law T at R = 20: beta {c.beta:g}, +-{100 * c.margin:.2f} % "
          f"(the spec's filter +-{100 * c.spec_margin:.2f} %), {len(c.scores)} evaluations, "
          f"{min(walls):.1f}-{max(walls):.1f} s wall")
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])

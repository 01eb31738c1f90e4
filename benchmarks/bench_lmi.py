"""Benchmark: full maximal-d_M search (bisection, numpy-verified) on the paper's plant (35).

Prints, for the nominal LQR gain (Q = diag(10, 1, 10, 1), R = 1000) and the paper's F0 (V-B),
the certified d_M per criterion with margin, solver status and wall time, plus the constant-delay
bound. Plain script: `.venv/bin/python benchmarks/bench_lmi.py [--quick] [--synth] [--long]`
(--quick: Jensen only; --synth: also the default synthesis of `wncs synth-lmi` (scan,
gain-scale search, short Nelder-Mead), with its certified d_M, margin and wall time, target
< 60 s; --long: Nelder-Mead alone from the LQR gain for 600 s, the former method).
Timings on a shared 2-core machine are noisy; the load average is printed with them.
"""

from __future__ import annotations

import os
import sys
import time
import warnings

import numpy as np

from wncs_design.lmi import analysis, verify
from wncs_design.lti.servo import lqr_F0
from wncs_design.spec.loader import default_spec_path, load_spec

PAPER_F0 = np.array([[1.9624, 0.3927, 2.4459, 0.7679]])  # Section V-B


def main() -> None:
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    crits = ("jensen",) if "--quick" in sys.argv else ("jensen", "wirtinger")
    spec = load_spec(default_spec_path())
    plant = spec.plant.build()
    d_m = spec.design.d_m
    gains = {"lqr(10,1,10,1;1000)": lqr_F0(plant.Ad, plant.Bd, spec.design.Q, spec.design.R),
             "paper F0": PAPER_F0}
    print(f"load average at start: {os.getloadavg()}")
    total = time.perf_counter()
    for name, F0 in gains.items():
        A_d = plant.Bd @ F0
        t = time.perf_counter()
        cmax = verify.constant_delay_max_stable(plant.Ad, A_d, d_m, 200)
        print(f"{name}: F0 = {np.round(F0, 4).tolist()}, constant delays stable for d in "
              f"[{d_m}, {cmax}] ({time.perf_counter() - t:.2f} s)")
        for c in crits:
            t = time.perf_counter()
            r = analysis.max_certified_dM(plant.Ad, A_d, d_m, c)
            dt = time.perf_counter() - t
            cert = r.certificate
            extra = (f"margin {cert.margin:.3g}, {cert.solver} {cert.status}"
                     if cert is not None else "no certificate")
            print(f"  {c:10s} d_M = {r.d_M}  ({extra}; {len(r.tried)} SDPs, wall {dt:.1f} s)")
    print(f"total wall time {time.perf_counter() - total:.1f} s; load average {os.getloadavg()}")
    if "--synth" in sys.argv:
        # the default synthesis of `wncs synth-lmi SPEC`: LQR start and scan (baseline),
        # gain-scale search, Nelder-Mead for DEFAULT_IMPROVE_BUDGET_S, final analysis
        from wncs_design.design import synthesis

        t = time.perf_counter()
        gs = synthesis.synthesize_gainset(
            spec, progress=lambda m: print(f"  [{time.perf_counter() - t:5.1f} s] {m}"))
        c = gs.certificate
        print(f"default synthesis: F0 = {np.round(gs.F0, 4).tolist()}, certified d in "
              f"[{gs.d_m}, {gs.d_M}] (margin {c['margin']:.3g}, {c['solver']} "
              f"{c['solver_status']}), constant delays stable to "
              f"{c['constant_delay_max_stable']}, LQR scan best {c['lqr_scan_best']['d_M']}; "
              f"delay-free time constant {c['nominal_time_constant_s']:.2f} s (LQR "
              f"{c['lqr_time_constant_s']:.2f} s, guard {c['max_time_constant_s']:.2f} s); "
              f"wall {time.perf_counter() - t:.1f} s (target < 60 s); load average "
              f"{os.getloadavg()}")
    if "--long" in sys.argv:
        from wncs_design.design import synthesis

        F_lqr = gains["lqr(10,1,10,1;1000)"]
        t = time.perf_counter()
        r0 = analysis.max_certified_dM(plant.Ad, plant.Bd @ F_lqr, d_m, "wirtinger")
        F, D, hist = synthesis.improve_nelder_mead(plant.Ad, plant.Bd, F_lqr, d_m, r0.d_M,
                                                   "wirtinger", max_evals=5000,
                                                   time_budget_s=600.0, progress=print)
        r = analysis.max_certified_dM(plant.Ad, plant.Bd @ F, d_m, "wirtinger", start=D)
        c = r.certificate
        print(f"Nelder-Mead alone from the LQR gain: F0 = {np.round(F, 4).tolist()}, "
              f"certified d_M = {r.d_M} (margin {c.margin:.3g}, {c.solver} {c.status}), "
              f"constant delays stable to {r.constant_delay_max_stable}; {len(hist)} SDPs, "
              f"wall {time.perf_counter() - t:.1f} s; load average {os.getloadavg()}")


if __name__ == "__main__":
    main()

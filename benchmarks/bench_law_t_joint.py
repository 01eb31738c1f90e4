"""Benchmark: law T's running loop tuned by K alone (the default) and by F0, G and K together
(``deployment.tune: joint``, design.law_t_joint), on the default run's gains.

Before and after in the same run, from tests/data/baseline_default.h5 and the default spec:
the kalman stage as it is (``tune: kalman``) and with ``tune: joint`` (``--evals`` margin
evaluations, default the spec's 400), each giving law T's certified input margin at the spec's
lags, model (14)'s certified d_M (stored by the synthesis, or re-certified for the new F0),
rho(Phi(d)) of (15) at d_m and at 20, the delay-free time constant against the guard, and the
stage's wall seconds. Then the search score against AB13DD: ``lmi.law_t.screened_input_margin``
(a refined frequency grid) and ``computed_input_margin`` at lags (10, 20) and (25, 50), values
and seconds (min over ``--repeat``).
With ``--band``: the band-against-margin curve (the best screened margin over the Kalman grid
at R = 0, 10, ..., 80) and ``deployment.t_rtt_max: auto`` (design.law_t_band) for min_margin
0.10 and 0.05: the R chosen, its certified margin and the wall seconds.
Plain script: `.venv/bin/python benchmarks/bench_law_t_joint.py [--evals N] [--repeat 3]
[--band]`.
Timings on a shared 2-core machine are noisy; the load average is printed.

Measured 2026-12-18, idle 2-core VM (load average 0.9-1.3, 2 runs): tune kalman +-17.78 %,
(14) d_M 36, 2.56-2.65 s (K ranked by AB13DD; 1.43-1.44 s in 2 later runs, since it ranks by
the screened score); tune joint +-23.37 %, d_M 10, 10.8-11.2 s (14.2-15.1 s in the later runs:
the host's speed varies; 400 evaluations, 11 rejected by the guards); screened against AB13DD
x5.7-6.0 at lags (10, 20), x12.8-13.9 at (25, 50), equal to 1.7e-12. --band: R = 0 +-38.52 %,
20 +-17.95 %, 50 +-5.82 %, 80 +-1.90 %; auto at 0.10: R = 35 (+-10.24 %) in 13.2 s, at 0.05:
R = 53 (+-5.22 %) in 32.2 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _figures(gs, wall: float) -> dict:
    from wncs_design.design.search import nominal_time_constant
    from wncs_design.lti import spectra

    T = gs.running_loop.get("T", {})
    return {"margin_%": 100 * float(T.get("input_margin", 0.0)), "d_M (14)": int(gs.d_M),
            "rho Phi(d_m)": spectra.rho_phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, int(gs.d_m)),
            "rho Phi(20)": spectra.rho_phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, 20),
            "tc_s": float(gs.h) * nominal_time_constant(gs.Ad, gs.Bd, gs.F0),
            "G": float(np.asarray(gs.G).ravel()[0]), "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evals", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--band", action="store_true")
    a = ap.parse_args()
    from wncs_design.design.law_t_design import time_constant_guard
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.lmi import law_t
    from wncs_design.pipeline import stages
    from wncs_design.spec.loader import load_spec

    spec = load_spec(ROOT / "specs" / "pendulum_manipulator.yaml")
    gs = read_gains(ROOT / "tests" / "data" / "baseline_default.h5")
    dep = dict(spec.deployment, tune="joint")
    if a.evals is not None:
        dep["joint_evals"] = a.evals
    joint_spec = dataclasses.replace(spec, deployment=dep)
    print(f"load average {os.getloadavg()[0]:.1f}; lags {spec.deployment['t_lags']}; guard "
          f"{time_constant_guard(gs, spec) * gs.h:.3f} s; G bracket {spec.design.G_bracket}")
    out = {}
    for name, sp in (("before: tune kalman", spec), ("after: tune joint", joint_spec)):
        t = time.perf_counter()
        g, _ = stages.kalman(gs, sp)
        out[name] = (g, _figures(g, time.perf_counter() - t))
    keys = list(next(iter(out.values()))[1])
    print(f"{'':22s}" + "".join(f"{k:>14s}" for k in keys))
    for name, (_, f) in out.items():
        print(f"{name:22s}" + "".join(f"{f[k]:14.6g}" for k in keys))
    fj = out["after: tune joint"][0].provenance["kalman"]["law_t_joint"]
    print(f"joint: {fj['evals']} evaluations, {fj['rejected']} rejected by the guards, beta "
          f"{fj['beta']:.4g}, F0 {np.round(out['after: tune joint'][0].F0.ravel(), 5)}")

    print("\nsearch score (screened, refined grid) against AB13DD (computed):")
    for lags in ((10, 20), (25, 50)):
        row = []
        for f in (law_t.screened_input_margin, law_t.computed_input_margin):
            best, val = float("inf"), None
            for _ in range(a.repeat):
                t = time.perf_counter()
                val = f(gs, lags)
                best = min(best, time.perf_counter() - t)
            row.append((val, best))
        (s, ts), (c, tc) = row
        print(f"  lags {lags}: screened {s:.12f} in {ts:.4f} s, computed {c:.12f} in {tc:.4f} s "
              f"(x{tc / ts:.1f}), relative difference {abs(s - c) / c:.1e}")

    if a.band:
        _band(gs, spec)


def _band(gs, spec) -> None:
    from wncs_design.design.kalman_margin import GRID_EXPONENTS
    from wncs_design.design.law_t_band import widest_band
    from wncs_design.lmi import law_t
    from wncs_design.lti.kalman import steady_state_kalman
    from wncs_design.runtime.lawt import lags_for_box

    W, V = spec.design.kalman_W, spec.design.kalman_V
    Ks = [steady_state_kalman(gs.Ad, gs.Bd, gs.C, W * 10.0 ** e, V) for e in GRID_EXPONENTS]
    print("\nband R (both links) against the best screened margin over the Kalman grid:")
    for R in range(0, 81, 10):
        m = max(law_t.screened_input_margin(gs.replace(K=K), lags_for_box(R, R)) for K in Ks)
        print(f"  R = {R:2d} ({5 * R:3d} ms): +-{100 * m:.2f} %")
    for mm in (0.10, 0.05):
        t = time.perf_counter()
        b = widest_band(gs, W, V, min_margin=mm, cap=spec.deployment["t_rtt_cap"])
        print(f"t_rtt_max: auto, min_margin {mm}: R = {b.R} (lags {b.lags}), certified "
              f"+-{100 * b.margin:.2f} %, {len(b.curve)} R scored, "
              f"{time.perf_counter() - t:.1f} s")



if __name__ == "__main__":
    main()

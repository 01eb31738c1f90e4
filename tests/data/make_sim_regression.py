"""Print the figures and array fingerprints stored in tests/test_sim_generic.py
(run on the tree BEFORE the generic-loop change, commit 4549cc8):

    .venv/bin/python tests/data/make_sim_regression.py
"""
from pathlib import Path

import numpy as np

from wncs_design.formats.gainfile import read_gains
from wncs_design.sim.montecarlo import make_trace
from wncs_design.sim.simulate import LinkDelays, run_simulation

HERE = Path(__file__).parent
CASES = {"calm": ("calm", 3, 8.0, 0.0), "moderate": ("moderate", 7, 8.0, 2.0),
         "severe": ("severe", 11, 8.0, 2.0)}
CTRLS = ["A", "B", "C", "D", "C:oracle"]
ARRAYS = ("x", "u", "u_plant", "alpha_meas", "xhat", "H")


def fingerprint(a):
    """(finite count, sum, weighted sum with weights 1 + (index mod 7)) of an array."""
    a = np.asarray(a, float).reshape(len(a), -1)
    w = 1.0 + (np.arange(a.size) % 7).reshape(a.shape)
    ok = np.isfinite(a)
    return [int(ok.sum()), float(a[ok].sum()), float((a * w)[ok].sum())]


def run(case):
    # the gains the figures were made with: the baseline of then, K of the spec's own filter
    # (the current baseline's K is chosen for law T's input margin, deployment.kalman: margin)
    gs = read_gains(HERE / "baseline_spec_kalman.h5")
    sev, seed, dur, start = CASES[case]
    tr = make_trace(sev, seed, dur, gs.h, start)
    d = LinkDelays.from_trace(tr, gs.h)
    return run_simulation(gs, d, CTRLS, seed=seed, predictors="persistence")


if __name__ == "__main__":
    out = {}
    for case in CASES:
        res = run(case)
        for name, r in res.runs.items():
            s = r.summary()
            fig = [s[k] for k in ("stable", "diverged_at_s", "rms_tracking_deg",
                                  "max_abs_alpha_deg", "max_abs_u")]
            out[f"{case}/{name}"] = fig + [fingerprint(getattr(r, a)) for a in ARRAYS]
    print("{")
    for k, v in out.items():
        print(f"    {k!r}: {v!r},")
    print("}")

"""The notebook API in one script: plant spec -> synthesize -> tune G -> simulate on a
generated trace -> margins. Run it as ``python docs/example_api.py [OUTDIR]`` (tests/test_api.py
runs it), or paste its cells into a notebook.

The synthesis budget is cut short so the script runs in seconds: the LQR start only (no LQR
scan, no gain-scale search, no Nelder-Mead), the Jensen criterion, d_M searched up to 24.
Those are the design options of ``wncs synth-lmi``; the full design of ``wncs run`` reaches a
larger d_M with the Wirtinger criterion.
"""

# %% imports: one namespace, loaded lazily (nothing heavy until a name is used)
from __future__ import annotations

import dataclasses
import sys
import tempfile
from pathlib import Path

import wncs_design as wncs
from wncs_design.spec.loader import default_spec_path


def main(outdir: str | Path | None = None) -> dict:
    out = Path(outdir or tempfile.mkdtemp(prefix="wncs-example-"))
    out.mkdir(parents=True, exist_ok=True)

    # %% the plant spec: the paper's pendulum on a manipulator (Section V), its d_M search
    # range narrowed for a short run
    spec = wncs.load_spec(default_spec_path())
    spec = dataclasses.replace(spec, design=dataclasses.replace(spec.design, d_M_range=(6, 24)))
    print(f"spec {spec.path.name}: h = {spec.plant.h * 1e3:g} ms, d_m = {spec.design.d_m}")

    # %% synthesize: F0 certified for every loop delay d(k) in [d_m, d_M] (14), then F1, H0, G, K
    gs = wncs.synthesize(spec, criterion="jensen", scan=False, scale=False, max_iters=0)
    print(f"synthesized F0 = {gs.F0.ravel().round(4)}, certified d_M = {gs.d_M} samples "
          f"({gs.d_M * gs.h * 1e3:g} ms), margin {gs.certificate['margin']:.3g}")

    # %% tune G on rho(Phi(d_M)) (15)
    tuned = wncs.tune_g(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.d_M, bracket=spec.design.G_bracket, G0=gs.G)
    gs = gs.replace(G=tuned.G, tuning=tuned.as_tuning())
    print(f"G = {tuned.G.ravel().round(5)}: rho(Phi(d_M)) = {tuned.rho:.5f} "
          f"(nominal G: {tuned.rho_ref:.5f})")
    gains_file = wncs.write_gains(out / "gains.h5", gs)

    # %% a 4 s RTT trace of the spec's network (two correlated WiFi links), on the control clock
    trace = wncs.generate_trace(spec, duration_s=4.0, h=gs.h, seed=1)
    trace_file = wncs.write_trace(out / "trace.h5", trace)
    print(f"trace: {trace.n} samples, median RTT [ms] {trace_median(trace)}")

    # %% simulate controllers A (no compensation), B, C (predicted RTT) side by side
    sim = wncs.simulate(str(gains_file), str(trace_file), ("A", "B", "C"), predictors="persistence")
    for name, run in sim.summary().items():
        print(f"controller {name}: stable {run['stable']}, RMS tracking error "
              f"{run['rms_tracking_deg']:.3f} deg, max |alpha| {run['max_abs_alpha_deg']:.3f} deg")

    # %% margins: the certificate re-verified in numpy and rho(Phi(d)) against the requirements
    res = wncs.check(gs, requirements=spec.requirements)
    m = res.margins
    print(f"margins: certified {m.certified} for d in [{m.d_m}, {m.d_M}] (margin "
          f"{m.cert_margin:.3g}), rho(Phi(d_M)) = {m.rho_dM:.5f}, Phi(d) Schur up to "
          f"d = {m.max_stable_delay}")
    for item in res.items:
        print(f"  {'pass' if item.ok else 'FAIL'}  {item.name}")
    return {"gains": gs, "trace": trace, "sim": sim, "check": res, "outdir": out}


def trace_median(trace) -> dict[str, float]:
    """Median RTT [ms] of each column of a trace (lost packets ignored)."""
    import numpy as np

    return {name: round(float(np.nanmedian(trace.column(name))), 1) for name in trace.names}


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)

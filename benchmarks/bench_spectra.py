"""Benchmark: the (d, H) sweep of rho(Phi(d)) (15) and rho(Phi'(d, H)) (41) on the paper's plant
and gains, structured (delay-line realisation) versus dense eigvals, in one run.

    .venv/bin/python benchmarks/bench_spectra.py            # d = 1..60, H = 0..d
    .venv/bin/python benchmarks/bench_spectra.py --dmax 40  # smaller
    .venv/bin/python benchmarks/bench_spectra.py --agree    # + structured vs dense, d = 1..80

Prints wall and CPU times of the one-core comparison (BLAS limited to one thread, serial), their
ratio, the largest |structured - dense| difference, and the wall time of the whole default
sweep through the local process pool (library call, and the ``wncs analyze`` command).
Targets (issue 4): structured >= 10x faster than dense on one core; default sweep < 10 s.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # "on one core": before numpy is imported

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
F0 = np.array([[1.9624, 0.3927, 2.4459, 0.7679]])  # Section V-B
F1 = np.array([[-53.643, -10.832, -92.426, -22.881]])
G = np.array([[-0.002]])


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dmax", type=int, default=60)
    ap.add_argument("--agree", action="store_true", help="also compare over d = 1..80, H <= d")
    args = ap.parse_args()

    from wncs_design._util.executor import blas_threads
    from wncs_design.analysis.sweep import run_sweep
    from wncs_design.spec.loader import load_spec

    plant = load_spec(ROOT / "specs" / "pendulum_manipulator.yaml").plant.build()
    Ad, Bd = plant.Ad, plant.Bd
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; "
          f"BLAS threads {blas_threads()}")
    d = range(1, args.dmax + 1)
    H = range(0, args.dmax + 1)
    n_cells = sum(k + 1 for k in d)
    print(f"grid: d = 1..{args.dmax}, H = 0..d: {n_cells} Phi' and {len(d)} Phi spectra")

    res = {}
    for method in ("structured", "dense"):
        sw, wall, cpu = _timed(lambda m=method: run_sweep(
            Ad, Bd, F0, F1, G, d, H, method=m, workers=1, desc=None))
        res[method] = sw
        print(f"{method:>10}: wall {wall:8.2f} s   cpu {cpu:8.2f} s   (one core, serial)")
        res[method + "_t"] = (wall, cpu)
    (ws, cs), (wd, cd) = res["structured_t"], res["dense_t"]
    print(f"     ratio: wall {wd / ws:6.1f}x   cpu {cd / cs:6.1f}x   (dense / structured)")
    diff = max(np.nanmax(np.abs(res["structured"].rho_pred - res["dense"].rho_pred)),
               np.max(np.abs(res["structured"].rho_phi - res["dense"].rho_phi)))
    print(f"max |structured - dense| over the grid: {diff:.2e}")

    _, wall, _ = _timed(lambda: run_sweep(Ad, Bd, F0, F1, G, range(1, 61), range(0, 61),
                                          desc=None))
    print(f"default sweep (d = 1..60, H = 0..60), local pool: wall {wall:.2f} s")
    with tempfile.TemporaryDirectory() as tmp:
        gains, out = Path(tmp) / "paper.h5", Path(tmp) / "sweep.h5"
        wncs = [sys.executable, "-m", "wncs_cli.main"]
        subprocess.run(wncs + ["gains", "import", str(ROOT / "specs" / "paper_gains.yaml"),
                               "-o", str(gains)], check=True, capture_output=True)
        w = time.perf_counter()
        subprocess.run(wncs + ["analyze", str(gains), "-o", str(out)], check=True,
                       capture_output=True)
        print(f"`wncs analyze GAINS -o SWEEP.h5` (default grid, end to end): wall "
              f"{time.perf_counter() - w:.2f} s")

    if args.agree:
        from wncs_design.lti.spectra import rho_phi, rho_phi_pred_many

        w = time.perf_counter()
        worst, where = 0.0, None
        for k in range(1, 81):
            a = rho_phi_pred_many(Ad, Bd, F0, F1, G, k, range(k + 1))
            b = rho_phi_pred_many(Ad, Bd, F0, F1, G, k, range(k + 1), method="dense")
            e = np.abs(a - b)
            p = abs(rho_phi(Ad, Bd, F0, F1, G, k) - rho_phi(Ad, Bd, F0, F1, G, k, "dense"))
            if max(e.max(), p) > worst:
                worst, where = max(e.max(), p), (k, int(np.argmax(e)))
        print(f"agreement d = 1..80, all H <= d: max |structured - dense| = {worst:.2e} "
              f"(at d, H = {where}); {time.perf_counter() - w:.0f} s")


if __name__ == "__main__":
    main()

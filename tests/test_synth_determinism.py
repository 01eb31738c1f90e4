"""The default synthesis is deterministic (budgets in SDP counts, fixed start, one solver
thread), and CI's gain check catches a weakened synthesis.

Both tests run the real synthesis of (14) on the default spec (slow)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "pendulum_manipulator.yaml"
BASELINE = ROOT / "tests" / "data" / "baseline_default.h5"


def _synth(out: Path, threads: int, *extra: str) -> None:
    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads))
    r = subprocess.run([sys.executable, "-m", "wncs_cli.main", "synth-lmi", str(SPEC), "-o",
                        str(out), "--quiet", *extra], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=3600)
    assert r.returncode == 0, r.stdout + r.stderr


def _datasets(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        out = {k: np.asarray(f[k]) for k in ("F0", "G", "K")}
        out["d_M"] = np.asarray(f.attrs["d_M"])
        return out


@pytest.mark.slow
def test_default_synthesis_is_bit_identical_across_processes_and_blas_threads(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    _synth(a, 1)
    _synth(b, 2)
    da, db = _datasets(a), _datasets(b)
    for k in da:
        assert da[k].dtype == db[k].dtype and da[k].shape == db[k].shape, k
        assert da[k].tobytes() == db[k].tobytes(), (k, da[k], db[k])   # bit for bit
    assert int(da["d_M"]) >= 36
    # the certificate's floats (solver margin t, verified margin, Jacobi scales) are NOT
    # bit-identical across BLAS thread counts (measured: verified margin 8.9e-7 with 1 thread,
    # 1.0e-6 with 2, same F0 and d_M): Clarabel's and numpy's dense kernels go through the
    # process's OpenBLAS, whose rounding depends on the thread split; both must verify
    from wncs_design.formats.gainfile import read_gains

    for f in (a, b):
        c = read_gains(f).certificate
        assert c["certified"] and c["margin"] > 1e-9 and c["d_M"] == int(da["d_M"])


@pytest.mark.slow
def test_gain_check_fails_on_a_weakened_synthesis(tmp_path):
    # the check CI runs (`wncs check GAINS --baseline tests/data/baseline_default.h5`) must
    # catch a synthesis that regressed: here one cut to its LQR start (no scan, no gain-scale
    # search, no improvement), certified only to 25 against the baseline's d_M
    weak = tmp_path / "weak.h5"
    _synth(weak, 1, "--no-scan", "--no-scale", "--max-iters", "0")
    r = subprocess.run([sys.executable, "-m", "wncs_cli.main", "check", str(weak), "--baseline",
                        str(BASELINE), "--spec", str(SPEC), "--json"], capture_output=True,
                       text=True, cwd=ROOT, timeout=1800)
    assert r.returncode == 1, r.stdout + r.stderr
    import json

    d = json.loads(r.stdout)
    assert d["ok"] is False and "d_M" in d["failed"]

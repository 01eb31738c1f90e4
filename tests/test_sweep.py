"""Tests of wncs_design.analysis.sweep (the (d, H) sweep, the wncs-sweep/1 file) and ``wncs analyze``."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from conftest import PAPER_F0, PAPER_F1, PAPER_G

from wncs_design._util.executor import single_threaded_blas
from wncs_design.analysis.sweep import SCHEMA, parse_span, read_sweep, run_sweep, write_sweep
from wncs_design.errors import DataError, InputError
from wncs_design.lti import spectra


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Dense reference eigvals: one BLAS thread (oversubscription on the shared machine)."""
    with single_threaded_blas():
        yield


@pytest.fixture(scope="module")
def plant(paper_plant):
    return paper_plant.Ad, paper_plant.Bd


@pytest.fixture(scope="module")
def small(plant):
    """d = 24..31, H = 0..20 on the paper's gains, serially."""
    return run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, range(24, 32), range(0, 21), workers=1)


def test_grid_values_and_nan(small, plant):
    sw = small
    assert sw.rho_pred.shape == (8, 21)
    assert sw.rho_at(30) == pytest.approx(1.007721, abs=1e-6)  # paper 1.0077
    assert sw.rho_at(30, 16) == pytest.approx(0.998640, abs=1e-6)  # paper 0.9986
    assert np.isnan(sw.rho_pred[~sw.valid]).all() and np.isfinite(sw.rho_pred[sw.valid]).all()
    # H = 0 column is Phi itself (Phi'(d, 0) = Phi(d))
    np.testing.assert_allclose(sw.rho_pred[:, 0], sw.rho_phi, atol=1e-12)
    # independent spot checks against dense eigvals
    Ad, Bd = plant
    for d, H in ((24, 0), (27, 13), (31, 20)):
        ref = spectra.rho_phi_pred(Ad, Bd, PAPER_F0, PAPER_F1, PAPER_G, d, H, method="dense")
        assert sw.rho_at(d, H) == pytest.approx(ref, abs=1e-9)


def test_stability_region_summaries(small, plant):
    sw = small
    Ad, Bd = plant
    # the delay margin of Phi: every d <= 25 is Schur, 26 is not (direct check)
    assert spectra.rho_phi(Ad, Bd, PAPER_F0, PAPER_F1, PAPER_G, 25) < 1
    assert spectra.rho_phi(Ad, Bd, PAPER_F0, PAPER_F1, PAPER_G, 26) >= 1
    assert sw.max_stable_d_phi == 25
    for i, d in enumerate(sw.d):
        hs = sw.H_stabilising[i]
        assert np.all(hs <= d)
        for j, h in enumerate(sw.H):
            assert (h in hs) == bool(h <= d and sw.rho_pred[i, j] < 1)
        if hs.size:
            assert sw.H_min_stable[i] == hs.min() and sw.H_max_stable[i] == hs.max()
    assert sw.max_stable_d_pred == 31
    # d = 30: H = 16 stabilises (Section V-E), H = 0 does not
    i30 = int(np.flatnonzero(sw.d == 30)[0])
    assert 16 in sw.H_stabilising[i30] and 0 not in sw.H_stabilising[i30]


def test_pool_and_serial_agree(plant, small):
    sw2 = run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, range(24, 32), range(0, 21), workers=2)
    np.testing.assert_array_equal(sw2.rho_phi, small.rho_phi)
    np.testing.assert_array_equal(sw2.rho_pred, small.rho_pred)


def test_dense_method_agrees(plant):
    a = run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, [3, 9], range(0, 10), workers=1)
    b = run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, [3, 9], range(0, 10), workers=1,
                  method="dense")
    np.testing.assert_allclose(a.rho_pred, b.rho_pred, atol=1e-9)
    assert b.method == "dense"


def test_file_roundtrip(small, tmp_path):
    sw = small
    sw.gains = {"F0": PAPER_F0, "G": PAPER_G, "h": 0.005, "L": 5}
    sw.provenance = {"tool": "wncs", "gains": {"spec_file": "x.yaml", "nested": {"a": 1}}}
    sw.attrs = {"gains_file": "paper.h5", "gains_sha256": "ab" * 32}
    p = write_sweep(tmp_path / "s.h5", sw)
    with h5py.File(p) as f:
        assert f.attrs["schema"] == SCHEMA
        assert f["phi_pred/stable"].dtype == bool and f["phi_pred/rho"].shape == (8, 21)
        assert f["phi"].attrs["max_stable_d"] == 25
        np.testing.assert_array_equal(f["phi_pred/n_stable"][()], sw.n_stable)
    back = read_sweep(p)
    np.testing.assert_array_equal(back.d, sw.d)
    np.testing.assert_array_equal(back.H, sw.H)
    np.testing.assert_array_equal(back.rho_pred, sw.rho_pred)  # NaN positions included
    assert back.max_stable_d_phi == 25 and back.attrs["gains_sha256"] == "ab" * 32
    assert back.provenance["gains"]["nested"]["a"] == 1
    np.testing.assert_array_equal(back.gains["F0"], PAPER_F0)


def test_read_sweep_errors(tmp_path, small):
    with pytest.raises(DataError, match="no such file"):
        read_sweep(tmp_path / "none.h5")
    junk = tmp_path / "junk.h5"
    junk.write_text("hello")
    with pytest.raises(DataError, match="not an HDF5"):
        read_sweep(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["schema"] = "wncs-gains/1"
    with pytest.raises(DataError, match="schema"):
        read_sweep(other)
    p = write_sweep(tmp_path / "s.h5", small)
    with h5py.File(p, "a") as f:
        del f["phi_pred/rho"]
        f["phi_pred/rho"] = np.zeros((3, 3))
    with pytest.raises(DataError, match="phi_pred/rho"):
        read_sweep(p)


def test_parse_span():
    np.testing.assert_array_equal(parse_span("1:5"), [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(parse_span("7"), [7])
    np.testing.assert_array_equal(parse_span("0:10:5"), [0, 5, 10])
    for bad in ("5:1", "a:b", "1:2:3:4", "-1:3", "1:4:0"):
        with pytest.raises(InputError):
            parse_span(bad)


def test_run_sweep_bad_args(plant):
    with pytest.raises(InputError):
        run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, [], [0])
    with pytest.raises(InputError, match="method"):
        run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, [1], [0], method="arnoldi")


# --- CLI ------------------------------------------------------------------------------------

def test_cli_analyze_json_and_file(wncs, paper_gains_file, tmp_path):
    out = tmp_path / "sweep.h5"
    r = wncs("analyze", paper_gains_file, "--delays", "28:31", "--horizons", "14:17",
             "--workers", "2", "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["phi"]["d"] == [28, 29, 30, 31]
    assert round(js["phi"]["rho"][2], 4) == 1.0077  # rho(Phi(30)), Section V-E
    assert js["phi_pred"]["H"] == [14, 15, 16, 17]
    assert round(js["phi_pred"]["rho"][2][2], 4) == 0.9986  # rho(Phi'(30, 16))
    sw = read_sweep(out)
    assert sw.provenance["command"] == "analyze"
    assert "gains" in sw.provenance and sw.attrs["gains_sha256"] == sw.provenance["gains_sha256"]
    assert sw.gains["d_M"] == 17 and sw.gains["L"] == 5


def test_cli_analyze_nan_as_null_and_text(wncs, paper_gains_file, tmp_path):
    r = wncs("analyze", paper_gains_file, "--delays", "2:3", "--horizons", "0:4", "-o",
             tmp_path / "a.h5", "--json")
    assert r.returncode == 0, r.stderr
    rho = json.loads(r.stdout)["phi_pred"]["rho"]
    assert rho[0][3] is None and rho[0][2] is not None  # H = 3 > d = 2
    r = wncs("analyze", paper_gains_file, "--delays", "20:27", "-o", tmp_path / "b.h5")
    assert r.returncode == 0 and "d <= 25" in r.stdout


def test_cli_analyze_bad_input(wncs, paper_gains_file, tmp_path):
    r = wncs("analyze", paper_gains_file, "--delays", "9:3", "-o", tmp_path / "c.h5")
    assert r.returncode == 2 and "--delays" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "c.h5").exists()
    r = wncs("analyze", tmp_path / "nope.h5", "-o", tmp_path / "c.h5")
    assert r.returncode == 2 and "no such file" in r.stderr


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    try:
        yield cluster
    finally:
        cluster.close()


def test_sweep_on_dask_matches_local(dask_cluster, plant, small):
    sw = run_sweep(*plant, PAPER_F0, PAPER_F1, PAPER_G, range(24, 32), range(0, 21),
                   scheduler=dask_cluster.scheduler_address)
    np.testing.assert_array_equal(sw.rho_pred, small.rho_pred)


def test_cli_analyze_on_dask(wncs, dask_cluster, paper_gains_file, tmp_path):
    out = tmp_path / "dask.h5"
    r = wncs("analyze", paper_gains_file, "--delays", "48:50", "--horizons", "22:23",
             "--scheduler", dask_cluster.scheduler_address, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert round(js["phi"]["rho"][2], 3) == 1.017  # rho(Phi(50)), Section V-E
    assert round(js["phi_pred"]["rho"][2][1], 4) == 1.0081  # rho(Phi'(50, 23))
    assert read_sweep(out).provenance["scheduler"] == dask_cluster.scheduler_address

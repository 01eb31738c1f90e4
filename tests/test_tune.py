"""Tests of wncs_design.design.tune.tune_g and the ``wncs tune-g`` command.

Acceptance (issue 4): with the paper's F0 at d = d_M = 17, tune-g finds a G whose rho(Phi) is no
worse than the paper's G = -0.002 gives (rho(Phi(17)) = 0.998641, Section V-B), and reports both.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_F0, PAPER_F1, PAPER_G

from wncs_design._util.executor import single_threaded_blas
from wncs_design.design.tune import tune_g
from wncs_design.errors import InputError
from wncs_design.lti import spectra

D_M = 17  # Section V-B


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Dense reference eigvals: one BLAS thread (oversubscription on the shared machine)."""
    with single_threaded_blas():
        yield


@pytest.fixture(scope="module")
def plant(paper_plant):
    return paper_plant.Ad, paper_plant.Bd


def test_paper_F0_at_dM_beats_paper_G(plant):
    Ad, Bd = plant
    res = tune_g(Ad, Bd, PAPER_F0, PAPER_F1, D_M, bracket=(-0.05, 0.05), G0=PAPER_G)
    ref = spectra.rho_phi(Ad, Bd, PAPER_F0, PAPER_F1, PAPER_G, D_M, method="dense")
    assert res.rho_ref == pytest.approx(ref, abs=1e-12)
    assert res.rho_ref == pytest.approx(0.998641, abs=1e-6)  # reported figure
    # strictly better than the hand-chosen G, not merely "kept G0"
    assert res.rho < res.rho_ref - 1e-3 and res.stable and not res.at_bound
    assert res.G.shape == (1, 1) and -0.05 < res.G[0, 0] < 0.05
    # the reported rho is the dense rho at the returned G (independent method)
    dense = spectra.rho_phi(Ad, Bd, PAPER_F0, PAPER_F1, res.G, D_M, method="dense")
    assert res.rho == pytest.approx(dense, abs=1e-9)


def test_scalar_search_is_global_on_a_fine_grid(plant):
    """Brute force: no point of a 2001-point grid over the bracket beats the result."""
    Ad, Bd = plant
    res = tune_g(Ad, Bd, PAPER_F0, PAPER_F1, D_M, bracket=(-0.05, 0.05))
    grid = np.linspace(-0.05, 0.05, 2001)
    brute = min(spectra.rho_phi(Ad, Bd, PAPER_F0, PAPER_F1, g, D_M) for g in grid)
    assert res.rho <= brute + 1e-12
    # and the local search refined the coarse scan
    assert res.rho <= res.scan_rho.min()


def test_never_worse_than_G0_even_with_a_poor_scan(plant):
    """A 3-point scan misses the basin; G0 = the paper's G still bounds the result."""
    Ad, Bd = plant
    res = tune_g(Ad, Bd, PAPER_F0, PAPER_F1, D_M, bracket=(-0.05, 0.05), G0=PAPER_G, n_scan=3)
    assert res.rho <= res.rho_ref


def test_at_bound_flag(plant):
    Ad, Bd = plant
    res = tune_g(Ad, Bd, PAPER_F0, PAPER_F1, D_M, bracket=(-0.004, -0.001))
    assert res.at_bound and res.G[0, 0] == pytest.approx(-0.004)


def test_multi_input_nelder_mead():
    """m = 2 inputs, q = 1: scan + bounded Nelder-Mead beats the scan and the start."""
    rng = np.random.default_rng(3)
    n, m, q, d = 3, 2, 1, 3
    Ad = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    Bd = 0.1 * rng.standard_normal((n, m))
    F0 = -0.5 * np.linalg.pinv(Bd) @ (Ad - 0.5 * np.eye(n))
    C = np.zeros((q, n))
    C[0, 0] = 1.0
    F1 = C @ np.linalg.inv(Ad + Bd @ F0 - np.eye(n))
    G0 = np.zeros((m, q))
    res = tune_g(Ad, Bd, F0, F1, d, bracket=(-2.0, 2.0), G0=G0, n_scan=40)
    assert res.G.shape == (m, q) and res.method == "scan+nelder-mead"
    assert res.rho <= res.scan_rho.min() + 1e-12
    assert res.rho <= res.rho_ref
    assert np.all(np.abs(res.G) <= 2.0)
    assert res.rho == pytest.approx(spectra.rho_phi(Ad, Bd, F0, F1, res.G, d, method="dense"),
                                    abs=1e-9)


@pytest.mark.parametrize("bracket", [(0.1, -0.1), (0.0, 0.0), (np.nan, 1.0), ("a", 1)])
def test_bad_bracket(plant, bracket):
    with pytest.raises(InputError, match="bracket"):
        tune_g(*plant, PAPER_F0, PAPER_F1, D_M, bracket=bracket)


def test_bad_delay(plant):
    with pytest.raises(InputError, match="delay"):
        tune_g(*plant, PAPER_F0, PAPER_F1, -1)


# --- CLI ------------------------------------------------------------------------------------

def test_cli_tune_g_paper_gains(wncs, paper_gains_file, tmp_path):
    from wncs_design.formats.gainfile import read_gains

    out = tmp_path / "tuned.h5"
    r = wncs("tune-g", paper_gains_file, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["d"] == D_M
    assert js["rho_previous"] == pytest.approx(0.998641, abs=1e-6)
    assert js["rho"] < js["rho_previous"] and js["stable"] is True
    gs = read_gains(out)
    np.testing.assert_allclose(gs.G, js["G"], rtol=0, atol=0)
    assert gs.tuning["d"] == D_M and gs.tuning["rho"] == pytest.approx(js["rho"])
    np.testing.assert_allclose(gs.tuning["G_previous"], PAPER_G)
    assert "tune_g" in gs.provenance and gs.provenance["tune_g"]["command"] == "tune-g"
    old = read_gains(paper_gains_file)
    np.testing.assert_array_equal(gs.F0, old.F0)  # only G (and groups) change
    np.testing.assert_array_equal(gs.H0, old.H0)


def test_cli_tune_g_delay_bracket_and_text(wncs, paper_gains_file, tmp_path):
    out = tmp_path / "t30.h5"
    r = wncs("tune-g", paper_gains_file, "--delay", "30", "--bracket", "-0.03", "0.0",
             "-o", out)
    assert r.returncode == 0, r.stderr
    assert "rho(Phi(30))" in r.stdout and "previous G" in r.stdout and out.exists()


def test_cli_tune_g_from_spec(wncs, default_spec_file, tmp_path):
    out = tmp_path / "spec.h5"
    r = wncs("tune-g", default_spec_file, "--delay", "17", "--bracket", "-0.2", "0.05",
             "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["d"] == 17 and js["rho"] <= js["rho_previous"]


def test_cli_tune_g_bad_input(wncs, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    r = wncs("tune-g", bad, "-o", tmp_path / "x.h5")
    assert r.returncode == 2 and r.stderr.startswith("error:") and "Traceback" not in r.stderr
    assert str(bad) in r.stderr and not (tmp_path / "x.h5").exists()
    r = wncs("tune-g", tmp_path / "missing.h5", "-o", tmp_path / "x.h5")
    assert r.returncode == 2 and "no such file" in r.stderr

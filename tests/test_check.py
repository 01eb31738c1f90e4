"""wncs_design.analysis.check and `wncs check`: margins recomputed from the gains, pass/fail against a
baseline and thresholds, JUnit XML.

Test gains: the paper's printed gains (Section V-B) with d_M = 14. With Clarabel the Wirtinger
certificate of (14) verifies for d(k) in [5, 14] (margin ~1.7e-6, measured) while rho(Phi(14))
= 0.998637 < 1 (G = -0.002). Two perturbations each break one margin:
- F0 x 1.2 (F1, H0 rederived by (10)-(11)): the certificate at d_M = 14 no longer verifies
  (Clarabel status "optimal", verified margin ~ -5e-7: a clear failure, not a rounding case);
- G = +0.002: F0 unchanged (certificate intact) but rho(Phi(14)) = 1.0014 > 1.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from wncs_design.analysis import check as C
from wncs_design.formats.gainfile import read_gains, write_gains
from wncs_design.lti.servo import servo_F1_H0
from wncs_design.lti.spectra import rho_phi

SOLVERS = ("CLARABEL",)  # one solver: deterministic and fast (SCS fallback is slow)
D_M = 14


@pytest.fixture(scope="module")
def base_file(paper_gains_file, tmp_path_factory):
    gs = read_gains(paper_gains_file).replace(d_M=D_M)
    p = tmp_path_factory.mktemp("check") / "base.h5"
    write_gains(p, gs)
    return p


@pytest.fixture(scope="module")
def base_margins(base_file):
    return C.compute_margins(read_gains(base_file), solvers=SOLVERS, file=base_file)


@pytest.fixture(scope="module")
def f0_file(base_file, tmp_path_factory):
    gs = read_gains(base_file)
    F0 = 1.2 * gs.F0
    F1, H0 = servo_F1_H0(gs.Ad, gs.Bd, gs.C_track, F0)
    p = tmp_path_factory.mktemp("check") / "f0.h5"
    write_gains(p, gs.replace(F0=F0, F1=F1, H0=H0))
    return p


@pytest.fixture(scope="module")
def g_file(base_file, tmp_path_factory):
    gs = read_gains(base_file)
    p = tmp_path_factory.mktemp("check") / "g.h5"
    write_gains(p, gs.replace(G=np.array([[0.002]])))
    return p


def test_margins_of_paper_gains(base_margins):
    m = base_margins
    assert m.certified and m.cert_margin > 0
    assert (m.d_m, m.d_M) == (5, D_M)
    # rho(Phi(14)) independently: the dense eigenvalues of Phi (15)
    gs = read_gains(m.file)
    dense = rho_phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, D_M, method="dense")
    assert m.rho_dM == pytest.approx(dense, abs=1e-9)  # two eigen-solvers on similar matrices
    # the paper's printed radii (V-E) from the same curve, at their printed precision
    assert m.rho[m.d == 30][0] == pytest.approx(1.0077, abs=5e-5)
    assert m.rho[m.d == 50][0] == pytest.approx(1.017, abs=5e-4)
    # brute force: the prefix of Schur delays from d_m
    ok = [rho_phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, d) < 1 for d in range(5, 40)]
    assert m.max_stable_delay == 5 + ok.index(False) - 1
    assert m.rho_max == pytest.approx(max(m.rho[(m.d >= 5) & (m.d <= D_M)]))


def test_gains_pass_against_themselves(base_file, base_margins):
    res = C.run_check(base_file, baseline=base_margins, requirements={"min_d_M": D_M},
                      solvers=SOLVERS)
    assert res.ok, C.format_table(res)
    names = [i.name for i in res.items]
    assert {"d_M", "rho(Phi(d_M))", "stable_delays", "rho(Phi(d_M)) vs baseline",
            "max_stable_delay vs baseline"} <= set(names)


def test_perturbed_F0_loses_d_M(f0_file, base_margins):
    res = C.run_check(f0_file, baseline=base_margins, solvers=SOLVERS)
    assert not res.ok
    failed = [i.name for i in res.failed]
    assert "d_M" in failed
    item = next(i for i in res.items if i.name == "d_M")
    assert "NOT certified" in item.message and f"[5, {D_M}]" in item.message
    assert "FAILED: d_M" in C.format_table(res)


@pytest.fixture(scope="module")
def g_result(g_file, base_margins):
    return C.run_check(g_file, baseline=base_margins, solvers=SOLVERS)


def test_perturbed_G_pushes_rho_above_one(g_result):
    res = g_result
    failed = {i.name for i in res.failed}
    assert "rho(Phi(d_M))" in failed and "rho(Phi(d_M)) vs baseline" in failed
    assert "d_M" not in failed  # F0 unchanged: the certificate of (14) still holds
    assert res.margins.rho_dM == pytest.approx(1.0014, abs=1e-4)


def test_min_dM_threshold_raises_the_required_delay(base_file):
    # requiring d_M = 30: beyond the constant-delay stability range (25): cannot be certified
    res = C.run_check(base_file, min_d_M=30, solvers=SOLVERS)
    failed = {i.name for i in res.failed}
    assert {"d_M", "rho(Phi(d_M))", "stable_delays"} <= failed
    assert res.margins.d_M == 30


def test_junit_xml(g_result, tmp_path):
    res = g_result
    out = C.write_junit(tmp_path / "j.xml", res)
    root = ET.parse(out).getroot()
    suite = root.find("testsuite")
    cases = suite.findall("testcase")
    assert int(suite.get("tests")) == len(cases) == len(res.items)
    failed = [c.get("name") for c in cases if c.find("failure") is not None]
    assert set(failed) == {i.name for i in res.failed} and "rho(Phi(d_M))" in failed
    assert int(suite.get("failures")) == len(failed)


def test_ranges_helper():
    assert C.format_ranges([3, 4, 5, 9, 11, 12]) == "3..5, 9, 11..12"


@pytest.mark.slow  # subprocesses: a fresh interpreter imports cvxpy and compiles the SDP
def test_cli_check_pass_fail_and_bad_input(wncs, base_file, g_file, tmp_path):
    r = wncs("check", base_file, "--baseline", base_file, "--min-dM", str(D_M),
             "--solver", "CLARABEL", "--no-spec", "--junit", tmp_path / "ok.xml")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all margins hold" in r.stdout
    assert ET.parse(tmp_path / "ok.xml").getroot().find("testsuite").get("failures") == "0"
    r = wncs("check", g_file, "--max-rho", "1.0", "--solver", "CLARABEL", "--no-spec", "--json")
    assert r.returncode == 1, r.stdout + r.stderr
    d = json.loads(r.stdout)
    assert d["ok"] is False and "rho(Phi(d_M))" in d["failed"]
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    r = wncs("check", bad)
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and str(bad) in r.stderr and "Traceback" not in r.stderr


BASELINE = Path(__file__).parent / "data" / "baseline_default.h5"


def test_committed_baseline_holds_its_margins(default_spec_file):
    """The CI baseline (tests/data/baseline_default.h5, the final gains of `wncs run` on the
    default spec: LMI-synthesized F0 certified for d in [5, 36], G tuned) still verifies with
    the current code and meets the default spec's requirements (min_d_M = 17, max_rho = 1)."""
    from wncs_design.spec.loader import load_spec

    gs = read_gains(BASELINE)
    assert gs.certificate["certified"] and gs.d_M >= 17
    res = C.run_check(BASELINE, baseline=BASELINE,
                      requirements=load_spec(default_spec_file).requirements, solvers=SOLVERS)
    assert res.ok, C.format_table(res)
    assert res.margins.rho_dM < 1 and res.margins.d_M == gs.d_M

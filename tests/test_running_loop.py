"""The running loop's certified region (lmi.running_loop), its gain-file entry, `wncs certify
GAINS` and `wncs verify GAINS`.

A small 2-state loop (two nodes, integrator, Kalman filter, L = 1) keeps the SDPs quick; the
default gains' figures are measured in benchmarks/bench_loop.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wncs_design.formats.gainfile import GainSet, read_gains, write_gains
from wncs_design.lmi import running_loop as rl
from wncs_design.lti import loop
from wncs_design.runtime.controller import Controller

WNCS = [sys.executable, "-c", "from wncs_cli.main import main; main()"]


def tiny() -> GainSet:
    return GainSet(Ad=np.array([[0.9, 0.05], [0.0, 0.8]]), Bd=np.array([[0.1], [0.1]]),
                   C=np.eye(2), C_track=np.array([[1.0, 0.0]]), F0=np.array([[-1.0, -0.5]]),
                   F1=np.array([[0.2, 0.0]]), G=np.array([[0.1]]), H0=np.array([[0.0]]),
                   K=0.3 * np.eye(2), h=0.005, L=1, d_m=0, d_M=0)


@pytest.fixture(scope="module")
def region():
    return rl.certified_region(tiny(), "A", criterion="jensen", r_cap=30, tradeoff_points=1)


def test_region_certified_and_below_constant_delay_limit(region):
    assert region.certified and region.box[0] == region.box[1] >= region.rtt_min[0]
    assert region.certificate.certified and region.certificate.margin > 0
    # the box cannot pass the first square box whose constant-delay corners diverge
    assert region.box[0] <= region.necessary_limit
    # maximality within the search: the next square box was tried and failed
    assert region.tried[f"{region.box[0] + 1},{region.box[0] + 1}"] is False
    # the trade-off curve: a smaller rtt2 allows at least as large an rtt1
    for (r2a, r1a), (r2b, r1b) in zip(region.tradeoff, region.tradeoff[1:], strict=False):
        assert r2a < r2b and r1a >= r1b


def test_tradeoff_points_on_a_pool_are_the_serial_ones():
    """The trade-off points run on the executor: a process pool gives the boxes (tried and
    certified) and the curve of a serial run, the curve monotone (a smaller rtt2 allows at
    least as large an rtt1)."""
    kw = dict(criterion="jensen", r_cap=30, tradeoff_points=3)
    serial = rl.certified_region(tiny(), "A", workers=1, **kw)
    pooled = rl.certified_region(tiny(), "A", workers=2, **kw)
    assert serial.certified and len(serial.tradeoff) >= 3
    assert pooled.tradeoff == serial.tradeoff and pooled.tried == serial.tried
    r1 = [r1 for _, r1 in serial.tradeoff]
    assert r1 == sorted(r1, reverse=True) and r1[-1] == serial.box[0]
    for r2, r1 in serial.tradeoff[:-1]:      # each point maximal: the next R1 was tried, failed
        assert serial.tried[f"{r1},{r2}"] and serial.tried.get(f"{r1 + 1},{r2}") is not True


def test_constant_delays_inside_the_box_are_stable_on_the_runtime(region):
    # an independent check on the real Controller: constant round trips at the box's corner
    gs = tiny()
    R = region.box[0]
    steps = 3000
    ca = np.full(steps, R // 2)
    sc = [np.full(steps, R - R // 2), np.full(steps, R)]
    cs = [np.zeros(steps, int), np.zeros(steps, int)]
    dist = np.zeros((steps, 2))
    dist[50] = [0.1, -0.1]
    run = loop.run_runtime_loop(Controller(gs, [], "A"), gs.Ad, gs.Bd, gs.L, ca, sc, cs, steps,
                                disturbance=dist)
    assert np.abs(run.X[-200:]).max() < 1e-3 * np.abs(run.X).max()


def test_entry_round_trip_and_tampering(region, tmp_path: Path):
    gs = tiny()
    entry = rl.certificate_entry(region, gs.h)
    path = write_gains(tmp_path / "g.h5", gs.replace(running_loop={"A": entry}))
    back = read_gains(path).running_loop["A"]
    chk = rl.verify_entry(gs, "A", back)
    assert chk.ok and abs(chk.margin - region.certificate.margin) < 1e-9
    bad = dict(back)
    bad["matrices"] = dict(back["matrices"])
    bad["matrices"]["P"] = -np.asarray(back["matrices"]["P"])
    assert not rl.verify_entry(gs, "A", bad).ok
    wider = dict(back)
    wider["rtt_max_samples"] = np.asarray(back["rtt_max_samples"]) + 3
    assert not rl.verify_entry(gs, "A", wider).ok
    # other gains (G changed, as tune-g does): the stored certificate no longer applies
    assert not rl.verify_entry(gs.replace(G=np.array([[0.4]])), "A", back).ok


def test_laws_without_a_model_are_not_certified():
    for law in ("B", "C", "D"):
        reg = rl.certified_region(tiny(), law)
        assert not reg.certified and reg.reason
        e = rl.certificate_entry(reg, 0.005)
        assert e["certified"] is False
        assert not rl.verify_entry(tiny(), law, e).ok


def test_cli_certify_gains_and_verify(tmp_path: Path):
    g = write_gains(tmp_path / "tiny.h5", tiny())
    out = tmp_path / "cert.h5"
    r = subprocess.run([*WNCS, "certify", str(g), "--law", "A", "--law", "D", "--criterion",
                        "jensen", "--loop-criterion", "jensen", "--tradeoff-points", "1",
                        "--json", "-o", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    by = {e["law"]: e for e in d["laws"]}
    a = by["A"]
    assert a["certified"] and a["rtt1_max_samples"] == a["rtt2_max_samples"] >= 1
    assert a["rtt1_max_ms"] == pytest.approx(5.0 * a["rtt1_max_samples"])
    assert by["D"]["certified"] is False and by["D"]["rtt1_max_samples"] is None
    assert d["idealised_14"]["criteria"][0]["criterion"] == "jensen"
    r = subprocess.run([*WNCS, "verify", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "re-verified in numpy" in r.stdout and "law D: not certified" in r.stdout
    # no certificate stored: nothing is said to be certified, exit status 1
    r = subprocess.run([*WNCS, "verify", str(g)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "no running-loop certificate" in r.stdout



def test_tune_g_drops_the_old_running_loop_certificate(region, tmp_path: Path):
    gs = tiny()
    g = write_gains(tmp_path / "g.h5", gs.replace(
        running_loop={"A": rl.certificate_entry(region, gs.h)}))
    out = tmp_path / "tuned.h5"
    r = subprocess.run([*WNCS, "tune-g", str(g), "--delay", "2", "--scan", "5", "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert read_gains(g).running_loop["A"]["certified"]
    assert read_gains(out).running_loop == {}


def test_cli_certify_reverifies_the_stored_idealised_certificate(tmp_path: Path):
    """Without --criterion, `wncs certify GAINS` states the idealised (14) figure from the gain
    file's stored certificate re-verified in numpy (no SDP); a changed F0 or a file without the
    matrices is "not certified", and --idealised search still searches."""
    from wncs_design.lmi import analysis
    from wncs_design.lmi import certify as cert_mod

    gs = tiny().replace(d_m=1)
    r = analysis.max_certified_dM(gs.Ad, gs.Bd @ gs.F0, 1, "jensen", d_cap=12)
    assert r.d_M is not None and r.d_M > 2
    gs = gs.replace(d_M=r.d_M, certificate=cert_mod.certificate_dict(r, gs.Ad, gs.Bd @ gs.F0))
    good = write_gains(tmp_path / "good.h5", gs)
    moved = write_gains(tmp_path / "moved.h5", gs.replace(F0=3.0 * gs.F0))
    bare = write_gains(tmp_path / "bare.h5", gs.replace(
        certificate={k: v for k, v in gs.certificate.items() if k != "values"}))

    def idealised(path, *extra):
        p = subprocess.run([*WNCS, "certify", str(path), "--law", "D", "--no-falsify", *extra,
                            "--json"], capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)["idealised_14"]

    ok = idealised(good)
    assert ok["source"] == "stored" and not ok["searched"]
    (row,) = ok["criteria"]
    assert row["certified"] and row["d_M"] == r.d_M and row["criterion"] == "jensen"
    assert row["margin"] == pytest.approx(r.certificate.margin, rel=1e-6)
    (row,) = idealised(moved)["criteria"]
    assert not row["certified"] and row["d_M"] is None and "does not verify" in row["reason"]
    (row,) = idealised(bare)["criteria"]
    assert not row["certified"] and "no certificate matrices" in row["reason"]
    s = idealised(moved, "--idealised", "search")
    assert s["searched"] and s["criteria"][0]["criterion"] == "jensen"
    p = subprocess.run([*WNCS, "certify", str(good), "--law", "D", "--no-falsify"],
                       capture_output=True, text=True, timeout=600)
    assert (f"jensen d in [1, {r.d_M}], the gain file's certificate re-verified in numpy"
            in p.stdout)

"""The widest RTT band law T certifies with a required input margin (design.law_t_band,
``deployment.t_rtt_max: auto``; issue 14, item 4): the answer against a brute-force look at its
neighbours, the search's assumption, the edge cases, and the stage and runtime that use it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wncs_design.design import law_t_band as lb
from wncs_design.design import law_t_design
from wncs_design.design.kalman_margin import GRID_EXPONENTS
from wncs_design.errors import InfeasibleError, SpecError
from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import law_t
from wncs_design.lti.kalman import steady_state_kalman
from wncs_design.pipeline import stages
from wncs_design.runtime.lawt import lags_for_box

BASE = "tests/data/baseline_default.h5"
MIN = 0.25          # R about 11 on the default gains: small loops, a fast test


def _best_screened(gs, W, V, R):
    """Brute force: the best screened margin over the whole Kalman grid at R."""
    return max(law_t.screened_input_margin(
        gs.replace(K=steady_state_kalman(gs.Ad, gs.Bd, gs.C, W * 10.0 ** e, V)),
        lags_for_box(R, R)) for e in GRID_EXPONENTS)


@pytest.fixture(scope="module")
def band(paper_spec):
    gs = read_gains(BASE)
    lines: list[str] = []
    b = lb.widest_band(gs, paper_spec.design.kalman_W, paper_spec.design.kalman_V,
                       min_margin=MIN, cap=60, progress=lines.append)
    return gs, b, lines


def test_band_is_the_widest_that_keeps_the_margin(band, paper_spec):
    gs, b, lines = band
    W, V = paper_spec.design.kalman_W, paper_spec.design.kalman_V
    assert 0 < b.R < 60 and not b.capped and b.lags == lags_for_box(b.R, b.R)
    # certified at R (an independent call with the K chosen), and R + 1 misses the margin even
    # by the best screened K (an upper estimate of every certified one)
    im = law_t.input_margin(gs.replace(K=b.K), b.lags)
    assert im.ok and im.margin == pytest.approx(b.margin, rel=1e-12) and b.margin >= MIN
    assert _best_screened(gs, W, V, b.R + 1) < MIN
    assert b.kalman is not None and b.kalman.certified
    assert b.facts()["R"] == b.R and len(b.curve) <= 2 * 6 + 2       # about 2 log2(60) scores
    assert any(f"R = {b.R} samples (lags {b.lags}), certified" in s for s in lines)


def test_the_score_falls_with_R_on_the_default_gains(paper_spec):
    """The search's assumption, checked where it is used: the best screened margin falls
    strictly along R = 0, 6, 12, ..., 48."""
    gs = read_gains(BASE)
    W, V = paper_spec.design.kalman_W, paper_spec.design.kalman_V
    m = [_best_screened(gs, W, V, R) for R in range(0, 49, 6)]
    assert all(a > b for a, b in zip(m, m[1:], strict=False)), m


def test_edges_infeasible_capped_and_the_spec_filter(paper_spec):
    gs = read_gains(BASE)
    W, V = paper_spec.design.kalman_W, paper_spec.design.kalman_V
    with pytest.raises(InfeasibleError, match=r"even R = 0 gives \+-38\.\d\d %"):
        lb.widest_band(gs, W, V, min_margin=0.5, cap=60)
    b = lb.widest_band(gs, W, V, min_margin=0.05, cap=8)
    assert b.R == 8 and b.capped
    # the spec's own filter (deployment.kalman: spec): about half the margin, a narrower band
    Ks = steady_state_kalman(gs.Ad, gs.Bd, gs.C, W, V)
    b2 = lb.widest_band(gs.replace(K=Ks), W, V, min_margin=0.15, cap=60, tune_K=False)
    b1 = lb.widest_band(gs, W, V, min_margin=0.15, cap=60)
    assert b2.kalman is None and b2.R < b1.R
    np.testing.assert_array_equal(b2.K, Ks)
    with pytest.raises(ValueError, match="min_margin"):
        lb.widest_band(gs, W, V, min_margin=1.5, cap=60)


def test_stage_stores_the_band_and_the_runtime_takes_it(paper_spec, band):
    from wncs_design.runtime.controller import Controller

    gs, b, _ = band
    spec = dataclasses.replace(paper_spec, deployment=dict(
        paper_spec.deployment, t_rtt_max="auto", t_lags=None, min_margin=MIN, t_rtt_cap=60))
    g2, _ = stages.kalman(gs, spec)
    T = g2.running_loop["T"]
    assert (T["lag_actuator_samples"], T["lag_sensor_samples"]) == b.lags
    assert T["input_margin"] == pytest.approx(b.margin, rel=1e-12)
    assert g2.provenance["kalman"]["law_t_band"]["R"] == b.R
    np.testing.assert_array_equal(g2.K, b.K)
    ctrl = Controller(g2, law="T")
    assert (ctrl.La, ctrl.Ls) == b.lags              # the runtime reads its lags from the file


def test_spec_keys(tmp_path):
    from wncs_design.spec.loader import load_spec

    base = ("plant: {type: state_space, h: 0.01, L: 0, domain: discrete, A: [[0.9]], "
            "B: [[1.0]], C: [[1.0]]}\n")
    p = tmp_path / "s.yaml"
    p.write_text(base + "deployment: {law: T, t_rtt_max: auto, min_margin: 0.2}\n")
    dep = load_spec(p).deployment
    assert dep["t_rtt_max"] == "auto" and dep["t_lags"] is None
    assert dep["min_margin"] == 0.2 and dep["t_rtt_cap"] == 60
    for bad, field in (("{t_rtt_max: widest}", r"deployment\.t_rtt_max.*or auto"),
                       ("{min_margin: 0}", r"deployment\.min_margin.*\(0, 1\)"),
                       ("{min_margin: true}", r"deployment\.min_margin"),
                       ("{t_rtt_cap: 0}", r"deployment\.t_rtt_cap.*1\.\.400"),
                       ("{t_rtt_cap: 401}", r"deployment\.t_rtt_cap")):
        p.write_text(base + f"deployment: {bad}\n")
        with pytest.raises(SpecError, match=field):
            load_spec(p)


def test_band_and_joint_search_alternate_and_keep_the_widest_round(paper_spec):
    """t_rtt_max: auto with tune: joint: band search and joint search alternate while the band
    widens (at most law_t_design.JOINT_ROUNDS rounds); the gain file holds the widest round's gains,
    certified at its band with at least min_margin, and (14) re-certified for its F0."""
    gs = read_gains(BASE)
    spec = dataclasses.replace(paper_spec, deployment=dict(
        paper_spec.deployment, t_rtt_max="auto", t_lags=None, min_margin=MIN, t_rtt_cap=60,
        tune="joint", joint_evals=30))
    g2, _ = stages.kalman(gs, spec)
    joint = g2.provenance["kalman"]["law_t_joint"]
    rounds = joint["rounds"]
    assert 2 <= len(rounds) <= law_t_design.JOINT_ROUNDS
    first = lb.widest_band(gs, paper_spec.design.kalman_W, paper_spec.design.kalman_V,
                           min_margin=MIN, cap=60)
    assert rounds[0]["R"] == first.R and rounds[1]["R"] > first.R     # the band widened
    R = max(r["R"] for r in rounds)
    T = g2.running_loop["T"]
    assert (T["lag_actuator_samples"], T["lag_sensor_samples"]) == lags_for_box(R, R)
    assert T["certified"] and T["input_margin"] >= MIN
    im = law_t.input_margin(g2, lags_for_box(R, R))          # independent re-certification
    assert im.ok and im.margin == pytest.approx(T["input_margin"], rel=1e-9)
    assert int(g2.certificate["before_retune"]["d_M"]) == gs.d_M

"""F0, G and K tuned together for law T's running loop (design.law_t_joint, ``deployment.tune:
joint``; issue 14, item 4): the search's budget, guards and certificate, the stage that
re-certifies (14) for the new F0, and what `wncs synth` prints of it. (Its search score,
``lmi.law_t.screened_input_margin``, is tested against AB13DD in test_law_t_margin.py.)"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wncs_design.design import law_t_design
from wncs_design.design import law_t_joint as lj
from wncs_design.errors import SpecError
from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import analysis, law_t
from wncs_design.lti.servo import servo_F1_H0
from wncs_design.pipeline import stages

BASE = "tests/data/baseline_default.h5"
LAGS = (10, 20)
EVALS = 40



@pytest.fixture(scope="module")
def joint(paper_spec):
    gs = read_gains(BASE)
    beta = gs.provenance["kalman"]["law_t_choice"]["beta"]
    guard = law_t_design.time_constant_guard(gs, paper_spec)
    c = lj.tune_joint(gs, paper_spec.design.kalman_W, paper_spec.design.kalman_V, LAGS,
                      beta=beta, max_evals=EVALS, max_time_constant=guard,
                      G_bracket=paper_spec.design.G_bracket)
    return gs, c, guard


def test_joint_search_certifies_more_than_the_start(joint, paper_spec):
    gs, c, guard = joint
    start = law_t.input_margin(gs, LAGS)
    assert start.ok and c.start_margin == pytest.approx(start.margin)
    assert c.changed and c.margin > c.start_margin
    assert c.evals == EVALS and len(c.trace) == EVALS
    # the margin is law T's certified one for the gains returned (an independent call), and F1,
    # H0 are (10)-(11) of the new F0
    g = gs.replace(F0=c.F0, F1=c.F1, H0=c.H0, G=c.G, K=c.K)
    im = law_t.input_margin(g, LAGS)
    assert im.ok and im.margin == pytest.approx(c.margin, rel=1e-12)
    F1, H0 = servo_F1_H0(gs.Ad, gs.Bd, gs.C_track, c.F0)
    np.testing.assert_allclose(c.F1, F1, rtol=1e-12)
    np.testing.assert_allclose(c.H0, H0, rtol=1e-12)
    # the guards hold at the answer; signs and structure of F0, G kept
    assert c.time_constant <= guard
    lo, hi = paper_spec.design.G_bracket
    assert np.all((c.G >= lo) & (c.G <= hi))
    assert np.array_equal(np.sign(c.F0), np.sign(gs.F0))
    assert c.facts()["changed"] is True and c.facts()["evals"] == EVALS


def test_joint_search_is_deterministic_and_respects_a_zero_budget(joint, paper_spec):
    gs, c, guard = joint
    beta = gs.provenance["kalman"]["law_t_choice"]["beta"]
    W, V = paper_spec.design.kalman_W, paper_spec.design.kalman_V
    c2 = lj.tune_joint(gs, W, V, LAGS, beta=beta, max_evals=EVALS, max_time_constant=guard,
                       G_bracket=paper_spec.design.G_bracket)
    np.testing.assert_array_equal(c2.F0, c.F0)
    np.testing.assert_array_equal(c2.G, c.G)
    assert c2.margin == c.margin
    c0 = lj.tune_joint(gs, W, V, LAGS, beta=beta, max_evals=0, max_time_constant=guard,
                       G_bracket=paper_spec.design.G_bracket)
    assert not c0.changed and c0.evals == 0
    np.testing.assert_array_equal(c0.F0, gs.F0)
    np.testing.assert_array_equal(c0.K, gs.K)


def test_a_tight_guard_rejects_every_slower_candidate():
    """With the guard at the start's own time constant and G pinned to its value by the
    bracket, every candidate the search keeps is no slower and has that G."""
    gs = read_gains(BASE)
    from wncs_design.design.search import nominal_time_constant

    tc = nominal_time_constant(gs.Ad, gs.Bd, gs.F0)
    g0 = float(gs.G.ravel()[0])
    c = lj.tune_joint(gs, None, None, LAGS, tune_K=False, max_evals=30, max_time_constant=tc,
                      G_bracket=(g0, g0))
    assert c.rejected > 0
    assert c.time_constant <= tc
    assert float(c.G.ravel()[0]) == g0
    np.testing.assert_array_equal(c.K, gs.K)          # K fixed when not tuned


@pytest.fixture(scope="module")
def staged(paper_spec):
    gs = read_gains(BASE)
    spec = dataclasses.replace(paper_spec, deployment=dict(paper_spec.deployment, tune="joint",
                                                           joint_evals=EVALS))
    lines: list[str] = []
    g2, _ = stages.kalman(gs, spec, progress=lines.append)
    return gs, g2, lines


def test_stage_recertifies_model_14_for_the_new_F0(staged):
    """The idealised d_M is the one an independent search certifies for the NEW F0, its stored
    certificate re-verifies in numpy, and what it was is kept."""
    from wncs_design.analysis.check import stored_certificate_row

    gs, g2, lines = staged
    assert not np.array_equal(g2.F0, gs.F0)
    r = analysis.max_certified_dM(g2.Ad, g2.Bd @ g2.F0, g2.d_m, "wirtinger",
                                  d_cap=int(g2.certificate["d_M_cap"]))
    assert g2.d_M == r.d_M < gs.d_M
    row = stored_certificate_row(g2)
    assert row["certified"] and row["d_M"] == g2.d_M
    before = g2.certificate["before_retune"]
    assert int(before["d_M"]) == gs.d_M
    np.testing.assert_array_equal(np.asarray(before["F0"]).ravel(), gs.F0.ravel())
    assert g2.provenance["kalman"]["law_t_joint"]["changed"] is True
    assert g2.tuning["G"].startswith("law T joint search")
    T = g2.running_loop["T"]
    assert T["input_margin"] == pytest.approx(g2.provenance["kalman"]["law_t_joint"]["margin"])
    assert T["input_margin"] > gs.running_loop["T"]["input_margin"]
    assert any("re-certifying the idealised (14)" in s for s in lines)


def test_synth_prints_what_the_joint_search_did(staged, capsys):
    """`wncs synth`'s lines for deployment.tune: joint: both margins and both d_M of (14)."""
    from wncs_cli.synth import _echo_joint

    gs, g2, _ = staged
    joint = g2.provenance["kalman"]["law_t_joint"]
    _echo_joint(g2, joint)
    out = capsys.readouterr().out
    assert f"+-{100 * joint['margin']:.2f} %" in out
    assert f"(K alone: +-{100 * joint['start_margin']:.2f} %)" in out
    assert f"d in [{g2.d_m}, {g2.d_M}] (was [{gs.d_m}, {gs.d_M}])" in out
    _echo_joint(gs, dict(joint, changed=False))
    assert "F0, G and K unchanged" in capsys.readouterr().out


def test_default_tune_leaves_F0_and_G(paper_spec):
    gs = read_gains(BASE)
    assert paper_spec.deployment["tune"] == "kalman"
    g1, _ = stages.kalman(gs, paper_spec)
    np.testing.assert_array_equal(g1.F0, gs.F0)
    np.testing.assert_array_equal(g1.G, gs.G)
    assert g1.d_M == gs.d_M and "law_t_joint" not in g1.provenance["kalman"]


@pytest.mark.parametrize("line, match", [
    ("  tune: both", r"deployment\.tune.*kalman, joint.*'both'"),
    ("  joint_evals: -1", r"deployment\.joint_evals.*0\.\.100000.*-1"),
    ("  joint_evals: 2.5", r"deployment\.joint_evals.*2\.5"),
])
def test_spec_keys_are_checked(tmp_path, default_spec_file, line, match):
    from wncs_design.spec.loader import load_spec

    text = open(default_spec_file).read()
    assert "  kalman: margin" in text
    p = tmp_path / "s.yaml"
    p.write_text(text.replace("  kalman: margin", "  kalman: margin\n" + line))
    with pytest.raises(SpecError, match=match):
        load_spec(p)


def test_report_synthesis_section_shows_the_retune(staged):
    """The report's synthesis section of re-tuned gains: (14)'s d_M before and after, and both
    law T margins, from the gain file (not the synthesis' own record, which is the old F0's)."""
    from wncs_design.report.build import section_synthesis

    gs, g2, _ = staged
    sec = section_synthesis(g2)
    rows = dict(sec.tables[0].rows)
    assert sec.available and "deployment.tune: joint" in sec.paragraphs[0]
    assert rows["synthesis F0: certified d_M (idealised (14))"] == str(gs.d_M)
    assert rows["re-tuned F0: certified d_M (idealised (14))"] == str(g2.d_M)
    joint = g2.provenance["kalman"]["law_t_joint"]
    assert rows["law T certified input margin, F0, G and K"] == f"+-{100 * joint['margin']:.2f} %"
    assert not sec.figures          # the gain-scale figure was of the synthesis' F0: not drawn

"""Law T's Kalman gain chosen for its certified input margin (design.kalman_margin; issue 14,
item 4): never worse than the spec's own filter, the best of what it tried, a fixed count of
evaluations, and the stage and the spec key that select it."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.design import kalman_margin as km
from wncs_design.errors import SpecError
from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import law_t
from wncs_design.lti.kalman import steady_state_kalman
from wncs_design.pipeline import stages

BASE = "tests/data/baseline_default.h5"


@pytest.fixture(scope="module")
def choice(paper_spec):
    gs = read_gains(BASE)
    return gs, km.choose_kalman_for_law_t(gs, paper_spec.design.kalman_W,
                                          paper_spec.design.kalman_V, (10, 20))


def test_choice_is_the_best_tried_and_beats_the_spec_filter(choice, paper_spec):
    gs, c = choice
    assert len(c.scores) == len(km.GRID_EXPONENTS) + len(km.REFINE)
    best = max(r for _, r in c.scores)
    assert dict(c.scores)[np.log10(c.beta)] == best          # the best computed candidate
    # certified: a little below the computed 1 / ||T_u||inf (the bound is >= 1.01 x the peak)
    assert best / 1.2 <= c.margin < best
    assert c.spec_margin == dict(c.scores)[0.0] > 0
    # measured on the default gains: the spec's filter +-8.65 %, the chosen one about twice
    assert c.margin > 1.5 * c.spec_margin
    K = steady_state_kalman(gs.Ad, gs.Bd, gs.C, c.beta * paper_spec.design.kalman_W,
                            paper_spec.design.kalman_V)
    np.testing.assert_array_equal(c.K, K)
    # the margin is law T's certified one for that K (an independent call)
    im = law_t.input_margin(gs.replace(K=c.K), (10, 20))
    assert im.ok and im.margin == c.margin


def test_kalman_stage_follows_the_spec_key(paper_spec, choice):
    gs, c = choice
    import dataclasses

    g1, _ = stages.kalman(gs, paper_spec)
    np.testing.assert_array_equal(g1.K, c.K)
    assert g1.provenance["kalman"]["law_t_choice"]["beta"] == c.beta
    assert g1.running_loop["T"]["input_margin"] == pytest.approx(c.margin)
    spec2 = dataclasses.replace(paper_spec, deployment=dict(paper_spec.deployment, kalman="spec"))
    g2, _ = stages.kalman(gs, spec2)
    np.testing.assert_array_equal(g2.K, steady_state_kalman(gs.Ad, gs.Bd, gs.C,
                                                            paper_spec.design.kalman_W,
                                                            paper_spec.design.kalman_V))
    assert "law_t_choice" not in g2.provenance["kalman"]
    assert c.spec_margin / 1.2 <= g2.running_loop["T"]["input_margin"] < c.spec_margin


def test_spec_key_is_checked(tmp_path, default_spec_file):
    from wncs_design.spec.loader import load_spec

    text = open(default_spec_file).read()
    assert "  kalman: margin" in text
    text = text.replace("  kalman: margin", "  kalman: best")
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(SpecError, match=r"deployment\.kalman.*margin, spec.*'best'"):
        load_spec(p)


def test_maglev_keeps_the_spec_filter_when_only_it_certifies():
    """The gallery's unstable maglev at R = 5: the six best computed candidates' bounded-real
    certificates fail, the spec's own filter's passes: it is kept, with its certified margin."""
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.spec.loader import load_spec

    spec = load_spec("specs/examples/maglev.yaml")
    gs = nominal_gainset(spec)
    c = km.choose_kalman_for_law_t(gs, spec.design.kalman_W, spec.design.kalman_V, (2, 5))
    assert c.certified and c.beta == 1.0 and 0 < c.margin < c.spec_margin
    assert c.margin == law_t.input_margin(gs.replace(K=c.K), (2, 5)).margin


def test_nothing_certified_keeps_the_spec_filter_and_claims_nothing(choice, paper_spec,
                                                                    monkeypatch):
    gs, _ = choice
    fail = law_t.InputMargin((10, 20), 1.0, 0.0, float("inf"), 0.0, None, None, 0, float("nan"),
                             float("nan"), False, "forced")
    monkeypatch.setattr(law_t, "input_margin", lambda *_a, **_k: fail)
    c = km.choose_kalman_for_law_t(gs, paper_spec.design.kalman_W, paper_spec.design.kalman_V,
                                   (10, 20))
    assert not c.certified and c.beta == 1.0 and c.margin == 0.0
    np.testing.assert_array_equal(c.K, steady_state_kalman(gs.Ad, gs.Bd, gs.C,
                                                           paper_spec.design.kalman_W,
                                                           paper_spec.design.kalman_V))
    assert c.facts()["certified"] is False
    with pytest.warns(UserWarning, match="no Kalman gain of the family"):
        g1, _ = stages.kalman(gs, paper_spec)
    assert "input_margin" not in g1.running_loop["T"]      # nothing claimed


def test_choice_is_the_same_across_processes_and_blas_threads():
    """The choice is a count of evaluations, not a time: two processes with 1 and 2 BLAS
    threads pick the same beta and a bit-identical K."""
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib, numpy as np\n"
            "from wncs_design.formats.gainfile import read_gains\n"
            "from wncs_design.spec.loader import load_spec\n"
            "from wncs_design.design.kalman_margin import choose_kalman_for_law_t\n"
            f"gs = read_gains({BASE!r})\n"
            "s = load_spec('specs/pendulum_manipulator.yaml')\n"
            "c = choose_kalman_for_law_t(gs, s.design.kalman_W, s.design.kalman_V, (10, 20))\n"
            "print(c.beta, hashlib.sha256(np.ascontiguousarray(c.K).tobytes()).hexdigest())\n")
    outs = []
    for threads in (1, 2):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads),
                   MKL_NUM_THREADS=str(threads))
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        outs.append(r.stdout.split())
    assert outs[0] == outs[1]
    assert float(outs[0][0]) == 1e-3
    K = read_gains(BASE).K
    assert outs[0][1] == hashlib.sha256(np.ascontiguousarray(K).tobytes()).hexdigest()


def test_screened_ranking_chooses_as_ab13dd_does(choice, paper_spec):
    """The default ranking (the screened grid norm) against AB13DD's: the same scores to 1e-9
    relative, the same beta, K and certified margin on the default gains."""
    from wncs_design.lmi import law_t as lt

    gs, c = choice
    c2 = km.choose_kalman_for_law_t(gs, paper_spec.design.kalman_W, paper_spec.design.kalman_V,
                                    (10, 20), score=lt.computed_input_margin)
    assert c.facts()["score"] == "law_t.screened_input_margin"
    assert c2.facts()["score"] == "law_t.computed_input_margin"
    np.testing.assert_allclose([r for _, r in c.scores], [r for _, r in c2.scores], rtol=1e-9)
    assert c2.beta == c.beta and c2.margin == c.margin
    np.testing.assert_array_equal(c2.K, c.K)

"""The predictor stage of `wncs run` (issue 20 item 3): the RTT predictor per node selected on a
generated trace of the spec's network, deterministically; a forced predictor (simulation.predictors);
the closed-loop Monte Carlo of law C per predictor; the report's "RTT predictor" section.

Small sizes keep it fast: an 8 s selection trace, one 4 s Monte Carlo run per severity.
"""

from __future__ import annotations

import shutil

import pytest

from wncs_design.errors import SpecError


def _spec(tmp, default_spec_file, extra: str, sim: str = ""):
    from wncs_design.spec.loader import load_spec

    p = tmp / "spec.yaml"
    shutil.copyfile(default_spec_file, p)
    text = p.read_text().replace("simulation:\n", "simulation:\n" + sim, 1)
    assert sim in text
    p.write_text(text + "\n" + extra)
    return load_spec(p)


SMALL = "rtt:\n  duration: 8\n  candidates: [persistence, markov, ar]\n  closed_loop_runs: 0\n"


def test_selection_is_deterministic_and_follows_the_rule(tmp_path, default_spec_file,
                                                         paper_gains_file):
    import numpy as np

    from wncs_design.formats.gainfile import read_gains
    from wncs_design.formats.predictor import read_predictor
    from wncs_design.network.generate import generate
    from wncs_design.pipeline.predictor import choose_predictor, selection_seed

    spec = _spec(tmp_path, default_spec_file, SMALL)
    gs = read_gains(paper_gains_file)
    a = choose_predictor(spec, gs, tmp_path / "a.h5", workers=1)
    b = choose_predictor(spec, gs, tmp_path / "b.h5", workers=1)
    assert a["mode"] == "selected" and a["winners"] == b["winners"]
    assert a["selection"]["nodes"] == b["selection"]["nodes"]   # same tables, bit for bit
    assert a["closed_loop"] == {"ran": False, "why": "rtt.closed_loop_runs is 0"}
    # the selection trace is the network's, seed network.seed + 1: not the simulated trace
    assert selection_seed(spec) == spec.network.seed + 1
    assert "seed 1)" in a["trace"] and "8 s" in a["trace"]
    tr = generate(spec, 8.0, h=gs.h, seed=selection_seed(spec))
    assert not np.array_equal(tr.rtt_ms, generate(spec, 8.0, h=gs.h).rtt_ms)
    pf = read_predictor(tmp_path / "a.h5")
    assert [m.kind for m in pf.nodes] == a["winners"]
    for r in a["selection"]["nodes"]:
        assert [v["kind"] for v in r["table"]] == ["persistence", "markov", "ar"]
        best = min(v["rmse_ms"] for v in r["table"])
        w = next(v for v in r["table"] if v["kind"] == r["winner"])
        ok = [v for v in r["table"] if v["rmse_ms"] <= 1.05 * best + 1e-12]
        assert w in ok and w["h_under"] <= min(v["h_under"] for v in ok) + 0.001 + 1e-12
        # persistence is far from the others on this network: a real comparison happened
        assert next(v for v in r["table"] if v["kind"] == "persistence")["rmse_ms"] > 1.2 * best


def test_forced_predictor_kind_and_file(tmp_path, default_spec_file, paper_gains_file):
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.formats.predictor import read_predictor
    from wncs_design.pipeline.predictor import choose_predictor

    gs = read_gains(paper_gains_file)
    spec = _spec(tmp_path, default_spec_file, SMALL, sim="  predictors: ar\n")
    out = tmp_path / "p.h5"
    r = choose_predictor(spec, gs, out, forced=spec.simulation["predictors"], workers=1)
    assert r["mode"] == "forced" and r["use"] == str(out) and "selection" not in r
    assert [m.kind for m in read_predictor(out).nodes] == ["ar", "ar"]
    # a kind the simulator knows (or a file) is used as it is: no predictor file is left behind
    r = choose_predictor(spec, gs, out, forced="persistence", workers=1)
    assert r["mode"] == "forced" and r["use"] == "persistence" and not out.exists()
    off = _spec(tmp_path, default_spec_file, "rtt:\n  select: false\n  closed_loop_runs: 0\n")
    r = choose_predictor(off, gs, out, workers=1)
    assert r["mode"] == "default" and r["use"] == "gru" and "rtt.select is false" in r["why"]


@pytest.mark.parametrize("extra, field", [
    ("rtt:\n  candidates: [lstm]\n", "rtt.candidates"),
    ("rtt:\n  closed_loop_runs: -1\n", "rtt.closed_loop_runs"),
    ("rtt:\n  select: maybe\n", "rtt.select"),
    ("rtt:\n  seeds: 3\n", "rtt"),
])
def test_bad_rtt_keys_are_located(tmp_path, default_spec_file, extra, field):
    with pytest.raises(SpecError) as e:
        _spec(tmp_path, default_spec_file, extra)
    msg = str(e.value)
    assert "spec.yaml:" in msg and field in msg


def test_candidates_match_the_selection_module():
    from wncs_design.rtt.select import CANDIDATES
    from wncs_design.spec.rtt import CANDIDATES as SPEC_CANDIDATES

    assert set(CANDIDATES) == set(SPEC_CANDIDATES)


def test_closed_loop_and_report_section(tmp_path, default_spec_file, paper_gains_file):
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.pipeline.predictor import choose_predictor
    from wncs_design.report.html import write_html
    from wncs_design.report.model import Report
    from wncs_design.report.pdf import write_pdf
    from wncs_design.report.predictor import section_predictor

    spec = _spec(tmp_path, default_spec_file,
                 SMALL.replace("closed_loop_runs: 0", "closed_loop_runs: 1\n"
                               "  closed_loop_duration: 4"))
    gs = read_gains(paper_gains_file)
    r = choose_predictor(spec, gs, tmp_path / "p.h5", workers=1, progress=False)
    cl = r["closed_loop"]
    assert cl["ran"] and cl["law"] == "C" and list(cl["table"]) == ["mild", "moderate", "severe"]
    labels = list(cl["predictors"])
    assert labels[0] == r["label"] and {"gru", "persistence", "oracle"} <= set(labels)
    for row in cl["table"].values():
        for v in row.values():
            assert v["runs"] == 1 and 0.0 <= v["ci95"][0] <= v["p_stable"] <= v["ci95"][1] <= 1.0
    sec = section_predictor(r)
    assert sec.available and sec.title == "RTT predictor"
    text = " ".join(sec.paragraphs)
    for node in r["selection"]["nodes"]:
        assert f"{node['node']}: {node['winner']}" in text
    assert "1 run(s) per severity" in text and "4 s each" in text and "Wilson" in text
    sel, mc = sec.tables[0], sec.tables[-1]
    assert sel.header[:2] == ["candidate", "RMSE [ms]"] and "horizon under" in sel.header
    assert sum("(selected)" in row[0] for row in sel.rows) == 1
    assert len(mc.rows) == 3 * len(labels) and "95 % Wilson" in mc.header
    rep = Report("t", "s", "now", [sec])
    html = write_html(tmp_path / "r.html", rep).read_text()
    assert "RTT predictor" in html and "horizon under" in html and "(selected)" in html
    assert write_pdf(tmp_path / "r.pdf", rep).stat().st_size > 1000
    assert section_predictor(None).available is False


def test_cli_select_spec_is_the_stage(tmp_path, default_spec_file, capsys):
    """`wncs rtt select --spec` runs the predictor stage's function: the same winners and table."""
    import json

    from test_rtt_train import _wncs

    from wncs_design.pipeline.predictor import choose_predictor

    spec = _spec(tmp_path, default_spec_file, SMALL)
    r = _wncs(capsys, "rtt", "select", "--spec", str(spec.path), "--json", "-o",
              str(tmp_path / "cli.h5"))
    assert r.returncode == 0, r.stderr
    cli = json.loads(r.stdout)
    lib = choose_predictor(spec, None, tmp_path / "lib.h5")
    assert cli["winners"] == lib["winners"]
    assert cli["selection"]["nodes"] == lib["selection"]["nodes"]
    assert cli["closed_loop"] == {"ran": False, "why": "rtt.closed_loop_runs is 0"}
    r = _wncs(capsys, "rtt", "select", "-o", str(tmp_path / "x.h5"))
    assert r.returncode == 2 and "exactly one" in r.stderr


def test_same_in_loop_needs_zero_paired_difference_everywhere():
    from wncs_design.report.predictor import same_in_loop

    def cell(stable, mean, runs):
        return {"stable": stable, "rms_minus_a": {"mean": mean, "runs": runs}}

    cl = {"predictors": {"a": "x", "b": "y", "c": "z"},
          "table": {"mild": {"a": cell(2, 0.0, 2), "b": cell(2, 0.0, 2), "c": cell(2, 0.0, 2)},
                    "severe": {"a": cell(1, 0.0, 1), "b": cell(1, 0.0, 1), "c": cell(1, 1e-9, 1)}}}
    assert same_in_loop(cl) == ["b"]
    cl["table"]["severe"]["b"] = cell(2, 0.0, 1)   # one more stable run: not the same loop
    assert same_in_loop(cl) == []

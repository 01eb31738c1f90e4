"""``wncs rtt select``: fit candidates on the first 80 %, score on the rest, write the winner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wncs_design.rtt.select import pick


def test_pick_rule_accuracy_first_then_under_prediction():
    rows = [{"kind": "persistence", "rmse_ms": 5.0, "h_under": 0.02},
            {"kind": "rfc6298", "rmse_ms": 4.1, "h_under": 0.03},
            {"kind": "markov", "rmse_ms": 4.0, "h_under": 0.025},
            {"kind": "ar", "rmse_ms": 4.15, "h_under": 0.01},
            {"kind": "gru", "rmse_ms": 40.0, "h_under": 0.0}]   # never under: always over
    kind, why = pick(rows, 0.05)
    assert kind == "ar" and "markov" in why          # within 5 % of 4.0 and the safest
    assert pick(rows, 0.01)[0] == "markov"            # 4.15 is not within 1 %
    rows[3]["h_under"] = 0.0254                        # ties markov (0.1 pp): lower RMSE wins
    assert pick(rows, 0.05)[0] == "markov"
    tie = [{"kind": "ar", "rmse_ms": 3.0, "h_under": 0.0},
           {"kind": "persistence", "rmse_ms": 3.0, "h_under": 0.0}]
    assert pick(tie)[0] == "persistence"              # equal: the cheaper


def _cli(capsys, *args):
    from test_rtt_train import _wncs

    r = _wncs(capsys, *args)
    return r.returncode, r.stdout, r.stderr


def test_cli_select_writes_a_loadable_winner_deterministically(tmp_path, capsys):
    pytest.importorskip("torch")
    from wncs_design.formats.predictor import read_predictor
    from wncs_design.network.generate import generate
    from wncs_design.network.traces import write_trace
    from wncs_design.runtime.predictor import load_predictor

    tfile = tmp_path / "tr.csv"
    write_trace(tfile, generate("wifi-2.4ghz", 20.0, seed=3))
    args = ["rtt", "select", str(tfile), "--node", "1", "--hidden", "6", "--epochs", "1",
            "--max-windows", "256", "--seed", "2", "--json"]
    code, out, err = _cli(capsys, *args, "-o", str(tmp_path / "a.h5"))
    assert code == 0, err
    res = json.loads(out)
    (node,) = res["nodes"]
    kinds = [r["kind"] for r in node["table"]]
    assert kinds == ["gru", "ar", "markov", "persistence", "rfc6298"]
    for r in node["table"]:
        assert r["h_exact"] + r["h_under"] + r["h_over"] == pytest.approx(1.0)
        assert np.isfinite(r["rmse_ms"]) and r["n"] == node["ticks_scored"]
    assert node["winner"] == pick(node["table"])[0]
    pf = read_predictor(tmp_path / "a.h5")
    assert pf.kinds == [node["winner"]] and pf.provenance["tool"] == "wncs rtt select"
    assert pf.nodes[0].training["selection"]["why"] == node["why"]
    pred = load_predictor(str(tmp_path / "a.h5"), 0.005)
    assert all(pred.update(v) >= 5 for v in (10.0, 20.0, 300.0))
    # seeded: the same table again
    code, out2, _ = _cli(capsys, *args, "-o", str(tmp_path / "b.h5"))
    assert code == 0 and json.loads(out2)["nodes"][0]["table"] == node["table"]
    # wncs rtt evaluate scores a selected file of any kind beside the baselines
    code, out4, err = _cli(capsys, "rtt", "evaluate", str(tmp_path / "a.h5"), str(tfile),
                           "--node", "1", "--json")
    assert code == 0, err
    meth = json.loads(out4)["nodes"][0]["methods"]
    key = "file:" + node["winner"] + "[1]" if node["winner"] != "gru" else "gru_kalman"
    row = next(r for r in node["table"] if r["kind"] == node["winner"])
    assert meth[key]["rmse_ms"] == pytest.approx(row["rmse_ms"], rel=1e-9)
    # text output names the rule and the winner
    code, out3, _ = _cli(capsys, "rtt", "select", str(tfile), "--node", "2", "--candidates",
                         "ar,persistence", "-o", str(tmp_path / "c.h5"))
    assert code == 0 and "rule: among the candidates" in out3 and "<- selected" in out3
    code, _, err = _cli(capsys, "rtt", "select", str(tfile), "--candidates", "lstm",
                        "-o", str(tmp_path / "d.h5"))
    assert code == 2 and err.startswith("error: ") and "lstm" in err

"""Per-network choice of the RTT predictor (``wncs rtt select``): fit, score on held-out data, pick.

Protocol, per node series x (ms per tick, :mod:`wncs_design.rtt.series`): every candidate is
fitted (or trained) on the first ``train_fraction`` of x only, then streamed through its
*runtime* predictor (:func:`wncs_design.runtime.baselines.node_predictor`, what the controller
runs) and scored on the rest: the prediction of RTT[k+H] (lead H + 1) it makes at each tick, and
the horizon H^ (30) the runtime returns (:func:`wncs_design.rtt.evaluate.score`). The GRU's
prediction is its smoothed yhat (27)-(29), from which its runtime horizon is rounded; its
training's own validation split is the last part of the training data (no held-out tick is seen).

Rule (:data:`RULE`): accuracy first, then safety: among the candidates whose RMSE is within
``rmse_tolerance`` (default 5 %) of the lowest, the one with the lowest under-prediction rate of
the horizon (within 0.1 percentage point: a tie), then the lowest RMSE, then the cheaper (order
of :data:`CANDIDATES`). A candidate that never under-predicts because it always over-predicts
cannot win unless it is also accurate.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..formats.predictor import BaselineModel, NodeModel, read_predictor
from ..runtime.smoother import FLOOR_SAMPLES
from .baselines import RFC6298_ALPHA, LinearAR, MarkovChain
from .evaluate import held_out, score, stream_predictions
from .series import RttSeries

#: candidates, cheapest first (the tie-break order)
CANDIDATES = ("persistence", "rfc6298", "markov", "ar", "gru")
RULE = ("among the candidates whose RMSE of the H-step prediction on the held-out part is within "
        "{tol:.0%} of the lowest, the one with the lowest horizon under-prediction rate (rates "
        "within 0.1 percentage point tie); then the lowest RMSE, then the cheaper (order: "
        + ", ".join(CANDIDATES) + ")")
UNDER_TIE = 0.001


def fit_candidate(kind: str, s: RttSeries, fit_end: int, node: int, *, gru_cfg=None,
                  gru_file: str | None = None, progress: bool | None = None,
                  log: Callable[[str], None] | None = None) -> NodeModel | BaselineModel:
    """The candidate ``kind`` fitted on s.x_ms[:fit_end], as a predictor-file node model."""
    h_ms = 1000.0 * s.h_s
    kw = {"node": node, "rtt_doubled": s.doubled}
    x = s.x_ms[:fit_end]
    facts = {"fitted_on": f"{s.source}:{s.column}[:{fit_end}]", "series_sha256": s.sha256}
    if kind == "persistence":
        return BaselineModel(s.column, "persistence", sample_period_ms=h_ms, training=facts, **kw)
    if kind == "rfc6298":
        return BaselineModel(s.column, "rfc6298", attrs={"alpha": RFC6298_ALPHA},
                             sample_period_ms=h_ms, training=facts, **kw)
    if kind == "ar":
        return LinearAR(5).fit(x).to_model(s.column, h_ms, training=facts, **kw)
    if kind == "markov":
        return MarkovChain(h_ms).fit(x).to_model(s.column, h_ms, training=facts, **kw)
    if kind == "gru":
        if gru_file is not None:
            pf = read_predictor(gru_file)
            names = [m.name for m in pf.nodes]
            m = pf.node(s.column) if s.column in names else pf.nodes[min(node, len(names)) - 1]
            if m.kind != "gru":
                from ..errors import DataError
                raise DataError(f"node {m.name} is a {m.kind} predictor, not a GRU",
                                file=gru_file, field=f"nodes/{m.name}.kind")
            return m
        from dataclasses import replace

        from .train import TrainConfig, train_node

        cfg = gru_cfg or TrainConfig()
        part = replace(s, x_ms=x)
        return train_node([part], cfg, name=s.column, node=node, progress=progress, log=log)
    raise ValueError(f"unknown candidate {kind!r}; expected one of {', '.join(CANDIDATES)}")


def fit_predictor_file(kind: str, series: Sequence[Sequence[RttSeries]], path: str,
                       provenance: dict[str, Any] | None = None) -> None:
    """Fit a baseline ``kind`` (ar, markov, rfc6298, persistence) per node on whole series and
    write a predictor file. series[i] : the traces of node i (concatenated for the fit)."""
    from dataclasses import replace

    from ..formats.predictor import write_predictor

    if kind == "gru":
        raise ValueError("fit_predictor_file fits the baselines; train a GRU with train_node")
    models = []
    for i, ss in enumerate(series):
        s = replace(ss[0], x_ms=np.concatenate([t.x_ms for t in ss]),
                    source=",".join(sorted({t.source for t in ss})))
        models.append(fit_candidate(kind, s, len(s.x_ms), i + 1))
    write_predictor(path, models, {"tool": "wncs_design.rtt.select.fit_predictor_file",
                                   "kind": kind, **(provenance or {})})


def pick(rows: list[dict[str, Any]], rmse_tolerance: float = 0.05) -> tuple[str, str]:
    """Winner's kind and the reason, by :data:`RULE` (rows: kind, rmse_ms, h_under)."""
    best = min(r["rmse_ms"] for r in rows)
    ok = [r for r in rows if r["rmse_ms"] <= best * (1.0 + rmse_tolerance) + 1e-12]
    lo = min(r["h_under"] for r in ok)
    safe = [r for r in ok if r["h_under"] <= lo + UNDER_TIE + 1e-12]
    w = min(safe, key=lambda r: (r["rmse_ms"], CANDIDATES.index(r["kind"])))
    why = (f"{w['kind']}: RMSE {w['rmse_ms']:.3f} ms (lowest {best:.3f} ms), horizon "
           f"under-predicted {w['h_under']:.1%}")
    others = [r["kind"] for r in ok if r is not w]
    if others:
        why += (f"; within {rmse_tolerance:.0%} of the lowest RMSE also "
                + ", ".join(f"{r['kind']} (under {r['h_under']:.1%})" for r in ok if r is not w))
    return w["kind"], why


def select_series(s: RttSeries, node: int, candidates: Sequence[str] = CANDIDATES,
                  horizon: int = 7, train_fraction: float = 0.8, rmse_tolerance: float = 0.05,
                  floor: int | None = FLOOR_SAMPLES, warmup: int = 500, gru_cfg=None,
                  gru_file: str | None = None, progress: bool | None = None,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fit, score and pick on one node's series; the result keeps the winner's model."""
    x = s.x_ms
    N = len(x)
    fit_end, t, target = held_out(s, horizon, train_fraction)
    h_ms = 1000.0 * s.h_s
    rows, models = [], {}
    for kind in candidates:
        if log:
            log(f"{s.column}: {kind} ...")
        m = fit_candidate(kind, s, fit_end, node, gru_cfg=gru_cfg, gru_file=gru_file,
                          progress=progress, log=log)
        start = max(0, fit_end - warmup) if kind == "gru" else 0
        y, _ = stream_predictions(m, x, start, horizon, floor)
        row = {"kind": kind, **score(y[t], target, h_ms, floor)}
        rows.append(row)
        models[kind] = m
        if log:
            log(f"{s.column}: {kind}: RMSE {row['rmse_ms']:.3f} ms, horizon exact "
                f"{row['h_exact']:.1%}, under {row['h_under']:.1%}, over {row['h_over']:.1%}")
    winner, why = pick(rows, rmse_tolerance)
    return {"node": s.column, "series": f"{s.source}:{s.column}", "n": int(N),
            "fit_end": int(fit_end), "ticks_scored": int(t.size), "horizon": horizon,
            "floor_samples": floor, "table": rows, "winner": winner, "why": why,
            "_model": models[winner]}


def select_trace(trace: str, candidates: Sequence[str] = CANDIDATES, horizon: int = 7,
                 node: int | None = None, train_fraction: float = 0.8,
                 rmse_tolerance: float = 0.05, floor: int | None = FLOOR_SAMPLES, gru_cfg=None,
                 gru_file: str | None = None, progress: bool | None = None,
                 log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``wncs rtt select``: per node of ``trace``, the winner (``nodes[i]["_model"]``) and table."""
    from .series import load_series

    bad = [c for c in candidates if c not in CANDIDATES]
    if bad or not candidates:
        from ..errors import InputError
        raise InputError(f"unknown candidate(s) {', '.join(bad) or '(none)'}; expected a "
                         f"comma-separated subset of {', '.join(CANDIDATES)}")
    series = load_series(trace, node)
    nodes = []
    for j, s in enumerate(series):
        idx = node if node is not None else j + 1
        nodes.append(select_series(s, idx, candidates, horizon, train_fraction, rmse_tolerance,
                                   floor, gru_cfg=gru_cfg, gru_file=gru_file, progress=progress,
                                   log=log))
    return {"trace": trace, "candidates": list(candidates), "horizon": horizon,
            "train_fraction": train_fraction, "rule": RULE.format(tol=rmse_tolerance),
            "nodes": nodes}


def select_memory(trace: Any, source: str, candidates: Sequence[str] = CANDIDATES,
                  horizon: int = 7, train_fraction: float = 0.8, rmse_tolerance: float = 0.05,
                  floor: int | None = FLOOR_SAMPLES, gru_file: str | None = None,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """:func:`select_trace` on an in-memory Trace (``wncs run``'s generated selection trace,
    named ``source`` in the table); GRU candidates are scored from ``gru_file`` as it is."""
    from dataclasses import replace

    from .series import series_from_trace

    nodes = []
    for j in range(len(trace.names)):
        s = replace(series_from_trace(trace, j + 1), source=source)
        r = select_series(s, j + 1, candidates, horizon, train_fraction, rmse_tolerance, floor,
                          gru_file=gru_file, log=log)
        nodes.append(r | {"series": f"{s.column} of the {source}"})
    return {"trace": source, "candidates": list(candidates), "horizon": horizon,
            "train_fraction": train_fraction, "rule": RULE.format(tol=rmse_tolerance),
            "nodes": nodes}


def format_selection(res: dict[str, Any]) -> str:
    """Plain-text table per node, the winner and why."""
    lines = [f"rule: {res['rule']}"]
    for r in res["nodes"]:
        lines.append(f"{r['series']}: fitted on {r['fit_end']} ticks, {r['ticks_scored']} held-out "
                     f"ticks scored, prediction of RTT[k+{r['horizon']}]")
        lines.append(f"  {'candidate':<13}{'RMSE ms':>9}{'MAE ms':>9}{'p99 ms':>9}"
                     f"{'H exact':>9}{'H under':>9}{'H over':>9}")
        for v in r["table"]:
            mark = "  <- selected" if v["kind"] == r["winner"] else ""
            lines.append(f"  {v['kind']:<13}{v['rmse_ms']:>9.3f}{v['mae_ms']:>9.3f}"
                         f"{v['p99_abs_ms']:>9.3f}{v['h_exact']:>9.1%}{v['h_under']:>9.1%}"
                         f"{v['h_over']:>9.1%}{mark}")
        lines.append(f"  selected {r['why']}")
    return "\n".join(lines)


def write_selection(res: dict[str, Any], path: str, argv: Sequence[str] | None = None) -> None:
    """Write the winners (one node model per node) as a predictor file with the table."""
    from datetime import UTC, datetime

    from .. import __version__
    from ..formats.predictor import write_predictor

    models = []
    for r in res["nodes"]:
        m = r["_model"]
        facts = {"selected_by": "wncs rtt select", "why": r["why"],
                 "candidates": [v["kind"] for v in r["table"]],
                 "rmse_ms": [v["rmse_ms"] for v in r["table"]],
                 "h_under": [v["h_under"] for v in r["table"]],
                 "h_exact": [v["h_exact"] for v in r["table"]]}
        models.append(_with_training(m, {**m.training, "selection": facts}))
    prov = {"tool": "wncs rtt select", "version": __version__,
            "time": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": " ".join(argv if argv is not None else sys.argv), "trace": res["trace"],
            "rule": res["rule"], "horizon": res["horizon"],
            "train_fraction": res["train_fraction"], "winners": [r["winner"] for r in res["nodes"]]}
    write_predictor(path, models, prov)


def _with_training(m, training: dict[str, Any]):
    from dataclasses import replace

    return replace(m, training=training)

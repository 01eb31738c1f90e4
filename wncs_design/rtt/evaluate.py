"""Scoring the GRU's H-step rollout against baselines (Section V-F, Table 2; Fig. 9a plot).

Protocol: series x (ms per tick, :mod:`wncs_design.rtt.series`); ticks t < fit_end are the
baselines' fitting part (AR, Markov), ticks t >= fit_end are scored. At tick t every method
predicts x[t + H + 1] (the paper's y_GRU[k+H] with RTT[k-1] = x[t] the newest sample). The GRU
runs through the streaming runtime path (:class:`wncs_design.runtime.gru.GruPredictor`),
started ``warmup`` ticks before fit_end. Errors in ms: RMSE, MAE and the 99th percentile of
|error|, and the control-relevant score of the horizon (:func:`horizon_rates`): how often
H^ = max(floor, Round(prediction / h)) (30) equals the true horizon max(floor, Round(RTT[k+H] /
h)), is below it (under-predicted: the law assumes too short a delay, the dangerous side) or
above it (over-predicted). Methods: ``gru`` (raw y_GRU[k+H]), ``gru_kalman`` (smoothed, (27)-(29)),
``gru_rounded`` (Round(yhat / h) * h, (30) without the floor), ``gru_horizon`` (H^_k * h
with the 5-sample floor of Section V-C: what the controller uses; not an RTT estimate when the
RTT is below 25 ms), and the baselines of :mod:`wncs_design.rtt.baselines`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..formats.predictor import NodeModel, read_predictor
from ..runtime.gru import GruPredictor
from ..runtime.smoother import FLOOR_SAMPLES, round_to_samples
from .baselines import baseline_predictions
from .series import RttSeries, load_series, split_index


def metrics(err: np.ndarray) -> dict[str, float]:
    e = np.asarray(err, dtype=np.float64)
    e = e[np.isfinite(e)]
    return {"rmse_ms": float(np.sqrt(np.mean(e ** 2))), "mae_ms": float(np.mean(np.abs(e))),
            "p99_abs_ms": float(np.percentile(np.abs(e), 99)), "n": int(e.size)}


def horizon_rates(pred_ms: np.ndarray, target_ms: np.ndarray, h_ms: float,
                  floor: int | None = FLOOR_SAMPLES) -> dict[str, float]:
    """Rates of exact, under- and over-predicted horizons (30), over the finite predictions.

    pred_ms, target_ms : (N,) ms; both are rounded half-up to samples of h_ms and floored at
    ``floor`` (the Section V-C floor the controller applies; None: no floor). Returns the
    fractions ``exact``, ``under`` (H^ < H: the law's horizon too short) and ``over``, which
    sum to 1, and ``n``.
    """
    p = np.asarray(pred_ms, dtype=np.float64)
    y = np.asarray(target_ms, dtype=np.float64)
    ok = np.isfinite(p) & np.isfinite(y)
    Hp = round_to_samples(p[ok], h_ms, floor)
    Ht = round_to_samples(y[ok], h_ms, floor)
    n = int(ok.sum())
    if n == 0:
        return {"exact": float("nan"), "under": float("nan"), "over": float("nan"), "n": 0}
    return {"exact": float(np.mean(Hp == Ht)), "under": float(np.mean(Hp < Ht)),
            "over": float(np.mean(Hp > Ht)), "n": n}


def score(pred_ms: np.ndarray, target_ms: np.ndarray, h_ms: float,
          floor: int | None = FLOOR_SAMPLES) -> dict[str, float]:
    """Errors (:func:`metrics`) and horizon rates (:func:`horizon_rates`) of one method, ms."""
    r = horizon_rates(pred_ms, target_ms, h_ms, floor)
    return {**metrics(np.asarray(pred_ms) - np.asarray(target_ms)),
            "h_exact": r["exact"], "h_under": r["under"], "h_over": r["over"]}


def gru_predictions(model: NodeModel, x: np.ndarray, start: int, horizon: int
                    ) -> dict[str, np.ndarray]:
    """Run the streaming predictor over x[start:]; arrays (N,) aligned with tick t (NaN before)."""
    import sys

    from tqdm.auto import tqdm

    pred = GruPredictor([model], horizon=horizon)
    N = len(x)
    raw, sm, hz = (np.full(N, np.nan) for _ in range(3))
    for t in tqdm(range(start, N), desc=f"GRU {model.name} hidden {model.params.hidden}",
                  file=sys.stderr, disable=not sys.stderr.isatty(), leave=False, mininterval=1):
        hz[t] = pred.update(x[t]) * model.sample_period_ms
        raw[t] = pred.last_rollout_ms[0, -1]
        sm[t] = pred.last_smoothed_ms[0]
    rounded = round_to_samples(np.nan_to_num(sm), model.sample_period_ms, None
                               ) * model.sample_period_ms
    rounded = np.where(np.isfinite(sm), rounded, np.nan)
    return {"gru": raw, "gru_kalman": sm, "gru_rounded": rounded, "gru_horizon": hz}


def stream_predictions(model, x: np.ndarray, start: int, horizon: int,
                       floor: int | None = FLOOR_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """The runtime predictor of a file's node model (any kind) run over x[start:]: the
    prediction of RTT[k+H] in ms (the GRU's smoothed yhat (27)-(29)) and H^ (30), both (N,)."""
    from ..runtime.baselines import node_predictor

    pred = node_predictor(model, horizon, floor)
    N = len(x)
    y, H = np.full(N, np.nan), np.full(N, -1, dtype=np.int64)
    gru = model.kind == "gru"
    for t in range(start, N):
        H[t] = pred.update(x[t])
        y[t] = pred.last_smoothed_ms[0] if gru else pred.last_prediction_ms
    return y, H


def held_out(s: RttSeries, horizon: int, train_fraction: float
             ) -> tuple[int, np.ndarray, np.ndarray]:
    """(fit_end, t, target): the first scored tick, the scored ticks t and x[t + H + 1] (ms)."""
    x, lead = s.x_ms, horizon + 1
    fit_end = split_index(len(x), train_fraction)
    if len(x) - fit_end <= lead + 1:
        from ..errors import DataError
        raise DataError(f"scored part too short ({len(x) - fit_end} ticks) for horizon "
                        f"{horizon}", file=s.source, field=s.column)
    t = np.arange(fit_end, len(x) - lead)
    return fit_end, t, x[t + lead]


def evaluate_series(models: list[NodeModel], s: RttSeries, horizon: int = 7,
                    train_fraction: float = 0.8, warmup: int = 500,
                    floor: int | None = FLOOR_SAMPLES) -> dict[str, Any]:
    """Scores of the GRU models (one per predictor file) and the baselines on one series.

    Per method: RMSE, MAE, p99 of |error| (ms) and the horizon rates h_exact, h_under, h_over
    (:func:`score`, H^ floored at ``floor``)."""
    x = s.x_ms
    N = len(x)
    lead = horizon + 1
    fit_end, t, target = held_out(s, horizon, train_fraction)
    h_ms = 1000.0 * s.h_s
    methods: dict[str, dict[str, float]] = {}
    series_out: dict[str, np.ndarray] = {}
    table2 = []
    for i, m in enumerate(models):
        if m.kind != "gru":     # a baseline node of a predictor file (e.g. from wncs rtt select)
            y, _ = stream_predictions(m, x, 0, horizon, floor)
            methods[f"file:{m.kind}[{i + 1}]"] = score(y[t], target, h_ms, floor)
            continue
        g = gru_predictions(m, x, max(0, fit_end - warmup), horizon)
        tag = "" if not series_out else f"[hidden {m.params.hidden}]"
        for k, v in g.items():
            if not tag or k == "gru":
                methods[k + tag] = score(v[t], target, h_ms, floor)
        if not tag:
            series_out.update({k: v[t] for k, v in g.items()})
        table2.append({"hidden": m.params.hidden, "node": m.name,
                       **{k: v for k, v in metrics(g["gru"][t] - target).items() if k != "n"},
                       "rmse_kalman_ms": metrics(g["gru_kalman"][t] - target)["rmse_ms"]})
    for k, v in baseline_predictions(x, lead, fit_end, h_ms).items():
        methods[k] = score(v[t], target, h_ms, floor)
        if k in ("persistence", "rfc6298_srtt"):
            series_out[k] = v[t]
    return {"series": f"{s.source}:{s.column}", "column": s.column, "ticks_scored": int(t.size),
            "fit_end": int(fit_end), "n": int(N), "horizon": horizon, "lead_samples": lead,
            "h_ms": h_ms, "floor_samples": floor, "methods": methods, "table2": table2,
            "_plot": {"t_s": (t + lead) * s.h_s, "measured": target, **series_out}}


def _match(pf, column: str, j: int) -> NodeModel:
    for m in pf.nodes:
        if m.name == column:
            return m
    return pf.nodes[min(j, len(pf.nodes) - 1)]


def evaluate_files(predictors: list[str], trace: str, horizon: int = 7, node: int | None = None,
                   train_fraction: float = 0.8, plot: str | None = None,
                   floor: int | None = FLOOR_SAMPLES) -> dict[str, Any]:
    """CLI entry: evaluate predictor files on a trace file (every node, or ``node``); the
    horizon rates floor H^ at ``floor`` samples (0 or None: no floor)."""
    pfs = [read_predictor(p) for p in predictors]
    series = load_series(trace, node)
    if node is None:
        series = series[: len(pfs[0].nodes)]
    out = []
    for j, s in enumerate(series):
        models = [_match(pf, s.column, (node - 1) if node else j) for pf in pfs]
        out.append(evaluate_series(models, s, horizon, train_fraction, floor=floor))
    if plot:
        plot_fig9a(out, plot)
    for r in out:
        r.pop("_plot", None)
    return {"trace": trace, "predictors": predictors, "horizon": horizon, "floor_samples": floor,
            "train_fraction": train_fraction, "nodes": out}


def plot_fig9a(results: list[dict[str, Any]], path: str, span_s: float = 20.0) -> None:
    """Measured RTT and the H-step predictions around the largest RTT (like Fig. 9a)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    from .._util.atomic import atomic_path

    fig = Figure(figsize=(9, 3.2 * len(results)))
    axes = fig.subplots(len(results), 1, squeeze=False)
    for ax, r in zip(axes[:, 0], results, strict=True):
        p = r["_plot"]
        ts, meas = p["t_s"], p["measured"]
        c = ts[int(np.argmax(meas))]
        sel = (ts >= c - span_s / 2) & (ts <= c + span_s / 2)
        ax.plot(ts[sel], meas[sel], color="0.6", lw=1.0, label="measured RTT")
        if "gru" in p:          # a file of baseline nodes has no GRU curves
            ax.plot(ts[sel], p["gru"][sel], lw=0.8, label=f"GRU {r['horizon']}-step (raw)")
            ax.plot(ts[sel], p["gru_kalman"][sel], lw=1.4, label="GRU + Kalman (27)-(29)")
            ax.step(ts[sel], p["gru_horizon"][sel], where="post", lw=1.0,
                    label="H^_k h (30), floor 5")
        ax.plot(ts[sel], p["rfc6298_srtt"][sel], lw=0.8, ls="--", label="RFC 6298 SRTT")
        top = float(np.percentile(meas[sel], 99.5))
        if meas[sel].max() > 3.0 * top:     # one huge outlier would flatten everything else
            ax.set_ylim(0.0, 1.5 * top + 10.0)
            ax.set_title(f"peak {meas[sel].max():.0f} ms clipped", fontsize=8)
        ax.set_ylabel(f"{r['column']} [ms]")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time of the predicted sample [s]")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)


def format_report(res: dict[str, Any]) -> str:
    """Plain-text tables: methods per node, then the Table 2 comparison."""
    lines = []
    for r in res["nodes"]:
        lines.append(f"{r['series']}: {r['ticks_scored']} ticks scored, prediction of RTT[k+"
                     f"{r['horizon']}] ({r['lead_samples']} samples after the newest)")
        lines.append(f"  {'method':<28}{'RMSE ms':>10}{'MAE ms':>10}{'p99 |e| ms':>12}"
                     f"{'H exact':>9}{'H under':>9}{'H over':>9}")
        for k, v in r["methods"].items():
            lines.append(f"  {k:<28}{v['rmse_ms']:>10.3f}{v['mae_ms']:>10.3f}"
                         f"{v['p99_abs_ms']:>12.3f}{v['h_exact']:>9.1%}{v['h_under']:>9.1%}"
                         f"{v['h_over']:>9.1%}")
        fl = r.get("floor_samples")
        lines.append(f"  H: horizon (30) in samples, floored at {fl}; under = predicted below the "
                     "true horizon (the law's delay too short)" if fl is not None else
                     "  H: horizon (30) in samples, no floor; under = predicted below the true "
                     "horizon (the law's delay too short)")
        if len(r["table2"]) > 1:
            lines.append("  Table 2 style: hidden units -> RMSE of the H-step prediction")
            for row in r["table2"]:
                lines.append(f"    {row['hidden']:>5}  {row['rmse_ms']:8.3f} ms (Kalman "
                             f"{row['rmse_kalman_ms']:.3f} ms)")
    return "\n".join(lines)

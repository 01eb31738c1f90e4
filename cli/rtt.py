"""``wncs rtt``: train the paper's GRU RTT predictor and evaluate it against baselines."""

from __future__ import annotations

import click

from .options import (
    duration_option,
    json_option,
    output_option,
    progress_option,
    seed_option,
    workers_option,
)


def _loss_options(f):
    """--rollout, --under-weight and --level-alpha of the GRU training (train, select)."""
    f = click.option("--level-alpha", type=click.FloatRange(0.0, 1.0), default=0.0,
                     show_default=True,
                     help="0: the cell sees the RTT with a fixed offset (the paper); a in (0, 1]: "
                          "the RTT relative to the running level l <- l + a (RTT - l) (1: "
                          "differences), so RTT levels absent from training stay in range.")(f)
    f = click.option("--under-weight", type=float, default=1.0, show_default=True,
                     help="Weight of the squared error where the prediction is below the "
                          "target (> 1 prefers over- to under-prediction; 1: MSE).")(f)
    return click.option("--rollout", type=click.IntRange(0, None), default=0,
                        show_default=True,
                        help="0: the paper's next-sample target (26); H: train on y_GRU[k+H] "
                             "through the rollout (about H + 1 times the cost per epoch).")(f)


@click.group("rtt")
def rtt() -> None:
    """GRU RTT predictor (Section IV-B): train (needs the [rtt] extra) and evaluate."""


@rtt.command("train")
@click.argument("traces", nargs=-1, required=True)
@click.option("--hidden", type=int, default=120, show_default=True, help="GRU hidden units.")
@click.option("--epochs", type=int, default=30, show_default=True,
              help="Maximum epochs (the paper ran 10,000).")
@click.option("--node", type=click.IntRange(1, None), default=None,
              help="Train only this node (1: RTT1/Sensor1, 2: RTT2/Sensor2); default: all.")
@click.option("--tau", type=int, default=50, show_default=True, help="Window length.")
@click.option("--patience", type=int, default=5, show_default=True,
              help="Early stopping: epochs without a better validation MSE.")
@click.option("--time-limit", type=float, default=None, help="Stop a node after this many s.")
@click.option("--max-windows", type=int, default=None,
              help="Training windows per epoch (a random subset; default: all).")
@_loss_options
@seed_option()
@click.option("--threads", type=int, default=1, show_default=True, help="torch threads.")
@click.option("--init", "init", default=None,
              help="Continue from this predictor file's weights and scaling (same node names).")
@output_option("Predictor file (.h5) to write.")
def train_cmd(traces: tuple[str, ...], hidden: int, epochs: int, node: int | None, tau: int,
              patience: int, time_limit: float | None, max_windows: int | None, rollout: int,
              under_weight: float, level_alpha: float, seed: int, threads: int,
              init: str | None, output: str) -> None:
    """Train one GRU per node on TRACE... and write PREDICTOR.h5 (weights, scaling, provenance)."""
    import hashlib
    import sys
    from datetime import UTC, datetime

    from wncs_design import __version__
    from wncs_design.formats.predictor import read_predictor, write_predictor
    from wncs_design.rtt.series import load_series
    from wncs_design.rtt.train import TrainConfig, _torch, train_node

    _torch()  # a clear DependencyError before any work
    init_pf = read_predictor(init) if init else None
    per_trace = [load_series(t, node) for t in traces]
    n_nodes = {len(s) for s in per_trace}
    if len(n_nodes) != 1:
        from wncs_design.errors import DataError
        raise DataError("traces have different numbers of RTT columns; pass --node",
                        file=traces[0])
    cfg = TrainConfig(hidden=hidden, tau=tau, epochs=epochs, patience=patience,
                      time_limit_s=time_limit, max_train_windows=max_windows, seed=seed,
                      threads=threads, rollout=rollout, under_weight=under_weight,
                      level_alpha=level_alpha)
    models = []
    for j in range(n_nodes.pop()):
        series = [s[j] for s in per_trace]
        name = series[0].column
        idx = node if node is not None else j + 1
        m = train_node(series, cfg, name=name, node=idx, progress=None,
                       log=lambda s, n=name: click.echo(f"{n}: {s}", err=True),
                       init=init_pf.node(name) if init_pf else None)
        models.append(m)
        click.echo(f"{name}: hidden {m.params.hidden}, {m.training['epochs_run']} epochs "
                   f"(best {m.training['best_epoch']}, {m.training['stopped_by']}), "
                   f"validation RMSE {m.training['val_rmse_ms']:.3f} ms "
                   f"({m.training['loss']}), "
                   f"{m.training['wall_s']:.0f} s", err=True)
    prov = {
        "tool": "wncs rtt train", "version": __version__,
        "time": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv), "traces": list(traces),
        "traces_sha256": [hashlib.sha256(open(t, "rb").read()).hexdigest() for t in traces],
        "hidden": models[0].params.hidden, "tau": models[0].tau, "epochs": epochs, "seed": seed,
        "init": init or "none",
    }
    write_predictor(output, models, prov)
    click.echo(f"wrote {output}")


@rtt.command("evaluate")
@click.argument("predictors", nargs=-1, required=True)
@click.argument("trace")
@click.option("--horizon", type=int, default=7, show_default=True,
              help="Rollout feedback steps H (the prediction is of RTT[k+H]).")
@click.option("--node", type=click.IntRange(1, None), default=None,
              help="Trace node to evaluate (default: each node the first predictor has).")
@click.option("--train-fraction", type=float, default=0.8, show_default=True,
              help="Baselines fit on this first part; scores on the rest. 0: score all "
                   "(held-out trace; baselines fit on the first 80 %).")
@click.option("--plot", default=None, help="Save a Fig. 9a-like figure here (PNG/PDF).")
@click.option("--floor", type=click.IntRange(0, None), default=5, show_default=True,
              help="Floor of the horizon H^ (30) in samples for the exact/under/over rates "
                   "(Section V-C; 0: none).")
@json_option("Print the results as JSON.")
def evaluate_cmd(predictors: tuple[str, ...], trace: str, horizon: int, node: int | None,
                 train_fraction: float, plot: str | None, floor: int, as_json: bool) -> None:
    """Score PREDICTOR... on TRACE: RMSE, MAE, p99 of the H-step error beside the baselines,
    and the rates at which the horizon H^ (30) is exact, under-predicted (the law's delay too
    short: the dangerous side) and over-predicted.

    Several predictors (e.g. hidden 50, 85, 120) give the Table 2 comparison.
    """
    from wncs_design.rtt.evaluate import evaluate_files, format_report

    res = evaluate_files(list(predictors), trace, horizon=horizon, node=node,
                         train_fraction=train_fraction, plot=plot, floor=floor or None)
    if as_json:
        from .options import echo_json
        echo_json(res)
    else:
        click.echo(format_report(res))


@rtt.command("select")
@click.argument("trace", required=False)
@click.option("--spec", "spec_path", type=click.Path(dir_okay=False), default=None,
              help="Instead of TRACE: the predictor stage of `wncs run` for this spec (a "
                   "generated trace of its network, its rtt section; the shipped GRU as it is).")
@click.option("--gains", default=None, type=click.Path(dir_okay=False),
              help="With --spec: gain file of the closed-loop Monte Carlo of law C per "
                   "predictor (rtt.closed_loop_runs).")
@click.option("--candidates", default="gru,ar,markov,persistence,rfc6298", show_default=True,
              help="Comma-separated candidates: gru, ar, markov, persistence, rfc6298.")
@click.option("--horizon", type=int, default=7, show_default=True,
              help="Rollout steps H (the prediction is of RTT[k+H]).")
@click.option("--node", type=click.IntRange(1, None), default=None,
              help="Trace node to select for (default: every node).")
@click.option("--train-fraction", type=float, default=0.8, show_default=True,
              help="Fit/train on this first part; score on the rest.")
@click.option("--rmse-tolerance", type=float, default=0.05, show_default=True,
              help="Candidates within this fraction of the lowest RMSE compete on the "
                   "horizon under-prediction rate.")
@click.option("--floor", type=click.IntRange(0, None), default=5, show_default=True,
              help="Floor of the horizon H^ (30) in samples (0: none).")
@click.option("--gru", "gru_file", default=None,
              help="Score this GRU predictor file instead of training one.")
@click.option("--hidden", type=int, default=120, show_default=True, help="GRU hidden units.")
@click.option("--epochs", type=int, default=10, show_default=True, help="GRU maximum epochs.")
@click.option("--max-windows", type=int, default=16384, show_default=True,
              help="GRU training windows per epoch (a seeded random subset).")
@_loss_options
@click.option("--threads", type=int, default=1, show_default=True, help="torch threads.")
@seed_option()
@progress_option()
@json_option("Print the results as JSON.")
@output_option("Predictor file (.h5) to write: the winner per node.")
def select_cmd(trace: str | None, spec_path: str | None, gains: str | None, candidates: str,
               horizon: int, node: int | None,
               train_fraction: float, rmse_tolerance: float, floor: int, gru_file: str | None,
               hidden: int, epochs: int, max_windows: int, rollout: int, under_weight: float,
               level_alpha: float, threads: int, seed: int,
               progress: bool | None, as_json: bool, output: str) -> None:
    """Fit each candidate predictor on the first part of TRACE, score it on the held-out rest
    (RMSE of the H-step prediction, rates of exact / under- / over-predicted horizons H^ (30))
    and write the winner per node as a predictor file the runtime loads.

    Rule: among the candidates within --rmse-tolerance of the lowest RMSE, the lowest
    under-prediction rate (0.1 percentage point: a tie), then the lowest RMSE, then the cheaper
    (persistence, rfc6298, markov, ar, gru).

    With --spec SPEC (no TRACE): what `wncs run`'s predictor stage does, on a generated trace
    of the spec's network with the spec's rtt section (candidates, duration, seed).
    """
    from wncs_design.rtt.select import format_selection, select_trace, write_selection

    if (trace is None) == (spec_path is None):
        from wncs_design.errors import InputError
        raise InputError("give a TRACE or --spec SPEC (exactly one)")
    if spec_path is not None:
        _select_spec(spec_path, gains, output, progress, as_json)
        return

    cands = [c.strip() for c in candidates.split(",") if c.strip()]
    cfg = None
    if "gru" in cands and gru_file is None:
        from wncs_design.rtt.train import TrainConfig, _torch

        _torch()  # a clear DependencyError before any work
        cfg = TrainConfig(hidden=hidden, epochs=epochs, max_train_windows=max_windows, seed=seed,
                          threads=threads, rollout=rollout, under_weight=under_weight,
                          level_alpha=level_alpha)

    def log(m: str) -> None:     # progress on stderr (the JSON goes to stdout)
        click.echo(m, err=True)

    res = select_trace(trace, cands, horizon=horizon, node=node, train_fraction=train_fraction,
                       rmse_tolerance=rmse_tolerance, floor=floor or None, gru_cfg=cfg,
                       gru_file=gru_file, progress=progress, log=log)
    write_selection(res, output)
    for r in res["nodes"]:
        r.pop("_model")
    res["output"] = output
    if as_json:
        from .options import echo_json
        echo_json(res)
    else:
        click.echo(format_selection(res))
        click.echo(f"wrote {output}")


def _select_spec(spec_path: str, gains: str | None, output: str, progress: bool | None,
                 as_json: bool) -> None:
    """``wncs rtt select --spec``: the predictor stage's library function."""
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.pipeline.predictor import choose_predictor
    from wncs_design.rtt.select import format_selection
    from wncs_design.spec.loader import load_spec

    spec = load_spec(spec_path)
    if spec.network is None:
        from wncs_design.errors import SpecError
        raise SpecError("the spec has no network section", file=spec_path, field="network")
    res = choose_predictor(spec, read_gains(gains) if gains else None, output,
                           sim_seed=int((spec.simulation or {}).get("seed", 0)),
                           progress=progress, log=lambda m: click.echo(m, err=True))
    res["output"] = output
    if as_json:
        from .options import echo_json
        echo_json(res)
        return
    if "selection" in res:
        click.echo(format_selection(res["selection"]))
        click.echo(f"wrote {output}")
    else:
        click.echo(f"no selection: {res['why']}")
    cl = res["closed_loop"]
    click.echo("closed loop: " + ("see --json" if cl.get("ran") else f"not run ({cl['why']})"))


FITTED = ("ar", "markov", "rfc6298")


@rtt.command("closed-loop")
@click.argument("gains")
@click.option("--predictors", default="gru,ar,markov,persistence,oracle", show_default=True,
              help="Comma-separated: gru (shipped), ar, markov, rfc6298 (fitted on separate "
                   "generated traces), persistence, oracle, or predictor files (.h5).")
@click.option("--law", type=click.Choice(["B", "C"]), default="C", show_default=True)
@click.option("--severities", default="mild,moderate,severe", show_default=True,
              help="Congestion severities of the generated traces: calm, mild, moderate, severe.")
@click.option("--runs", type=int, default=20, show_default=True, help="Traces per severity.")
@click.option("--fit-runs", type=int, default=2, show_default=True,
              help="Generated traces per severity the fitted predictors learn from (seeds "
                   "1000000 + seed + i, disjoint from the scored runs).")
@duration_option("Length of each run [s].", default=8.0)
@seed_option()
@workers_option()
@json_option("Print the results as JSON.")
def closed_loop_cmd(gains: str, predictors: str, law: str, severities: str, runs: int,
                    fit_runs: int, duration: float, seed: int, workers: int | None,
                    as_json: bool) -> None:
    """Monte Carlo of law C (or B) with each RTT predictor on the same generated traces per
    congestion severity: P(stable) with 95 % Wilson intervals and RMS tracking error with
    95 % Student-t intervals (over the stable runs)."""
    import os
    import tempfile

    from wncs_design.formats.gainfile import read_gains
    from wncs_design.rtt.select import fit_predictor_file
    from wncs_design.rtt.series import series_from_trace
    from wncs_design.sim.montecarlo import make_trace, monte_carlo_predictors

    gs = read_gains(gains)
    sev = [s.strip() for s in severities.split(",") if s.strip()]
    names = [p.strip() for p in predictors.split(",") if p.strip()]
    with tempfile.TemporaryDirectory(prefix="wncs-closed-loop-") as tmp:
        kinds: dict[str, str] = {}
        fit_traces = None
        for n in names:
            if n in FITTED:
                if fit_traces is None:
                    fit_traces = [make_trace(s, 1_000_000 + seed + i, duration, gs.h, 3.0)
                                  for s in sev for i in range(fit_runs)]
                per_node = [[series_from_trace(t, j + 1) for t in fit_traces]
                            for j in range(len(fit_traces[0].names))]
                kinds[n] = os.path.join(tmp, f"{n}.h5")
                fit_predictor_file(n, per_node, kinds[n],
                                   {"fit_traces": f"montecarlo.make_trace x {len(fit_traces)}"})
            else:
                kinds[os.path.basename(n)] = n
        res = monte_carlo_predictors(gs, kinds, law, sev, runs, seed=seed, duration_s=duration,
                                     workers=workers)
    for n in FITTED:
        if n in res["predictors"]:
            res["predictors"][n] = f"{n} fitted on {len(fit_traces)} generated traces"
    res.pop("monte_carlo")
    if as_json:
        from .options import echo_json
        echo_json(res)
        return
    click.echo(f"law {law}, {runs} runs per severity, {duration:g} s each, seed {seed}; "
               f"RMS tracking ({res['rms_key']}) over the stable runs")
    first = next(iter(res["predictors"]))
    click.echo(f"  {'severity':<10}{'predictor':<14}{'P(stable)':>10}  {'95% Wilson':<14}"
               f"{'RMS':>9}  {'95% t-interval':<20}RMS - {first} (paired, 95% t)")
    for s, row in res["table"].items():
        for label, v in row.items():
            lo, hi = v["rms_tracking_ci95"]
            d = v[f"rms_minus_{first}"]
            click.echo(f"  {s:<10}{label:<14}{v['p_stable']:>10.2f}  "
                       f"[{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}]  "
                       f"{v['rms_tracking_mean']:>9.4f}  [{lo:.4f}, {hi:.4f}]  "
                       f"{d['mean']:+.4f} [{d['ci95'][0]:+.4f}, {d['ci95'][1]:+.4f}]")


COMMANDS = [rtt]

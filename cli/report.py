"""``wncs report`` (HTML + PDF margin report), ``wncs check`` (gain-regression checks for CI)
and ``wncs run`` (the whole pipeline, spec -> report, with a manifest that skips unchanged
stages)."""

from __future__ import annotations

import click

from wncs_design.pipeline.stages import DEFAULT_DELAYS, NAMES

from .options import (
    criterion_option,
    duration_option,
    echo_json,
    json_option,
    output_option,
    progress_option,
    scheduler_option,
    solver_option,
    workers_option,
)


def _quiet_solver_warnings() -> None:
    """cvxpy warns "Solution may be inaccurate" on optimal_inaccurate; the numpy verification
    of every certificate decides, and the status is kept in the outputs, so the warning is
    only noise on the terminal here."""
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")


@click.command("report")
@click.argument("gains", type=click.Path(dir_okay=False))
@click.argument("inputs", nargs=-1, metavar="[SWEEP.h5] [RUN.h5...]",
                type=click.Path(dir_okay=False))
@output_option("Writes NAME.html (self-contained) and NAME.pdf.", metavar="reports/NAME")
@click.option("--spec", type=click.Path(dir_okay=False), default=None,
              help="Spec whose requirements judge the margins (default: the spec named in the "
                   "gain file's provenance).")
@click.option("--baseline", type=click.Path(dir_okay=False), default=None,
              help="Baseline gain file to compare the margins with.")
@solver_option("SDP solver(s) for the certificate, in order (default: {default}).")
@click.option("--title", default=None, help="Report title.")
@json_option("Print what was written as JSON.")
def report_cmd(gains, inputs, output, spec, baseline, solvers, title, as_json) -> None:
    """Margin report of GAINS: plant, gains, certificate, rho(Phi), (d, H) map, RTT and
    responses (from SWEEP.h5 of `wncs analyze` and RUN.h5 files of `wncs simulate`)."""
    from wncs_design.report import make_report

    _quiet_solver_warnings()
    sweep, runs = _split_inputs(inputs)
    res = make_report(gains, sweep, runs, out=output, spec=spec, baseline=baseline,
                      solvers=solvers, title=title)
    info = {"html": str(res.html), "pdf": str(res.pdf), "ok": res.ok, "figures": res.figures,
            "sections": res.sections, "failed": [i.name for i in res.check.failed]}
    if as_json:
        echo_json(info)
        return
    missing = [k for k, v in res.sections.items() if not v]
    click.echo(f"wrote {res.html} and {res.pdf} ({len(res.figures)} figures"
               + (f"; not available: {', '.join(missing)}" if missing else "") + ")")
    click.echo("margins: all hold" if res.ok else "margins FAILED: " + ", ".join(info["failed"]))


def _split_inputs(inputs: tuple[str, ...]) -> tuple[str | None, list[str]]:
    """Sort positional HDF5 files into one sweep (schema wncs-sweep/1) and runs (wncs-run/1)."""
    import h5py

    from wncs_design.errors import DataError

    sweep, runs = None, []
    for p in inputs:
        try:
            with h5py.File(p, "r") as f:
                schema = f.attrs.get("schema")
        except FileNotFoundError:
            raise DataError("no such file (expected a sweep or run file, HDF5)", file=p) from None
        except OSError:
            raise DataError("not an HDF5 file (expected a sweep or run file)", file=p) from None
        schema = schema.decode() if isinstance(schema, bytes) else schema
        if schema == "wncs-sweep/1":
            if sweep is not None:
                raise DataError("a second sweep file (give at most one)", file=p)
            sweep = p
        elif schema == "wncs-run/1":
            runs.append(p)
        else:
            raise DataError(f"schema {schema!r}: expected 'wncs-sweep/1' (wncs analyze) or "
                            "'wncs-run/1' (wncs simulate)", file=p, field="schema")
    return sweep, runs


@click.command("check")
@click.argument("gains", type=click.Path(dir_okay=False))
@click.option("--baseline", type=click.Path(dir_okay=False), default=None,
              help="Baseline gain file (e.g. the committed tests/data/baseline_default.h5).")
@click.option("--min-dM", "min_dM", type=int, default=None,
              help="Certified d_M must be at least this [samples] (default: the spec's "
                   "requirements.min_d_M).")
@click.option("--max-rho", type=float, default=None,
              help="rho(Phi(d_M)) must stay below this (default: requirements.max_rho, else 1).")
@click.option("--rho-tol", type=float, default=None,
              help="Allowed rise of rho(Phi(d_M)) over the baseline's (default 1e-6).")
@click.option("--spec", type=click.Path(dir_okay=False), default=None,
              help="Spec with the requirements (default: the spec named in the gain file's "
                   "provenance, when it exists).")
@click.option("--no-spec", is_flag=True, help="Ignore any spec: options and defaults only.")
@criterion_option("LMI criterion (default: the gain file's certificate criterion).")
@solver_option()
@click.option("--search", is_flag=True,
              help="When the certificate fails, search the largest d_M still certified.")
@click.option("--junit", type=click.Path(dir_okay=False), default=None,
              help="Write the checks as JUnit XML (one testcase per margin).")
@json_option("Print the result as JSON.")
def check_cmd(gains, baseline, min_dM, max_rho, rho_tol, spec, no_spec, criterion, solvers,
              search, junit, as_json) -> None:
    """Recompute the certificate and rho(Phi) of GAINS and judge them against the thresholds
    and the baseline. Exit 0: every margin holds; 1: one regressed (named); 2: bad input."""
    from wncs_design.analysis.check import format_table, run_check, write_junit
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.report import find_spec

    _quiet_solver_warnings()
    gs = read_gains(gains)
    sp = None if no_spec else find_spec(gs, spec, gains)
    res = run_check(gains, baseline=baseline,
                    requirements=None if sp is None else sp.requirements, min_d_M=min_dM,
                    max_rho=max_rho, rho_tol=rho_tol, criterion=criterion,
                    solvers=solvers, search=search,
                    deployed_law=None if sp is None else sp.deployment["law"])
    if junit:
        write_junit(junit, res)
    if as_json:
        d = res.as_dict()
        d["spec"] = None if sp is None else str(sp.path)
        echo_json(d)
    else:
        if sp is not None:
            click.echo(f"requirements from {sp.path}")
        click.echo(format_table(res))
    if not res.ok:
        raise SystemExit(1)


@click.command("run")
@click.argument("spec", required=False, type=click.Path(dir_okay=False))
@output_option("Output folder: gain files, sweep, runs, report, manifest.json.", dest="outdir", folder=True)
@click.option("--force", multiple=True, metavar="STAGE",
              help="Rerun STAGE (and what depends on it) even if unchanged; 'all' for all.")
@click.option("--only", default=None, metavar="STAGE",
              help=f"Stop after STAGE ({', '.join(NAMES)}).")
@duration_option("Simulated seconds (default: the spec's simulation.duration).")
@click.option("--delays", default=None, help=f"Sweep delays a:b (default {DEFAULT_DELAYS}).")
@click.option("--horizons", default=None, help="Sweep horizons a:b (default 0:<max delay>).")
@workers_option("Local pool size for the sweep.")
@scheduler_option("Dask scheduler address.")
@click.option("--baseline", type=click.Path(dir_okay=False), default=None,
              help="Baseline gain file for the report's margin comparison.")
@click.option("--gains", type=click.Path(dir_okay=False), default=None,
              help="Start from this gain file instead of the LMI synthesis (e.g. the paper's "
                   "gains from `wncs gains import specs/paper_gains.yaml`).")
@click.option("--controllers", default=None,
              help="Controllers to simulate, e.g. A,B,C (default: the spec's simulation).")
@click.option("--predictors", default=None, help="RTT predictor of laws B/C, forced (see "
              "`wncs simulate --help`; ar, markov, rfc6298: fitted on the predictor stage's "
              "trace); default: the spec's simulation.predictors, else selected per node "
              "(spec section rtt).")
@solver_option("SDP solver(s), in order (default: the synthesis takes the spec's design.solver "
               "name and fallback, then the rest of {default}; the other stages {default}).")
@progress_option("Progress bars on stderr (default: when stderr is a terminal).")
@json_option("Print the manifest as JSON.")
def run_cmd(spec, outdir, force, only, duration, delays, horizons, workers, scheduler,
            baseline, gains, controllers, predictors, solvers, progress, as_json) -> None:
    """The whole pipeline on SPEC (default: the packaged paper spec): identify (if the spec
    names logs), synth-lmi, tune-g, Kalman gain (law T: its design for its certified margin,
    as `wncs synth` says), analyze, the RTT predictor per node (with law C's closed loop per
    predictor), simulate on the spec's network, report. A rerun skips the stages whose inputs
    did not change (OUTDIR/manifest.json)."""
    from wncs_design.pipeline.run import Options, run_pipeline

    _quiet_solver_warnings()
    ctrls = tuple(c.strip() for c in controllers.split(",") if c.strip()) if controllers else None
    opts = Options(duration_s=duration, delays=delays, horizons=horizons, workers=workers,
                   scheduler=scheduler, baseline=baseline, progress=progress, gains=gains,
                   controllers=ctrls, predictors=predictors, solvers=solvers)
    res = run_pipeline(spec, outdir, options=opts, force=tuple(force), only=only,
                       echo=None if as_json else (lambda s: click.echo(s, err=True)))
    if as_json:
        echo_json(res.manifest)
    else:
        click.echo(res.summary_line())
    if not res.ok:
        raise SystemExit(1)


COMMANDS = [report_cmd, check_cmd, run_cmd]

"""``wncs identify`` and ``wncs gen-io``: fit the joint model (31) from I/O logs, and simulate
excitation experiments to make such logs."""

from __future__ import annotations

import click

from .options import duration_option, echo_json, json_option, output_option, progress_option, seed_option


@click.command("identify")
@click.argument("logs", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--spec", "spec_path", required=True, type=click.Path(dir_okay=False),
              help="Plant spec (YAML): h, outputs, and L unless --estimate-delay.")
@output_option("Write a copy of SPEC with the identified a1, a2, b1, L and provenance.", required=False)
@click.option("--estimate-delay", is_flag=True,
              help="Estimate L (samples) by minimum output error instead of using plant.L.")
@click.option("--max-delay", type=click.IntRange(0, 1000), default=None,
              help="Largest L tried by --estimate-delay [samples] (default max(30, 2 plant.L)).")
@click.option("--holdout", type=click.FloatRange(0.0, 0.8), default=0.3, show_default=True,
              help="Fraction of each log (its tail) kept out of the fit for the NRMSE.")
@click.option("--method", type=click.Choice(["casadi", "scipy"]), default="casadi",
              show_default=True, help="Output-error solver (casadi+IPOPT, or scipy).")
@click.option("--resample", is_flag=True,
              help="Interpolate non-uniform logs onto the spec's sample time.")
@progress_option("Progress bar for the delay search (default: when stderr is a terminal).")
@json_option("Print JSON.")
def identify_cmd(logs: tuple[str, ...], spec_path: str, output: str | None,
                 estimate_delay: bool, max_delay: int | None, holdout: float, method: str,
                 resample: bool, progress: bool | None, as_json: bool) -> None:
    """Fit a1, a2, b1 (and L) of theta'' + a1 theta' + a2 theta = b1 u(t - L), eq. (31).

    LOGS are CSV (header t,u,theta[,alpha]) or HDF5 files, one experiment each; without LOGS the
    spec's logs: list is used.
    """
    from wncs_design.identify.spec_io import identify_spec, read_spec_logs, write_identified_spec
    from wncs_design.spec.loader import load_spec

    spec = load_spec(spec_path)
    iologs = read_spec_logs(spec, list(logs), resample=resample)
    if max_delay is None:
        max_delay = max(30, 2 * spec.plant.L)
    res = identify_spec(spec, iologs, estimate_delay=estimate_delay, max_delay=max_delay,
                        holdout=holdout, method=method, progress=progress)
    if output:
        write_identified_spec(spec, res, iologs, output, holdout=holdout)
    out = res.summary() | {"logs": [lg.path for lg in iologs], "output": output}
    if as_json:
        echo_json(out)
        return
    _print(res, iologs, spec, holdout, output)


def _print(res, iologs, spec, holdout: float, output: str | None) -> None:
    src = "estimated" if res.delay_estimated else "from the spec"
    click.echo(f"joint model (31) from {len(iologs)} log(s), {res.n_samples} samples at "
               f"h = {res.h:g} s; L = {res.L} samples ({src})")
    units = {"a1": "1/s", "a2": "1/s^2", "b1": "1/s^2"}
    for k in ("a1", "a2", "b1"):
        v, se, (lo, hi) = getattr(res, k), res.stderr[k], res.ci95[k]
        click.echo(f"  {k} = {v:.6g} +- {se:.3g} {units[k]}  (95% CI [{lo:.6g}, {hi:.6g}]; "
                   f"spec had {spec.plant.params[k]:g})")
    on = f"held-out last {holdout:.0%} of each log" if res.nrmse_on == "held-out" else \
        "estimation data (no holdout)"
    click.echo(f"  NRMSE {res.nrmse_percent:.2f} % ({on}); noise std {res.noise_std:.3g} rad")
    w = res.whiteness
    verdict = "white" if w["white"] else "NOT white (model or delay may be wrong)"
    click.echo(f"  residuals {verdict}: Ljung-Box p = {w['ljung_box_p']:.3f}, "
               f"{w['n_outside']}/{w['lags']} autocorrelations outside +-{w['bound']:.3g}; "
               f"max |corr(res, u)| = {w.get('max_abs_crosscorr_u', float('nan')):.3g}")
    click.echo(f"  excitation: condition number {res.cond:.3g}; {res.method} "
               f"({res.solver_status}, {res.iterations} it), {res.seconds:.2f} s")
    if res.delay_estimated:
        costs = ", ".join(f"{d}: {c:.4g}" for d, c in sorted(res.delay_costs.items()))
        click.echo(f"  delay search (output-error cost by L): {costs}")
    for n in res.notes:
        click.echo(f"  note: {n}")
    if output:
        click.echo(f"wrote {output}")


@click.command("gen-io")
@click.argument("spec_path", metavar="SPEC", type=click.Path(dir_okay=False))
@output_option("Log to write: .csv (t,u,theta...) or .h5.")
@click.option("--signal", "kind", type=click.Choice(["prbs", "chirp", "steps"]), default="prbs",
              show_default=True, help="Excitation signal.")
@duration_option("Seconds.", default=60.0)
@click.option("--amplitude", type=float, default=0.2, show_default=True,
              help="Input amplitude [rad].")
@click.option("--noise", default="0.5%", show_default=True,
              help="Measurement noise std: in rad, or 'X%' of each output's range.")
@seed_option(help="Random seed.")
@click.option("--outputs", default=None,
              help="Comma-separated output columns (default theta; e.g. theta,alpha).")
@json_option("Print JSON.")
def gen_io_cmd(spec_path: str, output: str, kind: str, duration: float, amplitude: float,
               noise: str, seed: int, outputs: str | None, as_json: bool) -> None:
    """Simulate an excitation experiment on SPEC's plant (with its delay L) and write a log."""
    from wncs_design import __version__
    from wncs_design.formats.iolog import write_log_csv, write_log_h5
    from wncs_design.identify.excite import gen_io_from_spec
    from wncs_design.spec.loader import load_spec

    spec = load_spec(spec_path)
    outs = tuple(s.strip() for s in outputs.split(",") if s.strip()) if outputs else None
    log = gen_io_from_spec(spec, kind=kind, duration=duration, amplitude=amplitude,
                           noise=noise, seed=seed, outputs=outs)
    facts = {"tool": f"wncs {__version__} gen-io", "spec": str(spec_path),
             "spec_sha256": spec.sha256, "signal": kind, "duration_s": duration,
             "amplitude_rad": amplitude, "seed": seed, "h": log.h, "L": log.L,
             "noise": noise} | {f"noise_std_{k}": v for k, v in log.noise_std.items()}
    if output.lower().endswith((".h5", ".hdf5")):
        write_log_h5(output, log.t, log.u, log.outputs, attrs={k: str(v) for k, v in
                                                               facts.items()})
    else:
        write_log_csv(output, log.t, log.u, log.outputs,
                      comments=[", ".join(f"{k}={v}" for k, v in facts.items())])
    summary = facts | {"output": output, "samples": int(log.t.size),
                       "columns": ["t", "u", *log.outputs]}
    if as_json:
        echo_json(summary)
    else:
        click.echo(f"wrote {output}: {log.t.size} samples, {kind}, columns "
                   f"{','.join(summary['columns'])}, noise std "
                   + ", ".join(f"{k} {v:.3g} rad" for k, v in log.noise_std.items()))


COMMANDS = [identify_cmd, gen_io_cmd]

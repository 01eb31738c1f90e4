"""``wncs synth-lmi`` (delay-robust F0 with a verified certificate) and ``wncs certify``."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json

CRITERION_CHOICES = ["jensen", "wirtinger"]


def _progress(quiet: bool):
    if quiet:
        return None
    return lambda msg: click.echo(msg, err=True)


@click.command("synth-lmi")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--dm", "d_m", type=int, default=None,
              help="Smallest loop delay d_m [samples] (default: the spec's design.d_m).")
@click.option("--criterion", type=click.Choice(CRITERION_CHOICES), default=None,
              help="Certifying criterion (default: the spec's design.criterion).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Gain file to write (HDF5); only written when the certificate verifies.")
@click.option("--no-scan", is_flag=True, help="Skip the LQR-weight scan (start from the spec's LQR).")
@click.option("--max-iters", type=int, default=None,
              help="Improvement budget N (a count, so the result is the same on every machine): "
                   "10 x N Nelder-Mead margin SDPs in total, or N gradient steps; 0 = no "
                   "improvement (default: design.synthesis.DEFAULT_MAX_ITERS).")
@click.option("--improve", "method", type=click.Choice(["nelder-mead", "gradient"]),
              default="nelder-mead", show_default=True,
              help="Improvement method on the equilibrated SDP margin t*(F0).")
@click.option("--time-budget", type=float, default=None,
              help="Optional upper bound [s] on the improvement: stops early (the gains then "
                   "depend on the machine's speed). Default: none.")
@click.option("--no-scale", is_flag=True, help="Skip the gain-scale search (alpha F0).")
@click.option("--max-time-constant", type=float, default=None,
              help="Slowest mode [s] allowed for the delay-free loop Ad + Bd F0 (default: the "
                   "spec's design.max_time_constant_s, else 5 x the LQR gain's).")
@click.option("--json", "as_json", is_flag=True)
@click.option("--quiet", is_flag=True, help="No progress on stderr.")
def synth_lmi(spec: str, d_m: int | None, criterion: str | None, output: str | None,
              no_scan: bool, max_iters: int | None, method: str, time_budget: float | None,
              no_scale: bool,
              max_time_constant: float | None, as_json: bool, quiet: bool) -> None:
    """Synthesize F0 maximizing the certified d_M of eq. (14) and write a gain file."""
    import numpy as np

    from wncs_design.design import synthesis
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.spec.loader import load_spec

    sp = load_spec(spec)
    criterion = criterion or sp.design.criterion
    if criterion not in CRITERION_CHOICES:
        raise sp.error("design.criterion", f"one of {CRITERION_CHOICES}, got {criterion!r}")
    if max_time_constant is not None and not max_time_constant > 0:
        raise click.BadParameter(f"expected seconds > 0, got {max_time_constant}",
                                 param_hint="--max-time-constant")
    gs = synthesis.synthesize_gainset(
        sp, d_m=d_m, criterion=criterion, scan=not no_scan,
        max_iters=synthesis.DEFAULT_MAX_ITERS if max_iters is None else max_iters,
        method=method, progress=_progress(quiet), time_budget_s=time_budget,
        scale=not no_scale, max_time_constant_s=max_time_constant)
    cert = gs.certificate
    scan_best = cert.get("lqr_scan_best") or {}
    out = {
        "F0": gs.F0,
        "d_m": gs.d_m,
        "d_M": gs.d_M,
        "criterion": criterion,
        "certified": True,
        "margin": cert["margin"],
        "solver": cert["solver"],
        "solver_status": cert["solver_status"],
        "constant_delay_max_stable": cert["constant_delay_max_stable"],
        "lqr_scan_best_d_M": scan_best.get("d_M"),
        "nominal_time_constant_s": cert["nominal_time_constant_s"],
        "lqr_time_constant_s": cert["lqr_time_constant_s"],
        "wall_s": cert["synthesis_wall_s"],
    }
    if output:
        write_gains(output, gs)
        out["output"] = output
    d_m, r_dM = gs.d_m, gs.d_M
    if as_json:
        echo_json(out)
    else:
        with np.printoptions(precision=5, suppress=True, linewidth=100):
            click.echo(f"F0 = {gs.F0}")
        click.echo(f"certified d in [{d_m}, {r_dM}] by {criterion} (margin {cert['margin']:.3g}, "
                   f"{cert['solver']} {cert['solver_status']}); constant delays stable up to "
                   f"{cert['constant_delay_max_stable']}")
        click.echo(f"delay-free loop time constant {cert['nominal_time_constant_s']:.3g} s "
                   f"(LQR gain {cert['lqr_time_constant_s']:.3g} s, allowed "
                   f"{cert['max_time_constant_s']:.3g} s); LQR scan best d_M "
                   f"{scan_best.get('d_M', 'n/a')}; {cert['synthesis_wall_s']:.0f} s")
        if output:
            click.echo(f"wrote {output}")


@click.command("certify")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--criterion", "criteria_", multiple=True, type=click.Choice(CRITERION_CHOICES),
              help="Criteria to run (default: all).")
@click.option("--json", "as_json", is_flag=True)
def certify(source: str, criteria_: tuple[str, ...], as_json: bool) -> None:
    """Maximal certified d_M per criterion for a DELAYSPEC (YAML: A, A_d or Bd+F0, d_m
    [, d_M_max]) or a gain file (A = Ad, A_d = Bd F0, d_m from the file)."""
    from wncs_design.lmi import certify as cert_mod

    p = Path(source)
    if not p.exists():
        raise FileNotFoundError(2, "no such file", source)
    problem = cert_mod.load_delay_problem(p)
    rows = cert_mod.certify_all(problem, criteria_ or tuple(CRITERION_CHOICES))
    if as_json:
        echo_json({"source": source, "d_m": problem.d_m, "d_M_max": problem.d_M_max,
                   "constant_delay_max_stable": rows[0]["constant_delay_max_stable"]
                   if rows else None, "criteria": rows})
        return
    click.echo(f"{source}: d_m = {problem.d_m}")
    for r in rows:
        dm = r["d_M"] if r["d_M"] is not None else "none"
        # the search scans only the delays it needs: past the scan, the bound is a lower one
        more = (f", scanned to {r['constant_delay_scanned_to']}"
                if r["constant_delay_max_stable"] >= r["constant_delay_scanned_to"] else "")
        click.echo(f"  {r['criterion']:10s} d_M = {dm}  margin = {r.get('margin', float('nan')):.3g}"
                   f"  (constant delays stable up to {r['constant_delay_max_stable']}{more})")


COMMANDS = [synth_lmi, certify]

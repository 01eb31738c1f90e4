"""``wncs tune-g`` (G minimizing rho(Phi(d)), eq. (15)) and ``wncs analyze`` (the (d, H) sweep of
rho(Phi(d)) (15) and rho(Phi'(d, H)) (41) into a sweep file, schema wncs-sweep/1)."""

from __future__ import annotations

from pathlib import Path

import click

from .common import echo_json


def _is_spec(path: str) -> bool:
    """A YAML spec (by suffix, or by not being HDF5)."""
    p = Path(path)
    if p.suffix.lower() in (".yaml", ".yml"):
        return True
    if p.suffix.lower() in (".h5", ".hdf5"):
        return False
    try:
        with open(p, "rb") as f:
            return f.read(8) != b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def _load_input(path: str):
    """(GainSet, spec or None) from a gain file or a spec (nominal servo gains of the spec)."""
    from wncs_design.design.gainset import gainset_from_F0
    from wncs_design.errors import DataError
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.spec.loader import load_spec

    if not Path(path).exists():
        raise DataError("no such file (expected a gain file or a spec)", file=path)
    if _is_spec(path):
        spec = load_spec(path)
        return gainset_from_F0(spec, None, method="nominal LQR F0 (J1), F1/H0 (10)-(11)"), spec
    return read_gains(path), None


@click.command("tune-g")
@click.argument("source", metavar="GAINS|SPEC", type=click.Path(dir_okay=False))
@click.option("--delay", "delay", type=int, default=None,
              help="Loop delay d [samples, includes L] (default: the gain file's d_M).")
@click.option("--bracket", nargs=2, type=float, default=None, metavar="LO HI",
              help="Search interval for each entry of G (default: the spec's G_bracket, else "
                   "the gain file's previous tuning bracket, else -0.05 0.05).")
@click.option("--scan", "n_scan", type=int, default=101, show_default=True,
              help="Coarse scan points before the local search.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Gain file to write (G and the tuning group replaced).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def tune_g_cmd(source: str, delay: int | None, bracket: tuple[float, float] | None,
               n_scan: int, output: str, as_json: bool) -> None:
    """Choose G minimizing rho(Phi(d)) of eq. (15) (d = d_M by default); write it to a gain file.

    One G entry: coarse scan of the bracket then bounded Brent search; several: scan then
    bounded Nelder-Mead. The previous G and its rho are reported and kept in the tuning group.
    """
    import numpy as np

    from wncs_design.design.tune import tune_g
    from wncs_design.errors import InputError
    from wncs_design.formats.gainfile import provenance, write_gains

    gs, spec = _load_input(source)
    d = gs.d_M if delay is None else delay
    if d < 0:
        raise InputError(f"--delay must be >= 0 [samples], got {d}")
    if bracket is None:
        if spec is not None:
            bracket = tuple(spec.design.G_bracket)
        elif "bracket" in (gs.tuning or {}):
            bracket = tuple(np.asarray(gs.tuning["bracket"], dtype=float).ravel()[:2])
        else:
            bracket = (-0.05, 0.05)
    res = tune_g(gs.Ad, gs.Bd, gs.F0, gs.F1, d, bracket=bracket, G0=gs.G, n_scan=n_scan)
    tuning = res.as_tuning() | {"source": str(source)}
    prov = dict(gs.provenance or {})
    prov["tune_g"] = provenance(spec, command="tune-g", source=str(source), d=int(d))
    # a running-loop certificate was for the old G: it is dropped, not carried over unverified
    # (wncs certify OUTPUT -o OUTPUT certifies the new loop)
    write_gains(output, gs.replace(G=res.G, tuning=tuning, provenance=prov, running_loop={}))
    out = {"G": res.G, "rho": res.rho, "d": res.d, "stable": res.stable,
           "at_bound": res.at_bound,
           "G_previous": res.G_ref, "rho_previous": res.rho_ref,
           "bracket": list(res.bracket), "method": res.method, "n_evals": res.n_evals,
           "output": output}
    if not res.stable:
        click.echo(f"warning: no G in [{bracket[0]}, {bracket[1]}] makes Phi({d}) Schur "
                   f"(best rho = {res.rho:.6f})", err=True)
    if res.at_bound:
        click.echo(f"warning: G sits on the bracket's edge [{bracket[0]}, {bracket[1]}]; "
                   "widen --bracket", err=True)
    if as_json:
        echo_json(out)
        return
    with np.printoptions(precision=6, suppress=False):
        click.echo(f"G = {res.G.ravel()}: rho(Phi({d})) = {res.rho:.6f}; previous G = "
                   f"{res.G_ref.ravel()}: rho = {res.rho_ref:.6f}")
    click.echo(f"wrote {output}")


@click.command("analyze")
@click.argument("gains_file", metavar="GAINS", type=click.Path(dir_okay=False))
@click.option("--delays", default="1:60", show_default=True,
              help="Loop delays d [samples, includes L] as a:b (inclusive) or a:b:step.")
@click.option("--horizons", default=None,
              help="Prediction horizons H as a:b (default: 0:max delay). H > d is left NaN.")
@click.option("--scheduler", default=None, metavar="ADDR",
              help="Dask scheduler address (tcp://host:8786); default: local process pool.")
@click.option("--workers", type=int, default=None, help="Local pool size (default: CPUs).")
@click.option("--method", type=click.Choice(["structured", "dense"]), default="structured",
              show_default=True, help="Spectral radius: delay-line realisation or dense eigvals.")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar on stderr (default: when stderr is a terminal).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Sweep file to write (HDF5, schema wncs-sweep/1).")
@click.option("--json", "as_json", is_flag=True, help="Print the sweep as JSON.")
def analyze_cmd(gains_file: str, delays: str, horizons: str | None, scheduler: str | None,
                workers: int | None, method: str, progress: bool | None, output: str,
                as_json: bool) -> None:
    """rho(Phi(d)) (15) and rho(Phi'(d, H)) (41) over the (d, H) grid, into a sweep file."""
    from wncs_design._util.hashing import sha256_file
    from wncs_design.analysis.sweep import parse_span, run_sweep, write_sweep
    from wncs_design.formats.gainfile import provenance, read_gains

    gs = read_gains(gains_file)
    d = parse_span(delays, "--delays")
    H = parse_span(horizons, "--horizons") if horizons else parse_span(f"0:{int(d.max())}")
    sw = run_sweep(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, d, H, method=method, scheduler=scheduler,
                   workers=workers, progress=progress)
    sha = sha256_file(gains_file)
    sw.gains = {"Ad": gs.Ad, "Bd": gs.Bd, "F0": gs.F0, "F1": gs.F1, "G": gs.G, "H0": gs.H0,
                "h": float(gs.h), "L": int(gs.L), "d_m": int(gs.d_m), "d_M": int(gs.d_M)}
    sw.attrs = {"gains_file": str(gains_file), "gains_sha256": sha}
    sw.provenance = provenance(None, command="analyze", gains_file=str(gains_file),
                               gains_sha256=sha, delays=delays, horizons=horizons or "",
                               method=method, scheduler=scheduler or "local",
                               gains=dict(gs.provenance or {}))
    write_sweep(output, sw)
    if as_json:
        echo_json(sw.to_json() | {"output": output})
        return
    mp, mq = sw.max_stable_d_phi, sw.max_stable_d_pred
    click.echo(f"Phi(d) (15): Schur for every d <= {mp} of {int(d.min())}..{int(d.max())}"
               if mp >= 0 else "Phi(d) (15): unstable at the smallest delay")
    click.echo(f"Phi'(d, H) (41): a stabilising H exists for every d <= {mq}"
               if mq >= 0 else "Phi'(d, H) (41): no stabilising H at the smallest delay")
    click.echo(f"wrote {output}")


COMMANDS = [tune_g_cmd, analyze_cmd]

"""``wncs gains``: import gains given elsewhere into a gain file, and show a gain file."""

from __future__ import annotations

import click
import numpy as np

from .options import echo_json, json_option, output_option


@click.group("gains")
def gains() -> None:
    """Gain files (HDF5, schema wncs-gains/1): import and show."""


@gains.command("import")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--spec", "spec", type=click.Path(dir_okay=False), default=None,
              help="Plant spec (default: the file's plant_spec key).")
@output_option("Gain file to write (HDF5).")
@json_option()
def import_cmd(file: str, spec: str | None, output: str, as_json: bool) -> None:
    """Turn a gains YAML (like specs/paper_gains.yaml) or a MATLAB .mat file into a gain file."""
    from wncs_design.design.importer import import_gains
    from wncs_design.formats.gainfile import write_gains

    gs = import_gains(file, spec)
    write_gains(output, gs)
    if as_json:
        echo_json(_summary(gs) | {"output": output})
    else:
        click.echo(f"wrote {output}")


@gains.command("show")
@click.argument("gains_file", type=click.Path(dir_okay=False))
@json_option()
def show_cmd(gains_file: str, as_json: bool) -> None:
    """Print the gains, the certificate, the tuning result and the provenance of GAINS_FILE."""
    from wncs_design.formats.gainfile import read_gains

    gs = read_gains(gains_file)
    s = _summary(gs)
    if as_json:
        echo_json(s)
        return
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        click.echo(f"h = {gs.h} s, L = {gs.L}, d_m = {gs.d_m}, d_M = {gs.d_M}")
        for k, v in s["signals"].items():
            click.echo(f"{k}: {v}")
        for k in ("F0", "F1", "G", "H0", "K"):
            click.echo(f"{k} =\n{getattr(gs, k)}")
        for grp in ("certificate", "tuning", "provenance"):
            click.echo(f"{grp}: {s[grp]}")


def _summary(gs) -> dict:
    from wncs_design.formats.gainfile import MATRICES

    d = {k: getattr(gs, k) for k in MATRICES}
    d.update(h=gs.h, L=gs.L, d_m=gs.d_m, d_M=gs.d_M, certificate=gs.certificate,
             tuning=gs.tuning, provenance=gs.provenance, signals=_signals(gs))
    return d


def _signals(gs) -> dict:
    """Names with units (the file's, else the defaults x1.. marked as such), nodes, limits."""
    lab = lambda n: f"{n} [{gs.unit(n)}]" if gs.unit(n) else n  # noqa: E731
    out = {k: ", ".join(lab(n) for n in gs.names(k)) + ("" if getattr(gs, k) else " (defaults)")
           for k in ("states", "inputs", "outputs", "tracked")}
    outs = gs.names("outputs")
    out["nodes"] = "; ".join(f"node {i}: {', '.join(outs[r] for r in rows)}"
                             for i, rows in enumerate(gs.nodes()))
    for k in ("u_min", "u_max", "u_rate"):
        v = getattr(gs, k)
        out[k] = "none" if v is None else ", ".join(f"{x:g}" for x in v)
    out["plant_kind"] = gs.plant_kind or "(not stored)"
    return out


COMMANDS = [gains]

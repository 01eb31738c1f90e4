"""``wncs plant``, ``wncs spec`` and ``wncs design``: look at a spec's plant and nominal design."""

from __future__ import annotations

import click
import numpy as np

from .options import echo_json, json_option, output_option


@click.command("plant")
@click.argument("spec", type=click.Path(dir_okay=False))
@json_option("Print JSON.")
@click.option("--augmented", is_flag=True, help="Also print the input-delay-augmented model.")
def plant_cmd(spec: str, as_json: bool, augmented: bool) -> None:
    """Continuous model and its zero-order-hold discretization (eq. 5, 35) of SPEC."""
    from wncs_design.lti.plant import delay_augmented
    from wncs_design.spec.loader import load_spec

    p = load_spec(spec).plant.build()
    out = {"Ad": p.Ad, "Bd": p.Bd, "C": p.C, "C_track": p.C_track, "h": p.h, "L": p.L,
           "states": list(p.states), "outputs": list(p.outputs), "tracked": list(p.tracked),
           "A": p.A, "B": p.B, "poles_continuous": None, "poles_discrete": None}
    ev = np.linalg.eigvals(p.Ad)
    out["poles_discrete"] = {"re": ev.real, "im": ev.imag, "abs": np.abs(ev)}
    if p.A is not None:
        ec = np.linalg.eigvals(p.A)
        out["poles_continuous"] = {"re": ec.real, "im": ec.imag}
    if augmented:
        Aa, Ba = delay_augmented(p.Ad, p.Bd, p.L)
        out["augmented"] = {"A": Aa, "B": Ba}
    if as_json:
        echo_json(out)
        return
    with np.printoptions(precision=4, suppress=True, linewidth=100):
        click.echo(f"h = {p.h} s, L = {p.L} samples, states {list(p.states)}")
        click.echo(f"Ad =\n{p.Ad}\nBd =\n{p.Bd}")
        click.echo(f"C (measured {list(p.outputs)}) =\n{p.C}\nC_track ({list(p.tracked)}) = {p.C_track}")
        click.echo(f"|discrete poles| = {np.abs(ev)}")


@click.command("design")
@click.argument("spec", type=click.Path(dir_okay=False))
@output_option("Gain file to write (HDF5).")
@json_option("Print JSON.")
def design_cmd(spec: str, output: str, as_json: bool) -> None:
    """Nominal two-DOF servo of SPEC (LQR F0, F1, H0, LQR G, Kalman K); no delay certificate."""
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.spec.loader import load_spec

    gs = nominal_gainset(load_spec(spec))
    write_gains(output, gs)
    out = {k: getattr(gs, k) for k in ("F0", "F1", "G", "H0", "K")} | {"output": output}
    if as_json:
        echo_json(out)
    else:
        _print_gains(out)


@click.command("spec")
@click.argument("spec", type=click.Path(dir_okay=False))
def spec_cmd(spec: str) -> None:
    """Validate SPEC and print a one-line summary (exit 2 with the error otherwise).

    The format, every key with type, default, unit and allowed values, is docs/specs.md
    (generated from wncs_design/spec/schema.py, the schema the loader validates against);
    `wncs init KIND -o SPEC` writes a commented start; specs/examples/ has a gallery."""
    from wncs_design.pipeline.stages import validate_spec
    from wncs_design.spec.loader import load_spec

    s = load_spec(spec)
    validate_spec(s)
    n, m = s.plant.Bd.shape
    click.echo(f"{spec}: ok ({s.plant.kind}, n={n}, m={m}, h={s.plant.h}, L={s.plant.L}, "
               f"d_m={s.design.d_m}, network nodes={len(s.network.nodes) if s.network else 0})")


def _print_gains(d: dict) -> None:
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        for k in ("F0", "F1", "G", "H0", "K"):
            if k in d:
                click.echo(f"{k} =\n{np.asarray(d[k])}")


@click.command("init")
@click.argument("kind", type=click.Choice(["pendulum", "state_space", "transfer_function"]))
@output_option("Spec file to write (YAML); refused if it exists.")
def init_cmd(kind: str, output: str) -> None:
    """Write a commented starting spec: the paper's pendulum, a generic continuous
    state-space plant, or a transfer function (format: docs/specs.md)."""
    from pathlib import Path

    from wncs_design._util.atomic import write_text
    from wncs_design.errors import InputError
    from wncs_design.spec.templates import template

    p = Path(output)
    if p.exists():
        raise InputError(f"{output}: exists; not overwritten")
    if not p.parent.is_dir():
        raise InputError(f"{output}: folder {p.parent} does not exist")
    write_text(p, template(kind))
    click.echo(f"wrote {output} ({kind}); check it with `wncs spec {output}`")


COMMANDS = [plant_cmd, design_cmd, spec_cmd, init_cmd]

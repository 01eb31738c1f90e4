"""`wncs falsify`: search delay sequences in an RTT band against the runtime controller."""

from __future__ import annotations

import click

from .options import echo_json, json_option, scheduler_option, seed_option, workers_option


@click.command("falsify")
@click.argument("gains", type=click.Path(dir_okay=False))
@click.option("--law", default="A", show_default=True, help="Controller law (A, B, C, D, T).")
@click.option("--rtt1", default=None,
              help="Link-1 round-trip band LO:HI [samples] (default: the gain file's certified "
                   "running-loop box of the law, else its d_m:d_M, idealised (14)).")
@click.option("--rtt2", default=None, help="Link-2 round-trip band LO:HI [samples] (default: "
                                           "as --rtt1).")
@click.option("--horizon", type=int, default=1200, show_default=True,
              help="Ticks per candidate sequence.")
@click.option("--iterations", type=int, default=4, show_default=True,
              help="Rounds of the greedy search (each one batch of mutated sequences).")
@click.option("--batch", type=int, default=8, show_default=True,
              help="Mutated sequences per round.")
@seed_option(0, help="Seeds x0, the random walks and the search.")
@click.option("--predictors", default="persistence", show_default=True,
              help="RTT predictors of laws B, C ('persistence', 'const:N', a predictor file).")
@click.option("--plant-gain", type=float, default=1.0, show_default=True,
              help="The plant's input is this times the command: a model error the controller "
                   "does not know (law T's certified input margin: `wncs certify`).")
@scheduler_option()
@workers_option()
@json_option()
def falsify_cmd(gains, law, rtt1, rtt2, horizon, iterations, batch, seed, predictors,
                plant_gain, scheduler, workers, as_json) -> None:
    """Falsifier of the running loop: constant, switching, sawtooth, random-walk and searched
    RTT sequences inside a band, run on the runtime Controller with the noise-free linear
    plant; prints the worst growth rate of the state norm and its sequence."""
    from wncs_design.errors import InputError
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.sim.falsify import falsify, parse_band

    gs = read_gains(gains)
    band = None
    if rtt1 is not None or rtt2 is not None:
        if rtt1 is None:
            raise InputError("--rtt2 given without --rtt1")
        b1 = parse_band(rtt1, "--rtt1")
        band = (b1, parse_band(rtt2, "--rtt2") if rtt2 is not None else b1)
    res = falsify(gs, law, band, horizon=horizon, seed=seed, iterations=iterations,
                  batch=batch, predictors=predictors, scheduler=scheduler, workers=workers,
                  progress=None if as_json else True, plant_gain=plant_gain)
    s = res.summary()
    if as_json:
        echo_json(s)
        return
    w = s["worst"]
    verdict = ("GROWS: not stable for this sequence" if res.grows
               else "no growth found (evidence, not a certificate)")
    click.echo(f"falsify law {res.law}: rtt1 {s['rtt1'][0]}:{s['rtt1'][1]}, rtt2 "
               f"{s['rtt2'][0]}:{s['rtt2'][1]} samples ({s['band_source']}), {s['evaluated']} "
               f"sequences of {res.horizon} ticks, seed {res.seed}"
               + ("" if res.plant_gain == 1.0 else f", plant input gain x{res.plant_gain:g}"))
    click.echo(f"worst growth rate {w['rate']:+.3g} /sample ({w['rate_per_s']:+.3g} /s): "
               f"{verdict}")
    runs = " ".join(f"{a}/{b}x{n}" for a, b, n in w["runs"][:12])
    more = f" ... ({w['n_runs']} runs)" if w["n_runs"] > 12 else ""
    click.echo(f"worst sequence [{w['family']}: {w['desc']}] q1/q2 x ticks: {runs}{more}")
    click.echo("per family: " + ", ".join(f"{k} {v:+.3g}" for k, v in s["worst_by_family"].items()))


COMMANDS = [falsify_cmd]

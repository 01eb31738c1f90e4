"""``wncs verify GAINS``: re-check the stored running-loop certificates in numpy (no solver)."""

from __future__ import annotations

import click

from .options import echo_json, json_option


@click.command("verify")
@click.argument("gains", type=click.Path(dir_okay=False))
@json_option()
def verify(gains: str, as_json: bool) -> None:
    """Re-check every law's stored running-loop certificate (gain file group running_loop/,
    written by ``wncs certify GAINS -o``) in numpy: the loop is rebuilt from the file's gains,
    every LMI block from the stored matrices. Exit status 1 if a stored "certified" does not
    re-check, or if nothing certified is stored."""
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.lmi import running_loop as rl

    gs = read_gains(gains)
    rows = []
    for law, entry in sorted(gs.running_loop.items()):
        if not isinstance(entry, dict):
            continue
        chk = rl.verify_entry(gs, law, entry)
        hi = [int(v) for v in entry.get("rtt_max_samples", [-1, -1])]
        rows.append({"law": law, "stored_certified": bool(entry.get("certified")),
                     "verified": chk.ok, "margin": chk.margin, "message": chk.message,
                     "input_margin": chk.input_margin,
                     "rtt_max_samples": hi, "rtt_max_ms": [v * 1000.0 * gs.h for v in hi]})
    failed = [r for r in rows if r["stored_certified"] and not r["verified"]]
    ok = bool(rows) and not failed and any(r["verified"] for r in rows)
    if as_json:
        echo_json({"gains": gains, "ok": ok, "laws": rows})
    else:
        if not rows:
            click.echo(f"{gains}: no running-loop certificate stored (wncs certify {gains} -o "
                       f"{gains})")
        for r in rows:
            if r["verified"]:
                click.echo(f"  law {r['law']}: certified rtt1 <= {r['rtt_max_samples'][0]}, "
                           f"rtt2 <= {r['rtt_max_samples'][1]} samples, re-verified in numpy "
                           f"(margin {r['margin']:.3g})"
                           + ("" if r["input_margin"] is None else
                              f"; robust to actuator gain errors within "
                              f"+-{100 * r['input_margin']:.2f} %, re-verified"))
            elif r["stored_certified"]:
                click.echo(f"  law {r['law']}: FAILED re-verification ({r['message']})")
            else:
                click.echo(f"  law {r['law']}: not certified ({r['message']})")
    if not ok:
        raise click.exceptions.Exit(1)


COMMANDS = [verify]

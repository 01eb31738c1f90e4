"""``wncs net``: generate, fit and summarise RTT traces; run the delay relay; print netem."""

from __future__ import annotations

import sys

import click

from .options import (
    duration_option,
    echo_json,
    h_option,
    json_option,
    key_options,
    load_key_opt,
    output_option,
    seed_option,
)


@click.group("net")
def net() -> None:
    """RTT traces and network models (Section II-A): generate, fit, stats, relay, netem."""


@net.command("generate")
@click.argument("netspec")
@duration_option("Trace length [s].", required=True)
@seed_option(default=None, help="Seed (default: the spec's seed).")
@h_option(help="Control period [s] (default: the spec's network.h or plant.h, else 0.005).")
@output_option("Trace file (.h5 or .csv).")
def generate_cmd(netspec: str, duration: float, seed: int | None, h: float | None,
                 output: str) -> None:
    """Generate a send-indexed RTT trace from NETSPEC (a system spec, a network YAML or a
    preset name)."""
    from wncs_design.network.generate import generate
    from wncs_design.network.netspec import load_network
    from wncs_design.network.stats import summary
    from wncs_design.network.traces import write_trace

    network = load_network(netspec)
    h = h or network.h or _plant_h(netspec) or 0.005
    tr = generate(network, duration, h, seed)
    write_trace(output, tr)
    s = summary(tr)
    echo_json({"output": output, "samples": tr.n, "h": h, "seed": tr.meta["seed"],
               "columns": {k: {"p50_ms": v["quantiles_ms"]["p50"],
                               "p99_ms": v["quantiles_ms"]["p99"], "max_ms": v["max_ms"],
                               "loss_fraction": v["loss_fraction"],
                               "episodes": v["congestion"]["episodes"],
                               "max_seen_samples": v["seen_samples"]["max"]}
                           for k, v in s["columns"].items()}})


@net.command("episode")
@click.option("--severity", default="moderate", show_default=True,
              help="mild (RTT2 peak 10-20 samples), moderate (20-35), severe (35-50), or LO-HI.")
@duration_option("Length [s].", default=4.0)
@click.option("--start", type=float, default=1.0, show_default=True, help="Episode start [s].")
@click.option("--episode-s", type=float, default=None,
              help="Episode length [s] (default: drawn in 0.5-1.5 s).")
@click.option("--peak", type=int, default=None, help="RTT2 peak [samples] (default: drawn).")
@click.option("--rtt1-peak", type=int, default=None, help="Also congest RTT1 to this peak.")
@h_option(default=0.005)
@seed_option(default=None)
@output_option("Trace file (.h5 or .csv).")
def episode_cmd(severity: str, duration: float, start: float, episode_s: float | None,
                peak: int | None, rtt1_peak: int | None, h: float, seed: int | None,
                output: str) -> None:
    """Write a two-link trace with one Sensor2 congestion episode (Monte Carlo input)."""
    from wncs_design.errors import InputError
    from wncs_design.network.models import episode_trace
    from wncs_design.network.traces import to_samples, write_trace

    sev: str | tuple[int, int] = severity
    if "-" in severity:
        lo, _, hi = severity.partition("-")
        try:
            sev = (int(lo), int(hi))
        except ValueError:
            raise InputError(f"--severity: expected a name or LO-HI, got {severity!r}") from None
    tr = episode_trace(sev, h=h, duration_s=duration, start_s=start,
                       episode_s=episode_s if episode_s is not None else (0.5, 1.5),
                       peak_samples=peak, rtt1_peak_samples=rtt1_peak, seed=seed)
    write_trace(output, tr)
    d = to_samples(tr)
    echo_json({"output": output, **tr.meta["episode"], "seen_max_samples": d.max(axis=0)})


def _plant_h(path: str) -> float | None:
    try:
        from wncs_design.spec.loader import read_yaml

        value, _, _ = read_yaml(path)
        h = value.get("plant", {}).get("h") if isinstance(value, dict) else None
        return float(h) if isinstance(h, (int, float)) and h > 0 else None
    except Exception:  # not a spec file (e.g. a preset name): no plant period
        return None


def _is_seq(trace: str) -> bool:
    from pathlib import Path

    from wncs_design.network.netspec import _is_sequence

    p = Path(trace)
    return p.exists() and _is_sequence(p)


def _load(trace: str, sequence_h: float | None, packets: bool = False):
    """A trace file, or a one-RTT-per-line sequence: held onto the h clock (the controller's
    view), or with ``packets`` one round trip per step (the view a per-packet model fits)."""
    from wncs_design.network.traces import (
        read_rtt_sequence,
        read_trace,
        resample_rtt_sequence,
        sequence_as_packets,
    )

    if _is_seq(trace):
        x = read_rtt_sequence(trace)
        h = sequence_h or 0.005
        tr = sequence_as_packets(x, h) if packets else resample_rtt_sequence(x, h)
        tr.meta["source_file"] = trace
        return tr
    return read_trace(trace)


@net.command("fit")
@click.argument("trace")
@h_option(help="Control period [s] (default: the "
              "trace's; 0.005 for a one-RTT-per-line sequence).")
@click.option("--threshold-ms", type=float, default=50.0, show_default=True,
              help="RTT above which a sample counts as congested.")
@click.option("--merge-s", type=float, default=None,
              help="Merge normal gaps shorter than this into episodes (default 0.25 s; 0 for "
              "a one-RTT-per-line sequence, whose spikes are isolated round trips).")
@output_option("Write the fitted network YAML here.", required=False)
@json_option("Print parameters and diagnostics as JSON.")
def fit_cmd(trace: str, h: float | None, threshold_ms: float, merge_s: float | None,
            output: str | None, as_json: bool) -> None:
    """Fit the Markov-modulated model to every column of TRACE (a trace file, or a
    one-RTT-per-line sequence taken one round trip per step); prints a network YAML that
    `wncs net generate` accepts."""
    import yaml

    from wncs_design._util.atomic import write_text
    from wncs_design.network.fit import fit_trace

    seq = _is_seq(trace)
    tr = _load(trace, h, packets=True)
    if merge_s is None:
        merge_s = 0.0 if seq else 0.25
    res = fit_trace(tr, h, threshold_ms=threshold_ms, merge_s=merge_s)
    nodes = tr.meta.get("nodes") or [f"sensor{i + 1}" for i in range(len(tr.names))]
    doc = {"nodes": [{"name": nodes[i] if i < len(nodes) else name,
                      "model": {"preset": "wifi-5ghz",
                                "params": {k: round(v, 6) for k, v in p.to_dict().items()}}}
                     for i, (name, (p, _)) in enumerate(res.items())],
           "correlated": bool(tr.meta.get("correlated", False)),
           "rtt1_doubled": bool(tr.meta.get("rtt1_doubled", False)),
           "seed": 0}
    text = f"# fitted by wncs net fit from {trace}\n" + yaml.safe_dump(doc, sort_keys=False)
    if output:
        write_text(output, text)
    if as_json:
        echo_json({name: {"params": p.to_dict(), "diagnostics": d}
                   for name, (p, d) in res.items()})
    else:
        click.echo(text, nl=False)


@net.command("stats")
@click.argument("trace")
@h_option(help="Control period [s].")
@click.option("--threshold-ms", type=float, default=50.0, show_default=True)
@click.option("--plot", "plot", default=None, help="Save a figure (PNG/PDF) here.")
@click.option("--gains", default=None, type=click.Path(dir_okay=False),
              help="Gain file: the share of TRACE inside each law's certified running-loop "
                   "RTT box (re-verified in numpy first) and the longest excursion outside.")
@click.option("--law", "laws", multiple=True, type=click.Choice(["A", "B", "C", "D"]),
              help="With --gains: only these laws (default: every law stored in the file).")
@json_option("With --gains: print everything as JSON (without --gains the output is JSON "
             "anyway).")
def stats_cmd(trace: str, h: float | None, threshold_ms: float, plot: str | None,
              gains: str | None, laws: tuple[str, ...], as_json: bool) -> None:
    """Quantiles, congestion episodes, protuberances and eq. (3) delays of TRACE (JSON); with
    --gains, the part of TRACE inside the gain file's certified region (text, or --json)."""
    from wncs_design.network.stats import plot_trace, summary

    tr = _load(trace, h)
    s = summary(tr, h, threshold_ms=threshold_ms)
    if plot:
        plot_trace(tr, plot, h)
        s["plot"] = plot
    if gains is None:
        echo_json(s)
        return
    s["certified_region"] = rows = _region_rows(tr, s["h"], gains, laws)
    if as_json:
        echo_json(s)
        return
    click.echo(f"{trace}: {tr.n} ticks of {1000 * s['h']:g} ms; certified running-loop region "
               f"of {gains} (a tick is inside when every link's eq. (3) age lies in its band)")
    for r in rows:
        if r["inside_fraction"] is None:
            click.echo(f"  law {r['law']}: no certified region ({r['message']})")
            continue
        band = ", ".join(f"{p['column']} in [{p['rtt_min_samples']}, {p['rtt_max_samples']}]"
                         for p in r["per_link"])
        ex = r["longest_excursion"]
        tail = ("never outside" if ex is None else
                f"longest excursion {ex['samples']} samples ({ex['ms']:g} ms) from t = "
                f"{ex['start_s']:.3f} s (tick {ex['start_tick']}), ages up to "
                f"{ex['max_age_samples']}")
        click.echo(f"  law {r['law']} ({band} samples): {100 * r['inside_fraction']:.2f} % of "
                   f"ticks inside, {r['outside_ticks']} outside in {r['excursions']} "
                   f"excursions; {tail}")


def _region_rows(tr, h: float, gains: str, laws: tuple[str, ...]) -> list[dict]:
    """Per law: ``network.stats.region_stats`` of the re-verified certified box, or why none."""
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.lmi import running_loop as rl
    from wncs_design.network.stats import region_stats

    gs = read_gains(gains)
    stored = {k: v for k, v in gs.running_loop.items() if isinstance(v, dict)}
    rows = []
    for law in laws or sorted(stored):
        entry = stored.get(law)
        if entry is None:
            rows.append({"law": law, "inside_fraction": None,
                         "message": f"no running_loop/{law} entry (wncs certify {gains} -o "
                                    f"{gains})"})
            continue
        chk = rl.verify_entry(gs, law, entry)
        if not chk.ok:
            rows.append({"law": law, "inside_fraction": None, "message": chk.message})
            continue
        r = region_stats(tr, entry["rtt_min_samples"], entry["rtt_max_samples"], h)
        rows.append({"law": law, "margin": chk.margin, **r})
    if not rows:
        rows.append({"law": None, "inside_fraction": None,
                     "message": f"no running-loop certificate stored (wncs certify {gains} -o "
                                f"{gains})"})
    return rows


@net.command("relay")
@click.option("--listen", required=True,
              help="PORT (on 127.0.0.1) or HOST:PORT clients send to.")
@click.option("--open", "open_", is_flag=True, help="Allow listening beyond loopback.")
@click.option("--upstream", required=True, help="HOST:PORT datagrams are forwarded to.")
@click.option("--trace", "trace", default=None, help="Trace file giving RTT per packet.")
@click.option("--column", default=None, help="Trace column (default: the first).")
@click.option("--netspec", default=None, help="Generate the delays from this network instead.")
@click.option("--node", default=None, help="Node of --netspec (default: the first).")
@seed_option(default=None)
@click.option("--model-duration", type=float, default=600.0, show_default=True,
              help="Seconds of model trace to generate (wraps around after).")
@h_option(default=0.005)
@click.option("--split", type=float, default=1.0, show_default=True,
              help="Share of the RTT applied on the forward path.")
@click.option("--index", type=click.Choice(["count", "time"]), default="time",
              show_default=True, help="Packet index: ordinal per direction, or control step.")
@duration_option("Stop after this many seconds.")
@click.option("--idle", type=float, default=None, help="Stop after this many idle seconds.")
@click.option("--realtime", is_flag=True, help="Try SCHED_FIFO for lower wake-up latency.")
@key_options("the relayed datagrams (bad ones are dropped and counted)")
def relay_cmd(listen: str, open_: bool, upstream: str, trace: str | None, column: str | None,
              netspec: str | None, node: str | None, seed: int | None, model_duration: float,
              h: float, split: float, index: str, duration: float | None, idle: float | None,
              realtime: bool, key_file: str | None, key_env: str | None) -> None:
    """UDP relay that delays/drops datagrams per a trace or a network model (loopback
    stand-in for netem). Prints its counters as JSON when it stops."""
    from wncs_design.errors import InputError
    from wncs_design.network.measure import bind_addr, parse_addr
    from wncs_design.network.relay import Relay

    listen_a = bind_addr(listen, "--listen", open_)
    if (trace is None) == (netspec is None):
        raise InputError("give exactly one of --trace or --netspec")
    if trace is not None:
        tr = _load(trace, h)
        col = column or tr.names[0]
        sched = tr.column(col)
        h = tr.h or h
    else:
        from wncs_design.network.generate import generate
        from wncs_design.network.netspec import load_network

        net_ = load_network(netspec)
        tr = generate(net_, model_duration, h, seed)
        names = [nd.name for nd in net_.nodes]
        if node is not None and node not in names:
            raise InputError(f"--node {node!r} is not in {netspec} (nodes: {names})")
        sched = tr.rtt_ms[:, names.index(node) if node else 0]
    key = load_key_opt(key_file, key_env)
    auth = None
    if key is not None:
        from wncs_design.runtime.auth import PacketAuth

        auth = PacketAuth(key, known=tuple(range(256)))   # the relay checks, never seals
    r = Relay(listen_a, parse_addr(upstream, "--upstream"), sched, h=h,
              split=split, index=index, duration_s=duration, idle_s=idle, auth=auth)
    click.echo(f"relaying {r.addr[0]}:{r.addr[1]} -> {upstream}", err=True)
    sys.stderr.flush()
    try:
        stats = r.run(realtime_prio=realtime)
    except KeyboardInterrupt:
        stats = r.stats.as_dict()
    echo_json(stats)


@net.command("netem")
@click.argument("netspec")
@click.option("--dev", default="eth0", show_default=True, help="Network interface.")
@click.option("--host", "hosts", multiple=True, help="NODE=IP (repeatable).")
@h_option(default=0.005)
@click.option("--schedule", "sched", type=float, default=None,
              help="Also print a replay of this many seconds of generated delay.")
@seed_option(default=None)
def netem_cmd(netspec: str, dev: str, hosts: tuple[str, ...], h: float, sched: float | None,
              seed: int | None) -> None:
    """Print the `tc netem` commands equivalent to NETSPEC (nothing is executed)."""
    from wncs_design.errors import InputError
    from wncs_design.network.netem import commands, schedule

    hm = {}
    for s in hosts:
        name, sep, ip = s.partition("=")
        if not sep or not name or not ip:
            raise InputError(f"--host: expected NODE=IP, got {s!r}")
        hm[name] = ip
    lines = commands(netspec, dev=dev, hosts=hm, h=h)
    if sched:
        lines += schedule(netspec, duration_s=sched, seed=seed, h=h, dev=dev)
    click.echo("\n".join(lines))


COMMANDS = [net]

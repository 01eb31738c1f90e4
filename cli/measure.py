"""``wncs measure``: the leader/follower UDP RTT measurement of Section II-A."""

from __future__ import annotations

import sys

import click

from .options import duration_option, echo_json, h_option, key_options, load_key_opt, output_option


def _auth(key_file: str | None, key_env: str | None, role: str):
    """The endpoint's PacketAuth (leader: sender 255, follower: 0), None without a key."""
    key = load_key_opt(key_file, key_env)
    if key is None:
        return None
    from wncs_design.runtime.auth import CONTROLLER, PacketAuth

    me, peer = (CONTROLLER, 0) if role == "leader" else (0, CONTROLLER)
    return PacketAuth(key, sender=me, known=(peer,))


@click.group("measure")
def measure() -> None:
    """Measure RTT, tau1 and tau2 between two hosts with 12/24-byte UDP packets every h."""


@measure.command("leader")
@click.option("--peer", required=True, help="HOST:PORT of the follower (or of a relay).")
@h_option(default=0.005, help="Period [s].")
@duration_option("Seconds to measure.")
@click.option("--count", type=int, default=None, help="Packets to send (instead of --duration).")
@click.option("--bind", default=None,
              help="Local HOST:PORT (default 127.0.0.1:0; 0.0.0.0:0 with --open).")
@click.option("--open", "open_", is_flag=True,
              help="Allow binding beyond loopback (needed for a peer on another host).")
@click.option("--drain", type=float, default=1.0, show_default=True,
              help="Seconds to wait for late replies after the last send.")
@click.option("--name", default="rtt1", show_default=True, help="Trace column name.")
@output_option("Write the trace (.h5 or .csv).", required=False)
@click.option("--realtime", is_flag=True, help="Try SCHED_FIFO for lower wake-up latency.")
@key_options("the packets")
def leader_cmd(peer: str, h: float, duration: float | None, count: int | None,
               bind: str | None, open_: bool, drain: float, name: str, output: str | None,
               realtime: bool, key_file: str | None, key_env: str | None) -> None:
    """Send, time the replies, write a send-indexed trace (aux: tau1_ms, tau2_ms and their
    Section II-A held views held_rtt_ms, held_tau1_ms, held_tau2_ms) and print counters and
    RTT quantiles as JSON. Delays in samples with eq. (3): `wncs net stats TRACE`."""
    import numpy as np

    from wncs_design.network.measure import Leader, bind_addr, count_for, is_loopback, parse_addr
    from wncs_design.network.traces import to_samples, write_trace

    n = count_for(duration, count, h)
    peer_a = parse_addr(peer, "--peer")
    if bind is None:
        bind = "127.0.0.1:0" if is_loopback(peer_a[0]) or not open_ else "0.0.0.0:0"
    if not open_ and not is_loopback(peer_a[0]):
        from wncs_design.errors import InputError

        raise InputError(f"--peer {peer} is beyond this host: pass --open (binds 0.0.0.0:0) or "
                         "--bind LOCAL_ADDRESS:0 --open")
    ld = Leader(peer_a, h=h, count=n, bind=bind_addr(bind, "--bind", open_),
                drain_s=drain, name=name, auth=_auth(key_file, key_env, "leader"))
    click.echo(f"leader {ld.addr[0]}:{ld.addr[1]} -> {peer}: {n} packets every {h} s",
               err=True)
    tr = ld.run(progress=sys.stderr.isatty(), realtime_prio=realtime)
    if output:
        write_trace(output, tr)
    x = tr.rtt_ms[:, 0]
    ok = np.isfinite(x)
    out = {"output": output, "packets": n, "lost": int((~ok).sum()),
           "counters": tr.meta["counters"], "late_sends": tr.meta["late_sends"],
           "kernel_stamps": tr.meta["kernel_stamps"], "realtime": tr.meta["realtime"]}
    if ok.any():
        q = np.quantile(x[ok], [0.5, 0.9, 0.99])
        out["rtt_ms"] = {"p50": q[0], "p90": q[1], "p99": q[2], "max": float(x[ok].max())}
        out["tau1_ms_p50"] = float(np.nanmedian(tr.aux["tau1_ms"]))
        out["tau2_ms_p50"] = float(np.nanmedian(tr.aux["tau2_ms"]))
        out["max_delay_samples"] = int(to_samples(tr).max())
    echo_json(out)


@measure.command("follower")
@click.option("--listen", required=True,
              help="PORT (on 127.0.0.1) or HOST:PORT to answer on.")
@click.option("--open", "open_", is_flag=True,
              help="Allow listening beyond loopback (e.g. --listen 0.0.0.0:9000).")
@duration_option("Stop after this many seconds.")
@click.option("--idle", type=float, default=5.0, show_default=True,
              help="Stop this many seconds after the last valid packet (0: never).")
@click.option("--realtime", is_flag=True, help="Try SCHED_FIFO for lower wake-up latency.")
@key_options("the packets")
def follower_cmd(listen: str, open_: bool, duration: float | None, idle: float,
                 realtime: bool, key_file: str | None, key_env: str | None) -> None:
    """Answer leader packets; print the counters (malformed, duplicate, reordered) as JSON."""
    from wncs_design.network.measure import Follower, bind_addr

    f = Follower(bind_addr(listen, "--listen", open_), idle_s=idle or None, duration_s=duration,
                 auth=_auth(key_file, key_env, "follower"))
    click.echo(f"follower listening on {f.addr[0]}:{f.addr[1]}", err=True)
    sys.stderr.flush()
    try:
        counters = f.run(realtime_prio=realtime)
    except KeyboardInterrupt:
        counters = f.counters.as_dict()
    echo_json(counters)


COMMANDS = [measure]

"""``tc netem`` commands equivalent (as far as netem can express it) to a network spec.

netem delays and drops on one host's egress. Per node the commands put a netem qdisc on its own
band of a ``prio`` root, selected by the node's destination address, with

- ``delay`` = the normal-state median RTT (the whole RTT on this egress, like the relay's
  split = 1), jitter = median * sigma, ``distribution normal`` (netem has no lognormal);
- ``loss gemodel p r 1-h 1-k`` (Gilbert-Elliott loss): p = P(normal -> congested) per packet
  = h / gap_mean_s, r = P(congested -> normal) = h / mean episode, 1-h = loss_congested,
  1-k = loss_normal (one packet per control period h).

netem cannot modulate the *delay* by the Gilbert-Elliott state; :func:`schedule` prints a
shell loop of ``tc qdisc change`` commands that replays a generated trace's delay (median per
``step_s``) for that. Nothing here runs tc: it only prints.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .netspec import Network, load_network


def _ms(x: float) -> str:
    return f"{x:.3f}ms"


def node_netem_args(params: Any, h: float, doubled: bool = False) -> str:
    """netem arguments for one model node."""
    f = 2.0 if doubled else 1.0
    med = params.rtt_median_ms * f
    jitter = med * params.rtt_sigma
    ep_mean = 0.5 * (params.episode_min_s + params.episode_max_s)
    p = min(1.0, h / params.gap_mean_s) * 100
    r = min(1.0, h / max(ep_mean, h)) * 100
    return (f"delay {_ms(med)} {_ms(jitter)} distribution normal "
            f"loss gemodel {p:.4f}% {r:.4f}% {100 * params.loss_congested:.3f}% "
            f"{100 * params.loss_normal:.3f}%")


def commands(network: Any, *, dev: str = "eth0", hosts: dict[str, str] | None = None,
             h: float = 0.005) -> list[str]:
    """Shell lines (comments start with #) that set up netem for every model node."""
    net: Network = load_network(network)
    hosts = hosts or {}
    n = len(net.nodes)
    lines = [
        f"# wncs net netem: {n} node(s), h = {h} s; run as root on the controller host",
        f"tc qdisc del dev {dev} root 2>/dev/null || true",
        f"tc qdisc add dev {dev} root handle 1: prio bands {3 + n}",
    ]
    for i, nd in enumerate(net.nodes):
        band = 4 + i
        ip = hosts.get(nd.name, f"<{nd.name.upper()}_IP>")
        doubled = net.rtt1_doubled and i == net.sensor1_index()
        if nd.params is None:
            lines.append(f"# node {nd.name}: recorded trace {nd.trace_file}; netem cannot "
                         "replay it statically, use `wncs net netem --schedule` or the relay")
            continue
        lines.append(f"# node {nd.name} ({nd.preset}{', RTT doubled' if doubled else ''}): "
                     f"normal {nd.params.rtt_median_ms * (2 if doubled else 1):.1f} ms; "
                     f"congestion every ~{nd.params.gap_mean_s:.0f} s for "
                     f"{nd.params.episode_min_s:g}-{nd.params.episode_max_s:g} s at "
                     f"{nd.params.cong_lo_ms:g}-{nd.params.cong_hi_ms:g} ms (delay part needs "
                     "--schedule)")
        lines.append(f"tc qdisc add dev {dev} parent 1:{band} handle {band}0: netem "
                     + node_netem_args(nd.params, h, doubled))
        lines.append(f"tc filter add dev {dev} protocol ip parent 1:0 prio 1 u32 match ip dst "
                     f"{ip}/32 flowid 1:{band}")
    return lines


def schedule(network: Any, *, duration_s: float, seed: int | None = None, h: float = 0.005,
             step_s: float = 0.1, dev: str = "eth0") -> list[str]:
    """A shell script replaying a generated trace's delay with ``tc qdisc change`` every
    ``step_s`` (median RTT of each step; jitter and loss as in :func:`commands`)."""
    from .generate import generate

    net = load_network(network)
    tr = generate(net, duration_s, h, seed)
    m = max(1, int(round(step_s / h)))
    lines = [f"# replay of a generated trace: {duration_s} s, seed {tr.meta['seed']}, "
             f"step {step_s} s; run after the commands of `wncs net netem`"]
    nsteps = tr.n // m
    for s in range(nsteps):
        for i, nd in enumerate(net.nodes):
            x = tr.rtt_ms[s * m:(s + 1) * m, i]
            x = x[np.isfinite(x)]
            if x.size == 0 or nd.params is None:
                continue
            band = 4 + i
            med = float(np.median(x))
            p = nd.params
            cong = med > 0.5 * (p.rtt_median_ms + p.cong_lo_ms) * (2 if tr.meta[
                "rtt1_doubled"] and i == net.sensor1_index() else 1)
            jit = p.cong_sd_ms if cong else med * p.rtt_sigma
            loss = p.loss_congested if cong else p.loss_normal
            # `change` replaces the whole netem setup: restate jitter and the state's loss
            lines.append(f"tc qdisc change dev {dev} parent 1:{band} handle {band}0: netem "
                         f"delay {_ms(med)} {_ms(jit)} distribution normal "
                         f"loss random {100 * loss:.3f}%")
        lines.append(f"sleep {step_s}")
    return lines

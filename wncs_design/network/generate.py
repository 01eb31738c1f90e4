"""RTT traces generated from a network spec: every node's Markov-modulated model (or its trace),
on one shared state path when the nodes are correlated."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import SpecError
from .models import node_rtt, state_path
from .netspec import Network, load_network
from .traces import Trace


def generate(network: Any, duration_s: float, h: float = 0.005,
             seed: int | None = None) -> Trace:
    """Generate a ``send``-indexed RTT trace for every node of a network spec.

    Trace nodes (``trace:``) are hold-resampled onto h. With ``correlated`` every model node
    follows the state path (episode timing) drawn from the first model node's switching
    parameters; levels, jitter and losses stay per node. With ``rtt1_doubled`` the Sensor1
    column is doubled (Section V-D: the worst case RTT1 = 2D). Deterministic for a given
    (network, duration, h, seed).

    Parameters
    ----------
    network : Network, SystemSpec, dict, str or PathLike
        Anything :func:`wncs_design.network.netspec.load_network` reads: a Network, a spec, a
        dict of the ``network`` section, a YAML path, or a preset name.
    duration_s : float
        Length of the trace [s].
    h : float
        Control period [s]: the trace's clock, ``t = k h``.
    seed : int, optional
        Overrides the network's seed.

    Returns
    -------
    Trace
        Columns ``rtt1, rtt2, ...`` (node i -> ``rtt{i+1}``) [ms], N = duration_s / h rows;
        ``meta`` with nodes, params, seed, correlated, rtt1_doubled.
    """
    spec = network if isinstance(network, Network) else load_network(network)
    if not (duration_s > 0 and h > 0):
        raise SpecError(f"duration ({duration_s}) and h ({h}) must be positive",
                        field="duration")
    n = int(round(duration_s / h))
    seed = spec.seed if seed is None else seed
    ss = np.random.SeedSequence(seed)
    state_ss, *node_ss = ss.spawn(len(spec.nodes) + 1)
    shared_ep = None
    cols = []
    for i, node in enumerate(spec.nodes):
        rng = np.random.default_rng(node_ss[i])
        if node.params is not None:
            if spec.correlated:
                if shared_ep is None:
                    # the first model node's switching drives every correlated node
                    shared_ep = state_path(node.params, n, h, np.random.default_rng(state_ss))
                ep = shared_ep
            else:
                ep = state_path(node.params, n, h, rng)
            cols.append(node_rtt(node.params, ep, rng))
        else:
            cols.append(node.trace_column(n, h))
    rtt = np.column_stack(cols)
    if spec.rtt1_doubled:
        j = spec.sensor1_index()
        rtt[:, j] = 2.0 * rtt[:, j]
    meta = {
        "indexing": "send",
        "generator": "wncs_design.network.generate.generate",
        "nodes": [nd.name for nd in spec.nodes],
        "models": {nd.name: nd.describe() for nd in spec.nodes},
        "seed": seed,
        "correlated": spec.correlated,
        "rtt1_doubled": spec.rtt1_doubled,
        "duration_s": float(duration_s),
    }
    if spec.path:
        meta["netspec"] = str(spec.path)
    return Trace(h * np.arange(n), rtt, [f"rtt{i + 1}" for i in range(len(spec.nodes))], h,
                 meta)

"""Per-packet delays of the simulated links from an RTT trace (eq. (2)-(3)): the split of each
round trip into the controller-to-actuator and sensor-to-controller hops (the rules are in
:mod:`wncs_design.sim.simulate`'s docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

# ----------------------------------------------------------------------------- delays


@dataclass
class LinkDelays:
    """Per-packet delays in samples by send tick (-1 = lost), one column per network node:
    down (N, nodes): controller -> node (node 0: the command to the plant, others: the poll);
    up (N, nodes): node -> controller (the measurement packet). rtt_ms (N, nodes): the trace
    values they came from (NaN where unknown). The paper's names: ca = down[:, 0],
    sc1 = up[:, 0], cs2 = down[:, 1], sc2 = up[:, 1] (-1 everywhere when there is no node 1)."""

    down: np.ndarray
    up: np.ndarray
    rtt_ms: np.ndarray
    split2: str = "uplink"

    def __post_init__(self) -> None:
        self.down = np.asarray(self.down, dtype=np.int64).reshape(len(self.down), -1)
        self.up = np.asarray(self.up, dtype=np.int64).reshape(self.down.shape)

    @property
    def n(self) -> int:
        return len(self.down)

    @property
    def nnodes(self) -> int:
        return self.down.shape[1]

    def _col(self, a: np.ndarray, i: int) -> np.ndarray:
        return a[:, i] if i < a.shape[1] else np.full(len(a), -1, dtype=np.int64)

    ca = property(lambda self: self._col(self.down, 0))
    sc1 = property(lambda self: self._col(self.up, 0))
    cs2 = property(lambda self: self._col(self.down, 1))
    sc2 = property(lambda self: self._col(self.up, 1))

    @classmethod
    def constant(cls, n: int, ca: int, sc1: int, cs2: int = 0, sc2: int | None = None,
                 nnodes: int = 2) -> LinkDelays:
        """Constant delays: node 0 (ca, sc1), every other node (cs2, sc2 (default sc1))."""
        sc2 = sc1 if sc2 is None else sc2
        down = np.array([ca] + [cs2] * (nnodes - 1), dtype=np.int64)
        up = np.array([sc1] + [sc2] * (nnodes - 1), dtype=np.int64)
        return cls(np.tile(down, (n, 1)), np.tile(up, (n, 1)), np.full((n, nnodes), np.nan))

    @classmethod
    def from_round_trips(cls, Q: np.ndarray, split2: str = "uplink",
                         rtt_ms: np.ndarray | None = None) -> LinkDelays:
        """Round trips in samples (N, nodes) per send tick (NaN = lost) -> one-way delays:
        node 0 split d_ca = floor(q/2) down, q - d_ca up (RTT1 = 2D, Section V-D); the other
        nodes by ``split2``: "uplink" (the whole RTT on the measurement) or "half" (as node 0)."""
        if split2 not in ("uplink", "half"):
            raise InputError(f"split2 must be 'uplink' or 'half', got {split2!r}")
        Q = np.asarray(Q, dtype=float)
        Q = Q.reshape(len(Q), -1)
        lost = ~np.isfinite(Q)
        a = np.where(lost, 0, Q).astype(np.int64)
        down = a // 2
        if split2 == "uplink":
            down[:, 1:] = 0
        up = a - down
        down[lost] = -1
        up[lost] = -1
        if rtt_ms is None:
            rtt_ms = np.full(Q.shape, np.nan)
        return cls(down, up, np.asarray(rtt_ms, dtype=float), split2)

    @classmethod
    def from_samples(cls, q1: np.ndarray, q2: np.ndarray, split2: str = "uplink",
                     rtt_ms: np.ndarray | None = None) -> LinkDelays:
        """Two nodes' round trips in samples per send tick (NaN = lost) -> one-way delays."""
        return cls.from_round_trips(np.column_stack([np.asarray(q1, float),
                                                     np.asarray(q2, float)]), split2, rtt_ms)

    @classmethod
    def from_trace(cls, trace: Any, h: float, split2: str = "uplink",
                   n: int | None = None, nnodes: int = 2) -> LinkDelays:
        """From a Trace (``wncs_design.network.traces``) on the h clock, one column per node
        (rtt1 = node 0's link, rtt2 = node 1's, ...); a trace with fewer columns than nodes
        repeats its last column. Tiled (repeated) when shorter than n ticks."""
        from ..network.traces import quantize

        if trace.h is not None and abs(trace.h - h) > 1e-9:
            from ..network.traces import resample_trace

            trace = resample_trace(trace, h)
        r = np.asarray(trace.rtt_ms, dtype=float)
        if r.ndim == 1:
            r = r[:, None]
        if r.shape[1] < nnodes:
            r = np.column_stack([r] + [r[:, -1]] * (nnodes - r.shape[1]))
        r = r[:, :nnodes]
        if n is not None and len(r) < n:
            r = np.tile(r, (int(math.ceil(n / len(r))), 1))
        if n is not None:
            r = r[:n]
        return cls.from_round_trips(quantize(r, h), split2, r)

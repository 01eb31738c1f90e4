"""A UDP relay that delays and drops datagrams per an RTT trace: a portable stand-in for netem.

Topology: clients send to ``listen``; the relay forwards each datagram to ``upstream`` after the
*forward* delay; datagrams coming back from upstream go to the most recent client after the
*reverse* delay. For packet index k the trace's RTT ``r_k`` [ms] is split as
``split * r_k`` forward and ``(1 - split) * r_k`` back (default split = 1: the whole RTT on the
forward path, so a round trip through the relay takes ``r_k`` plus the loopback time). A NaN
RTT drops the forward datagram.

Index k of a datagram: ``count`` mode: its ordinal in its direction (0, 1, 2, ...);
``time`` mode: ``round((t_arrival - t_first) / h)`` on the relay's clock (the control step, for
a client that sends once per h). Past the trace's end the index wraps around.

Bounded: at most ``max_pending`` datagrams wait in the delay heap (more are dropped, counted
``overflow``) and ``max_log`` log rows are kept (more are counted ``log_dropped``). The client
is the configured ``client`` address or else the first sender; datagrams from any other sender
are dropped (``foreign``), and only the upstream's exact address (host and port) may answer.

Authenticated path (``auth``, a :class:`wncs_design.runtime.auth.PacketAuth` with the shared
key; ``wncs net relay --key-file/--key-env``): the relay checks the tag, sender and sequence
number of every datagram in both directions and drops (counts in ``auth``) the bad ones; it
forwards the authenticated datagram unchanged (the endpoints verify it again).

Fault injection (``faults``: {kind: [(k0, k1), ...]}, packet index ranges, both directions;
counted in ``faults``): ``loss`` drops, ``duplicate`` sends twice (the copy h/2 later),
``reorder`` holds the datagram 2 h longer (it arrives after later ones), ``replay`` also sends
the datagram seen 8 indexes earlier in that direction, ``forge`` also sends a copy with one byte
of its payload altered (a forgery: only a key detects it).
"""

from __future__ import annotations

import heapq
import math
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ._udp import ServeLoop, drain, enable_timestamps, wait_until
from .traces import Trace


@dataclass
class RelayStats:
    forwarded: int = 0
    returned: int = 0
    dropped: int = 0
    late_max_ms: float = 0.0
    late_over_1ms: int = 0
    overflow: int = 0
    foreign: int = 0
    log_dropped: int = 0
    faults: dict[str, int] = field(default_factory=dict)
    auth: Any = None
    log: list[tuple[str, int, float, float]] = field(default_factory=list)
    max_log: int = 1_000_000

    def record(self, row: tuple[str, int, float, float]) -> None:
        if len(self.log) < self.max_log:
            self.log.append(row)
        else:
            self.log_dropped += 1

    def as_dict(self) -> dict[str, Any]:
        return {"forwarded": self.forwarded, "returned": self.returned,
                "dropped": self.dropped, "late_max_ms": self.late_max_ms,
                "late_over_1ms": self.late_over_1ms, "overflow": self.overflow,
                "foreign": self.foreign, "log_dropped": self.log_dropped,
                "faults": dict(self.faults),
                "auth": None if self.auth is None else dict(self.auth.counts)}


#: the fault kinds a relay can inject (see the module docstring)
FAULTS = ("loss", "duplicate", "reorder", "replay", "forge")


class Relay(ServeLoop):
    """Delay/drop relay. ``schedule_ms``: (N,) RTT per packet index [ms] (NaN = drop)."""

    def __init__(self, listen: tuple[str, int], upstream: tuple[str, int],
                 schedule_ms: np.ndarray, *, h: float = 0.005, split: float = 1.0,
                 index: str = "count", keep_log: bool = False,
                 duration_s: float | None = None, idle_s: float | None = None,
                 spin_s: float = 0.0, client: tuple[str, int] | None = None,
                 max_pending: int = 65536, max_log: int = 1_000_000, auth: Any = None,
                 faults: dict[str, list[tuple[int, int]]] | None = None) -> None:
        if index not in ("count", "time"):
            raise InputError(f"index must be 'count' or 'time', got {index!r}")
        if not 0.0 <= split <= 1.0:
            raise InputError(f"split must be in [0, 1], got {split}")
        x = np.asarray(schedule_ms, dtype=float).reshape(-1)
        if x.size == 0:
            raise InputError("empty delay schedule")
        self.schedule, self.h, self.split, self.index = x, h, split, index
        self.upstream = upstream
        try:
            self._up_addr = (socket.gethostbyname(upstream[0]), int(upstream[1]))
            self._client = (None if client is None
                            else (socket.gethostbyname(client[0]), int(client[1])))
        except OSError as e:
            raise InputError(f"cannot resolve {upstream[0]!r} or {client!r}: {e}") from None
        self._active = False              # a client datagram has arrived
        self.max_pending = int(max_pending)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(listen)
            self.up.bind((listen[0], 0))
        except OSError as e:
            self.close()
            raise InputError(f"cannot bind UDP {listen[0]}:{listen[1]}: {e.strerror}") from None
        for s in (self.sock, self.up):
            s.setblocking(False)
            enable_timestamps(s)
        self.addr = self.sock.getsockname()
        self.stats = RelayStats(max_log=int(max_log), auth=auth)
        self.auth = auth
        self.faults = {}
        for kind, ranges in (faults or {}).items():
            if kind not in FAULTS:
                raise InputError(f"fault kind must be one of {', '.join(FAULTS)}, got {kind!r}")
            self.faults[kind] = [(int(a), int(b)) for a, b in ranges]
            self.stats.faults[kind] = 0
        self._past = {"fwd": deque(maxlen=8), "rev": deque(maxlen=8)}
        self.keep_log = keep_log
        self.spin_ns = int(spin_s * 1e9)
        self.duration_s, self.idle_s = duration_s, idle_s
        self._heap: list[tuple[int, int, int, bytes, Any]] = []
        self._seq = 0
        self._n = {"fwd": 0, "rev": 0}
        self._t_first: int | None = None
        self._stop = False

    @classmethod
    def from_trace(cls, listen: tuple[str, int], upstream: tuple[str, int], trace: Trace,
                   column: str | None = None, **kw: Any) -> Relay:
        """A relay replaying ``trace``'s column (default: the first) on the trace's clock."""
        col = column or trace.names[0]
        h = kw.pop("h", None) or trace.h or 0.005
        return cls(listen, upstream, trace.column(col), h=h, **kw)

    def close(self) -> None:
        for s in (self.sock, self.up):
            try:
                s.close()
            except OSError:
                pass

    def _index(self, direction: str, t_ns: int) -> int:
        if self.index == "count":
            k = self._n[direction]
            self._n[direction] += 1
            return k
        if self._t_first is None:
            self._t_first = t_ns
        return int(math.floor((t_ns - self._t_first) / (self.h * 1e9) + 0.5))

    def _fault(self, kind: str, k: int) -> bool:
        for a, b in self.faults.get(kind, ()):
            if a <= k < b:
                self.stats.faults[kind] += 1
                return True
        return False

    def _push(self, direction: str, data: bytes, t_ns: int) -> None:
        k = self._index(direction, t_ns)
        if self.faults:
            past = self._past[direction]
            old = past[0] if len(past) == past.maxlen else None
            past.append(data)
            if self._fault("loss", k):
                return
            if self._fault("duplicate", k):
                self._queue(direction, k, data, t_ns + int(self.h * 5e8))
            if self._fault("reorder", k):
                t_ns += int(2 * self.h * 1e9)
            if old is not None and self._fault("replay", k):
                self._queue(direction, k, old, t_ns)
            if self._fault("forge", k):
                forged = bytearray(data)
                forged[min(len(forged) - 1, 5)] ^= 0x40
                self._queue(direction, k, bytes(forged), t_ns)
        self._queue(direction, k, data, t_ns)

    def _queue(self, direction: str, k: int, data: bytes, t_ns: int) -> None:
        r = self.schedule[k % self.schedule.size]
        if direction == "fwd":
            if not np.isfinite(r):
                self.stats.dropped += 1
                if self.keep_log:
                    self.stats.record((direction, k, math.nan, 0.0))
                return
            delay = self.split * r
            target = self.upstream
        else:
            if self._client is None:
                return
            delay = (1.0 - self.split) * (r if np.isfinite(r) else 0.0)
            target = self._client
        if len(self._heap) >= self.max_pending:
            self.stats.overflow += 1
            return
        due = t_ns + int(delay * 1e6)
        heapq.heappush(self._heap, (due, self._seq, k, data, (direction, target, delay)))
        self._seq += 1

    def _flush(self) -> None:
        now = time.time_ns()
        while self._heap and self._heap[0][0] <= now:
            due, _, k, data, (direction, target, delay) = heapq.heappop(self._heap)
            sock = self.up if direction == "fwd" else self.sock
            try:
                sock.sendto(data, target)
            except OSError:
                pass
            late = (time.time_ns() - due) / 1e6
            self.stats.late_max_ms = max(self.stats.late_max_ms, late)
            if late > 1.0:
                self.stats.late_over_1ms += 1
            if direction == "fwd":
                self.stats.forwarded += 1
            else:
                self.stats.returned += 1
            if self.keep_log:
                self.stats.record((direction, k, delay, late))
            now = time.time_ns()

    def _forward(self, data: bytes, addr: Any, t_ns: int) -> None:
        if self.auth is not None and self.auth.open(data, tuple(addr[:2])) is None:
            return
        if self._client is None:
            self._client = addr[:2]        # the first sender is the client from now on
        elif tuple(addr[:2]) != self._client:
            self.stats.foreign += 1
            return
        self._active = True
        self._push("fwd", data, t_ns)

    def _reverse(self, data: bytes, addr: Any, t_ns: int) -> None:
        if tuple(addr[:2]) == self._up_addr:   # only the upstream peer may answer
            if self.auth is None or self.auth.open(data, tuple(addr[:2])) is not None:
                self._push("rev", data, t_ns)
        else:
            self.stats.foreign += 1

    # ServeLoop: stop(), run(realtime_prio) -> stats; close() is above
    def _serve_once(self) -> bool:
        due = self._heap[0][0] if self._heap else time.time_ns() + 50_000_000
        r = wait_until(due, [self.sock, self.up], self.spin_ns)
        if self.sock in r:
            drain(self.sock, self._forward)
        if self.up in r:
            drain(self.up, self._reverse)
        self._flush()
        return bool(r)

    def _idle_armed(self) -> bool:
        return self._active and not self._heap   # nothing left to deliver

    def _result(self) -> dict[str, Any]:
        return self.stats.as_dict()

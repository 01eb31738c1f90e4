"""The leader/follower UDP RTT measurement of Section II-A on real sockets.

The leader sends a 24-byte packet (clock readout, counter, padding; :mod:`.packets`) every h;
the follower answers each with a 24-byte packet (the leader's first 12 bytes, its receive time
and its own counter): never more bytes than it received. The leader takes replies only from its
peer's address (others counted ``foreign``); the follower remembers the last ``window``
counters (duplicate detection in a sliding window, bounded memory). Listening sockets bind
127.0.0.1 unless asked otherwise (:func:`bind_addr`, the CLI's ``--open``).
Per leader packet k the leader records

- ``rtt_ms[k]``: its receive time (the kernel's stamp, SO_TIMESTAMPNS) minus its send time,
  NaN if no reply came;
- ``tau1_ms[k]``: follower receive time - leader send time (wall clocks; needs synchronised
  clocks between hosts, exact on one host);
- ``tau2_ms[k]``: leader receive time - follower time in the reply (wall clocks);
- ``held_rtt_ms[j]`` (and ``held_tau1_ms``, ``held_tau2_ms``): the Section II-A per-interval
  view: the freshest reply received in interval j, or the preceding one when none arrived
  ("we used the preceding packet").

The delays in samples with the rule of eq. (3) follow from :func:`.traces.to_samples` on the
send-indexed result. Every datagram is validated; malformed (length, magic, checksum),
duplicate, reordered and unknown-counter packets are counted, never fatal.

With a shared key (``auth``: a :class:`wncs_design.runtime.auth.PacketAuth`; CLI ``--key-file`` /
``--key-env``) every datagram carries the sender id (leader 255, follower 0), a sequence number
and a truncated HMAC-SHA256 tag (24 -> 37 bytes, request and reply alike: still no
amplification); a datagram with a bad tag, an unknown sender, a replayed sequence number or from
another address than its sender's first is dropped before decoding and counted in ``auth``.
"""

from __future__ import annotations

import ipaddress
import math
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ._udp import ServeLoop, drain, enable_timestamps, realtime, wait_until
from .packets import PacketError, decode_reply, decode_request, encode_reply, encode_request, us_diff, wire_us
from .traces import Trace


def parse_addr(s: str, what: str = "address") -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); InputError naming ``what`` otherwise."""
    host, sep, port = s.rpartition(":")
    if not sep or not host:
        raise InputError(f"{what}: expected HOST:PORT, got {s!r}")
    try:
        p = int(port)
    except ValueError:
        raise InputError(f"{what}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise InputError(f"{what}: port {p} is out of range 0-65535")
    return host.strip("[]"), p


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) resolves to a loopback address."""
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def bind_addr(s: str, what: str, open_: bool = False) -> tuple[str, int]:
    """A local address to bind: ``PORT`` (127.0.0.1) or ``HOST:PORT``. A host beyond loopback
    (0.0.0.0, an interface's address) needs ``open_`` (the CLI's ``--open``), else InputError."""
    if s.strip().isdigit():
        s = f"127.0.0.1:{s.strip()}"
    host, port = parse_addr(s, what)
    if not open_ and not is_loopback(host):
        raise InputError(f"{what} {host}:{port} listens beyond this host; pass --open to allow "
                         f"it (default: 127.0.0.1)")
    return host, port


def _udp(bind: tuple[str, int]) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(bind)
    except OSError as e:
        s.close()
        raise InputError(f"cannot bind UDP {bind[0]}:{bind[1]}: {e.strerror}") from None
    s.setblocking(False)
    return s


@dataclass
class Counters:
    """Packet bookkeeping of one endpoint."""

    received: int = 0
    valid: int = 0
    malformed: int = 0
    malformed_by_reason: dict[str, int] = field(default_factory=dict)
    duplicate: int = 0
    reordered: int = 0
    unknown: int = 0
    foreign: int = 0
    sent: int = 0
    auth: Any = None          # the PacketAuth of this endpoint, if any

    def open(self, data: bytes, addr: Any) -> bytes | None:
        """``data`` itself without a key, else its authenticated inner packet or None."""
        return data if self.auth is None else self.auth.open(data, tuple(addr[:2]))

    def bad(self, reason: str) -> None:
        self.malformed += 1
        self.malformed_by_reason[reason] = self.malformed_by_reason.get(reason, 0) + 1

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "valid": self.valid, "malformed": self.malformed,
                "malformed_by_reason": dict(self.malformed_by_reason),
                "duplicate": self.duplicate, "reordered": self.reordered,
                "unknown": self.unknown, "foreign": self.foreign, "sent": self.sent,
                "auth": None if self.auth is None else dict(self.auth.counts)}


class Follower(ServeLoop):
    """Answers leader packets on ``listen``. Stops on :meth:`stop`, after ``duration_s``, or
    ``idle_s`` after the last valid packet (once one has arrived). Duplicates are detected
    among the last ``window`` distinct counters."""

    def __init__(self, listen: tuple[str, int] = ("127.0.0.1", 0), *,
                 idle_s: float | None = 5.0, duration_s: float | None = None,
                 window: int = 4096, auth: Any = None) -> None:
        self.sock = _udp(listen)
        enable_timestamps(self.sock)
        self.addr = self.sock.getsockname()
        self.idle_s, self.duration_s = idle_s, duration_s
        self.counters = Counters(auth=auth)
        self.window = int(window)
        self._seen: set[int] = set()
        self._order: deque[int] = deque()
        self._max_counter = -1
        self._stop = False

    def handle(self, data: bytes, addr: Any, t_ns: int | None = None) -> None:
        """Validate one datagram (arrived at ``t_ns``, realtime) and answer a leader packet."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        c = self.counters
        c.received += 1
        data = c.open(data, addr)
        if data is None:
            return
        try:
            req = decode_request(data)
        except PacketError as e:
            c.bad(e.reason)
            return
        c.valid += 1
        if req.counter in self._seen:
            c.duplicate += 1
        else:
            self._seen.add(req.counter)
            self._order.append(req.counter)
            if len(self._order) > self.window:
                self._seen.discard(self._order.popleft())
            if req.counter < self._max_counter:
                c.reordered += 1
            self._max_counter = max(self._max_counter, req.counter)
        reply = encode_reply(req.raw, c.sent, wire_us(t_ns))
        if c.auth is not None:
            reply = c.auth.seal(reply)
        elif len(reply) > len(data):   # never more bytes than received (cannot happen: REQ_LEN)
            return
        try:
            self.sock.sendto(reply, addr)
            c.sent += 1
        except OSError:
            pass  # the leader went away: keep counting

    # ServeLoop: stop(), run(realtime_prio) -> counters
    def _serve_once(self) -> bool:
        r, _, _ = select.select([self.sock], [], [], 0.05)
        return bool(r) and drain(self.sock, self.handle, 2048) > 0

    def _idle_armed(self) -> bool:
        return self.counters.valid > 0   # the idle timeout runs from the first valid packet

    def close(self) -> None:
        self.sock.close()

    def _result(self) -> dict[str, Any]:
        return self.counters.as_dict()


class Leader:
    """Sends ``count`` packets every ``h`` s to ``peer`` and times the replies."""

    def __init__(self, peer: tuple[str, int], *, h: float = 0.005, count: int = 1000,
                 bind: tuple[str, int] = ("127.0.0.1", 0), drain_s: float = 1.0,
                 name: str = "rtt1", auth: Any = None) -> None:
        if not (h > 0 and count > 0):
            raise InputError(f"h ({h}) and count ({count}) must be positive")
        self.peer, self.h, self.count, self.drain_s, self.name = peer, h, count, drain_s, name
        self.sock = _udp(bind)
        try:
            self._peer_addr = (socket.gethostbyname(peer[0]), int(peer[1]))
        except OSError as e:
            self.sock.close()
            raise InputError(f"cannot resolve peer {peer[0]!r}: {e}") from None
        self.kernel_stamps = enable_timestamps(self.sock)
        self.addr = self.sock.getsockname()
        self.counters = Counters(auth=auth)
        n = count
        self.send_ns = np.full(n, np.nan)
        self.rtt_ms = np.full(n, np.nan)
        self.tau1_ms = np.full(n, np.nan)
        self.tau2_ms = np.full(n, np.nan)
        self.recv_slot = np.full(n, -1, dtype=np.int64)
        self._max_counter = -1
        self._t0 = 0
        self.late_sends = 0

    def _on_reply(self, data: bytes, t_wall: int) -> None:
        c = self.counters
        c.received += 1
        try:
            rep = decode_reply(data)
        except PacketError as e:
            c.bad(e.reason)
            return
        k = rep.counter
        if k >= self.count or not np.isfinite(self.send_ns[k]):
            c.unknown += 1
            return
        c.valid += 1
        if np.isfinite(self.rtt_ms[k]):
            c.duplicate += 1
            return
        if k < self._max_counter:
            c.reordered += 1
        self._max_counter = max(self._max_counter, k)
        self.rtt_ms[k] = (t_wall - self.send_ns[k]) / 1e6
        self.tau1_ms[k] = us_diff(rep.f_recv_us, rep.t_leader_us) / 1000.0
        self.tau2_ms[k] = us_diff(wire_us(t_wall), rep.f_recv_us) / 1000.0
        self.recv_slot[k] = int((t_wall - self._t0) // int(self.h * 1e9))

    def _on_datagram(self, data: bytes, addr, t_ns: int) -> None:
        if tuple(addr[:2]) != self._peer_addr:   # only the configured peer may answer
            self.counters.foreign += 1
            return
        data = self.counters.open(data, addr)
        if data is not None:
            self._on_reply(data, t_ns)

    def _drain(self) -> None:
        drain(self.sock, self._on_datagram, 2048)

    def _wait(self, due_ns: int) -> None:
        while wait_until(due_ns, [self.sock]):
            self._drain()

    def run(self, progress: bool = False, realtime_prio: bool = False) -> Trace:
        """Measure; returns a send-indexed Trace (one column) with tau1/tau2/held RTT in aux.
        ``realtime_prio`` tries SCHED_FIFO for this thread (see ``_udp.realtime``)."""
        with realtime(realtime_prio) as rt:
            self.realtime = rt.active
            return self._run(progress)

    def _run(self, progress: bool) -> Trace:
        h_ns = int(round(self.h * 1e9))
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.count, desc="measure", unit="pkt", leave=False)
        self._t0 = time.time_ns() + 2 * h_ns
        start_wall = self._t0 / 1e9
        try:
            for k in range(self.count):
                due = self._t0 + k * h_ns
                self._wait(due)
                t_ns = time.time_ns()
                if t_ns - due > h_ns // 2:
                    self.late_sends += 1
                self.send_ns[k] = t_ns
                try:
                    req = encode_request(k, wire_us(t_ns))
                    if self.counters.auth is not None:
                        req = self.counters.auth.seal(req)
                    self.sock.sendto(req, self.peer)
                    self.counters.sent += 1
                except OSError:
                    pass
                if bar is not None and k % 200 == 0:
                    bar.update(min(200, self.count - bar.n))
            end = time.time_ns() + int(self.drain_s * 1e9)
            while time.time_ns() < end and np.isnan(self.rtt_ms).any():
                self._wait(min(end, time.time_ns() + 20_000_000))
                self._drain()
        finally:
            self.sock.close()
            if bar is not None:
                bar.close()
        return self._trace(start_wall)

    def held_rtt(self, values: np.ndarray | None = None) -> np.ndarray:
        """Section II-A per-interval RTT: of the replies received in interval j the freshest
        one's RTT (even if older than one received before: the paper's measured view; the
        controller's freshest-packet view is ``to_samples``), else the preceding interval's
        value (NaN before the first reply). ``values`` (default the RTTs) may be tau1/tau2,
        held the same way. (count,)."""
        values = self.rtt_ms if values is None else values
        n = self.count
        best = np.full(n, -1, dtype=np.int64)
        ok = np.flatnonzero((self.recv_slot >= 0) & (self.recv_slot < n))
        np.maximum.at(best, self.recv_slot[ok], ok)  # freshest packet per receive interval
        slot = np.where(best >= 0, np.arange(n), -1)
        slot = np.maximum.accumulate(slot)  # last interval that received something
        out = np.full(n, np.nan)
        has = slot >= 0
        out[has] = values[best[slot[has]]]
        return out

    def _trace(self, start_wall: float) -> Trace:
        n = self.count
        meta = {
            "indexing": "send", "source": "wncs measure leader",
            "peer": f"{self.peer[0]}:{self.peer[1]}", "start_unix_s": start_wall,
            "counters": self.counters.as_dict(), "late_sends": self.late_sends,
            "lost": int(np.isnan(self.rtt_ms).sum()), "kernel_stamps": self.kernel_stamps,
            "realtime": bool(getattr(self, "realtime", False)),
        }
        return Trace(self.h * np.arange(n), self.rtt_ms.copy()[:, None], [self.name], self.h,
                     meta, {"tau1_ms": self.tau1_ms.copy(), "tau2_ms": self.tau2_ms.copy(),
                            "held_rtt_ms": self.held_rtt(),
                            "held_tau1_ms": self.held_rtt(self.tau1_ms),
                            "held_tau2_ms": self.held_rtt(self.tau2_ms)})


def count_for(duration_s: float | None, count: int | None, h: float) -> int:
    """Number of packets from --duration or --count."""
    if count is not None:
        return int(count)
    if duration_s is None:
        raise InputError("give --duration or --count")
    return max(1, int(math.floor(duration_s / h + 1e-9)))

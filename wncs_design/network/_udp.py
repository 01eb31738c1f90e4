"""Small UDP helpers shared by measure and relay: kernel receive timestamps, precise waits, and
the serve loop of the UDP servers (``ServeLoop``)."""

from __future__ import annotations

import select
import socket
import struct
import sys
import time

_TS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_ANC = socket.CMSG_SPACE(16) if hasattr(socket, "CMSG_SPACE") else 0


def enable_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each received datagram (CLOCK_REALTIME, ns); False if unsupported."""
    if _TS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _TS, 1)
        return True
    except OSError:
        return False


def recv_stamped(sock: socket.socket, size: int = 65536) -> tuple[bytes, object, int]:
    """(data, addr, arrival time [ns, realtime]): the kernel's stamp when available, else now.
    Raises BlockingIOError when nothing is queued."""
    if _TS is not None and _ANC:
        data, anc, _flags, addr = sock.recvmsg(size, _ANC)
        for level, typ, cdata in anc:
            if level == socket.SOL_SOCKET and typ == _TS and len(cdata) >= 16:
                sec, nsec = struct.unpack("qq", cdata[:16])
                return data, addr, sec * 1_000_000_000 + nsec
        return data, addr, time.time_ns()
    data, addr = sock.recvfrom(size)
    return data, addr, time.time_ns()


#: datagrams one ``drain`` call reads at most: a flood cannot livelock the caller's loop
DRAIN_LIMIT = 256


def drain(sock: socket.socket, on_datagram, size: int = 65536, limit: int = DRAIN_LIMIT) -> int:
    """Read up to ``limit`` queued datagrams of a non-blocking socket, calling
    ``on_datagram(data, addr, t_ns)`` (kernel receive time, ns); returns how many. Stops at an
    empty queue, after ``limit`` datagrams (the rest wait for the next call) or at a socket
    error (e.g. ICMP port unreachable from an earlier send: the peer is not there yet)."""
    n = 0
    while n < limit:
        try:
            data, addr, t_ns = recv_stamped(sock, size)
        except OSError:   # BlockingIOError (empty), InterruptedError, ICMP errors
            return n
        on_datagram(data, addr, t_ns)
        n += 1
    return n


def wait_until(due_ns: int, socks: list[socket.socket], spin_ns: int = 0) -> list:
    """Block in select until ``spin_ns`` before ``due_ns`` (realtime) or until a socket is
    readable; the last ``spin_ns`` are spun so that a late wake-up of the scheduler is absorbed.
    Returns the readable sockets (empty when the due time was reached)."""
    while True:
        now = time.time_ns()
        left = due_ns - now
        if left <= 0:
            return []
        if left > spin_ns:
            r, _, _ = select.select(socks, [], [], (left - spin_ns) / 1e9)
            if r:
                return r
            continue
        r, _, _ = select.select(socks, [], [], 0)
        if r:
            return r


class realtime:
    """Context manager: run the calling thread under SCHED_FIFO (priority 10) when the OS allows
    it, to keep wake-up latency well under 1 ms on a loaded host; restores the old policy. The
    loops that use it block in select and spin at most the last ``spin_ns`` (0.1 ms in `wncs
    hil`) before a due time, so they cannot starve the host. ``.active`` says whether it took
    effect."""

    def __init__(self, enabled: bool = True, priority: int = 10) -> None:
        self.enabled, self.priority, self.active = enabled, priority, False
        self._old: tuple[int, int] | None = None

    def __enter__(self) -> realtime:
        import os

        if not self.enabled or not hasattr(os, "sched_setscheduler"):
            return self
        try:
            self._old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            self.active = True
        except (OSError, AttributeError):
            self.active = False
        return self

    def __exit__(self, *exc: object) -> None:
        import os

        if self.active and self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], os.sched_param(self._old[1]))
            except OSError:
                pass


class ServeLoop:
    """The serve loop shared by the UDP servers (``measure.Follower``, ``relay.Relay``).

    A subclass sets ``duration_s`` and ``idle_s`` (None: no limit) and implements
    ``_serve_once()`` (wait a little, handle what arrived; True when something did),
    ``_idle_armed()`` (may the idle timeout stop it now), ``close()`` and ``_result()``.
    ``run`` serves until :meth:`stop`, ``duration_s`` or ``idle_s`` without traffic, then closes
    the sockets and returns ``_result()``.
    """

    duration_s: float | None = None
    idle_s: float | None = None
    _stop: bool = False

    def stop(self) -> None:
        self._stop = True

    def run(self, realtime_prio: bool = False) -> dict:
        """Serve until stopped; ``realtime_prio`` tries SCHED_FIFO (see :class:`realtime`)."""
        with realtime(realtime_prio) as rt:
            self.realtime = rt.active
            start = last = time.monotonic()
            try:
                while not self._stop:
                    now = time.monotonic()
                    if self.duration_s is not None and now - start >= self.duration_s:
                        break
                    if (self.idle_s is not None and self._idle_armed()
                            and now - last >= self.idle_s):
                        break
                    if self._serve_once():
                        last = time.monotonic()
            finally:
                self.close()
            return self._result()

    def _serve_once(self) -> bool:
        raise NotImplementedError

    def _idle_armed(self) -> bool:
        return True

    def close(self) -> None:
        raise NotImplementedError

    def _result(self) -> dict:
        raise NotImplementedError


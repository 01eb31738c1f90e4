"""The node processes of ``wncs hil`` (:mod:`.hil`): the plant with the actuator node (node 0),
the other sensor nodes, the trace-driven relays, and their shared UDP, log and framing helpers.

Framing (the runtime's 'U' and 'Y' packets of ``runtime.packets``, unchanged): a command for m
inputs is m command packets back to back in one datagram (the same ts; 9 m bytes); a node
measuring several outputs sends its rows' measurement packets back to back in one datagram
(the same node, ts and sample; 14 bytes per row, in the order of the node's rows). With one
input and one row per node (the paper's layout) these are the plain 9- and 14-byte packets.
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any

import numpy as np

HOST = "127.0.0.1"
# SCHED_FIFO priorities (where the OS allows them): the controller, whose timing is what the
# command measures, above the plant and sensor nodes (which sample on the tick), above the
# relays (whose own lateness is logged and only adds network delay).
PRIO_CONTROLLER, PRIO_NODE = 30, 20
#: sender id of the wired plant -> sensor-node datagrams (not on a network link)
WIRED = 9
#: a restarted sender's sequence numbers resume at SEQ_PER_TICK * k (each sends fewer per tick)
SEQ_PER_TICK = 8
_CMD_LEN, _MEAS_LEN = 9, 14


# ----------------------------------------------------------------------------- framing


def encode_command(ts: int, u: Any) -> bytes:
    """(m,) command -> m 'U' packets back to back (one datagram)."""
    from ..runtime import packets

    return b"".join(packets.encode_command(ts, float(v)) for v in np.atleast_1d(u))


def decode_command(data: bytes, m: int) -> tuple[int, np.ndarray]:
    """-> (ts, u (m,)); DataError unless m 'U' packets with one ts."""
    from ..errors import DataError
    from ..runtime import packets

    if len(data) != _CMD_LEN * m:
        raise DataError(f"command datagram: expected {m} packets of {_CMD_LEN} bytes, got "
                        f"{len(data)} bytes", field="packet")
    parts = [packets.decode_command(data[i:i + _CMD_LEN]) for i in range(0, len(data), _CMD_LEN)]
    if any(ts != parts[0][0] for ts, _ in parts):
        raise DataError("command datagram: packets with different ts", field="packet")
    return parts[0][0], np.array([u for _, u in parts])


def encode_measurement(node: int, ts: int, values: Any, sample: int | None) -> bytes:
    """A node's rows -> their 'Y' packets back to back (one datagram)."""
    from ..runtime import packets

    return b"".join(packets.encode_measurement(node, ts, float(v), sample)
                    for v in np.atleast_1d(values))


def decode_measurement(data: bytes, rows: int | None = None) -> Any:
    """-> Arrival(node, ts, value, sample): value a float for one row, else a list of ``rows``
    floats (``rows`` None: as many as the datagram holds). DataError on anything else."""
    from ..errors import DataError
    from ..runtime import packets

    if len(data) % _MEAS_LEN or not data or (rows is not None and len(data) != _MEAS_LEN * rows):
        raise DataError(f"measurement datagram: expected {rows or 'k'} packets of {_MEAS_LEN} "
                        f"bytes, got {len(data)} bytes", field="packet")
    if len(data) == _MEAS_LEN:
        return packets.decode_measurement(data)
    parts = [packets.decode_measurement(data[i:i + _MEAS_LEN])
             for i in range(0, len(data), _MEAS_LEN)]
    a = parts[0]
    if any((p.node, p.ts, p.sample) != (a.node, a.ts, a.sample) for p in parts):
        raise DataError("measurement datagram: packets of different nodes or ticks",
                        field="packet")
    return type(a)(a.node, a.ts, [float(p.value) for p in parts], a.sample)


# ----------------------------------------------------------------------------- helpers


def auth_for(key: bytes | None, me: int, known: tuple[int, ...], k: int = 0):
    """A PacketAuth of sender ``me`` (None without a key), sequence numbers from 8 k."""
    from ..runtime.auth import PacketAuth

    return None if key is None else PacketAuth(key, sender=me, known=known,
                                               seq_start=SEQ_PER_TICK * k)


def open_(auth, data: bytes, addr: Any) -> bytes | None:
    return data if auth is None else auth.open(data, addr)


def seal(auth, packet: bytes) -> bytes:
    return packet if auth is None else auth.seal(packet)


def send(sock: socket.socket, data: bytes, addr: Any) -> None:
    """sendto that survives the peer's absence (ICMP port unreachable after a node died)."""
    try:
        sock.sendto(data, addr)
    except OSError:
        pass


class Log:
    """One line per tick, flushed at once (a SIGKILL loses nothing written before it)."""

    def __init__(self, log_dir: str | None, name: str, header: str | None = None) -> None:
        self.f = None
        if log_dir is not None:
            path = os.path.join(log_dir, name)
            new = not os.path.exists(path)
            self.f = open(path, "a", buffering=1)   # noqa: SIM115 - open for the process's life
            if header and new:
                self.f.write(header + "\n")

    def write(self, line: str) -> None:
        if self.f is not None:
            self.f.write(line + "\n")
            self.f.flush()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((HOST, 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def udp(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, port))
    s.setblocking(False)
    return s


def udp_retry(port: int, tries: int = 200) -> socket.socket:
    """Bind ``port`` once a killed predecessor's socket is gone (5 ms between tries)."""
    for _ in range(tries - 1):
        try:
            return udp(port)
        except OSError:
            time.sleep(0.005)
    return udp(port)


def drain(sock: socket.socket) -> list[tuple[bytes, Any]]:
    """Every queued datagram as (data, addr) (``network._udp.drain``)."""
    from ..network._udp import drain as _drain

    out: list[tuple[bytes, Any]] = []
    _drain(sock, lambda data, addr, _t_ns: out.append((data, addr)), 2048)
    return out


def sleep_until(due_ns: int) -> None:
    """Block until due_ns (CLOCK_REALTIME), spinning the last 0.1 ms."""
    from ..network._udp import wait_until

    wait_until(due_ns, [], spin_ns=100_000)


def start(sync) -> int:
    """Report ready, wait for the common start time t0 [ns, CLOCK_REALTIME]."""
    ready, go, t0 = sync
    ready.put(os.getpid())
    go.wait()
    return int(t0.value)


def join_late(sync, hn: int, k_from: int) -> int:
    """A standby successor: wait (not reporting ready) for t0, then until tick ``k_from`` - 1
    (+ h/2: after its predecessor was killed at the start of a tick). Returns t0."""
    sync[1].wait()
    t0 = int(sync[2].value)
    sleep_until(t0 + (k_from - 1) * hn + hn // 2)
    return t0


# ----------------------------------------------------------------------------- processes


def relay_proc(listen: int, upstream: int, sched: np.ndarray, h: float, split: float,
               dur: float, q, sync, faults=None) -> None:
    from ..network.relay import Relay

    r = Relay((HOST, listen), (HOST, upstream), sched, h=h, split=split, index="time",
              duration_s=dur, faults=faults)
    start(sync)
    q.put(("relay", listen, r.run(realtime_prio=True)))


def plant_proc(port: int, node_ports: list[int], cfg: dict, n: int, q, sync, key=None,
               log_dir=None) -> None:
    """The plant (35) with its L-sample input delay and node 0 (actuator + its rows of C):
    per tick the newest command (eq. (3)) enters the delay line; node 0 sends its rows (with
    noise) echoing the held command's ts; every other node i gets its rows wired (no delay)
    on ``node_ports[i]``."""
    from ..network._udp import realtime

    Ad, C, L, h = (np.asarray(cfg["Ad"], float), np.asarray(cfg["C"], float), int(cfg["L"]),
                   float(cfg["h"]))
    nx = Ad.shape[0]
    Bd = np.asarray(cfg["Bd"], float).reshape(nx, -1)
    m = Bd.shape[1]
    rows = [list(r) for r in cfg["node_rows"]]
    noise = np.asarray(cfg["noise"], float)
    sock = udp(port)
    x = np.zeros(nx)
    X = np.full((n, nx), np.nan)
    held_ts, held_u, relay_addr = -1, np.zeros(m), None
    line = [np.zeros(m)] * L
    hn = int(h * 1e9)
    auth = auth_for(key, 0, (255,))
    log = Log(log_dir, "plant.csv", "k,held_ts," + ",".join(f"u_act{j}" for j in range(m)) + ","
              + ",".join(f"x{i}" for i in range(nx)))
    t0 = start(sync)
    with realtime(True, PRIO_NODE):
        for k in range(n):
            # commands that arrived during the last tick are taken at its end (eq. (3))
            sleep_until(t0 + k * hn)
            for data, addr in drain(sock):
                data = open_(auth, data, addr)
                if data is None:
                    continue
                try:
                    ts, u = decode_command(data, m)
                except Exception:  # noqa: BLE001 - a bad datagram is dropped
                    continue
                relay_addr = addr
                if ts > held_ts and np.isfinite(u).all():
                    held_ts, held_u = ts, u
            line.append(held_u)
            u_act = line.pop(0)
            X[k] = x
            y = C @ x + noise[k]
            if relay_addr is not None and held_ts >= 0:
                send(sock, seal(auth, encode_measurement(0, held_ts, y[rows[0]], k)), relay_addr)
            for i in range(1, len(rows)):
                send(sock, seal(auth, encode_measurement(WIRED, 0, y[rows[i]], k)),
                     (HOST, node_ports[i]))
            log.write(f"{k},{held_ts}," + ",".join(repr(float(v)) for v in (*u_act, *x)))
            x = Ad @ x + Bd @ u_act
    log.close()
    q.put(("plant", X, None if auth is None else dict(auth.counts)))


class SensorState:
    """What a sensor node knows: the newest poll (and the relay it came through) and the newest
    sample of its ``rows`` outputs wired from the plant. ``on_datagram`` never raises: a
    malformed or unknown datagram is counted in ``malformed`` and dropped (one bad packet must
    not kill the node)."""

    def __init__(self, auth: Any = None, rows: int = 1) -> None:
        self.poll_ts, self.relay_addr, self.a_tick = -1, None, -1
        self.values = np.zeros(rows)
        self.rows = rows
        self.malformed = 0
        self.auth = auth      # runtime.auth.PacketAuth: drops unauthentic datagrams first

    @property
    def alpha(self) -> float:
        """The first row's newest value (the paper's Sensor2: alpha)."""
        return float(self.values[0])

    def on_datagram(self, data: bytes, addr: Any) -> None:
        from ..errors import DataError
        from ..runtime import packets

        data = open_(self.auth, data, addr)
        if data is None:
            return
        try:
            if data[:1] == b"P":
                ts = packets.decode_poll(data)
                self.relay_addr = addr
                self.poll_ts = max(self.poll_ts, ts)
                return
            a = decode_measurement(data, self.rows)   # DataError unless 'Y' packets
        except DataError:
            self.malformed += 1
            return
        v = np.atleast_1d(np.asarray(a.value, float))
        if a.sample is not None and a.sample > self.a_tick and np.isfinite(v).all():
            self.values[:] = v
            self.a_tick = a.sample


#: the paper's name of node 1's state (tests/test_bounded.py)
Sensor2State = SensorState


def sensor_name(node: int) -> str:
    """The log file of node ``node`` >= 1: sensor{node + 1}.csv (the paper's Sensor2: node 1)."""
    return f"sensor{node + 1}.csv"


def sensor_proc(node: int, rows: int, port: int, n: int, h: float, q, sync, key=None,
                log_dir=None, k_from: int = 0) -> None:
    """Sensor node ``node`` >= 1: per tick (after the plant sampled) its newest rows, echoing
    the newest poll, to the relay the poll came through. With ``k_from`` > 0 a standby
    successor of a killed one (started with the run: a cold Python start takes seconds on a
    loaded host), serving from tick ``k_from`` (or the next tick of the clock if late)."""
    from ..network._udp import realtime

    hn = int(h * 1e9)
    if k_from == 0:
        sock = udp(port)
        t0 = start(sync)
    else:
        t0 = join_late(sync, hn, k_from)
        sock = udp_retry(port)
        k_from = max(k_from, (time.time_ns() - t0) // hn + 1)   # a late successor joins the clock
    st = SensorState(auth_for(key, node, (255, 0), k_from), rows)
    log = Log(log_dir, sensor_name(node), "k,poll_ts,a_tick,sent,auth_dropped")
    with realtime(True, PRIO_NODE):
        for k in range(k_from, n):
            sleep_until(t0 + k * hn + hn // 5)  # after the plant has sampled
            for data, addr in drain(sock):
                st.on_datagram(data, addr)
            sent = st.relay_addr is not None and st.poll_ts >= 0 and st.a_tick >= 0
            if sent:
                send(sock, seal(st.auth, encode_measurement(node, st.poll_ts, st.values,
                                                            st.a_tick)), st.relay_addr)
            log.write(f"{k},{st.poll_ts},{st.a_tick},{int(sent)},"
                      f"{0 if st.auth is None else st.auth.dropped}")
    log.close()
    q.put(("sensor", node, {"malformed": st.malformed, "first_tick": int(k_from),
                            "auth": None if st.auth is None else dict(st.auth.counts)}))


def steal_ticks() -> tuple[int, int] | None:
    """(steal, total) CPU time of the host so far from /proc/stat (Linux), else None."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    return (v[7], sum(v)) if len(v) == 8 else None

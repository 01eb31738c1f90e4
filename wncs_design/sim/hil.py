"""`wncs hil`: the Fig. 8 setup as separate processes exchanging the runtime's packets
(``runtime.packets``) over UDP on 127.0.0.1, in real time at h, with two trace-driven relays
(``network.relay.Relay``, the engine of ``wncs net relay``) imposing the delays:

  controller --cmd--> relay1 --> plant + Sensor1 node --theta--> relay1 --> controller
  controller --poll-> relay2 --> Sensor2 node      --alpha--> relay2 --> controller
  plant node --alpha (wired, no delay)--> Sensor2 node

Relay 1 splits RTT1 half forward, half back; relay 2 puts RTT2 on the alpha packet (split 0),
as ``simulate.LinkDelays`` does (split2 = "uplink"). All processes tick on one clock
(t0 + k h, CLOCK_REALTIME; synchronised by construction on one host), so each measurement
carries the tick it was sampled at. The controller logs its achieved timing: per tick the
lateness of its wake-up and compute time (and the controller step alone); a tick is *missed*
when the command leaves more than h/2 after its due time. Missed ticks are split by cause:
those whose wake-up alone was more than h/4 late (the process was not running: on a shared
virtual machine the hypervisor's stalls, whose share of the run ``host_steal_pct`` reports from
/proc/stat) and the rest (compute). After sending u the controller runs
``Controller.prepare_next()`` (the estimator update and the GRU products for the next tick),
off the latency path. The log also holds, per tick, the runtime monitor's flag (``inside_region``:
the data's ages inside the gain file's certified running-loop region) and its counters
(``monitor``: time outside, longest excursion). Loopback only: every socket binds 127.0.0.1.

Authentication (``key``; CLI ``--key-file``/``--key-env``, or the spec's ``network.auth``): every
datagram is sealed by ``runtime.auth.PacketAuth`` (sender id: plant/Sensor1 node 0, Sensor2 node
1, controller 255; sequence number; 8-byte HMAC-SHA256 tag) end to end through the relays;
each process drops and counts (``auth`` in the result) datagrams with a bad tag, an unknown
sender, a replayed sequence number or from another address than the sender's first. The
controller checks each datagram as it arrives during the tick and seals the poll before the
tick, so its latency path holds only the command's seal and the datagrams arriving last.

Fault injection (``faults``, ticks; CLI ``--fault``; see :func:`parse_faults`): loss,
duplication, reordering, replayed and forged datagrams at both relays (``Relay(faults=...)``);
``kill_node`` (k_kill, k_restart): the Sensor2 process is killed (SIGKILL) at k_kill and a new
one serves from k_restart (its sequence numbers resume at 8 k, above the old ones);
``restart_controller`` k: the controller is rebuilt at tick k from the last line of its log (a
checkpoint of its estimator, integrator, command buffer and packet bookkeeping; its predictors
restart cold, its sequence numbers resume at 8 k, its anti-replay window and address bindings
come from the log). The restart is in-process: a new Controller
object and PacketAuth restored from the flushed log file, the way a restarted process would.
With ``log_dir`` the controller (``controller.jsonl``: per tick u and the checkpoint), the plant
(``plant.csv``) and Sensor2 (``sensor2.csv``) write one line per tick, flushed at once, so that a
killed process's log is complete up to the tick it died in.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import socket
import time
from typing import Any

import numpy as np

from ..runtime.auth import CONTROLLER
from .hil_faults import (  # noqa: F401 (part of this module's interface)
    RELAY_FAULTS,
    add_counts,
    auth_dropped,
    checkpoint,
    fault_summary,
    last_dropped,
    parse_faults,
    restore,
)

HOST = "127.0.0.1"
# SCHED_FIFO priorities (where the OS allows them): the controller, whose timing is what this
# command measures, above the plant and Sensor2 nodes (which sample on the tick), above the
# relays (whose own lateness is logged and only adds network delay). Equal priorities let a
# relay's or node's spin hold the controller's CPU until it blocks: five processes share two
# cores here.
PRIO_CONTROLLER, PRIO_NODE = 30, 20
#: sender ids of the sealed datagrams (runtime.auth)
PLANT_ID, SENSOR2_ID = 0, 1
#: a restarted sender's sequence numbers resume at SEQ_PER_TICK * k (each sends fewer per tick)
SEQ_PER_TICK = 8


def _auth(key: bytes | None, me: int, known: tuple[int, ...], k: int = 0):
    from ..runtime.auth import PacketAuth

    return None if key is None else PacketAuth(key, sender=me, known=known,
                                               seq_start=SEQ_PER_TICK * k)


def _open(auth, data: bytes, addr: Any) -> bytes | None:
    return data if auth is None else auth.open(data, addr)


def _seal(auth, packet: bytes) -> bytes:
    return packet if auth is None else auth.seal(packet)


def _send(sock: socket.socket, data: bytes, addr: Any) -> None:
    """sendto that survives the peer's absence (ICMP port unreachable after a node died)."""
    try:
        sock.sendto(data, addr)
    except OSError:
        pass


class _Log:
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


def _free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((HOST, 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _udp(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, port))
    s.setblocking(False)
    return s


def _drain(sock: socket.socket) -> list[tuple[bytes, Any]]:
    """Every queued datagram as (data, addr) (``network._udp.drain``)."""
    from ..network._udp import drain

    out: list[tuple[bytes, Any]] = []
    drain(sock, lambda data, addr, _t_ns: out.append((data, addr)), 2048)
    return out


def _sleep_until(due_ns: int) -> None:
    """Block until due_ns (CLOCK_REALTIME), spinning the last 0.1 ms."""
    from ..network._udp import wait_until

    wait_until(due_ns, [], spin_ns=100_000)


def _steal_ticks() -> tuple[int, int] | None:
    """(steal, total) CPU time of the host so far from /proc/stat (Linux), else None."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    return (v[7], sum(v)) if len(v) == 8 else None


def _start(sync) -> int:
    """Report ready, wait for the common start time t0 [ns, CLOCK_REALTIME]."""
    ready, go, t0 = sync
    ready.put(os.getpid())
    go.wait()
    return int(t0.value)


def _relay_proc(listen: int, upstream: int, sched: np.ndarray, h: float, split: float,
                dur: float, q, sync, faults=None) -> None:
    from ..network.relay import Relay

    r = Relay((HOST, listen), (HOST, upstream), sched, h=h, split=split, index="time",
              duration_s=dur, faults=faults)
    _start(sync)
    q.put(("relay", listen, r.run(realtime_prio=True)))


def _plant_proc(port: int, s2_port: int, gains: dict, n: int, q, sync, key=None,
                log_dir=None) -> None:
    from ..network._udp import realtime
    from ..runtime import packets

    Ad, Bd, C, L, h = (np.asarray(gains["Ad"]), np.asarray(gains["Bd"]).reshape(-1),
                       np.asarray(gains["C"]), int(gains["L"]), float(gains["h"]))
    sock = _udp(port)
    x = np.zeros(Ad.shape[0])
    X = np.full((n, x.size), np.nan)
    held_ts, held_u, relay_addr = -1, 0.0, None
    line = [0.0] * L
    hn = int(h * 1e9)
    auth = _auth(key, PLANT_ID, (CONTROLLER,))
    log = _Log(log_dir, "plant.csv", "k,held_ts,u_act," + ",".join(f"x{i}" for i in range(x.size)))
    t0 = _start(sync)
    with realtime(True, PRIO_NODE):
        for k in range(n):
            due = t0 + k * hn
            # commands that arrived during the last tick are taken at its end (eq. (3))
            _sleep_until(due)
            for data, addr in _drain(sock):
                data = _open(auth, data, addr)
                if data is None:
                    continue
                try:
                    ts, u = packets.decode_command(data)
                except Exception:  # noqa: BLE001 - a bad datagram is dropped
                    continue
                relay_addr = addr
                if ts > held_ts and math.isfinite(u):
                    held_ts, held_u = ts, u
            line.append(held_u)
            u_act = line.pop(0)
            X[k] = x
            if relay_addr is not None and held_ts >= 0:
                _send(sock, _seal(auth, packets.encode_measurement(0, held_ts, float(C[0] @ x),
                                                                   k)), relay_addr)
            _send(sock, _seal(auth, packets.encode_measurement(9, 0, float(C[1] @ x), k)),
                  (HOST, s2_port))
            log.write(f"{k},{held_ts},{u_act!r}," + ",".join(repr(float(v)) for v in x))
            x = Ad @ x + Bd * u_act
    log.close()
    q.put(("plant", X, None if auth is None else dict(auth.counts)))


class Sensor2State:
    """What the Sensor2 node knows: the newest poll (and the relay it came through) and the
    newest alpha sample from the plant. ``on_datagram`` never raises: a malformed or unknown
    datagram is counted in ``malformed`` and dropped (one bad packet must not kill the node)."""

    def __init__(self, auth: Any = None) -> None:
        self.poll_ts, self.relay_addr, self.alpha, self.a_tick = -1, None, 0.0, -1
        self.malformed = 0
        self.auth = auth      # runtime.auth.PacketAuth: drops unauthentic datagrams first

    def on_datagram(self, data: bytes, addr: Any) -> None:
        from ..errors import DataError
        from ..runtime import packets

        data = _open(self.auth, data, addr)
        if data is None:
            return
        try:
            if data[:1] == b"P":
                ts = packets.decode_poll(data)
                self.relay_addr = addr
                self.poll_ts = max(self.poll_ts, ts)
                return
            a = packets.decode_measurement(data)   # DataError unless a 'Y' packet
        except DataError:
            self.malformed += 1
            return
        if a.sample is not None and a.sample > self.a_tick and math.isfinite(a.value):
            self.alpha, self.a_tick = float(a.value), a.sample


def _sensor2_proc(port: int, n: int, h: float, noise_deg: float, seed: int, q,
                  sync, key=None, log_dir=None, k_from: int = 0) -> None:
    """The Sensor2 node. With ``k_from`` > 0 a standby successor: it waits (not reporting
    ready) for t0, then for tick ``k_from`` - 1, binds the port (its predecessor was killed
    before) and serves from the next tick (a cold Python start takes seconds on a loaded host,
    so the successor is started with the run)."""
    from ..network._udp import realtime
    from ..runtime import packets

    rng = np.random.default_rng(seed)
    noise = rng.uniform(-noise_deg, noise_deg, n) * math.pi / 180
    hn = int(h * 1e9)
    if k_from == 0:
        sock = _udp(port)
        t0 = _start(sync)
    else:
        sync[1].wait()
        t0 = int(sync[2].value)
        _sleep_until(t0 + (k_from - 1) * hn)
        for _ in range(200):         # the predecessor's socket closes when it is reaped
            try:
                sock = _udp(port)
                break
            except OSError:
                time.sleep(0.005)
        k_from = max(k_from, (time.time_ns() - t0) // hn + 1)   # a late successor joins the clock
    st = Sensor2State(_auth(key, SENSOR2_ID, (CONTROLLER, PLANT_ID), k_from))
    log = _Log(log_dir, "sensor2.csv", "k,poll_ts,a_tick,sent,auth_dropped")
    with realtime(True, PRIO_NODE):
        for k in range(k_from, n):
            _sleep_until(t0 + k * hn + hn // 5)  # after the plant has sampled
            for data, addr in _drain(sock):
                st.on_datagram(data, addr)
            sent = st.relay_addr is not None and st.poll_ts >= 0 and st.a_tick >= 0
            if sent:
                _send(sock, _seal(st.auth, packets.encode_measurement(
                    1, st.poll_ts, st.alpha + noise[st.a_tick % n], st.a_tick)), st.relay_addr)
            log.write(f"{k},{st.poll_ts},{st.a_tick},{int(sent)},"
                      f"{0 if st.auth is None else st.auth.dropped}")
    log.close()
    q.put(("sensor2", {"malformed": st.malformed, "first_tick": int(k_from),
                       "auth": None if st.auth is None else dict(st.auth.counts)}))


def _take(sock: socket.socket, auth: Any, arr: list) -> None:
    """Open and decode the queued measurement datagrams into ``arr`` (the rest is dropped)."""
    from ..runtime import packets

    for data, addr in _drain(sock):
        data = _open(auth, data, addr)
        if data is None:
            continue
        try:
            arr.append(packets.decode_measurement(data))
        except Exception:  # noqa: BLE001 - malformed datagram: dropped
            continue


def _auth_state(auth: Any) -> dict[str, Any] | None:
    """The receive state of a PacketAuth (newest sequence number, window, bound address)."""
    if auth is None:
        return None
    return {"newest": auth.newest, "seen": auth.seen,
            "addr": {i: list(a) for i, a in auth.addr.items()}}


def _restart_controller(gains: Any, predictors: str, h: float, law: str, key: bytes | None,
                        k: int, log_path: str, auth: Any, auth_past: dict[str, int]):
    """A new Controller (cold predictors) restored from the last line of the controller log,
    and a new PacketAuth whose sequence numbers resume at SEQ_PER_TICK * k."""
    from ..runtime import Controller
    from .simulate import make_predictors

    ctrl = Controller(gains, make_predictors(predictors, h), law)
    last = None
    with open(log_path, "rb") as f:
        for line in f:
            if line.strip():
                last = line
    new = _auth(key, CONTROLLER, (PLANT_ID, SENSOR2_ID), k)
    if last is not None:
        rec = json.loads(last)
        restore(ctrl, rec["ckpt"])
        st = rec.get("auth")
        if new is not None and st:      # the anti-replay window and address bindings survive
            new.newest = {int(i): v for i, v in st["newest"].items()}
            new.seen = {int(i): v for i, v in st["seen"].items()}
            new.addr = {int(i): tuple(v) for i, v in st["addr"].items()}
    if auth is not None:
        auth_past.update(add_counts(auth_past, auth.counts))
    return ctrl, new


def run_hil(gains: Any, trace: Any, law: str = "C", duration_s: float = 60.0, *,
            predictors: str = "persistence", seed: int = 0, noise_deg: float = 1.0,
            diverge_deg: float = 30.0, key: bytes | None = None,
            faults: dict[str, Any] | None = None, log_dir: str | None = None) -> dict[str, Any]:
    """Run the loop in real time; returns timing figures and the same summary as simulate.

    key : shared key of authenticated packets (None: plain packets). faults : see
    :func:`parse_faults` (ticks). log_dir : folder of the per-process logs (needed by
    ``restart_controller``)."""
    from ..network.traces import resample_trace
    from ..runtime import Controller, packets
    from ..runtime.controller import Arrival  # noqa: F401  (decoded packets are Arrivals)
    from .setup import is_paper_shaped
    from .simulate import DEG, make_predictors, monitor_summary, reference_profile

    if not is_paper_shaped(gains):
        from ..errors import InputError

        C = np.atleast_2d(gains.C)
        raise InputError(f"wncs hil runs the paper's two-node layout (4 states, 1 input, theta on "
                         f"Sensor1, alpha on Sensor2); this gain file has {C.shape[1]} states, "
                         f"{np.asarray(gains.Bd).reshape(C.shape[1], -1).shape[1]} input(s), "
                         f"{C.shape[0]} output(s): use `wncs simulate` (any plant)")
    h = float(gains.h)
    n = int(round(duration_s / h))
    tr = resample_trace(trace, h) if trace.h is None or abs(trace.h - h) > 1e-9 else trace
    r = np.asarray(tr.rtt_ms, float)
    r = np.column_stack([r[:, 0], r[:, -1]])
    if len(r) < n:
        r = np.tile(r, (int(math.ceil(n / len(r))), 1))
    r = r[:n]
    faults = dict(faults or {})
    rf = {k: v for k, v in faults.items() if k in RELAY_FAULTS} or None
    kill = faults.get("kill_node")
    k_restart_ctrl = faults.get("restart_controller")
    if k_restart_ctrl is not None and log_dir is None:
        from ..errors import InputError

        raise InputError("restart_controller needs log_dir (it resumes from the log)")
    if log_dir is not None:
        os.makedirs(log_dir, exist_ok=True)
    p_c, p_r1, p_r2, p_p, p_s2 = _free_ports(5)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    gd = {"Ad": gains.Ad, "Bd": gains.Bd, "C": gains.C, "L": gains.L, "h": gains.h}
    sync = (ctx.Queue(), ctx.Event(), ctx.Value("q", 0))
    procs = [
        ctx.Process(target=_relay_proc, args=(p_r1, p_p, r[:, 0], h, 0.5, duration_s + 2, q,
                                              sync, rf)),
        ctx.Process(target=_relay_proc, args=(p_r2, p_s2, r[:, 1], h, 0.0, duration_s + 2, q,
                                              sync, rf)),
        ctx.Process(target=_plant_proc, args=(p_p, p_s2, gd, n, q, sync, key, log_dir)),
        ctx.Process(target=_sensor2_proc, args=(p_s2, n, h, noise_deg, seed, q, sync, key,
                                                log_dir)),
    ]
    standby = None
    if kill is not None:
        standby = ctx.Process(target=_sensor2_proc, args=(p_s2, n, h, noise_deg, seed, q, sync,
                                                          key, log_dir, kill[1]))
    for p in procs + ([standby] if standby is not None else []):
        p.start()
    import queue as _queue

    for _ in procs:  # every node has imported, bound its socket and waits for t0
        try:
            sync[0].get(timeout=120)
        except _queue.Empty:
            for p in procs + ([standby] if standby is not None else []):
                p.terminate()
            from ..errors import SolverError

            raise SolverError("hil: node processes did not start within 120 s") from None
    t0 = time.time_ns() + int(0.3e9)
    sync[2].value = t0
    sync[1].set()
    ctrl = Controller(gains, make_predictors(predictors, h), law)
    auth = _auth(key, CONTROLLER, (PLANT_ID, SENSOR2_ID))
    auth_past: dict[str, int] = {}     # the drop counts of a restarted controller's old PacketAuth
    ctrl_log = _Log(log_dir, "controller.jsonl")
    log_path = None if log_dir is None else os.path.join(log_dir, "controller.jsonl")
    restarts = {"node": 0, "controller": 0}
    sock = _udp(p_c)
    ref = reference_profile(n, h)
    hn = int(h * 1e9)
    late = np.zeros(n)
    comp = np.zeros(n)
    stp = np.zeros(n)
    U = np.zeros(n)
    inside = np.zeros(n, dtype=np.int8)  # runtime monitor: data ages inside the certified region
    from ..network._udp import realtime, wait_until

    steal0 = _steal_ticks()
    try:
        with realtime(True, PRIO_CONTROLLER) as rt:
            for k in range(n):
                if k == k_restart_ctrl:
                    ctrl, auth = _restart_controller(gains, predictors, h, law, key, k, log_path,
                                                     auth, auth_past)
                    restarts["controller"] += 1
                due = t0 + k * hn + (2 * hn) // 5  # after both nodes have sent this tick
                # the poll carries only the tick: sealed before it; datagrams are opened (tag
                # checked) as they arrive, so the latency path verifies only the late ones
                poll = _seal(auth, packets.encode_poll(k))
                arr: list = []
                while wait_until(due, [sock], spin_ns=100_000):
                    _take(sock, auth, arr)
                t_w = time.time_ns()
                _take(sock, auth, arr)
                # the poll to Sensor2 leaves before the computation
                sock.sendto(poll, (HOST, p_r2))
                t_c = time.time_ns()
                u = float(ctrl.step(k, arr, ref[k])[0])
                stp[k] = (time.time_ns() - t_c) / 1e3
                U[k] = u
                inside[k] = ctrl.monitor.inside
                sock.sendto(_seal(auth, packets.encode_command(k, u)), (HOST, p_r1))
                t_s = time.time_ns()
                late[k] = (t_s - due) / 1e3
                comp[k] = (t_s - t_w) / 1e3
                ctrl.prepare_next()      # off the latency path: the next tick's GRU products
                if ctrl_log.f is not None:
                    ctrl_log.write(json.dumps({"k": k, "u": u, "ckpt": checkpoint(ctrl),
                                               "auth": _auth_state(auth)}))
                if kill is not None and k == kill[0]:     # SIGKILL Sensor2; the standby follows
                    procs[3].kill()
                    procs[3].join(timeout=5)
                    procs[3] = standby
                    restarts["node"] += 1
                    restarts["killed_node_auth_dropped"] = last_dropped(log_dir)
            rt_active = rt.active
        steal1 = _steal_ticks()
        res: dict[str, Any] = {}
        import queue

        deadline = time.monotonic() + 30
        got = 0
        while got < len(procs):
            try:
                kind, *rest = q.get(timeout=1.0)
            except queue.Empty:
                if time.monotonic() > deadline or any(
                        p.exitcode not in (None, 0) for p in procs):
                    from ..errors import SolverError

                    raise SolverError("hil: a node process failed or did not report "
                                      f"(exit codes {[p.exitcode for p in procs]})") from None
                continue
            got += 1
            if kind == "plant":
                res["X"] = rest[0]
                res["auth_plant"] = rest[1]
            elif kind == "relay":
                res.setdefault("relays", {})[rest[0]] = rest[1]
            elif kind == "sensor2":
                res["sensor2"] = rest[0]
    finally:
        sock.close()
        ctrl_log.close()
        if standby is not None and standby not in procs:   # the kill tick was never reached
            standby.terminate()
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
    X = res["X"]
    a = X[:, 0]
    bad = ~np.isfinite(a) | (np.abs(a) > diverge_deg * DEG)
    stable = not bad.any()
    settle = int(1.0 / h)
    e = (X[settle:, 2] - ref[settle:]) / DEG
    miss = late > 0.5 * h * 1e6
    wake = late - comp
    missed = int(miss.sum())
    steal = (100.0 * (steal1[0] - steal0[0]) / max(1, steal1[1] - steal0[1])
             if steal0 is not None and steal1 is not None else None)
    return {
        "law": law, "ticks": n, "h": h, "realtime_sched": bool(rt_active),
        "missed_ticks": missed, "missed_pct": 100.0 * missed / n,
        "missed_woke_late": int(np.sum(miss & (wake > 0.25 * h * 1e6))),
        "host_steal_pct": steal,
        "wake_late_us": {"p50": float(np.percentile(wake, 50)),
                         "p99": float(np.percentile(wake, 99)), "max": float(wake.max())},
        "lateness_us": {"p50": float(np.percentile(late, 50)),
                        "p99": float(np.percentile(late, 99)), "max": float(late.max())},
        "compute_us": {"p50": float(np.percentile(comp, 50)),
                       "p99": float(np.percentile(comp, 99))},
        "step_us": {"p50": float(np.percentile(stp, 50)), "p99": float(np.percentile(stp, 99))},
        "summary": {"stable": bool(stable),
                    "diverged_at_s": float("nan") if stable else float(np.argmax(bad) * h),
                    "rms_tracking_deg": float(np.sqrt(np.nanmean(e**2))) if stable
                    else float("inf"),
                    "max_abs_alpha_deg": float(np.nanmax(np.abs(a)) / DEG),
                    "max_abs_u": float(np.max(np.abs(U)))},
        "relays": res.get("relays", {}), "sensor2": res.get("sensor2", {}), "pid": os.getpid(),
        "monitor": monitor_summary(ctrl, h),
        "auth": None if key is None else {
            "controller": add_counts(auth_past, auth.counts), "plant": res.get("auth_plant"),
            "sensor2": res.get("sensor2", {}).get("auth")},
        "faults": fault_summary(res.get("relays", {}), restarts, key is not None and auth_dropped(
            add_counts(auth_past, auth.counts), res)),
        "x": X, "u": U, "late_us": late, "wake_us": wake, "inside_region": inside,
    }

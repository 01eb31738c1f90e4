"""The controller process of ``wncs hil`` (:mod:`.hil`), and its successor after a restart.

Per tick k (at t0 + k h + 2h/5, after every node has sent): the datagrams that arrived are
opened (tag checked) and decoded, the polls to the sensor nodes leave (sealed before the tick),
``Controller.step`` computes u[k], the command leaves for node 0's relay, then
``Controller.prepare_next()`` runs off the latency path and, with a log folder, one line of
``controller.jsonl`` is written and flushed: k, u, the tick's timing, the runtime monitor's flag
and the checkpoint (:func:`.hil_faults.checkpoint`) with the packet authenticator's receive
state and counts.

A successor (``restart_controller``: the main process SIGKILLs the controller process at the
start of tick k_kill) is a new OS process started with the run (a cold Python start takes
seconds on a loaded host), waiting, not bound, until the main process has reaped the killed
one. It then reads the tail of the log (an incomplete last line, cut by the kill, is cut off
the file and counted), restores the last complete line's checkpoint into a new Controller,
re-warms the predictors with the logged RTTs of the last ``REWARM`` ticks, and replays the ticks
the loop ran without a controller (from the last logged tick to the resume tick) with no
packets, the input held at the last command sent (what the plant holds, eq. (3)): estimator
open loop, integrator as under packet loss; then it binds the controller's port and serves
from the next tick of the clock. Its sequence numbers resume at 8 k, its anti-replay window,
address bindings and drop counts come from the log.
"""

from __future__ import annotations

import json
import os
import re
import time
from typing import Any

import numpy as np

from .hil_faults import checkpoint, read_log_tail, restore, rewarm
from .hil_nodes import (
    HOST,
    PRIO_CONTROLLER,
    Log,
    auth_for,
    decode_measurement,
    drain,
    encode_command,
    seal,
    start,
    udp,
    udp_retry,
)

#: ticks of logged RTTs a successor feeds its predictors
REWARM = 40
#: bytes of the log's tail a successor reads (a line is about 11 kB for the pendulum)
TAIL_BYTES = 1 << 20
LOG_NAME = "controller.jsonl"


def _take(sock, auth: Any, arr: list) -> None:
    """Open and decode the queued measurement datagrams into ``arr`` (the rest is dropped)."""
    for data, addr in drain(sock):
        try:                # with a key: opened and decoded in one call (PacketAuth.open)
            a = (decode_measurement(data) if auth is None
                 else auth.open(data, addr, decode_measurement))
        except Exception:  # noqa: BLE001 - malformed datagram: dropped
            continue
        if a is not None:   # None: dropped (and counted) by auth
            arr.append(a)


def _auth_state(auth: Any) -> dict[str, Any] | None:
    """The receive state of a PacketAuth (newest sequence numbers, window, bound addresses,
    drop counts)."""
    if auth is None:
        return None
    return {"newest": auth.newest, "seen": auth.seen, "counts": dict(auth.counts),
            "addr": {i: list(a) for i, a in auth.addr.items()}}


def _restore_auth(auth: Any, st: dict | None) -> None:
    if auth is None or not st:
        return
    auth.newest = {int(i): v for i, v in st["newest"].items()}
    auth.seen = {int(i): v for i, v in st["seen"].items()}
    auth.addr = {int(i): tuple(v) for i, v in st["addr"].items()}
    auth.counts.update(st.get("counts", {}))


def make_controller(cfg: dict) -> Any:
    """The runtime Controller of a hil run (its predictors built in this process)."""
    from ..runtime import Controller
    from .predictors import make_predictors

    nn = len(cfg["node_rows"])
    preds = ([] if cfg["law"] in ("A", "D")
             else make_predictors(cfg["predictors"], cfg["h"], cfg.get("delays"), nn))
    return Controller(cfg["gains"], preds, cfg["law"], node_rows=cfg["node_rows"],
                      **cfg.get("options", {}))


def hold_ticks(ctrl: Any, j0: int, j1: int, ref: np.ndarray, log: Log) -> int:
    """Replay ticks j0 .. j1 - 1 with no packets and u held at the last command (each logged
    as ``{"k", "u", "sent": false}``). Returns how many."""
    u_hold = np.asarray(ctrl.u, float).copy()
    for j in range(j0, j1):
        ctrl.step(j, [], ref[j])
        ctrl.u[...] = u_hold
        ctrl.ubuf[j % ctrl.nb] = ctrl.ubuf[j % ctrl.nb + ctrl.nb] = u_hold
        ctrl.prepare_next()
        log.write(json.dumps({"k": j, "u": u_hold.tolist(), "sent": False}))
    return max(0, j1 - j0)


_RTT = re.compile(rb'"rtt": \[([^\]]*)\]')


def resume(ctrl: Any, auth: Any, log_path: str) -> dict[str, Any]:
    """Restore ``ctrl`` and ``auth`` from the log's last complete line with a checkpoint and
    re-warm the predictors with the RTTs of the last ``REWARM`` lines (module docstring).
    Returns what it did (the restored tick, the bytes cut, the time taken)."""
    t = time.perf_counter()
    lines, cut = read_log_tail(log_path, TAIL_BYTES)
    info: dict[str, Any] = {"log_cut_bytes": cut, "restored_tick": None, "replayed_ticks": 0}
    last, rtts = None, []
    for ln in reversed(lines):
        if b'"ckpt"' not in ln:
            continue
        if last is None:
            try:
                last = json.loads(ln)
            except ValueError:
                continue
        hit = _RTT.search(ln)
        if hit:
            rtts.append([int(v) for v in hit.group(1).split(b",")])
        if len(rtts) >= REWARM:
            break
    if last is not None:
        restore(ctrl, last["ckpt"])
        _restore_auth(auth, last.get("auth"))
        rewarm(ctrl, rtts[::-1])
        info["restored_tick"] = int(last["k"])
    info["resume_ms"] = 1e3 * (time.perf_counter() - t)
    return info


def controller_proc(cfg: dict, q, sync, restart: tuple[int, int] | None = None,
                    killed: Any = None) -> None:
    """The controller process (``restart`` None) or the standby successor of a killed one
    (``restart`` = (k_kill, k_resume); ``killed``: the event the main process sets once the
    killed process is reaped). Puts ("controller", result) on ``q`` at the end."""
    from ..network._udp import realtime, wait_until
    from ..runtime import packets
    from .simulate import monitor_summary

    h, n, ref = float(cfg["h"]), int(cfg["n"]), cfg["ref"]
    nn = len(cfg["node_rows"])
    relays = cfg["relay_ports"]
    hn = int(h * 1e9)
    ctrl = make_controller(cfg)
    log_dir = cfg.get("log_dir")
    log_path = None if log_dir is None else os.path.join(log_dir, LOG_NAME)
    info: dict[str, Any] = {}
    late = np.full(n, np.nan)
    comp = np.full(n, np.nan)
    stp = np.full(n, np.nan)
    U = np.full((n, ctrl.m), np.nan)
    inside = np.zeros(n, dtype=np.int8)
    # a successor restores and replays at the controller's priority too (behind spinning
    # SCHED_FIFO nodes an ordinary process gets a few per cent of a core)
    with realtime(True, PRIO_CONTROLLER) as rt:
        if restart is None:
            k0 = 0
            auth = auth_for(cfg["key"], 255, tuple(range(nn)))
            sock = udp(cfg["port"])
            log = Log(log_dir, LOG_NAME)
            t0 = start(sync)
        else:
            sync[1].wait()
            t0 = int(sync[2].value)
            killed.wait()               # set by the main process once the old one is reaped
            t_wake = time.perf_counter()
            k0 = min(n, max(restart[1], (time.time_ns() - t0) // hn + 1))
            auth = auth_for(cfg["key"], 255, tuple(range(nn)), k0)
            info = resume(ctrl, auth, log_path)    # the killed process's log is final
            log = Log(log_dir, LOG_NAME)
            sock = udp_retry(cfg["port"])
            while info["restored_tick"] is not None:   # replay up to the clock's next tick
                k1 = min(n, max(k0, (time.time_ns() - t0) // hn + 1))
                if ctrl.k + 1 >= k1:
                    break
                info["replayed_ticks"] += hold_ticks(ctrl, ctrl.k + 1, k1, ref, log)
            k0 = max(k0, ctrl.k + 1)
            info["wake_to_resume_ms"] = 1e3 * (time.perf_counter() - t_wake)
        try:
            for k in range(k0, n):
                due = t0 + k * hn + (2 * hn) // 5  # after every node has sent this tick
                # the polls carry only the tick: sealed before it; datagrams are opened (tag
                # checked) as they arrive, so the latency path verifies only the late ones
                polls = [seal(auth, packets.encode_poll(k)) for _ in range(1, nn)]
                arr: list = []
                while wait_until(due, [sock], spin_ns=100_000):
                    _take(sock, auth, arr)
                t_w = time.time_ns()
                _take(sock, auth, arr)
                for i in range(1, nn):      # the polls to the sensor nodes leave first
                    sock.sendto(polls[i - 1], (HOST, relays[i]))
                t_c = time.time_ns()
                u = ctrl.step(k, arr, ref[k])
                stp[k] = (time.time_ns() - t_c) / 1e3
                U[k] = u
                inside[k] = ctrl.monitor.inside
                sock.sendto(seal(auth, encode_command(k, u)), (HOST, relays[0]))
                t_s = time.time_ns()
                late[k] = (t_s - due) / 1e3
                comp[k] = (t_s - t_w) / 1e3
                ctrl.prepare_next()      # off the latency path: the next tick's GRU products
                if log.f is not None:
                    log.write(json.dumps({"k": k, "u": u.tolist(), "rtt": ctrl.rtt[:nn],
                                          "late_us": late[k],
                                          "comp_us": comp[k], "step_us": stp[k],
                                          "inside": int(inside[k]), "ckpt": checkpoint(ctrl),
                                          "auth": _auth_state(auth)}))
        finally:
            sock.close()
            log.close()
        rt_active = rt.active
    q.put(("controller", {
        "first_tick": int(k0), "U": U, "late": late, "comp": comp, "step": stp,
        "inside": inside, "rt_active": bool(rt_active), "monitor": monitor_summary(ctrl, h),
        "auth": None if auth is None else dict(auth.counts), "pid": os.getpid(),
        "state": {k: v for k, v in ctrl.state.items() if isinstance(v, (int, bool, str))},
        **info}))


def log_arrays(log_path: str, n: int, m: int, upto: int) -> dict[str, np.ndarray]:
    """The per-tick figures of the ticks < ``upto`` from a controller log (a killed process's:
    its last result is its log). Replayed ticks (``sent`` false) keep NaN timing."""
    out = {"U": np.full((n, m), np.nan), "late": np.full(n, np.nan),
           "comp": np.full(n, np.nan), "step": np.full(n, np.nan),
           "inside": np.zeros(n, dtype=np.int8), "down": np.zeros(n, dtype=bool)}
    with open(log_path, "rb") as f:
        for ln in f:
            try:
                rec = json.loads(ln)
            except ValueError:
                continue
            k = int(rec["k"])
            if not 0 <= k < upto:
                continue
            out["U"][k] = rec["u"]
            if rec.get("sent", True):
                out["late"][k], out["comp"][k] = rec["late_us"], rec["comp_us"]
                out["step"][k], out["inside"][k] = rec["step_us"], rec["inside"]
            else:
                out["down"][k] = True
    return out

"""`wncs hil`: the loop of Fig. 8, for any plant, as separate OS processes exchanging the
runtime's packets (``runtime.packets``) over UDP on 127.0.0.1, in real time at h, with one
trace-driven relay per network node (``network.relay.Relay``, the engine of ``wncs net relay``)
imposing the delays:

  controller --cmd--> relay 0 --> plant + node 0 (actuator) --its rows--> relay 0 --> controller
  controller --poll-> relay i --> node i                    --its rows--> relay i --> controller
  plant --node i's rows (wired, no delay, with the measurement noise)--> node i     (i >= 1)

The node layout (which rows of C each node measures; node 0 holds the actuator), the signal
names and units, the reference, the measurement noise, the divergence criterion and the
actuator limits come from the simulation setup (``sim.setup``: ``setup_from_spec``, else the
paper's for a gain file of the pendulum's layout, else one node per output), as in
``wncs simulate``. Node i's link replays the trace's column i (``LinkDelays.from_trace``: a
trace with fewer columns repeats its last): relay 0 splits the RTT half forward, half back,
relay i >= 1 puts it on the measurement (split 0), as ``simulate.LinkDelays`` does (split2 =
"uplink"). Datagrams: m command packets back to back for m inputs, a node's rows' measurement
packets back to back (``hil_nodes``). All processes tick on one clock (t0 + k h,
CLOCK_REALTIME; synchronised by construction on one host), so each measurement carries the tick
it was sampled at. The controller (``hil_ctrl``) logs its achieved timing: per tick the
lateness of its wake-up and compute time (and the controller step alone); a tick is *missed*
when the command leaves more than h/2 after its due time. Missed ticks are split by cause:
those whose wake-up alone was more than h/4 late (the process was not running: on a shared
virtual machine the hypervisor's stalls, whose share of the run ``host_steal_pct`` reports from
/proc/stat) and the rest (compute). After sending u the controller runs
``Controller.prepare_next()`` off the latency path. The log also holds, per tick, the runtime
monitor's flag (``inside_region``) and its counters (``monitor``). Loopback only: every socket
binds 127.0.0.1.

Authentication (``key``; CLI ``--key-file``/``--key-env``, or the spec's ``network.auth``): every
datagram is sealed by ``runtime.auth.PacketAuth`` (sender id: node i (the plant is node 0),
controller 255; sequence number; 8-byte HMAC-SHA256 tag) end to end through the relays; each
process drops and counts (``auth`` in the result) datagrams with a bad tag, an unknown sender, a
replayed sequence number or from another address than the sender's first.

Fault injection (``faults``, ticks; CLI ``--fault``; see :func:`parse_faults`): loss,
duplication, reordering, replayed and forged datagrams at every relay (``Relay(faults=...)``);
``kill_node`` (k_kill, k_restart): node 1's process is killed (SIGKILL) at the start of tick
k_kill and a standby successor serves from k_restart (its sequence numbers resume at 8 k);
``restart_controller`` (k_kill, k_resume): the controller process is killed (SIGKILL) at the
start of tick k_kill and a new OS process (a standby started with the run) resumes from the
last complete line of the killed one's log at k_resume (``hil_ctrl``: estimator, integrator,
commands, monitor and guard counters, packet bookkeeping restored; predictors re-warmed on the
logged RTTs; the ticks without a controller replayed with u held). With ``log_dir`` the
controller (``controller.jsonl``), the plant (``plant.csv``) and each sensor node i
(``sensor{i+1}.csv``) write one line per tick, flushed at once, so that a killed process's log
is complete up to the tick it died in.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import time
from typing import Any

import numpy as np

from .hil_ctrl import LOG_NAME, controller_proc, log_arrays
from .hil_faults import (  # noqa: F401 (part of this module's interface)
    RELAY_FAULTS,
    auth_dropped,
    checkpoint,
    fault_summary,
    last_dropped,
    parse_faults,
    restore,
)
from .hil_nodes import (  # noqa: F401 (part of this module's interface)
    HOST,
    PRIO_CONTROLLER,
    SEQ_PER_TICK,
    Sensor2State,
    SensorState,
    free_ports,
    plant_proc,
    relay_proc,
    sensor_name,
    sensor_proc,
    sleep_until,
    steal_ticks,
)


def _figures(X: np.ndarray, U: np.ndarray, ref: np.ndarray, gains: Any, su: Any, h: float):
    """The summary of ``wncs simulate`` (``simulate._figures``: per tracked output the RMS
    tracking error, per output max |y|, max |u|, in the setup's names and display units) for
    the plant's logged states; diverged at the first tick with |y_i| over the setup's limit."""
    from types import SimpleNamespace

    from .simulate import _figures as figures

    C = np.atleast_2d(np.asarray(gains.C, float))
    Ct = np.atleast_2d(np.asarray(gains.C_track, float)).reshape(-1, C.shape[1])
    lim = su.diverge_model
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(X).all(axis=1) | np.any(np.abs(X @ C.T) > lim, axis=1)
    div = int(np.argmax(bad)) if bad.any() else -1
    lp = SimpleNamespace(X=X, U=U, diverged_at=div)
    return figures(lp, ref, h, C, Ct, su, int(round(1.0 / h)))


def _pct(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def run_hil(gains: Any, trace: Any, law: str = "C", duration_s: float = 60.0, *,
            predictors: str = "persistence", seed: int = 0, setup: Any = None,
            key: bytes | None = None, faults: dict[str, Any] | None = None,
            log_dir: str | None = None) -> dict[str, Any]:
    """Run the loop in real time; returns timing figures and the summary of ``wncs simulate``.

    Parameters
    ----------
    gains : GainSet
        Any plant (n states, m inputs, p measured outputs).
    trace : Trace
        RTT trace; node i's relay replays column i (the last for the nodes beyond).
    law : str
        ``"A"`` .. ``"D"``.
    duration_s : float
        Seconds of real time.
    predictors : str
        RTT predictors of laws B, C (``make_predictors``: persistence, oracle, const:N, a file).
    seed : int
        Seed of the measurement noise (the same draw as ``run_simulation``).
    setup : SimSetup, optional
        Nodes, names, units, reference, noise, divergence, actuator limits
        (``setup_from_spec``; default ``default_setup(gains)``).
    key : bytes, optional
        Shared key of authenticated packets (None: plain packets).
    faults : dict, optional
        See :func:`parse_faults` (ticks).
    log_dir : str, optional
        Folder of the per-process logs (needed by ``restart_controller``).

    Returns
    -------
    dict
        ticks, missed ticks and lateness [us], ``summary`` (stable, diverged_at_s, per-output
        figures keyed by the setup's names and units), ``relays``, ``sensors`` (per node >= 1),
        ``monitor``, ``auth``, ``faults``, and the arrays x (N, n), u (N, m), late_us, wake_us,
        inside_region.
    """
    from ..errors import InputError, SolverError
    from ..network._udp import realtime
    from ..runtime.controller import LAWS
    from .delays import LinkDelays
    from .setup import default_setup, reference_matrix

    law = law.upper()
    if law not in LAWS:
        raise InputError(f"unknown law {law!r}; expected one of {', '.join(LAWS)}")
    su = setup or default_setup(gains)
    h = float(gains.h)
    n = int(round(duration_s / h))
    rows = [list(r) for r in su.node_rows]
    nn = len(rows)
    nx = np.asarray(gains.Ad).shape[0]
    m = np.asarray(gains.Bd).reshape(nx, -1).shape[1]
    if nn > SEQ_PER_TICK - 1:
        raise InputError(f"wncs hil runs at most {SEQ_PER_TICK - 1} nodes (the controller seals "
                         f"one poll per sensor node and the command each tick), got {nn}")
    delays = LinkDelays.from_trace(trace, h, "uplink", n, nn)
    r = delays.rtt_ms
    faults = dict(faults or {})
    rf = {k: v for k, v in faults.items() if k in RELAY_FAULTS} or None
    kill = faults.get("kill_node")
    rst = faults.get("restart_controller")
    if rst is not None and log_dir is None:
        raise InputError("restart_controller needs log_dir (it resumes from the log)")
    if kill is not None and nn < 2:
        raise InputError("kill_node kills node 1's process; this plant has one node")
    for what, ev in (("kill_node", kill), ("restart_controller", rst)):
        if ev is not None and ev[1] >= n:
            raise InputError(f"--fault {what}: its restart at tick {ev[1]} is past the run's "
                             f"end ({n} ticks)")
    if log_dir is not None:
        os.makedirs(log_dir, exist_ok=True)
        for name in [LOG_NAME, "plant.csv"] + [sensor_name(i) for i in range(1, nn)]:
            if os.path.exists(os.path.join(log_dir, name)):
                os.remove(os.path.join(log_dir, name))   # the logs of this run only
    ports = free_ports(1 + 2 * nn)
    p_c, p_relay, p_node = ports[0], ports[1:1 + nn], ports[1 + nn:]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    sync = (ctx.Queue(), ctx.Event(), ctx.Value("q", 0))
    noise = su.noise_samples(n, np.random.default_rng(seed))
    ref = reference_matrix(su, n, h, su.extra.get("base_dir", "."))
    plant_cfg = {"Ad": gains.Ad, "Bd": gains.Bd, "C": gains.C, "L": gains.L, "h": h,
                 "node_rows": rows, "noise": noise}
    opts = {k: getattr(su, k) for k in ("u_min", "u_max", "u_rate")
            if getattr(su, k, None) is not None}
    ctrl_cfg = {"gains": gains, "law": law, "predictors": predictors, "h": h, "n": n,
                "ref": ref, "node_rows": rows, "relay_ports": p_relay, "port": p_c, "key": key,
                "log_dir": log_dir, "options": opts,
                "delays": delays if predictors == "oracle" else None}
    procs = {("relay", i): ctx.Process(target=relay_proc, args=(
        p_relay[i], p_node[i], r[:, i], h, 0.5 if i == 0 else 0.0, duration_s + 2, q, sync, rf))
        for i in range(nn)}
    procs["plant"] = ctx.Process(target=plant_proc, args=(p_node[0], p_node, plant_cfg, n, q,
                                                           sync, key, log_dir))
    for i in range(1, nn):
        procs[("sensor", i)] = ctx.Process(target=sensor_proc, args=(
            i, len(rows[i]), p_node[i], n, h, q, sync, key, log_dir))
    procs["controller"] = ctx.Process(target=controller_proc, args=(ctrl_cfg, q, sync))
    # standby successors (not reporting ready) and the kill events, by tick
    events: list[tuple[int, Any, Any, str]] = []
    if kill is not None:
        events.append((kill[0], ("sensor", 1), ctx.Process(target=sensor_proc, args=(
            1, len(rows[1]), p_node[1], n, h, q, sync, key, log_dir, kill[1])), "node"))
    killed_ev = ctx.Event()
    if rst is not None:
        events.append((rst[0], "controller", ctx.Process(target=controller_proc, args=(
            ctrl_cfg, q, sync, rst, killed_ev)), "controller"))
    events.sort(key=lambda e: e[0])
    standbys = [e[2] for e in events]
    for p in list(procs.values()) + standbys:
        p.start()
    restarts: dict[str, Any] = {"node": 0, "controller": 0}
    killed: dict[str, int] = {}          # the pids of the killed processes
    res: dict[str, Any] = {"relays": {}, "sensors": {}}
    steal0 = steal1 = None
    try:
        ready, t_end = 0, time.monotonic() + 120
        while ready < len(procs):  # every process has imported, bound its socket, waits for t0
            try:
                sync[0].get(timeout=1.0)
                ready += 1
            except queue.Empty:
                dead = {str(k): p.exitcode for k, p in procs.items() if p.exitcode is not None}
                if dead or time.monotonic() > t_end:
                    raise SolverError(f"hil: processes did not start within 120 s (exited: "
                                      f"{dead or 'none'})") from None
        hn = int(h * 1e9)
        t0 = time.time_ns() + int(0.3e9)
        sync[2].value = t0
        sync[1].set()
        steal0 = steal_ticks()
        with realtime(bool(events), PRIO_CONTROLLER + 1):   # kills on time
            for k_ev, name, succ, kind in events:    # SIGKILL at the start of tick k_ev
                sleep_until(t0 + k_ev * hn)
                old = procs[name]
                os.kill(old.pid, signal.SIGKILL)
                old.join(timeout=5)
                procs[name] = succ
                standbys.remove(succ)
                restarts[kind] += 1
                killed[kind] = old.pid
                if kind == "controller":
                    killed_ev.set()
                if kind == "node":
                    restarts["killed_node_auth_dropped"] = last_dropped(log_dir, sensor_name(1))
        expect = len(procs)
        deadline = time.monotonic() + duration_s + 60
        got = 0
        while got < expect:
            try:
                kind, *rest = q.get(timeout=1.0)
            except queue.Empty:
                if time.monotonic() > deadline or any(
                        p.exitcode not in (None, 0) for p in procs.values()):
                    raise SolverError("hil: a process failed or did not report (exit codes "
                                      f"{ {str(k): p.exitcode for k, p in procs.items()} })"
                                      ) from None
                continue
            got += 1
            if kind == "plant":
                res["X"], res["auth_plant"] = rest
            elif kind == "relay":
                res["relays"][rest[0]] = rest[1]
            elif kind == "sensor":
                res["sensors"][rest[0]] = rest[1]
            elif kind == "controller":
                res["ctrl"] = rest[0]
        steal1 = steal_ticks()
    finally:
        for p in standbys:                    # a kill tick never reached
            p.terminate()
        for p in procs.values():
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
    c = res["ctrl"]
    arrs = {"U": c["U"], "late": c["late"], "comp": c["comp"], "step": c["step"],
            "inside": c["inside"]}
    down = np.zeros(n, dtype=bool)
    if c["first_tick"] > 0:                   # the killed controller's ticks: from its log
        old = log_arrays(os.path.join(log_dir, LOG_NAME), n, m, c["first_tick"])
        for k in arrs:
            arrs[k][: c["first_tick"]] = old[k][: c["first_tick"]]
        down = old["down"]
        down[: c["first_tick"]] |= ~np.isfinite(arrs["late"][: c["first_tick"]])
    restarts["controller_down_ticks"] = int(down.sum())
    late, comp, U = arrs["late"], arrs["comp"], arrs["U"]
    X = res["X"]
    fig = _figures(X, U, ref, gains, su, h)
    sent = np.isfinite(late)
    miss = sent & (np.nan_to_num(late) > 0.5 * h * 1e6)
    wake = late - comp
    missed = int(miss.sum())
    steal = (100.0 * (steal1[0] - steal0[0]) / max(1, steal1[1] - steal0[1])
             if steal0 is not None and steal1 is not None else None)
    auth = None if key is None else {"controller": c["auth"], "plant": res.get("auth_plant"),
                                     **{f"node{i}": res["sensors"].get(i, {}).get("auth")
                                        for i in range(1, nn)}}
    U1 = U[:, 0] if m == 1 else U
    return {
        "law": law, "ticks": n, "h": h, "nodes": rows, "realtime_sched": bool(c["rt_active"]),
        "missed_ticks": missed, "missed_pct": 100.0 * missed / max(1, int(sent.sum())),
        "missed_woke_late": int(np.sum(miss & (np.nan_to_num(wake) > 0.25 * h * 1e6))),
        "host_steal_pct": steal,
        "wake_late_us": {"p50": _pct(wake, 50), "p99": _pct(wake, 99),
                         "max": float(np.nanmax(wake))},
        "lateness_us": {"p50": _pct(late, 50), "p99": _pct(late, 99),
                        "max": float(np.nanmax(late))},
        "compute_us": {"p50": _pct(comp, 50), "p99": _pct(comp, 99)},
        "step_us": {"p50": _pct(arrs["step"], 50), "p99": _pct(arrs["step"], 99)},
        "summary": fig,
        "relays": res["relays"], "sensors": res["sensors"], "pid": c["pid"],
        "controller": {k: c.get(k) for k in ("first_tick", "restored_tick", "replayed_ticks",
                                             "read_ms", "resume_ms",
                                             "wake_to_resume_ms",
                                             "log_cut_bytes", "state") if k in c},
        "monitor": c["monitor"], "auth": auth, "killed_pids": killed,
        "faults": fault_summary(res["relays"], restarts,
                                auth is not None and auth_dropped(auth)),
        "x": X, "u": U1, "late_us": late, "wake_us": wake, "inside_region": arrs["inside"],
    }

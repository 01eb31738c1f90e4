"""Fault injection and recovery of ``wncs hil``: the ``--fault KIND:T0-T1`` parser, the controller
checkpoint a restarted controller process resumes from (the last complete line of its flushed
log), the re-warm of its predictors, and the run summary's fault and drop counts."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

#: the faults a relay can inject (``Relay(faults=...)``)
RELAY_FAULTS = ("loss", "duplicate", "reorder", "replay", "forge")


def parse_faults(items: list[str] | tuple[str, ...], h: float) -> dict[str, Any]:
    """``--fault`` values -> the ``faults`` of :func:`run_hil` (ticks). Each item:
    ``KIND:T0-T1`` [s] for a relay fault (loss, duplicate, reorder, replay, forge),
    ``kill_node:T_KILL-T_RESTART`` (node 1's process) or ``restart_controller:T_KILL[-T_RESUME]``
    (the controller process killed at T_KILL, a new one serving from T_RESUME, default the
    next tick). Returns kill_node and restart_controller as (k_kill, k_resume)."""
    from ..errors import InputError

    out: dict[str, Any] = {}
    for it in items:
        kind, _, span = it.partition(":")
        try:
            t = [float(x) for x in span.split("-")]
        except ValueError:
            t = []
        ticks = [int(round(x / h)) for x in t]
        if kind in RELAY_FAULTS and len(ticks) == 2 and 0 <= ticks[0] < ticks[1]:
            out.setdefault(kind, []).append((ticks[0], ticks[1]))
        elif kind == "kill_node" and len(ticks) == 2 and 0 < ticks[0] < ticks[1]:
            out[kind] = (ticks[0], ticks[1])
        elif kind == "restart_controller" and 1 <= len(ticks) <= 2 and 0 < ticks[0] \
                and (len(ticks) == 1 or ticks[0] < ticks[1]):
            out[kind] = (ticks[0], ticks[1] if len(ticks) == 2 else ticks[0] + 1)
        else:
            raise InputError(f"--fault {it!r}: expected KIND:T0-T1 with KIND one of "
                             f"{', '.join(RELAY_FAULTS)}, kill_node:T_KILL-T_RESTART or "
                             "restart_controller:T_KILL[-T_RESUME] (seconds, increasing)")
    return out


#: the Controller's state a restart restores (attributes of the controller, its estimator, law
#: D's fusion estimator, the monitor's counters and the guards' counters and last good
#: reference); the rest (gains, predictors) is rebuilt, the predictors re-warmed (:func:`rewarm`)
_CKPT = {"ctrl": ("y", "have", "_have_all", "ts_new", "sample_new", "rtt", "Hhat", "H",
                  "w", "zeta", "xhat", "xlaw", "u", "k", "_track_all", "rejected", "stale"),
         "est": ("x", "_z"),
         "fusion": ("y", "have", "tag", "held", "held_tag", "newest", "x"),
         "monitor": ("inside", "ticks_outside", "excursion", "longest"),
         "guards": ("counts", "r_good")}


def checkpoint(ctrl: Any) -> dict[str, Any]:
    """The controller's restorable state as JSON-ready lists and numbers (after prepare_next)."""
    W = min(ctrl.nb, 2 * ctrl.hmax)    # the commands a step can still read (H <= horizon_max)
    js = range(max(0, ctrl.k - W + 1), ctrl.k + 1)
    out: dict[str, Any] = {"ubuf": {"j0": js.start, "u": ctrl.ubuf[[j % ctrl.nb for j in js]].tolist()}}
    for part, names in _CKPT.items():
        obj = ctrl if part == "ctrl" else getattr(ctrl, part, None)
        if obj is None:
            continue
        d = out.setdefault(part, {})
        for nm in names:
            if hasattr(obj, nm):
                v = getattr(obj, nm)
                d[nm] = dict(v) if isinstance(v, dict) else np.asarray(v).tolist()
    return out


def restore(ctrl: Any, ck: dict[str, Any]) -> None:
    """Load :func:`checkpoint` output into a fresh ``ctrl`` (arrays in place: views stay)."""
    ck = dict(ck)
    ub = ck.pop("ubuf")
    for i, row in enumerate(ub["u"]):
        j = (ub["j0"] + i) % ctrl.nb
        ctrl.ubuf[j] = ctrl.ubuf[j + ctrl.nb] = row
    for part, d in ck.items():
        obj = ctrl if part == "ctrl" else getattr(ctrl, part)
        for nm, v in d.items():
            cur = getattr(obj, nm)
            if isinstance(cur, np.ndarray):
                cur[...] = np.asarray(v, dtype=cur.dtype).reshape(cur.shape)
            else:
                setattr(obj, nm, v)


def rewarm(ctrl: Any, rtts: list[list[int]]) -> None:
    """Re-warm a restored controller's predictors: feed them the logged RTTs [ticks] of the
    last ticks (oldest first) as ``Controller.step`` does (in ms); a recurrent predictor (GRU)
    then holds the state those inputs give, a persistence predictor its last value."""
    h_ms = 1000.0 * ctrl.h
    for rtt in rtts:
        if ctrl.multi:
            ctrl.predictors[0].update([v * h_ms for v in rtt[:int(ctrl.predictors[0].n_nodes)]])
        else:
            for i, pr in enumerate(ctrl.predictors[: ctrl.nnodes]):
                pr.update(float(rtt[i]) * h_ms)
    for prep in ctrl._prepares:
        prep()


def read_log_tail(path: str, nbytes: int = 1 << 22) -> tuple[list[bytes], int]:
    """The complete lines of the last ``nbytes`` of a log (the first, maybe cut, dropped unless
    the file is shorter) and the length of an incomplete last line (a process killed while
    writing it), which is cut off the file so that an appended line starts on its own."""
    with open(path, "r+b") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - nbytes))
        buf = f.read()
        cut = len(buf) - (buf.rfind(b"\n") + 1)
        if cut:
            f.truncate(size - cut)
            buf = buf[: len(buf) - cut]
    lines = buf.split(b"\n")[:-1]
    if size > nbytes and lines:
        lines = lines[1:]
    return [ln for ln in lines if ln.strip()], cut


def last_dropped(log_dir: str | None, name: str = "sensor2.csv") -> int | None:
    """A killed sensor node's drop count: the last column of its log's last line."""
    if log_dir is None:
        return None
    with open(os.path.join(log_dir, name)) as f:
        last = f.readlines()[-1]
    return int(last.rsplit(",", 1)[1])


def add_counts(a: dict[str, int], b: dict[str, int]) -> dict[str, int]:
    return {k: a.get(k, 0) + b.get(k, 0) for k in set(a) | set(b)}


def auth_dropped(auth: dict[str, dict[str, int] | None]) -> dict[str, int]:
    """Unauthentic datagrams dropped, per drop reason, summed over the endpoints' counts."""
    from ..runtime.auth import DROPS

    parts = [p or {} for p in auth.values()]
    return {r: sum(p.get(r, 0) for p in parts) for r in DROPS}


def fault_summary(relays: dict, restarts: dict[str, int], drops: Any) -> dict[str, Any]:
    """Every fault the run saw: injected at the relays (per kind, both relays), restarts, and
    the unauthentic datagrams the endpoints dropped (False without a key)."""
    inj: dict[str, int] = {}
    for st in relays.values():
        for k, v in (st.get("faults") or {}).items():
            inj[k] = inj.get(k, 0) + v
    return {"injected": inj, "node_restarts": restarts["node"],
            "controller_restarts": restarts["controller"], "auth_dropped": drops,
            "killed_node_auth_dropped": restarts.get("killed_node_auth_dropped"),
            "controller_down_ticks": restarts.get("controller_down_ticks", 0)}

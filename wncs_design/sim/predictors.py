"""The RTT predictors a simulation gives laws B and C: persistence, oracle (the trace's own future),
the shipped GRU (when it fits the plant's h and node count), and one predictor shared by several
controllers so each tick's update runs once."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import InputError
from ..runtime.predictor import OraclePredictor, PersistencePredictor, RttPredictor
from .delays import LinkDelays

# ----------------------------------------------------------------------------- predictors


def make_predictors(kind: str, h: float, delays: LinkDelays | None = None,
                    nnodes: int = 2) -> list[RttPredictor]:
    """Predictors for the ``nnodes`` nodes (paper: Sensor1, Sensor2) of ``kind``: "persistence",
    "oracle" (the true round trips of the packets being sent, eq. (30) without error),
    "const:N", "gru" (the shipped GRU predictor, two nodes), or a predictor file (one
    multi-node file, or "PATH1,PATH2,...", one per node)."""
    if kind == "persistence":
        return [PersistencePredictor(h) for _ in range(nnodes)]
    if kind == "oracle":
        if delays is None:
            raise InputError("the oracle predictor needs the delays")
        return [OraclePredictor(np.where(delays.up[:, i] >= 0,
                                         delays.down[:, i] + delays.up[:, i], 0))
                for i in range(nnodes)]
    from ..runtime.predictor import load_predictor

    paths = kind.split(",")
    if len(paths) == 1:
        if kind.startswith("const:"):
            return [load_predictor(kind, h) for _ in range(nnodes)]
        return [load_predictor(kind, h)]  # one multi-node predictor file (rtt1, rtt2)
    return [load_predictor(p, h) for p in paths[:nnodes]]


class SharedPredictor:
    """One predictor serving several controllers of one simulation.

    Every controller on a trace sees the same packet timestamps (the delays do not depend on
    the law), hence the same RTTs, so the predictor's answer at tick k is the same for all:
    it is computed once and replayed to the others. A proxy whose input ever differs from the
    recorded one gets its own private predictor (built by ``factory``) from then on.
    """

    def __init__(self, factory: Callable[[], RttPredictor]) -> None:
        self.factory = factory
        self.pred = factory()
        self.calls: list[tuple[bytes, Any]] = []

    def proxy(self) -> _SharedProxy:
        return _SharedProxy(self)


class _SharedProxy:
    def __init__(self, owner: SharedPredictor) -> None:
        self.owner = owner
        self.i = 0
        self.private: RttPredictor | None = None
        self.n_nodes = int(getattr(owner.pred, "n_nodes", 1))

    def update(self, rtt_ms):
        key = np.asarray(rtt_ms, dtype=float).tobytes()
        o = self.owner
        i = self.i
        self.i += 1
        if self.private is not None:
            return self.private.update(rtt_ms)
        if i == len(o.calls):
            out = o.pred.update(rtt_ms)
            o.calls.append((key, np.copy(out)))
            return out
        if o.calls[i][0] == key:
            return np.copy(o.calls[i][1])
        self.private = o.factory()  # diverging inputs: replay history into a fresh predictor
        for _k, _ in o.calls[:i]:
            self.private.update(np.frombuffer(_k))
        return self.private.update(rtt_ms)

    def reset(self) -> None:
        pass


#: sample time [s] the shipped GRU predictor was trained at (two nodes, the paper's links)
SHIPPED_PREDICTOR_H = 0.005


def default_predictor_kind(h: float | None = None, nnodes: int = 2) -> str:
    """The shipped GRU predictor if present ("gru"), else "persistence". For a plant with
    another sample time ``h`` [s] or another number of nodes than the GRU's (trained at
    h = 5 ms on two nodes) "persistence", with a warning saying so."""
    from ..formats.predictor import default_predictor_path

    if not default_predictor_path().exists():
        return "persistence"
    if (h is not None and abs(h - SHIPPED_PREDICTOR_H) > 1e-9) or nnodes != 2:
        import warnings

        warnings.warn(f"the shipped GRU RTT predictor was trained at h = "
                      f"{SHIPPED_PREDICTOR_H * 1e3:g} ms on 2 nodes; this plant has h = "
                      f"{(h or SHIPPED_PREDICTOR_H) * 1e3:g} ms, {nnodes} node(s): using the "
                      f"persistence predictor", stacklevel=2)
        return "persistence"
    return "gru"

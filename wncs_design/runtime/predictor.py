"""RTT predictor interface used by the runtime, and small numpy-only predictors.

The runtime asks each node's predictor, once per tick, for the prediction horizon in samples:
``horizon = predictor.update(rtt_ms)`` where ``rtt_ms`` is the node's current RTT under the hold
rule of eq. (3) (age of the newest echoed controller timestamp, in ms). The shipped GRU predictor
(``wncs_design.rtt``: GRU (21)-(25), H-step rollout, smoother (27)-(29), rounding (30)) satisfies
this protocol; the classes here are test doubles and fallbacks with the same interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import DataError


@runtime_checkable
class RttPredictor(Protocol):
    """Streaming RTT predictor: one ``update`` per control tick.

    update(rtt_ms) -> predicted horizon H_hat_k in samples (eq. (30)), an int >= 0.
    reset() -> forget the history (a fresh run).
    """

    def update(self, rtt_ms: float) -> int: ...

    def reset(self) -> None: ...


class ConstantPredictor:
    """Always predicts ``horizon`` samples (consistency tests of eq. (41) with fixed H)."""

    def __init__(self, horizon: int) -> None:
        self.horizon = int(horizon)

    def update(self, rtt_ms: float) -> int:  # noqa: ARG002 (RttPredictor protocol)
        return self.horizon

    def reset(self) -> None:
        pass


class PersistencePredictor:
    """Predicts the last measured RTT: H_hat = round(rtt_ms / (1000 h)) (30) with y_GRU = RTT."""

    def __init__(self, h: float) -> None:
        self.h_ms = 1000.0 * float(h)
        self.last = 0

    def update(self, rtt_ms: float) -> int:
        if np.isfinite(rtt_ms) and rtt_ms >= 0:
            self.last = int(round(rtt_ms / self.h_ms))
        return self.last

    def reset(self) -> None:
        self.last = 0


class OraclePredictor:
    """Knows the future: returns ``future[k + lead]`` (samples) at its k-th update.

    Used to separate the value of the control law from the quality of the RTT prediction.
    """

    def __init__(self, future_samples: Sequence[int] | np.ndarray, lead: int = 0) -> None:
        self.future = np.asarray(future_samples, dtype=np.int64)
        self.lead = int(lead)
        self.k = 0

    def update(self, rtt_ms: float) -> int:  # noqa: ARG002 (RttPredictor protocol)
        i = min(self.k + self.lead, len(self.future) - 1)
        self.k += 1
        return int(self.future[i]) if i >= 0 else 0

    def reset(self) -> None:
        self.k = 0


def load_predictor(path: str, h: float, nodes: Sequence[str] | None = None) -> RttPredictor:
    """Load a predictor file (``wncs-predictor/1`` or ``/2``, any node kind: GRU, AR, Markov,
    RFC 6298, persistence; :func:`wncs_design.runtime.baselines.from_predictor_file`, numpy
    inference); ``"gru"`` is the shipped default predictor. ``nodes`` picks node models by
    name (None: all nodes in the file, one multi-node predictor).

    ``path`` may also be ``"persistence"`` or ``"const:N"`` for the built-in doubles.
    """
    if path == "persistence":
        return PersistencePredictor(h)
    if path.startswith("const:"):
        return ConstantPredictor(int(path.split(":", 1)[1]))
    from ..formats.predictor import default_predictor_path, read_predictor
    from .baselines import from_predictor_file

    pf = read_predictor(default_predictor_path() if path == "gru" else path)
    try:
        return from_predictor_file(pf, nodes)
    except ValueError as e:  # a readable file the runtime cannot run (e.g. tau <= the horizon)
        raise DataError(f"the runtime cannot use it: {e}", file=str(path)) from None

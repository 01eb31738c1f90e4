"""Streaming linear (AR), Markov-chain, RFC 6298 and persistence RTT predictors (numpy only).

The runtime twins of the offline baselines of ``wncs_design.rtt.baselines``, with the
:class:`~wncs_design.runtime.predictor.RttPredictor` interface of the GRU: one ``update(rtt_ms)``
per tick returns H^_k = max(floor, Round(y / h)) (30), y the prediction of RTT[k+H] in ms
(lead = H + 1 samples after the newest, as the GRU's rollout y_GRU[k+H]); ``last_prediction_ms``
holds y. No smoother: y is the baseline's own prediction, equal to the offline one (tests: 1e-9).

- :class:`ArPredictor`: x[t] = a0 + sum_i a_i x[t-i] rolled out lead times, composed once into
  y = c + w . [x[t], .., x[t-L+1]] (L multiply-adds per tick).
- :class:`MarkovPredictor`: y = (P^lead m)[s], s = min(S - 1, Round(x[t] / state_ms)) (a lookup).
- :class:`SrttPredictor`: SRTT <- (1 - alpha) SRTT + alpha x[t] (RFC 6298, first SRTT = x[0]).
- :class:`HoldPredictor`: y = x[t] (persistence, floored like the others).
- :class:`NodeSetPredictor`: one predictor per node behind one multi-node ``update``.

Per-tick cost: a few microseconds in CPython (``benchmarks/bench_rtt.py``). A non-finite sample
holds the previous one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..formats.predictor import BaselineModel, NodeModel, PredictorFile
from .gru_rollout import DEFAULT_HORIZON
from .smoother import FLOOR_SAMPLES


class _Stream:
    """Common part: hold rule for non-finite samples, rounding (30) and the floor."""

    def __init__(self, horizon: int, h_ms: float, floor: int | None) -> None:
        self.horizon, self.lead = int(horizon), int(horizon) + 1
        self.h_ms, self.floor = float(h_ms), floor
        self.last_prediction_ms = math.nan
        self._last = math.nan

    def _sample(self, rtt_ms: float) -> float:
        v = float(rtt_ms)
        if not math.isfinite(v):
            v = self._last if math.isfinite(self._last) else 0.0
        self._last = v
        return v

    def _horizon(self, y: float) -> int:
        self.last_prediction_ms = y
        H = math.floor(y / self.h_ms + 0.5)                        # (30), half-up
        return H if self.floor is None else max(self.floor, H)      # Section V-C

    def reset(self) -> None:
        self.last_prediction_ms = math.nan
        self._last = math.nan


class ArPredictor(_Stream):
    """Linear AR(L) predictor; coef = [a0, a1 .. aL] (ms), rolled out lead = H + 1 steps."""

    def __init__(self, coef: np.ndarray, horizon: int = DEFAULT_HORIZON, h_ms: float = 5.0,
                 floor: int | None = FLOOR_SAMPLES) -> None:
        super().__init__(horizon, h_ms, floor)
        coef = np.asarray(coef, dtype=np.float64)
        L = coef.size - 1
        # affine companion map on [1; x[t] .. x[t-L+1]], composed lead times: first state row
        M = np.zeros((L + 1, L + 1))
        M[0, 0] = 1.0
        M[1, :] = coef
        M[2:, 1:-1] = np.eye(L - 1)
        row = np.linalg.matrix_power(M, self.lead)[1]
        self.c, self.w = float(row[0]), row[1:].tolist()
        self.n_lags = L
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._lags: list[float] | None = None

    def update(self, rtt_ms: float) -> int:
        v = self._sample(rtt_ms)
        if self._lags is None:
            self._lags = [v] * self.n_lags          # the first sample fills the history
        else:
            self._lags.insert(0, v)
            self._lags.pop()
        y = self.c
        for a, b in zip(self.w, self._lags, strict=True):
            y += a * b
        return self._horizon(y)


class MarkovPredictor(_Stream):
    """Markov chain on delay states: y = (P^lead mean)[min(S-1, Round(x / state_ms))]."""

    def __init__(self, P: np.ndarray, mean: np.ndarray, state_ms: float,
                 horizon: int = DEFAULT_HORIZON, h_ms: float = 5.0,
                 floor: int | None = FLOOR_SAMPLES) -> None:
        super().__init__(horizon, h_ms, floor)
        self.v = (np.linalg.matrix_power(np.asarray(P, dtype=np.float64), self.lead)
                  @ np.asarray(mean, dtype=np.float64)).tolist()
        self.state_ms, self.top = float(state_ms), len(self.v) - 1

    def update(self, rtt_ms: float) -> int:
        s = math.floor(self._sample(rtt_ms) / self.state_ms + 0.5)
        return self._horizon(self.v[min(max(s, 0), self.top)])


class SrttPredictor(_Stream):
    """RFC 6298 smoothed RTT (the same prediction for every horizon)."""

    def __init__(self, alpha: float = 1.0 / 8.0, horizon: int = DEFAULT_HORIZON,
                 h_ms: float = 5.0, floor: int | None = FLOOR_SAMPLES) -> None:
        super().__init__(horizon, h_ms, floor)
        self.alpha = float(alpha)
        self.srtt = math.nan

    def reset(self) -> None:
        super().reset()
        self.srtt = math.nan

    def update(self, rtt_ms: float) -> int:
        v = self._sample(rtt_ms)
        s = self.srtt
        self.srtt = v if math.isnan(s) else (1.0 - self.alpha) * s + self.alpha * v
        return self._horizon(self.srtt)


class HoldPredictor(_Stream):
    """Persistence: y = the newest sample."""

    def __init__(self, horizon: int = DEFAULT_HORIZON, h_ms: float = 5.0,
                 floor: int | None = FLOOR_SAMPLES) -> None:
        super().__init__(horizon, h_ms, floor)

    def update(self, rtt_ms: float) -> int:
        return self._horizon(self._sample(rtt_ms))


class NodeSetPredictor:
    """Several single-node predictors as one multi-node predictor (``n_nodes``, array out)."""

    def __init__(self, preds: Sequence) -> None:
        self.preds = list(preds)
        self._prepares = [p.prepare for p in self.preds if hasattr(p, "prepare")]

    @property
    def n_nodes(self) -> int:
        return len(self.preds)

    def update(self, rtt_ms) -> np.ndarray:
        x = rtt_ms if isinstance(rtt_ms, list) else np.asarray(rtt_ms, np.float64).reshape(-1).tolist()
        if len(x) != len(self.preds):
            raise ValueError(f"expected {len(self.preds)} RTT values, got {len(x)}")
        return np.array([p.update(v) for p, v in zip(self.preds, x, strict=True)], dtype=np.int64)

    def prepare(self) -> None:
        for prep in self._prepares:
            prep()

    def reset(self) -> None:
        for p in self.preds:
            p.reset()


def node_predictor(m: NodeModel | BaselineModel, horizon: int = DEFAULT_HORIZON,
                   floor: int | None = FLOOR_SAMPLES):
    """The streaming predictor of one node model of a predictor file (any kind)."""
    kw = {"horizon": horizon, "h_ms": m.sample_period_ms, "floor": floor}
    if m.kind == "gru":
        from .gru import GruPredictor

        return GruPredictor([m], horizon=horizon, floor=floor)
    if m.kind == "ar":
        return ArPredictor(m.arrays["coef"], **kw)
    if m.kind == "markov":
        return MarkovPredictor(m.arrays["P"], m.arrays["mean"], m.attrs["state_ms"], **kw)
    if m.kind == "rfc6298":
        return SrttPredictor(m.attrs["alpha"], **kw)
    return HoldPredictor(**kw)


def from_predictor_file(pf: PredictorFile, nodes: Sequence[str] | None = None,
                        horizon: int = DEFAULT_HORIZON, floor: int | None = FLOOR_SAMPLES):
    """Runtime predictor of a file: GRU-only files -> one GruPredictor (stacked nodes); any
    other kind -> one predictor per node (a NodeSetPredictor when there are several)."""
    models = pf.nodes if nodes is None else [pf.node(n) for n in nodes]
    if all(m.kind == "gru" for m in models):
        from .gru import GruPredictor

        return GruPredictor(models, horizon=horizon, floor=floor)
    preds = [node_predictor(m, horizon, floor) for m in models]
    return preds[0] if len(preds) == 1 else NodeSetPredictor(preds)

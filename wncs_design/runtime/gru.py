"""Streaming GRU RTT predictor used by the runtime: rollout (IV-B), smoother (27)-(29), (30).

API (numpy only; no torch)::

    from wncs_design.runtime.gru import GruPredictor
    pred = GruPredictor.from_file("predictor.h5")        # every node in the file, in order
    pred = GruPredictor.from_default()                   # the shipped predictor (2 nodes)
    H = pred.update([rtt1_ms, rtt2_ms])  # once per control tick -> int64 array (nodes,)
    one = GruPredictor.from_file(path, nodes=["sensor2"])   # a single node:
    h2 = one.update(rtt2_ms)            # -> int (satisfies wncs_design.runtime.predictor's
    one.reset()                         #    RttPredictor protocol: update(float) -> int, reset())

``update`` takes, per node, the RTT the controller sees this tick in ms (the hold rule of
eq. (3): age of the newest echoed timestamp, d_k * h; for node 1 the *doubled* RTT1 when the
model says ``rtt_doubled``, Section V-D: the network traces already hold it doubled). It runs
the H-step rollout (default H = 7, :class:`wncs_design.runtime.gru_rollout.FastRollout`), smooths
y_GRU[k+H] with (27)-(29) (r = 0.05, q = 20), and returns H^_k = max(5, Round(yhat / h)) (30),
floored at the constant delay of 5 samples (Section V-C; ``floor=None`` turns the floor off).
A node whose file gives a running level (``level_alpha`` > 0, schema ``wncs-predictor/3``) is
fed z = RTT - l (scaled, clipped to +-``input_clip``) and predicts l + z^ (a few float
operations per tick more; :mod:`wncs_design.formats.predictor`); its smoother (27)-(29) acts
on the predicted change from the level l[k+1], so the smoothed prediction follows the level.
A non-finite sample is replaced by the node's previous one (hold). After an update,
``last_rollout_ms`` (nodes, H+1) holds y_GRU[k..k+H] and ``last_smoothed_ms`` (nodes,) yhat.
The first update fills the history with its sample (about 50 chain steps, a few ms once);
later updates cost one batched GRU step for the tau chains plus H small steps.

``dtype`` (default :data:`DEFAULT_DTYPE`, float32) is the rollout's arithmetic; float64 gives
the literal loop's numbers to ~1e-13 at about twice the cost (figures in
``benchmarks/bench_rtt.py``). The smoother and the rounding are float64 either way.
``engine``: ``"auto"`` (default) runs the float32 rollout in the compiled kernel
(:class:`wncs_design.runtime.gru_rollout.CompiledRollout`, built at install when a C compiler is there)
and otherwise in numpy (:class:`~wncs_design.runtime.gru_rollout.FastRollout`); ``"numpy"`` or
``"compiled"`` force one (``"compiled"`` raises ImportError when it was not built). The
environment variable ``WNCS_ROLLOUT=numpy`` makes ``"auto"`` pick numpy. ``self.engine`` says
which one runs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import DTypeLike

from ..formats.predictor import NodeModel, PredictorFile, default_predictor_path, read_predictor
from .gru_rollout import DEFAULT_HORIZON, CompiledRollout, FastRollout, compiled_available
from .smoother import FLOOR_SAMPLES, Q_PAPER, R_PAPER

# Arithmetic of the runtime rollout. float32: about half the per-tick cost of float64, within
# ~1e-6 of it in scaled units (~1e-4 ms) and the same horizons on long traces (measured in
# benchmarks/bench_rtt.py; tested in tests/test_rtt.py). float64 stays available.
DEFAULT_DTYPE = np.float32


class GruPredictor:
    """Streaming H-step GRU RTT predictor for one or more nodes (see the module docstring)."""

    def __init__(self, models: Sequence[NodeModel], horizon: int = DEFAULT_HORIZON,
                 r: float = R_PAPER, q: float = Q_PAPER, floor: int | None = FLOOR_SAMPLES,
                 smooth: bool = True, dtype: DTypeLike = DEFAULT_DTYPE,
                 engine: str = "auto") -> None:
        if not models:
            raise ValueError("no node models")
        if not (r >= 0 and q > 0):
            raise ValueError(f"need r >= 0 and q > 0, got r={r}, q={q}")
        self.models = list(models)
        self.horizon = int(horizon)
        self.floor = floor
        self.smooth = smooth
        self.dtype = np.dtype(dtype)
        self.r, self.q = float(r), float(q)
        M = len(self.models)
        self.h_ms = np.array([m.sample_period_ms for m in self.models])
        self._h_list = self.h_ms.tolist()
        self._off = np.array([m.offset_ms for m in self.models])
        self._scale = np.array([m.scale_ms for m in self.models])
        self._off_c, self._scale_c = self._off[:, None], self._scale[:, None]
        self._off_list, self._scale_list = self._off.tolist(), self._scale.tolist()
        # running-level inputs (formats.predictor): per node alpha (0: fixed offset) and clip
        self._alpha = [float(m.level_alpha) for m in self.models]
        self._clip = [math.inf if m.input_clip is None else float(m.input_clip)
                      for m in self.models]
        self._relative = any(a > 0.0 for a in self._alpha)
        # nodes with the same shapes share one stacked engine
        groups: dict[tuple[int, int, int], list[int]] = {}
        for i, m in enumerate(self.models):
            groups.setdefault((m.params.hidden, m.params.n_lags, m.tau), []).append(i)
        self.engine = _pick_engine(engine, self.dtype)
        self._engines = [(np.array(idx), self._make_engine([self.models[i].params for i in idx],
                                                           tau=key[2]))
                         for key, idx in groups.items()]
        self._one = self._engines[0][1] if len(self._engines) == 1 else None
        self._prepares = [eng.prepare for _, eng in self._engines if hasattr(eng, "prepare")]
        self._y = np.empty((M, self.horizon + 1))
        self.reset()

    def _make_engine(self, params, tau: int) -> FastRollout | CompiledRollout:
        if self.engine == "compiled":
            return CompiledRollout(params, tau=tau, horizon=self.horizon)
        return FastRollout(params, tau=tau, horizon=self.horizon, dtype=self.dtype)

    @classmethod
    def from_file(cls, path: str | os.PathLike, nodes: Sequence[str] | None = None,
                  **kw) -> GruPredictor:
        pf = read_predictor(path)
        return cls.from_predictor_file(pf, nodes, **kw)

    @classmethod
    def from_predictor_file(cls, pf: PredictorFile, nodes: Sequence[str] | None = None,
                            **kw) -> GruPredictor:
        models = pf.nodes if nodes is None else [pf.node(n) for n in nodes]
        return cls(models, **kw)

    @classmethod
    def from_default(cls, nodes: Sequence[str] | None = None, **kw) -> GruPredictor:
        return cls.from_file(default_predictor_path(), nodes, **kw)

    @property
    def n_nodes(self) -> int:
        return len(self.models)

    def reset(self) -> None:
        """Forget the history: the next update starts a fresh run."""
        for _, eng in self._engines:
            eng.started = False
        M = len(self.models)
        self._last = [math.nan] * M                # the last finite RTT per node (ms)
        self._level = [math.nan] * M               # running level l[k+1] per node (ms)
        self._raw = np.full((M, self.horizon + 1), np.nan)   # last rollout, scaled units
        self._yhat: list[float] | None = None      # smoother state (27)-(29), per node
        self._smoothed = [math.nan] * M
        self._p = 0.0                              # p[k] is the same for every node

    @property
    def last_rollout_ms(self) -> np.ndarray:
        """y_GRU[k..k+H] of the last update in ms, (nodes, H+1) (NaN before the first); for a
        running-level node the RTTs l[j] + z^[j] that the predicted z^ give."""
        y = self._raw * self._scale_c
        y += self._off_c
        if self._relative:
            for i, a in enumerate(self._alpha):
                if a > 0.0:
                    y[i] = _level_carried(self._raw[i].tolist(), self._scale_list[i],
                                          self._off_list[i], a, self._level[i])
        return y

    @property
    def last_smoothed_ms(self) -> np.ndarray:
        """yhat[k+H] (28) of the last update in ms, (nodes,) (NaN before the first)."""
        return np.array(self._smoothed)

    def prepare(self) -> None:
        """Optional, between ticks (after this tick's horizon has been used): precompute the
        part of the next update that does not depend on the next RTT (compiled engine: ~2/3 of
        the chains' step; a no-op for numpy). Same numbers with or without it."""
        for prep in self._prepares:
            prep()

    def _feed(self, rtt_ms: Sequence[float] | float | np.ndarray) -> list[float]:
        """One tick of the rollout: store its scaled result; return y_GRU[k+H] per node (ms).

        Per-tick work on a handful of values is done on Python floats (IEEE double, the
        numbers of the equivalent numpy expressions): at these sizes every numpy call costs
        more than its arithmetic, and this is the runtime's latency path."""
        if isinstance(rtt_ms, np.ndarray):
            x = rtt_ms.reshape(-1).tolist()
        elif isinstance(rtt_ms, (int, float)):
            x = [rtt_ms]
        else:
            x = list(rtt_ms)
        if len(x) != len(self.models):
            raise ValueError(f"expected {len(self.models)} RTT values, got {len(x)}")
        last, off, scale = self._last, self._off_list, self._scale_list
        xs = []
        for i, v in enumerate(x):
            v = float(v)
            if not math.isfinite(v):            # hold the node's previous sample
                v = last[i] if math.isfinite(last[i]) else off[i]   # nothing held: the offset
            last[i] = v
            a = self._alpha[i]
            if a > 0.0:                         # relative to the running level l[k]
                lv = self._level[i]
                z = 0.0 if math.isnan(lv) else v - lv          # l[0] = RTT[0]
                self._level[i] = v if (math.isnan(lv) or a == 1.0) else lv + a * z   # l[k+1]
                c = self._clip[i]
                xs.append(min(max((z - off[i]) / scale[i], -c), c))
            else:
                xs.append((v - off[i]) / scale[i])
        if self._one is not None:
            raw = self._one.step(xs)
        else:
            raw = np.empty_like(self._y)
            xa = np.array(xs)
            for idx, eng in self._engines:
                raw[idx] = eng.step(xa[idx])
        self._raw = raw
        if self._relative:                      # l[k+1+H] + z^[k+1+H] per node (Python floats)
            return [_level_carried(row, s, o, a, lv)[-1] if a > 0.0 else row[-1] * s + o
                    for row, s, o, a, lv in zip(raw.tolist(), scale, off, self._alpha,
                                                self._level, strict=True)]
        return [v * s + o for v, s, o in zip(raw[:, -1].tolist(), scale, off, strict=True)]

    def rollout_ms(self, rtt_ms: Sequence[float] | float) -> np.ndarray:
        """Feed one tick; return y_GRU[k..k+H] in ms, (nodes, H+1) (no smoothing/rounding)."""
        self._feed(rtt_ms)
        return self.last_rollout_ms

    def update(self, rtt_ms: Sequence[float] | float) -> np.ndarray | int:
        """One control tick: RTTs seen now (ms) -> predicted horizon H^_k in samples (30)."""
        y = self._feed(rtt_ms)
        if self._relative:
            # a running-level node: (27)-(29) smooth the predicted change from the level l[k+1]
            # (the cell's own output), not the level itself, which the last samples give
            base = [lv if a > 0.0 else 0.0 for lv, a in zip(self._level, self._alpha, strict=True)]
            y = [v - b for v, b in zip(y, base, strict=True)]
        # (27)-(29) on Python floats (the same numbers as KalmanSmoother)
        if not self.smooth:
            yh = y
        elif self._yhat is None:
            yh = self._yhat = y
        else:
            pr = self._p + self.r
            K = pr / (pr + self.q)                                      # (27)
            yh = self._yhat = [a + K * (b - a) for a, b in zip(self._yhat, y, strict=True)]  # (28)
            self._p = (1.0 - K) * pr                                    # (29)
        if self._relative:
            yh = [v + b for v, b in zip(yh, base, strict=True)]
        self._smoothed = yh
        H = [math.floor(v / h + 0.5) for v, h in zip(yh, self._h_list, strict=True)]  # (30), half-up
        if self.floor is not None:
            H = [max(self.floor, v) for v in H]                         # Section V-C
        return H[0] if self.n_nodes == 1 else np.array(H, dtype=np.int64)


def _level_carried(row: list[float], scale: float, off: float, alpha: float,
                   level: float) -> list[float]:
    """A running-level node's rollout in ms: RTT^[j] = l[j] + z^[j], z^[j] = off + scale row[j]
    (row: the scaled rollout, H + 1 values), l[j + 1] = l[j] + alpha z^[j] from l = ``level``."""
    out = []
    for v in row:
        z = v * scale + off
        out.append(level + z)
        level += alpha * z
    return out


def _pick_engine(engine: str, dtype: np.dtype) -> str:
    """'auto' -> 'compiled' for float32 when the kernel is built (and WNCS_ROLLOUT != numpy)."""
    if engine not in ("auto", "numpy", "compiled"):
        raise ValueError(f"engine must be 'auto', 'numpy' or 'compiled', got {engine!r}")
    if engine == "compiled" and dtype != np.float32:
        raise ValueError("the compiled rollout is float32 only")
    if engine == "auto":
        use = (dtype == np.float32 and os.environ.get("WNCS_ROLLOUT", "") != "numpy"
               and compiled_available())
        return "compiled" if use else "numpy"
    return engine

"""Predictor files: per node, a GRU (weights, input scaling) or a baseline, with provenance (HDF5).

Schema ``wncs-predictor/2`` (written when every GRU node has a fixed input offset),
``wncs-predictor/3`` (written when a GRU node's input is relative to a running level, which
readers of /2 must not take for a fixed offset); ``wncs-predictor/1`` (GRU nodes only) still
reads::

    /                       attrs: schema, n_nodes, node_names (comma separated), created
    /provenance             attrs: tool, version, time, trace files + sha256, command facts
    /nodes/<name>           attrs: kind (one of KINDS; absent in /1: "gru"), sample_period_ms,
                                   node, rtt_doubled
      kind "gru"            attrs: cell = "paper-gru-reset-before-matmul", tau, n_lags, hidden,
                                   input_offset_ms, input_scale_ms, sample_period_ms, node,
                                   rtt_doubled (bool: trained on the doubled RTT1, Section V-D);
                                   /3 only: input_level_alpha (a, 0 < a <= 1), input_clip
                            datasets: W_r W_z W_h (hidden, n_lags), U_r U_z U_h (hidden, hidden),
                                      b_r b_z b_h (hidden,), V (hidden,), c (1,)
      kind "ar"             datasets: coef (1 + n_lags,) = [a0, a1 .. aL] of x[t] = a0 + sum a_i x[t-i]
      kind "markov"         attrs: state_ms; datasets: P (S, S) row-stochastic transitions of the
                                   state round(x / state_ms) capped at S - 1, mean (S,) RTT per state
      kind "rfc6298"        attrs: alpha (SRTT gain)
      kind "persistence"    nothing more
    /nodes/<name>/training  attrs: epochs, best_epoch, train_mse, val_mse, seed, lr, ... (scaled)

Scaling: the GRU sees x = (RTT_ms - input_offset_ms) / input_scale_ms and its output y maps back
as RTT_ms = input_offset_ms + input_scale_ms * y.

Running level (/3, ``input_level_alpha`` = a > 0): the GRU's series is the RTT relative to an
exponentially weighted level, z[t] = RTT[t] - l[t] with l[0] = RTT[0] and l[t+1] = l[t] + a z[t]
(a = 1: l[t+1] = RTT[t], the series of differences), scaled as above and clipped to
+-input_clip; its output is the next z, and the prediction of RTT[t+1] is l[t+1] + z^[t+1]
(``wncs_design.runtime.gru``). Whatever the network's typical RTT, the cell sees the same
range of inputs, so a level its training data lacked does not put it out of range.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from .gainfile import read_facts, write_facts

_F32_MAX = float(np.finfo(np.float32).max)
GRU_NAMES = ("W_r", "W_z", "W_h", "U_r", "U_z", "U_h", "b_r", "b_z", "b_h", "V", "c")


@dataclass(frozen=True)
class GruParams:
    """Weights of one paper GRU, eq. (21)-(25), float64 C-contiguous.

    W_r, W_z, W_h : (hidden, n_lags);  U_r, U_z, U_h : (hidden, hidden);
    b_r, b_z, b_h : (hidden,);  V : (hidden,) (the single output row);  c : float.
    """

    W_r: np.ndarray
    W_z: np.ndarray
    W_h: np.ndarray
    U_r: np.ndarray
    U_z: np.ndarray
    U_h: np.ndarray
    b_r: np.ndarray
    b_z: np.ndarray
    b_h: np.ndarray
    V: np.ndarray
    c: float
    # fused copies for the fast paths (derived, not compared)
    W_rzh: np.ndarray = field(init=False, repr=False, compare=False)
    b_rzh: np.ndarray = field(init=False, repr=False, compare=False)
    U_rz: np.ndarray = field(init=False, repr=False, compare=False)
    U_hT: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        f = lambda a: np.ascontiguousarray(np.asarray(a, dtype=np.float64))  # noqa: E731
        for name in GRU_NAMES[:-1]:
            object.__setattr__(self, name, f(getattr(self, name)))
        object.__setattr__(self, "V", f(self.V).reshape(-1))
        object.__setattr__(self, "c", float(np.asarray(self.c, dtype=np.float64).reshape(-1)[0]))
        if self.W_r.ndim != 2:
            raise DataError(f"GRU weight W_r has shape {self.W_r.shape}, expected (hidden, n_lags)",
                            field="W_r")
        n, m = self.W_r.shape
        expect = {
            "W_r": (n, m), "W_z": (n, m), "W_h": (n, m),
            "U_r": (n, n), "U_z": (n, n), "U_h": (n, n),
            "b_r": (n,), "b_z": (n,), "b_h": (n,), "V": (n,),
        }
        for name, shape in expect.items():
            a = getattr(self, name)
            if a.shape != shape:
                raise DataError(f"GRU weight {name} has shape {a.shape}, expected {shape}",
                                field=name)
            if not np.all(np.abs(a) <= _F32_MAX):
                raise DataError(f"GRU weight {name} has non-finite entries or entries beyond "
                                "float32 (the rollout's type)", field=name)
        if not abs(self.c) <= _F32_MAX:
            raise DataError("GRU output bias c is not finite (or beyond float32)", field="c")
        object.__setattr__(self, "W_rzh", f(np.concatenate([self.W_r, self.W_z, self.W_h]).T))
        object.__setattr__(self, "b_rzh", f(np.concatenate([self.b_r, self.b_z, self.b_h])))
        object.__setattr__(self, "U_rz", f(np.concatenate([self.U_r, self.U_z]).T))
        object.__setattr__(self, "U_hT", f(self.U_h.T))

    @property
    def hidden(self) -> int:
        return self.W_r.shape[0]

    @property
    def n_lags(self) -> int:
        return self.W_r.shape[1]

    def as_dict(self) -> dict[str, np.ndarray]:
        """The eleven named weights of eq. (21)-(25) (c as a length-1 array)."""
        d = {name: getattr(self, name) for name in GRU_NAMES[:-1]}
        d["c"] = np.array([self.c])
        return d

    @classmethod
    def random(cls, hidden: int, n_lags: int = 5, seed: int = 0, scale: float = 1.0
               ) -> GruParams:
        """Random weights, uniform(-scale/sqrt(hidden), +scale/sqrt(hidden)) like PyTorch's init."""
        rng = np.random.default_rng(seed)
        k = scale / np.sqrt(hidden)
        u = lambda *s: rng.uniform(-k, k, size=s)  # noqa: E731
        return cls(W_r=u(hidden, n_lags), W_z=u(hidden, n_lags), W_h=u(hidden, n_lags),
                   U_r=u(hidden, hidden), U_z=u(hidden, hidden), U_h=u(hidden, hidden),
                   b_r=u(hidden), b_z=u(hidden), b_h=u(hidden), V=u(hidden), c=float(u(1)[0]))


SCHEMA = "wncs-predictor/2"
#: written instead of SCHEMA when a GRU node's input is relative to a running level
SCHEMA_LEVEL = "wncs-predictor/3"
SCHEMAS_READ = ("wncs-predictor/1", SCHEMA, SCHEMA_LEVEL)
#: elements of one GRU weight at most (a 2,000-unit U matrix)
_MAX_WEIGHTS = 4_000_000
#: the longest input window [samples] (the paper: 50)
_MAX_TAU = 100_000
CELL = "paper-gru-reset-before-matmul"
#: node kinds of a predictor file: the paper GRU and the baselines of ``wncs_design.rtt.baselines``
KINDS = ("gru", "ar", "markov", "rfc6298", "persistence")


@dataclass(frozen=True)
class NodeModel:
    """One node's trained predictor: GRU weights, window length and scaling (ms)."""

    name: str
    params: GruParams
    tau: int = 50
    offset_ms: float = 0.0
    scale_ms: float = 1.0
    sample_period_ms: float = 5.0
    node: int = 0
    rtt_doubled: bool = False
    training: dict[str, Any] = field(default_factory=dict)
    #: 0: the input is the RTT itself (fixed offset); 0 < a <= 1: the RTT relative to the running
    #: level l[t+1] = l[t] + a (RTT[t] - l[t]) (module docstring; 1: differences)
    level_alpha: float = 0.0
    #: with a running level, the scaled input is clipped to +-input_clip (None: not clipped)
    input_clip: float | None = None

    kind = "gru"

    def to_scaled(self, rtt_ms: np.ndarray | float) -> np.ndarray:
        return (np.asarray(rtt_ms, dtype=np.float64) - self.offset_ms) / self.scale_ms

    def to_ms(self, y: np.ndarray | float) -> np.ndarray:
        return self.offset_ms + self.scale_ms * np.asarray(y, dtype=np.float64)


def relative_to_level(x: np.ndarray, alpha: float) -> np.ndarray:
    """z[t] = x[t] - l[t], l[0] = x[0], l[t+1] = l[t] + alpha z[t]; x itself for alpha = 0. (N,)."""
    x = np.asarray(x, dtype=np.float64)
    if alpha == 0.0 or x.size == 0:
        return x.copy()
    if alpha == 1.0:
        return np.diff(x, prepend=x[0])
    z, lv = [], float(x[0])
    for v in x.tolist():                      # the runtime's recursion, once over a series
        z.append(v - lv)
        lv += alpha * z[-1]
    return np.array(z)


_BASELINE_DATA = {"ar": ("coef",), "markov": ("P", "mean"), "rfc6298": (), "persistence": ()}
_BASELINE_ATTRS = {"ar": (), "markov": ("state_ms",), "rfc6298": ("alpha",), "persistence": ()}


@dataclass(frozen=True)
class BaselineModel:
    """One node's non-GRU predictor (kind "ar", "markov", "rfc6298" or "persistence"), in ms.

    arrays: "ar": coef (1 + n_lags,); "markov": P (S, S), mean (S,). attrs: "markov": state_ms;
    "rfc6298": alpha. Checked on construction (a bad file is a DataError naming the field).
    """

    name: str
    kind: str
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, float] = field(default_factory=dict)
    sample_period_ms: float = 5.0
    node: int = 0
    rtt_doubled: bool = False
    training: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in _BASELINE_DATA:
            raise DataError(f"kind is {self.kind!r}, expected one of {', '.join(KINDS)}",
                            field="kind")
        arr = {}
        for k in _BASELINE_DATA[self.kind]:
            if k not in self.arrays:
                raise DataError(f"missing dataset {k} of a {self.kind} predictor", field=k)
            a = np.ascontiguousarray(np.asarray(self.arrays[k], dtype=np.float64))
            if not np.all(np.isfinite(a)):
                raise DataError(f"{k} has non-finite entries", field=k)
            arr[k] = a
        at = {}
        for k in _BASELINE_ATTRS[self.kind]:
            if k not in self.attrs:
                raise DataError(f"missing attribute {k} of a {self.kind} predictor", field=k)
            at[k] = float(self.attrs[k])
        if self.kind == "ar" and (arr["coef"].ndim != 1 or arr["coef"].size < 2):
            raise DataError(f"coef has shape {arr['coef'].shape}, expected (1 + n_lags,)",
                            field="coef")
        if self.kind == "markov":
            P, m = arr["P"], arr["mean"]
            if P.ndim != 2 or P.shape[0] != P.shape[1] or m.shape != (P.shape[0],):
                raise DataError(f"P {P.shape} and mean {m.shape} must be (S, S) and (S,)",
                                field="P")
            if np.any(P < 0) or np.max(np.abs(P.sum(axis=1) - 1.0)) > 1e-9:
                raise DataError("P must be row-stochastic (entries >= 0, rows sum to 1)",
                                field="P")
            if not at["state_ms"] > 0:
                raise DataError(f"state_ms must be > 0, got {at['state_ms']}", field="state_ms")
        if self.kind == "rfc6298" and not 0.0 < at["alpha"] <= 1.0:
            raise DataError(f"alpha must be in (0, 1], got {at['alpha']}", field="alpha")
        object.__setattr__(self, "arrays", arr)
        object.__setattr__(self, "attrs", at)


@dataclass(frozen=True)
class PredictorFile:
    """The contents of a predictor file: node models in order, plus provenance."""

    nodes: list[NodeModel | BaselineModel]
    provenance: dict[str, Any] = field(default_factory=dict)
    path: str | None = None

    @property
    def kinds(self) -> list[str]:
        return [m.kind for m in self.nodes]

    def node(self, name: str) -> NodeModel | BaselineModel:
        for m in self.nodes:
            if m.name == name:
                return m
        raise DataError(f"no node {name!r} (has {', '.join(m.name for m in self.nodes)})",
                        file=self.path, field="nodes")


def write_predictor(path: str | os.PathLike, nodes: list[NodeModel | BaselineModel],
                    provenance: dict[str, Any] | None = None) -> None:
    """Write node models to an HDF5 predictor file atomically (schema ``wncs-predictor/2``, or
    ``/3`` when a GRU node's input is relative to a running level)."""
    import h5py

    from .._util.atomic import atomic_path

    if not nodes:
        raise ValueError("no node models to write")
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        level = any(getattr(m, "level_alpha", 0.0) > 0.0 for m in nodes)
        f.attrs["schema"] = SCHEMA_LEVEL if level else SCHEMA
        f.attrs["n_nodes"] = len(nodes)
        f.attrs["node_names"] = ",".join(m.name for m in nodes)
        f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
        write_facts(f.create_group("provenance"), dict(provenance or {}))
        g_nodes = f.create_group("nodes")
        for m in nodes:
            g = g_nodes.create_group(m.name)
            g.attrs.update({"kind": m.kind, "sample_period_ms": float(m.sample_period_ms),
                            "node": int(m.node), "rtt_doubled": np.bool_(m.rtt_doubled)})
            if isinstance(m, BaselineModel):
                g.attrs.update(m.attrs)
                for name, a in m.arrays.items():
                    g.create_dataset(name, data=a)
                write_facts(g.create_group("training"), dict(m.training))
                continue
            g.attrs.update({
                "cell": CELL, "tau": int(m.tau), "n_lags": m.params.n_lags,
                "hidden": m.params.hidden, "input_offset_ms": float(m.offset_ms),
                "input_scale_ms": float(m.scale_ms), "sample_period_ms": float(m.sample_period_ms),
                "node": int(m.node), "rtt_doubled": np.bool_(m.rtt_doubled),
            })
            if m.level_alpha > 0.0:
                g.attrs["input_level_alpha"] = float(m.level_alpha)
                if m.input_clip is not None:
                    g.attrs["input_clip"] = float(m.input_clip)
            for name, a in m.params.as_dict().items():
                g.create_dataset(name, data=np.asarray(a, dtype=np.float64))
            write_facts(g.create_group("training"), dict(m.training))


def read_predictor(path: str | os.PathLike) -> PredictorFile:
    """Read and validate a predictor file; any problem is a DataError naming file and field."""
    import h5py

    from .._util.limits import dataset_values, text_attr

    p = str(path)
    if not Path(p).is_file():
        raise DataError("no such predictor file", file=p)
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        raise DataError(f"not an HDF5 predictor file ({e})", file=p) from None
    with f:
        schema = text_attr(f.attrs.get("schema"))
        if schema not in SCHEMAS_READ:
            raise DataError(f"schema is {schema!r}, expected one of {', '.join(SCHEMAS_READ)}",
                            file=p, field="schema")
        g_nodes = f.get("nodes")
        if not isinstance(g_nodes, h5py.Group) or not len(g_nodes):
            raise DataError("no node models", file=p, field="nodes")
        listed = text_attr(f.attrs.get("node_names"))
        names = listed.split(",") if listed is not None else list(g_nodes)
        names = [n for n in names if n in g_nodes] or list(g_nodes)
        nodes = []
        for name in names:
            g = g_nodes[name]
            where = f"nodes/{name}"
            if not isinstance(g, h5py.Group):
                raise DataError("expected a group", file=p, field=where)
            kind = "gru" if "kind" not in g.attrs else text_attr(g.attrs["kind"])
            if kind not in KINDS:
                raise DataError(f"kind is {kind!r}, expected one of {', '.join(KINDS)}", file=p,
                                field=f"{where}.kind")
            if kind != "gru":
                nodes.append(_read_baseline(g, name, kind, p, where))
                continue
            cell = text_attr(g.attrs.get("cell"))
            if cell != CELL:
                raise DataError(f"cell is {cell!r}, expected {CELL!r}", file=p,
                                field=f"{where}.cell")
            missing = [k for k in GRU_NAMES if k not in g]
            if missing:
                raise DataError(f"missing weights {', '.join(missing)}", file=p, field=where)
            for k in ("tau", "input_offset_ms", "input_scale_ms"):
                if k not in g.attrs:
                    raise DataError("missing attribute", file=p, field=f"{where}.{k}")
            w = {k: dataset_values(g, k, file=p, field=f"{where}/{k}", max_size=_MAX_WEIGHTS)
                 for k in GRU_NAMES}
            if w["c"].size != 1:
                raise DataError(f"expected one value, got shape {w['c'].shape}", file=p,
                                field=f"{where}/c")
            try:
                params = GruParams(**w)
            except DataError as e:
                raise DataError(e.message, file=p, field=f"{where}/{e.field}") from None
            try:
                tau, scale, offset, period, node = (
                    _scalar(g.attrs[k], t) if k in g.attrs else default
                    for k, t, default in (("tau", int, None), ("input_scale_ms", float, None),
                                          ("input_offset_ms", float, None),
                                          ("sample_period_ms", float, 5.0), ("node", int, 0)))
                doubled = bool(_scalar(g.attrs.get("rtt_doubled", False), int))
            except (TypeError, ValueError, OverflowError):
                raise DataError("attributes tau, node (integers), input_offset_ms, "
                                "input_scale_ms, sample_period_ms (numbers) and rtt_doubled "
                                "(bool) must be scalars", file=p, field=where) from None
            if not 1 <= tau <= _MAX_TAU:
                raise DataError(f"tau must be in 1..{_MAX_TAU}, got {tau}", file=p,
                                field=f"{where}.tau")
            if not (np.isfinite(scale) and scale > 0 and np.isfinite(offset)):
                raise DataError("input scaling must be finite with scale > 0", file=p,
                                field=f"{where}.input_scale_ms")
            alpha, clip = _level_attrs(g, schema, p, where)
            training = _facts(g, "training", p, where)
            nodes.append(NodeModel(
                name=name, params=params, tau=tau, offset_ms=offset, scale_ms=scale,
                sample_period_ms=period, node=node, rtt_doubled=doubled, training=training,
                level_alpha=alpha, input_clip=clip))
        prov = _facts(f, "provenance", p, "")
    return PredictorFile(nodes=nodes, provenance=prov, path=p)


def _level_attrs(g: Any, schema: str, p: str, where: str) -> tuple[float, float | None]:
    """(level_alpha, input_clip) of a GRU node: (0, None) unless /3 names a running level."""
    if "input_level_alpha" not in g.attrs:
        if "input_clip" in g.attrs:
            raise DataError("input_clip without input_level_alpha", file=p,
                            field=f"{where}.input_clip")
        return 0.0, None
    if schema != SCHEMA_LEVEL:
        raise DataError(f"input_level_alpha needs schema {SCHEMA_LEVEL}, the file says {schema}",
                        file=p, field=f"{where}.input_level_alpha")
    try:
        alpha = _scalar(g.attrs["input_level_alpha"], float)
        clip = _scalar(g.attrs["input_clip"], float) if "input_clip" in g.attrs else None
    except (TypeError, ValueError, OverflowError):
        raise DataError("input_level_alpha and input_clip must be scalar numbers", file=p,
                        field=where) from None
    if not 0.0 < alpha <= 1.0:
        raise DataError(f"input_level_alpha must be in (0, 1], got {alpha}", file=p,
                        field=f"{where}.input_level_alpha")
    if clip is not None and not (np.isfinite(clip) and clip > 0):
        raise DataError(f"input_clip must be a finite number > 0, got {clip}", file=p,
                        field=f"{where}.input_clip")
    return alpha, clip


def _read_baseline(g, name: str, kind: str, p: str, where: str) -> BaselineModel:
    try:
        return BaselineModel(
            name=name, kind=kind, arrays={k: g[k][()] for k in _BASELINE_DATA[kind] if k in g},
            attrs={k: g.attrs[k] for k in _BASELINE_ATTRS[kind] if k in g.attrs},
            sample_period_ms=float(g.attrs.get("sample_period_ms", 5.0)),
            node=int(g.attrs.get("node", 0)), rtt_doubled=bool(g.attrs.get("rtt_doubled", False)),
            training=read_facts(g["training"]) if "training" in g else {})
    except DataError as e:
        raise DataError(e.message, file=p, field=f"{where}/{e.field}") from None
    except (AttributeError, KeyError, OSError, TypeError, ValueError) as e:
        raise DataError(f"unreadable baseline node ({e})", file=p, field=where) from None


def _scalar(v: Any, kind: type) -> Any:
    """A numeric attribute as ``kind`` (int: integral values only); TypeError/ValueError else."""
    if isinstance(v, str | bytes) or np.ndim(v) != 0:
        raise TypeError("not a scalar number")
    x = float(v)
    if kind is int:
        if x != int(x):
            raise ValueError("not an integer")
        return int(x)
    return x


def _facts(g: Any, key: str, p: str, where: str) -> dict:
    if key not in g:
        return {}
    try:
        return read_facts(g[key], file=p)
    except (OSError, TypeError, ValueError) as e:
        raise DataError(f"unreadable ({e})", file=p, field=f"{where}/{key}".lstrip("/")) from None


def default_predictor_path() -> Path:
    """Path of the predictor file shipped in the package, wncs_design/data/rtt_predictor_default.h5
    (trained on the default network preset). The file may be absent (a tree without the data
    file): ``sim.simulate.default_predictor_kind`` checks ``.exists()`` and falls back to the
    persistence predictor."""
    from importlib import resources

    return Path(str(resources.files("wncs_design") / "data" / "rtt_predictor_default.h5"))

"""YAML specs, loaded and validated in one place.

A system spec is one YAML file with the sections

- ``plant``   (required): the physical pendulum-manipulator template of eq. (33)-(34)
  (``type: pendulum_manipulator``) or a generic LTI plant (``type: state_space``, continuous or
  discrete A, B, C); both carry ``h`` [s] and the constant input delay ``L`` [samples];
- ``design``  : d_m, the d_M search range, LQR weights Q, R (8), Omega, Theta (9), Kalman noise
  covariances W, V (16), the G search bracket, the LMI criterion and solver options;
- ``network`` : nodes and their RTT model or trace file (validated in detail by
  :mod:`wncs_design.network`);
- ``requirements``: margins the report and ``wncs check`` judge pass/fail against;
- ``logs``    : I/O logs for ``wncs identify``; ``simulation``: options of ``wncs simulate``.
- ``monitor`` : the runtime monitor's action while the data's ages leave the gain file's certified
  running-loop region: ``action: alarm`` (default), ``hold``, or ``switch`` with ``law: A..D``.

Every error names the file, the line and the field path; unknown keys get a "did you mean" hint.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import SpecError
from ..lti.plant import Plant, pendulum_manipulator_AB, zoh

PENDULUM_STATES = ("alpha", "alpha_dot", "theta", "theta_dot")
PENDULUM_PARAMS = ("m1", "l1", "J1", "D", "L0", "a1", "a2", "b1", "g")
#: default plausibility bound of a pendulum angle output: 100 x the simulations' divergence
#: criterion (|alpha| > 30 deg), 52.4 rad; of a rate output: that angle covered in 10 samples
PENDULUM_ANGLE_BOUND = 100 * math.radians(30.0)


# ----------------------------------------------------------------------------- YAML with lines
class _Located:
    """Parsed YAML value plus a map from field path to 1-based line number."""

    def __init__(self, value: Any, lines: dict[str, int]) -> None:
        self.value = value
        self.lines = lines


def _compose(text: str, file: str) -> _Located:
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise SpecError(f"malformed YAML: {problem}", file=file, line=line) from None
    lines: dict[str, int] = {}
    loader = yaml.SafeLoader("")

    def build(n: yaml.Node, path: str) -> Any:
        lines[path] = n.start_mark.line + 1
        if isinstance(n, yaml.MappingNode):
            out: dict[str, Any] = {}
            for k, v in n.value:
                key = loader.construct_object(k)
                if not isinstance(key, str):
                    raise SpecError(
                        f"keys must be strings, got {key!r}", file=file, line=k.start_mark.line + 1
                    )
                sub = f"{path}.{key}" if path else key
                if key in out:
                    raise SpecError(
                        "duplicate key", file=file, line=k.start_mark.line + 1, field=sub
                    )
                lines[sub] = k.start_mark.line + 1
                out[key] = build(v, sub)
                lines.setdefault(sub, k.start_mark.line + 1)
            return out
        if isinstance(n, yaml.SequenceNode):
            return [build(v, f"{path}[{i}]") for i, v in enumerate(n.value)]
        try:
            return loader.construct_object(n, deep=True)
        except yaml.YAMLError as e:
            raise SpecError(f"bad value: {e}", file=file, line=n.start_mark.line + 1) from None

    if node is None:
        return _Located({}, {})
    return _Located(build(node, ""), lines)


class _Ctx:
    """Validation context: the file and its line map, for errors that name file:line: field."""

    def __init__(self, file: str, lines: dict[str, int]) -> None:
        self.file = file
        self.lines = lines

    def line_of(self, path: str) -> int | None:
        p = path
        while p:
            if p in self.lines:
                return self.lines[p]
            p = p.rsplit(".", 1)[0] if "." in p else (p.rsplit("[", 1)[0] if "[" in p else "")
        return None

    def error(self, path: str, message: str) -> SpecError:
        return SpecError(message, file=self.file, line=self.line_of(path), field=path or None)


def _check_keys(ctx: _Ctx, path: str, d: Any, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(d, dict):
        raise ctx.error(path, f"expected a mapping, got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            hint = difflib.get_close_matches(k, sorted(allowed), n=1)
            msg = f"unknown key {k!r}"
            msg += f" (did you mean {hint[0]!r}?)" if hint else f"; expected one of {sorted(allowed)}"
            raise ctx.error(f"{path}.{k}" if path else k, msg)
    for k in sorted(required):
        if k not in d:
            raise ctx.error(path, f"missing required field {k!r}")
    return d


def _yaml12_float(v: Any) -> Any:
    """PyYAML follows YAML 1.1, where ``1e-3`` (no dot) is a string; accept it as YAML 1.2 does."""
    if isinstance(v, str) and _FLOAT_RE.fullmatch(v.strip()):
        return float(v)
    return v


_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)")


def _number(ctx: _Ctx, path: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    v = _yaml12_float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.error(path, f"expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ctx.error(path, f"expected a finite number, got {v!r}")
    if positive and x <= 0:
        raise ctx.error(path, f"expected a positive number, got {v!r}")
    if nonneg and x < 0:
        raise ctx.error(path, f"expected a non-negative number, got {v!r}")
    return x


def _integer(ctx: _Ctx, path: str, v: Any, *, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ctx.error(path, f"expected an integer, got {v!r}")
    if minimum is not None and v < minimum:
        raise ctx.error(path, f"expected an integer >= {minimum}, got {v}")
    return int(v)


def _matrix(
    ctx: _Ctx, path: str, v: Any, shape: tuple[int | None, int | None] | None = None,
    *, diag_ok: bool = False,
) -> np.ndarray:
    """A matrix from a list of rows; with ``diag_ok`` a flat list is a diagonal and a scalar s
    is s * I (when the square size is known)."""
    v = _yaml12_float(v)
    if diag_ok and shape is not None and shape[0] is not None and shape[0] == shape[1]:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return _number(ctx, path, v) * np.eye(shape[0])
        if isinstance(v, list) and v and all(not isinstance(r, list) for r in v):
            d = np.array([_number(ctx, f"{path}[{i}]", x) for i, x in enumerate(v)])
            if d.size != shape[0]:
                raise ctx.error(path, f"expected {shape[0]} diagonal entries, got {d.size}")
            return np.diag(d)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [[v]]
    if not isinstance(v, list) or not v:
        raise ctx.error(path, f"expected a matrix (a list of rows), got {v!r}")
    rows = v if all(isinstance(r, list) for r in v) else None
    if rows is None:
        if shape is not None and shape[1] == 1:
            rows = [[x] for x in v]  # a column written as a flat list
        elif shape is not None and shape[0] == 1:
            rows = [v]
        else:
            raise ctx.error(path, "expected a list of rows (a matrix), got a flat list")
    width = len(rows[0])
    out = np.empty((len(rows), width))
    for i, r in enumerate(rows):
        if len(r) != width:
            raise ctx.error(f"{path}[{i}]", f"row has {len(r)} entries, expected {width}")
        for j, x in enumerate(r):
            out[i, j] = _number(ctx, f"{path}[{i}][{j}]", x)
    if shape is not None:
        r0, c0 = shape
        if (r0 is not None and out.shape[0] != r0) or (c0 is not None and out.shape[1] != c0):
            want = f"{r0 if r0 is not None else 'any'} x {c0 if c0 is not None else 'any'}"
            raise ctx.error(path, f"expected a {want} matrix, got {out.shape[0]} x {out.shape[1]}")
    return out


def _pair(ctx: _Ctx, path: str, v: Any, conv: Callable) -> tuple:
    if not isinstance(v, list) or len(v) != 2:
        raise ctx.error(path, f"expected a pair [low, high], got {v!r}")
    lo, hi = conv(ctx, f"{path}[0]", v[0]), conv(ctx, f"{path}[1]", v[1])
    if lo > hi:
        raise ctx.error(path, f"expected low <= high, got [{lo}, {hi}]")
    return lo, hi


def _names(ctx: _Ctx, path: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v) or not v:
        raise ctx.error(path, f"expected a non-empty list of names, got {v!r}")
    return tuple(v)


# ----------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class PlantSpec:
    """The validated ``plant`` section. ``build()`` gives the sampled :class:`Plant`."""

    kind: str
    h: float
    L: int
    A: np.ndarray | None
    B: np.ndarray | None
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    C_track: np.ndarray
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    tracked: tuple[str, ...]
    params: dict
    raw: dict
    #: (p,) |y_i| above it is implausible (the runtime rejects the value): ``plant.output_bounds``,
    #: default for the pendulum PENDULUM_ANGLE_BOUND (angles) / ... / (10 h) (rates), for a
    #: state-space plant None (the runtime's guards.DEFAULT_OUTPUT_BOUND)
    output_bounds: np.ndarray | None = None

    def build(self) -> Plant:
        return Plant(
            Ad=self.Ad, Bd=self.Bd, C=self.C, C_track=self.C_track, h=self.h, L=self.L,
            A=self.A, B=self.B, states=self.states, outputs=self.outputs, tracked=self.tracked,
            params=dict(self.params),
        )


def _selector(ctx: _Ctx, path: str, names: tuple[str, ...], states: tuple[str, ...]) -> np.ndarray:
    C = np.zeros((len(names), len(states)))
    for i, s in enumerate(names):
        if s not in states:
            hint = difflib.get_close_matches(s, states, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ctx.error(f"{path}[{i}]", f"unknown state {s!r}{extra}; states are {list(states)}")
        C[i, states.index(s)] = 1.0
    return C


def _parse_plant(ctx: _Ctx, d: Any) -> PlantSpec:
    if not isinstance(d, dict):
        raise ctx.error("plant", "expected a mapping")
    kind = d.get("type")
    if kind not in ("pendulum_manipulator", "state_space"):
        raise ctx.error("plant.type", f"expected 'pendulum_manipulator' or 'state_space', got {kind!r}")
    common = {"type", "h", "L", "outputs", "tracked", "note", "provenance", "output_bounds"}
    if kind == "pendulum_manipulator":
        _check_keys(ctx, "plant", d, common | {"params"}, {"h", "L", "params"})
        p = _check_keys(ctx, "plant.params", d["params"], set(PENDULUM_PARAMS) | {"note"},
                        set(PENDULUM_PARAMS) - {"g", "D"})
        params = {k: _number(ctx, f"plant.params.{k}", p[k]) for k in PENDULUM_PARAMS if k in p}
        params.setdefault("g", 9.81)
        params.setdefault("D", 0.0)
        for k in ("m1", "l1", "L0", "g"):
            if params[k] <= 0:
                raise ctx.error(f"plant.params.{k}", f"expected a positive number, got {params[k]}")
        if params["J1"] < 0 or params["D"] < 0:
            raise ctx.error("plant.params", "J1 and D must be non-negative")
        states = PENDULUM_STATES
        A, B = pendulum_manipulator_AB(**params)
        h = _number(ctx, "plant.h", d["h"], positive=True)
        Ad, Bd = zoh(A, B, h)
        outputs = _names(ctx, "plant.outputs", d.get("outputs", ["theta", "alpha"]))
        tracked = _names(ctx, "plant.tracked", d.get("tracked", ["theta"]))
        C = _selector(ctx, "plant.outputs", outputs, states)
        C_track = _selector(ctx, "plant.tracked", tracked, states)
    else:
        _check_keys(ctx, "plant", d, common | {"domain", "A", "B", "C", "C_track", "states"},
                    {"h", "L", "A", "B", "C", "domain"})
        domain = d["domain"]
        if domain not in ("continuous", "discrete"):
            raise ctx.error("plant.domain", f"expected 'continuous' or 'discrete', got {domain!r}")
        h = _number(ctx, "plant.h", d["h"], positive=True)
        M = _matrix(ctx, "plant.A", d["A"])
        if M.shape[0] != M.shape[1]:
            raise ctx.error("plant.A", f"expected a square matrix, got {M.shape[0]} x {M.shape[1]}")
        n = M.shape[0]
        Bm = _matrix(ctx, "plant.B", d["B"], (n, None))
        C = _matrix(ctx, "plant.C", d["C"], (None, n))
        C_track = _matrix(ctx, "plant.C_track", d["C_track"], (None, n)) if "C_track" in d else C[:1]
        states = _names(ctx, "plant.states", d["states"]) if "states" in d else tuple(
            f"x{i + 1}" for i in range(n))
        if len(states) != n:
            raise ctx.error("plant.states", f"expected {n} state names, got {len(states)}")
        outputs = _names(ctx, "plant.outputs", d["outputs"]) if "outputs" in d else tuple(
            f"y{i + 1}" for i in range(C.shape[0]))
        if len(outputs) != C.shape[0]:
            raise ctx.error("plant.outputs", f"expected {C.shape[0]} output names (rows of C)")
        tracked = _names(ctx, "plant.tracked", d["tracked"]) if "tracked" in d else tuple(
            f"r{i + 1}" for i in range(C_track.shape[0]))
        if domain == "continuous":
            A, B = M, Bm
            Ad, Bd = zoh(A, B, h)
        else:
            A = B = None
            Ad, Bd = M, Bm
        params = {}
    L = _integer(ctx, "plant.L", d["L"], minimum=0)
    if "output_bounds" in d:
        v = d["output_bounds"]
        if not isinstance(v, list) or len(v) != C.shape[0]:
            raise ctx.error("plant.output_bounds", f"expected a list of {C.shape[0]} positive "
                            f"numbers (one per output {list(outputs)}), got {v!r}")
        bounds = np.array([_number(ctx, f"plant.output_bounds[{i}]", x, positive=True)
                           for i, x in enumerate(v)])
    elif kind == "pendulum_manipulator":
        bounds = np.array([PENDULUM_ANGLE_BOUND / (1.0 if s in ("alpha", "theta") else 10 * h)
                           for s in outputs])
    else:
        bounds = None
    return PlantSpec(kind=kind, h=h, L=L, A=A, B=B, Ad=Ad, Bd=Bd, C=C, C_track=C_track,
                     states=states, outputs=outputs, tracked=tracked, params=params, raw=d,
                     output_bounds=bounds)


# ----------------------------------------------------------------------------- design
@dataclass(frozen=True)
class DesignSpec:
    """The validated ``design`` section (defaults where the spec is silent).

    Q (n, n), R (m, m): LQR weights of J1 (8). Omega (q, q), Theta (m, m): weights of J2 (9).
    kalman_W (n, n), kalman_V (p, p): process and measurement noise covariances of (16);
    kalman_W already includes ``input_noise * Bd Bd'`` (noise entering with the input).
    max_time_constant_s: slowest mode allowed for the delay-free loop Ad + Bd F0 of a
    synthesized gain (None: 5 x that of the LQR gain), so that delay robustness is not bought
    with a needlessly sluggish loop.
    """

    d_m: int
    d_M_range: tuple[int, int]
    Q: np.ndarray
    R: np.ndarray
    Omega: np.ndarray
    Theta: np.ndarray
    kalman_W: np.ndarray
    kalman_V: np.ndarray
    G_bracket: tuple[float, float]
    criterion: str
    solver: dict
    max_time_constant_s: float | None = None
    raw: dict = field(default_factory=dict)


def _psd(ctx: _Ctx, path: str, M: np.ndarray, strict: bool) -> np.ndarray:
    if not np.allclose(M, M.T, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise ctx.error(path, "expected a symmetric matrix")
    w = np.linalg.eigvalsh((M + M.T) / 2)
    if (strict and w.min() <= 0) or (not strict and w.min() < -1e-12 * max(1.0, w.max())):
        kind = "positive definite" if strict else "positive semidefinite"
        raise ctx.error(path, f"expected a {kind} matrix (smallest eigenvalue {w.min():.3g})")
    return (M + M.T) / 2


def _parse_design(ctx: _Ctx, d: Any, plant: PlantSpec) -> DesignSpec:
    d = {} if d is None else d
    _check_keys(ctx, "design", d, {"d_m", "d_M_range", "lqr", "integral", "kalman", "G_bracket",
                                   "criterion", "solver", "max_time_constant_s", "note"}, set())
    n, m = plant.Bd.shape
    p, q = plant.C.shape[0], plant.C_track.shape[0]
    d_m = _integer(ctx, "design.d_m", d.get("d_m", plant.L), minimum=0)
    rng = _pair(ctx, "design.d_M_range", d.get("d_M_range", [d_m, d_m + 60]),
                lambda c, pth, v: _integer(c, pth, v, minimum=0))
    if rng[0] < d_m:
        raise ctx.error("design.d_M_range", f"expected low >= d_m = {d_m}, got {rng[0]}")
    lqr = _check_keys(ctx, "design.lqr", d.get("lqr", {}), {"Q", "R"}, set())
    Q = _psd(ctx, "design.lqr.Q", _matrix(ctx, "design.lqr.Q", lqr.get("Q", [10.0, 1.0, 10.0, 1.0]
             if n == 4 else 1.0), (n, n), diag_ok=True), strict=False)
    R = _psd(ctx, "design.lqr.R", _matrix(ctx, "design.lqr.R", lqr.get("R", 1000.0), (m, m),
             diag_ok=True), strict=True)
    integ = _check_keys(ctx, "design.integral", d.get("integral", {}), {"Omega", "Theta"}, set())
    Omega = _psd(ctx, "design.integral.Omega", _matrix(ctx, "design.integral.Omega",
                 integ.get("Omega", 1.0), (q, q), diag_ok=True), strict=True)
    Theta = _psd(ctx, "design.integral.Theta", _matrix(ctx, "design.integral.Theta",
                 integ.get("Theta", 2.5e5), (m, m), diag_ok=True), strict=True)
    kal = _check_keys(ctx, "design.kalman", d.get("kalman", {}),
                      {"W", "V", "input_noise", "note"}, set())
    W = _psd(ctx, "design.kalman.W", _matrix(ctx, "design.kalman.W", kal.get("W", 0.0),
             (n, n), diag_ok=True), strict=False)
    input_noise = _number(ctx, "design.kalman.input_noise", kal.get("input_noise", 1000.0),
                          nonneg=True)
    W = W + input_noise * plant.Bd @ plant.Bd.T  # noise entering with the input: Bd s2 Bd'
    V = _psd(ctx, "design.kalman.V", _matrix(ctx, "design.kalman.V", kal.get("V", 1.0),
             (p, p), diag_ok=True), strict=True)
    G_bracket = _pair(ctx, "design.G_bracket", d.get("G_bracket", [-0.05, 0.05]),
                      lambda c, pth, v: _number(c, pth, v))
    criterion = d.get("criterion", "wirtinger")
    if not isinstance(criterion, str):
        raise ctx.error("design.criterion", f"expected a criterion name, got {criterion!r}")
    solver = d.get("solver", {})
    _check_keys(ctx, "design.solver", solver, {"name", "fallback", "eps", "max_iters", "verbose",
                                               "margin"}, set())
    tc = d.get("max_time_constant_s")
    if tc is not None:
        tc = _number(ctx, "design.max_time_constant_s", tc)
        if not tc > 0:
            raise ctx.error("design.max_time_constant_s", f"expected seconds > 0, got {tc}")
    return DesignSpec(d_m=d_m, d_M_range=rng, Q=Q, R=R, Omega=Omega, Theta=Theta, kalman_W=W,
                      kalman_V=V, G_bracket=G_bracket, criterion=criterion, solver=dict(solver),
                      max_time_constant_s=tc, raw=d)


# ----------------------------------------------------------------------------- network
@dataclass(frozen=True)
class NetworkSpec:
    """The ``network`` section: its shape is checked here, model parameters by the network module."""

    nodes: list[dict]
    correlated: bool
    rtt1_doubled: bool
    seed: int
    raw: dict


def parse_network(ctx: _Ctx, d: Any, path: str = "network") -> NetworkSpec:
    """Validate the shape of a network section (also used for standalone network YAML files)."""
    _check_keys(ctx, path, d, {"nodes", "correlated", "rtt1_doubled", "seed", "h", "note", "auth"},
                {"nodes"})
    if "auth" in d:
        _parse_auth(ctx, f"{path}.auth", d["auth"])
    nodes = d["nodes"]
    if not isinstance(nodes, list) or not nodes:
        raise ctx.error(f"{path}.nodes", "expected a non-empty list of nodes")
    for i, nd in enumerate(nodes):
        pth = f"{path}.nodes[{i}]"
        _check_keys(ctx, pth, nd, {"name", "model", "trace", "note"}, {"name"})
        if not isinstance(nd["name"], str):
            raise ctx.error(f"{pth}.name", "expected a node name")
        if ("model" in nd) == ("trace" in nd):
            raise ctx.error(pth, "expected exactly one of 'model' or 'trace'")
        if "model" in nd:
            _check_keys(ctx, f"{pth}.model", nd["model"], {"preset", "params"}, set())
            if "params" in nd["model"] and not isinstance(nd["model"]["params"], dict):
                raise ctx.error(f"{pth}.model.params", "expected a mapping of parameters")
        else:
            _check_keys(ctx, f"{pth}.trace", nd["trace"], {"file", "column"}, {"file"})
            if not isinstance(nd["trace"]["file"], str):
                raise ctx.error(f"{pth}.trace.file", "expected a file path")
    flags = {}
    for k, dflt in (("correlated", True), ("rtt1_doubled", True)):
        v = d.get(k, dflt)
        if not isinstance(v, bool):
            raise ctx.error(f"{path}.{k}", f"expected true or false, got {v!r}")
        flags[k] = v
    seed = _integer(ctx, f"{path}.seed", d.get("seed", 0), minimum=0)
    return NetworkSpec(nodes=nodes, correlated=flags["correlated"],
                       rtt1_doubled=flags["rtt1_doubled"], seed=seed, raw=d)


def _parse_auth(ctx: _Ctx, path: str, a: Any) -> dict:
    """``network.auth``: where the shared key of authenticated packets is (``runtime.auth``):
    exactly one of ``key_env`` (an environment variable's name) or ``key_file`` (a path,
    relative to the spec's folder); never the key itself."""
    _check_keys(ctx, path, a, {"key_env", "key_file", "note"}, set())
    if ("key_env" in a) == ("key_file" in a):
        raise ctx.error(path, "expected exactly one of 'key_env' (a variable name) or 'key_file' "
                              "(a path); the key itself never goes in the spec")
    for k in ("key_env", "key_file"):
        if k in a and not (isinstance(a[k], str) and a[k]):
            raise ctx.error(f"{path}.{k}", f"expected a non-empty string, got {a[k]!r}")
    if "key_env" in a and not all(c.isalnum() or c == "_" for c in a["key_env"]):
        raise ctx.error(f"{path}.key_env", f"expected an environment variable name "
                                           f"(letters, digits, _), got {a['key_env']!r}")
    return a


def spec_key(spec: Any) -> bytes | None:
    """The shared key named by ``spec.network.auth`` (None without one); DataError naming the
    variable or file when it is missing or shorter than 16 bytes."""
    from ..runtime.auth import load_key

    a = (spec.network.raw.get("auth") if spec.network is not None else None) or None
    if a is None:
        return None
    if "key_file" in a:
        return load_key(key_file=str(Path(spec.path).parent / a["key_file"]))
    return load_key(key_env=a["key_env"])


# ----------------------------------------------------------------------------- requirements
REQUIREMENT_KEYS = {"min_d_M", "max_rho", "stable_delays", "note"}


def _parse_requirements(ctx: _Ctx, d: Any) -> dict:
    d = {} if d is None else d
    _check_keys(ctx, "requirements", d, REQUIREMENT_KEYS, set())
    out: dict[str, Any] = {}
    if "min_d_M" in d:
        out["min_d_M"] = _integer(ctx, "requirements.min_d_M", d["min_d_M"], minimum=0)
    if "max_rho" in d:
        out["max_rho"] = _number(ctx, "requirements.max_rho", d["max_rho"], positive=True)
    if "stable_delays" in d:
        out["stable_delays"] = _pair(ctx, "requirements.stable_delays", d["stable_delays"],
                                     lambda c, pth, v: _integer(c, pth, v, minimum=0))
    return out


# ----------------------------------------------------------------------------- system spec
@dataclass(frozen=True)
class SystemSpec:
    """A loaded, validated system spec: the plant, design, network, requirements and logs."""

    path: Path
    sha256: str
    plant: PlantSpec
    design: DesignSpec
    network: NetworkSpec | None
    requirements: dict
    logs: list[Path]
    simulation: dict
    raw: dict
    lines: dict[str, int]
    monitor: dict = field(default_factory=lambda: {"action": "alarm", "law": None})

    def line_of(self, path: str) -> int | None:
        """1-based line of a field path like ``design.lqr.Q`` (or of its nearest parent)."""
        return _Ctx(str(self.path), self.lines).line_of(path)

    def error(self, path: str, message: str) -> SpecError:
        """A :class:`SpecError` naming this file, the field's line and the field path."""
        return _Ctx(str(self.path), self.lines).error(path, message)

    def resolve(self, relative: str) -> Path:
        """A path written in the spec, relative to the spec's folder."""
        p = Path(relative)
        return p if p.is_absolute() else self.path.parent / p


TOP_KEYS = {"name", "description", "plant", "design", "network", "requirements", "logs",
            "simulation", "monitor", "provenance", "note"}


def _parse_monitor(ctx: _Ctx, d: Any) -> dict:
    """``monitor: {action: alarm | hold | switch, law: A..D}``: what the runtime controller
    does while the data's ages leave the certified region (runtime/monitor.py); ``law`` is the
    law switched to (required by, and only allowed with, ``switch``)."""
    from ..runtime.controller import LAWS as CONTROLLER_LAWS
    from ..runtime.monitor import ACTIONS as MONITOR_ACTIONS

    d = {} if d is None else d
    _check_keys(ctx, "monitor", d, {"action", "law", "note"}, set())
    action = d.get("action", "alarm")
    if action not in MONITOR_ACTIONS:
        raise ctx.error("monitor.action", f"expected one of {', '.join(MONITOR_ACTIONS)}, "
                                          f"got {action!r}")
    law = d.get("law")
    if action == "switch":
        if law not in CONTROLLER_LAWS:
            raise ctx.error("monitor.law" if "law" in d else "monitor",
                            f"action 'switch' needs law: one of {', '.join(CONTROLLER_LAWS)}, "
                            f"got {law!r}")
    elif law is not None:
        raise ctx.error("monitor.law", f"law is only used with action 'switch' (action is "
                                       f"{action!r})")
    return {"action": action, "law": law}


def read_yaml(path: str | Path) -> tuple[Any, _Ctx, bytes]:
    """Read a YAML file: (value, validation context with line numbers, raw bytes)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise SpecError("no such file", file=str(p)) from None
    except OSError as e:
        raise SpecError(f"cannot read: {e.strerror}", file=str(p)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError("not a UTF-8 text file (expected YAML)", file=str(p)) from None
    loc = _compose(text, str(p))
    return loc.value, _Ctx(str(p), loc.lines), data


def load_spec(path: str | Path) -> SystemSpec:
    """Load and validate a system spec file (YAML: plant, design, network, requirements).

    Parameters
    ----------
    path : str or Path
        The spec file, e.g. ``specs/pendulum_manipulator.yaml`` (:func:`default_spec_path`:
        the packaged paper system of Section V).

    Returns
    -------
    SystemSpec
        The validated spec: ``plant`` (its ``build()`` gives Ad, Bd of the ZOH (5)), ``design``
        (d_m, LQR weights of (8)-(9), Kalman (16), criterion), ``network``, ``requirements``,
        and the file's SHA-256.

    Raises
    ------
    SpecError
        ``FILE:LINE: FIELD.PATH: what was expected`` for a malformed or invalid field.
    """
    p = Path(path)
    value, ctx, data = read_yaml(p)
    if not isinstance(value, dict):
        raise SpecError("expected a mapping at the top level (plant:, design:, ...)", file=str(p))
    _check_keys(ctx, "", value, TOP_KEYS, {"plant"})
    plant = _parse_plant(ctx, value["plant"])
    design = _parse_design(ctx, value.get("design"), plant)
    network = parse_network(ctx, value["network"]) if value.get("network") is not None else None
    requirements = _parse_requirements(ctx, value.get("requirements"))
    logs_raw = value.get("logs", [])
    if not isinstance(logs_raw, list) or not all(isinstance(s, str) for s in logs_raw):
        raise ctx.error("logs", "expected a list of log file paths")
    logs = [(Path(s) if Path(s).is_absolute() else p.parent / s) for s in logs_raw]
    simulation = value.get("simulation", {}) or {}
    if not isinstance(simulation, dict):
        raise ctx.error("simulation", "expected a mapping")
    return SystemSpec(path=p, sha256=hashlib.sha256(data).hexdigest(), plant=plant,
                      design=design, network=network, requirements=requirements, logs=logs,
                      simulation=simulation, raw=value, lines=ctx.lines,
                      monitor=_parse_monitor(ctx, value.get("monitor")))


def default_spec_path() -> Path:
    """The packaged default spec: the paper's pendulum-on-manipulator system."""
    return Path(str(resources.files("wncs_design") / "data" / "pendulum_manipulator.yaml"))

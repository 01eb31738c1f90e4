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
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError
from ..lti.plant import Plant, pendulum_manipulator_AB, zoh
from . import schema as _schema
from .deployment import parse_deployment as _parse_deployment
from .rtt import parse_rtt
from .values import (  # noqa: F401 (re-exported: importer and netspec use them)
    _FLOAT_RE,
    FIELD_HINTS,
    _check_keys,
    _compose,
    _Ctx,
    _integer,
    _Located,
    _matrix,
    _names,
    _number,
    _pair,
    _yaml12_float,
)

PENDULUM_STATES = ("alpha", "alpha_dot", "theta", "theta_dot")
PENDULUM_PARAMS = ("m1", "l1", "J1", "D", "L0", "a1", "a2", "b1", "g")
#: default plausibility bound of a pendulum angle output: 100 x the simulations' divergence
#: criterion (|alpha| > 30 deg), 52.4 rad; of a rate output: that angle covered in 10 samples
PENDULUM_ANGLE_BOUND = 100 * math.radians(30.0)


PENDULUM_UNITS = {"alpha": "deg", "theta": "deg", "alpha_dot": "deg/s", "theta_dot": "deg/s",
                  "u": "deg"}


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
    #: input names (default u1.. ; the pendulum's "u")
    inputs: tuple[str, ...] = ()
    #: display unit per signal name (states, inputs, outputs): ``plant.units``
    units: dict = field(default_factory=dict)
    #: rows of C per network node (``plant.nodes``: output names per node; default one per output)
    node_rows: tuple[tuple[int, ...], ...] = ()
    #: actuator limits (m,) [model units] or None: ``plant.u_min``, ``u_max``, ``u_rate`` (per tick)
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    u_rate: np.ndarray | None = None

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


def _sampled(domain: str, M: np.ndarray, Bm: np.ndarray, h: float) -> tuple:
    """(A, B, Ad, Bd): a continuous (M, Bm) sampled by the ZOH (5); a discrete one as given
    (A, B None)."""
    if domain == "continuous":
        return (M, Bm, *zoh(M, Bm, h))
    return None, None, M, Bm


def _coeffs(ctx: _Ctx, path: str, v: Any) -> np.ndarray:
    if not isinstance(v, list) or not v or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ctx.error(path, f"expected a list of polynomial coefficients, highest power "
                              f"first (e.g. [1, 3, 2] for s^2 + 3 s + 2), got {v!r}")
    return np.array([float(x) for x in v])


def _parse_plant(ctx: _Ctx, d: Any) -> PlantSpec:
    if not isinstance(d, dict):
        raise ctx.error("plant", "expected a mapping")
    kind = d.get("type")
    if "type" not in d:
        raise ctx.error("plant", f"missing required field 'type' ({_schema.hint('plant', 'type')})")
    if kind not in _schema.PLANT_TYPES:
        raise ctx.error("plant.type", f"expected {_schema.hint('plant', 'type')}, got {kind!r}")
    if kind == "pendulum_manipulator":
        _check_keys(ctx, "plant", d, _schema.keys("plant", kind), _schema.required("plant", kind))
        p = _check_keys(ctx, "plant.params", d["params"], _schema.keys("plant.params"),
                        _schema.required("plant.params"))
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
    elif kind == "transfer_function":
        _check_keys(ctx, "plant", d, _schema.keys("plant", kind), _schema.required("plant", kind))
        domain = d["domain"]
        if domain not in _schema.DOMAINS:
            raise ctx.error("plant.domain", f"expected {_schema.hint('plant', 'domain')}, got {domain!r}")
        h = _number(ctx, "plant.h", d["h"], positive=True)
        num = _coeffs(ctx, "plant.num", d["num"])
        den = _coeffs(ctx, "plant.den", d["den"])
        while len(num) > 1 and num[0] == 0:
            num = num[1:]
        if den[0] == 0 or len(den) < 2:
            raise ctx.error("plant.den", "expected a polynomial of degree >= 1 with a non-zero "
                                         "leading coefficient (highest power first)")
        if len(num) >= len(den):
            raise ctx.error("plant.num", f"expected a strictly proper transfer function: degree "
                                         f"of num ({len(num) - 1}) < degree of den ({len(den) - 1})")
        n = len(den) - 1
        a_, b_ = den[1:] / den[0], np.concatenate([np.zeros(n - len(num)), num]) / den[0]
        M = np.zeros((n, n))               # controllable canonical form
        M[:-1, 1:] = np.eye(n - 1)
        M[-1] = -a_[::-1]
        Bm = np.zeros((n, 1))
        Bm[-1, 0] = 1.0
        C = b_[::-1].reshape(1, n)
        C_track = C.copy()
        states = tuple(f"x{i + 1}" for i in range(n))
        outputs = _names(ctx, "plant.outputs", d["outputs"]) if "outputs" in d else ("y1",)
        tracked = _names(ctx, "plant.tracked", d["tracked"]) if "tracked" in d else outputs
        if len(outputs) != 1 or len(tracked) != 1:
            raise ctx.error("plant.outputs", "a transfer function has one output: one name")
        A, B, Ad, Bd = _sampled(domain, M, Bm, h)
        params = {"num": num.tolist(), "den": den.tolist()}
    else:
        _check_keys(ctx, "plant", d, _schema.keys("plant", kind), _schema.required("plant", kind))
        domain = d["domain"]
        if domain not in ("continuous", "discrete"):
            raise ctx.error("plant.domain", f"expected {_schema.hint('plant', 'domain')}, got {domain!r}")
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
        A, B, Ad, Bd = _sampled(domain, M, Bm, h)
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
    m = np.asarray(Bd).reshape(len(states), -1).shape[1]
    dflt_in = ("u",) if kind == "pendulum_manipulator" else tuple(f"u{i + 1}" for i in range(m))
    inputs = _names(ctx, "plant.inputs", d["inputs"]) if "inputs" in d else dflt_in
    if len(inputs) != m:
        raise ctx.error("plant.inputs", f"expected {m} input names (columns of B), got {len(inputs)}")
    units = dict(PENDULUM_UNITS) if kind == "pendulum_manipulator" else {}
    if "units" in d:
        v = d["units"]
        known = set(states) | set(inputs) | set(outputs)
        if not isinstance(v, dict):
            raise ctx.error("plant.units", "expected a mapping of signal name to unit, e.g. "
                                           "{theta: deg}")
        for k, u in v.items():
            if k not in known:
                raise ctx.error(f"plant.units.{k}", f"unknown signal {k!r}; signals are "
                                                    f"{sorted(known)}")
            if not isinstance(u, str):
                raise ctx.error(f"plant.units.{k}", f"expected a unit string, got {u!r}")
            units[k] = u
    if "nodes" in d:
        v = d["nodes"]
        if not isinstance(v, list) or not v or not all(isinstance(r, list) and r for r in v):
            raise ctx.error("plant.nodes", f"expected a list of nodes, each a list of output "
                                           f"names from {list(outputs)}, e.g. {[[o] for o in outputs]}")
        node_rows = []
        for i, r in enumerate(v):
            for j, o in enumerate(r):
                if o not in outputs:
                    raise ctx.error(f"plant.nodes[{i}][{j}]", f"unknown output {o!r}; outputs "
                                                               f"are {list(outputs)}")
            node_rows.append(tuple(outputs.index(o) for o in r))
        flat = sorted(i for r in node_rows for i in r)
        if flat != list(range(len(outputs))):
            raise ctx.error("plant.nodes", f"every output {list(outputs)} must be carried by "
                                           f"exactly one node")
        node_rows = tuple(node_rows)
    else:
        node_rows = tuple((i,) for i in range(len(outputs)))
    lim = {}
    for k in ("u_min", "u_max", "u_rate"):
        if k in d:
            v = d[k]
            v = [v] * m if isinstance(v, (int, float)) and not isinstance(v, bool) else v
            if not isinstance(v, list) or len(v) != m:
                raise ctx.error(f"plant.{k}", f"expected a number or a list of {m} numbers "
                                              f"(one per input {list(inputs)}), got {d[k]!r}")
            lim[k] = np.array([_number(ctx, f"plant.{k}[{i}]", x, positive=(k == "u_rate"))
                               for i, x in enumerate(v)])
    if "u_min" in lim and "u_max" in lim and np.any(lim["u_min"] >= lim["u_max"]):
        raise ctx.error("plant.u_max", "expected u_max > u_min for every input")
    return PlantSpec(kind=kind, h=h, L=L, A=A, B=B, Ad=Ad, Bd=Bd, C=C, C_track=C_track,
                     states=states, outputs=outputs, tracked=tracked, params=params, raw=d,
                     output_bounds=bounds, inputs=inputs, units=units, node_rows=node_rows,
                     u_min=lim.get("u_min"), u_max=lim.get("u_max"), u_rate=lim.get("u_rate"))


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
    solver: the ``design.solver`` mapping (``design.synthesis.spec_solvers``: the SDP solvers
    it names, in order).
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
    _check_keys(ctx, "design", d, _schema.keys("design"), _schema.required("design"))
    n, m = plant.Bd.shape
    p, q = plant.C.shape[0], plant.C_track.shape[0]
    d_m = _integer(ctx, "design.d_m", d.get("d_m", plant.L), minimum=0)
    rng = _pair(ctx, "design.d_M_range", d.get("d_M_range", [d_m, d_m + 60]),
                lambda c, pth, v: _integer(c, pth, v, minimum=0))
    if rng[0] < d_m:
        raise ctx.error("design.d_M_range", f"expected low >= d_m = {d_m}, got {rng[0]}")
    lqr = _check_keys(ctx, "design.lqr", d.get("lqr", {}), _schema.keys("design.lqr"), set())
    Q = _psd(ctx, "design.lqr.Q", _matrix(ctx, "design.lqr.Q", lqr.get("Q", [10.0, 1.0, 10.0, 1.0]
             if n == 4 else 1.0), (n, n), diag_ok=True), strict=False)
    R = _psd(ctx, "design.lqr.R", _matrix(ctx, "design.lqr.R", lqr.get("R", 1000.0), (m, m),
             diag_ok=True), strict=True)
    integ = _check_keys(ctx, "design.integral", d.get("integral", {}),
                        _schema.keys("design.integral"), set())
    Omega = _psd(ctx, "design.integral.Omega", _matrix(ctx, "design.integral.Omega",
                 integ.get("Omega", 1.0), (q, q), diag_ok=True), strict=True)
    Theta = _psd(ctx, "design.integral.Theta", _matrix(ctx, "design.integral.Theta",
                 integ.get("Theta", 2.5e5), (m, m), diag_ok=True), strict=True)
    kal = _check_keys(ctx, "design.kalman", d.get("kalman", {}),
                      _schema.keys("design.kalman"), set())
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
    _check_keys(ctx, "design.solver", solver, _schema.keys("design.solver"), set())
    for k in ("name", "fallback"):
        if k in solver and not (isinstance(solver[k], str) and solver[k].strip()):
            raise ctx.error(f"design.solver.{k}", f"expected a solver name (IPM, CLARABEL, SCS "
                            f"or another of cvxpy's), got {solver[k]!r}")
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
    _check_keys(ctx, path, d, _schema.keys("network"), _schema.required("network"))
    if "auth" in d:
        _parse_auth(ctx, f"{path}.auth", d["auth"])
    nodes = d["nodes"]
    if not isinstance(nodes, list) or not nodes:
        raise ctx.error(f"{path}.nodes", "expected a non-empty list of nodes")
    for i, nd in enumerate(nodes):
        pth = f"{path}.nodes[{i}]"
        _check_keys(ctx, pth, nd, _schema.keys("network.nodes[]"),
                    _schema.required("network.nodes[]"))
        if not isinstance(nd["name"], str):
            raise ctx.error(f"{pth}.name", "expected a node name")
        if ("model" in nd) == ("trace" in nd):
            raise ctx.error(pth, "expected exactly one of 'model' or 'trace'")
        if "model" in nd:
            _check_keys(ctx, f"{pth}.model", nd["model"], _schema.keys("network.nodes[].model"),
                        set())
            if "params" in nd["model"] and not isinstance(nd["model"]["params"], dict):
                raise ctx.error(f"{pth}.model.params", "expected a mapping of parameters")
        else:
            _check_keys(ctx, f"{pth}.trace", nd["trace"], _schema.keys("network.nodes[].trace"),
                        _schema.required("network.nodes[].trace"))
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
REQUIREMENT_KEYS = _schema.keys("requirements")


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
    deployment: dict = field(default_factory=lambda: _parse_deployment(None, None))
    rtt: dict = field(default_factory=dict)  # section rtt with defaults (spec.rtt.parse_rtt)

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


TOP_KEYS = _schema.keys("")


def _parse_monitor(ctx: _Ctx, d: Any) -> dict:
    """``monitor: {action: alarm | hold | switch, law: A..D}``: what the runtime controller
    does while the data's ages leave the certified region (runtime/monitor.py); ``law`` is the
    law switched to (required by, and only allowed with, ``switch``)."""
    from ..runtime.controller import LAWS as CONTROLLER_LAWS
    from ..runtime.monitor import ACTIONS as MONITOR_ACTIONS

    d = {} if d is None else d
    _check_keys(ctx, "monitor", d, _schema.keys("monitor"), set())
    action = d.get("action", "alarm")
    if action not in MONITOR_ACTIONS:
        raise ctx.error("monitor.action", f"expected one of {', '.join(MONITOR_ACTIONS)}, "
                                          f"got {action!r}")
    law = d.get("law")
    if action == "switch":
        if law not in CONTROLLER_LAWS or law == "T":
            raise ctx.error("monitor.law" if "law" in d else "monitor",
                            f"action 'switch' needs law: one of "
                            f"{', '.join(x for x in CONTROLLER_LAWS if x != 'T')}, got {law!r}")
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
    _check_keys(ctx, "", value, TOP_KEYS, _schema.required(""))
    plant = _parse_plant(ctx, value["plant"])
    design = _parse_design(ctx, value.get("design"), plant)
    network = parse_network(ctx, value["network"]) if value.get("network") is not None else None
    requirements = _parse_requirements(ctx, value.get("requirements"))
    logs_raw = value.get("logs", [])
    if not isinstance(logs_raw, list) or not all(isinstance(s, str) for s in logs_raw):
        raise ctx.error("logs", "expected a list of log file paths")
    logs = [(Path(s) if Path(s).is_absolute() else p.parent / s) for s in logs_raw]
    simulation = value.get("simulation", {}) or {}
    _check_keys(ctx, "simulation", simulation, _schema.keys("simulation"), set())
    return SystemSpec(path=p, sha256=hashlib.sha256(data).hexdigest(), plant=plant,
                      design=design, network=network, requirements=requirements, logs=logs,
                      simulation=simulation, raw=value, lines=ctx.lines,
                      monitor=_parse_monitor(ctx, value.get("monitor")),
                      deployment=_parse_deployment(ctx, value.get("deployment")),
                      rtt=parse_rtt(ctx, value.get("rtt")))


def default_spec_path() -> Path:
    """The packaged default spec: the paper's pendulum-on-manipulator system."""
    return Path(str(resources.files("wncs_design") / "data" / "pendulum_manipulator.yaml"))

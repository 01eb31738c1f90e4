"""What a closed-loop simulation needs beyond the gains (issue 15): the names and units of the
signals, the assignment of measured outputs to network nodes, the reference per tracked output,
the measurement noise and the divergence limit per measured output, and the actuator limits.

Units: values inside the simulator are in the model's units (those of A, B, C: the pendulum's
angles in rad); a signal's ``unit`` is the one it is displayed in, ``per_unit`` the model units
per display unit (the pendulum's "deg": pi / 180, so a display value is model value / per_unit).

:func:`paper_setup` is the paper's configuration (Section V-D) and today's behavior of
``run_simulation`` for a gain file of the pendulum's shape without a spec: theta on node 0
(Sensor1, with the actuator), alpha on node 1 (Sensor2), the +-5 deg trapezoid on theta, uniform
+-1 deg noise on alpha, divergence at |alpha| > 30 deg. :func:`generic_setup` is the default
of any other plant; :func:`setup_from_spec` reads a spec's ``plant`` and ``simulation`` sections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..spec import schema as _schema

DEG = math.pi / 180.0
#: display units with a known factor from the model's SI unit (model units per display unit)
PER_UNIT = {"deg": DEG, "deg/s": DEG, "mm": 1e-3, "mm/s": 1e-3, "ms": 1e-3}
#: reference shapes (``simulation.reference[i].type``)
REFERENCE_TYPES = _schema.REFERENCE_TYPES


@dataclass(frozen=True)
class Signal:
    """A named signal: ``unit`` shown, ``per_unit`` model units per display unit."""

    name: str
    unit: str = ""
    per_unit: float = 1.0

    def label(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit else self.name

    def key(self, prefix: str) -> str:
        """A JSON/attribute key: ``prefix_name_unit`` (``max_abs_alpha_deg``)."""
        return "_".join(s for s in (prefix, self.name, self.unit.replace("/", "_per_")) if s)


@dataclass(frozen=True)
class Reference:
    """One tracked output's reference, in display units; see :func:`reference_signal`."""

    type: str = "zero"
    amplitude: float = 0.0
    start_s: float = 1.0
    ramp_s: float = 2.0
    hold_s: float = 8.0
    period_s: float = 10.0
    slope: float = 0.0
    file: str = ""
    column: str = ""


@dataclass(frozen=True)
class SimSetup:
    """Everything a simulation needs besides gains and delays (module docstring).

    node_rows : rows of C per network node (node 0 holds the actuator).
    noise : (p,) half-width of the uniform measurement noise per output [display units].
    diverge : (p,) the run stops when |y_i| exceeds it [display units]; inf: not checked.
    u_min, u_max : (m,) saturation of u [model units] (None: none); u_rate: (m,) max |du| per
    tick (None: none).
    """

    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    tracked: tuple[Signal, ...]
    node_rows: tuple[tuple[int, ...], ...]
    reference: tuple[Reference, ...]
    noise: np.ndarray
    diverge: np.ndarray
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    u_rate: np.ndarray | None = None
    name: str = "generic"
    extra: dict = field(default_factory=dict)

    def replace(self, **kw) -> SimSetup:
        return replace(self, **kw)

    def noise_samples(self, N: int, rng: np.random.Generator) -> np.ndarray:
        """(N, p) uniform noise [model units], drawn output by output (rows with noise only)."""
        out = np.zeros((N, len(self.outputs)))
        for i, (w, s) in enumerate(zip(self.noise, self.outputs, strict=True)):
            if w > 0:
                out[:, i] = rng.uniform(-w, w, N) * s.per_unit
        return out

    @property
    def diverge_model(self) -> np.ndarray:
        """(p,) divergence limits in model units."""
        return np.array([v * s.per_unit for v, s in zip(self.diverge, self.outputs, strict=True)])


def _signals(names: Sequence[str], units: dict | None = None) -> tuple[Signal, ...]:
    units = units or {}
    out = []
    for nm in names:
        u = str(units.get(nm, ""))
        out.append(Signal(nm, u, PER_UNIT.get(u, 1.0)))
    return tuple(out)


def paper_setup() -> SimSetup:
    """The paper's configuration (Section V-D): x = [alpha, alpha_dot, theta, theta_dot]."""
    deg = {"alpha": "deg", "theta": "deg", "alpha_dot": "deg/s", "theta_dot": "deg/s", "u": "deg"}
    return SimSetup(
        states=_signals(("alpha", "alpha_dot", "theta", "theta_dot"), deg),
        inputs=_signals(("u",), deg), outputs=_signals(("theta", "alpha"), deg),
        tracked=_signals(("theta",), deg), node_rows=((0,), (1,)),
        reference=(Reference("trapezoid", 5.0, 1.0, 2.0, 8.0),),
        noise=np.array([0.0, 1.0]), diverge=np.array([math.inf, 30.0]),
        name="pendulum_manipulator")


def generic_setup(gains: Any, node_rows: Sequence[Sequence[int]] | None = None) -> SimSetup:
    """Defaults of a plant without a spec: x1.., u1.., y1.. without unit, one node per output,
    a unit step at 1 s on each tracked output, no noise, divergence at |y_i| > 100 (a plant
    whose outputs grow 100 times past the unit reference has left its linear model)."""
    n = np.asarray(gains.Ad).shape[0]
    m = np.asarray(gains.Bd).reshape(n, -1).shape[1]
    p = np.atleast_2d(gains.C).shape[0]
    q = np.atleast_2d(gains.C_track).reshape(-1, n).shape[0]
    rows = tuple(tuple(int(i) for i in r) for r in (node_rows or [[i] for i in range(p)]))
    return SimSetup(
        states=_signals([f"x{i + 1}" for i in range(n)]),
        inputs=_signals([f"u{i + 1}" for i in range(m)]),
        outputs=_signals([f"y{i + 1}" for i in range(p)]),
        tracked=_signals([f"r{i + 1}" for i in range(q)]), node_rows=rows,
        reference=tuple(Reference("step", 1.0, 1.0) for _ in range(q)),
        noise=np.zeros(p), diverge=np.full(p, 100.0))


def is_paper_shaped(gains: Any) -> bool:
    """A gain file of the pendulum's layout: 4 states, 1 input, C selecting theta then alpha,
    theta tracked (the layout of specs/pendulum_manipulator.yaml)."""
    C = np.atleast_2d(np.asarray(gains.C, float))
    Ct = np.atleast_2d(np.asarray(gains.C_track, float))
    sel = lambda *i: np.eye(4)[list(i)]  # noqa: E731
    return (C.shape == (2, 4) and np.array_equal(C, sel(2, 0)) and Ct.shape == (1, 4)
            and np.array_equal(Ct, sel(2)) and np.asarray(gains.Bd).size == 4)


def default_setup(gains: Any) -> SimSetup:
    """The setup a gain file alone gives: :func:`paper_setup` for the pendulum's layout, else
    :func:`generic_setup`; with the names, units, nodes and actuator limits the file stores
    (``GainSet.states`` ..., ``u_min`` ...; files without them keep the defaults)."""
    base = paper_setup() if is_paper_shaped(gains) else generic_setup(
        gains, getattr(gains, "node_rows", None) or None)
    lims = {k: getattr(gains, k, None) for k in ("u_min", "u_max", "u_rate")}
    names = {k: tuple(getattr(gains, k, ()) or ()) for k in ("states", "inputs", "outputs", "tracked")}
    if not any(names.values()) or base.name == "pendulum_manipulator":
        return base.replace(**lims)
    units = dict(getattr(gains, "units", {}) or {})
    sig = {k: _signals(v, units) if v else getattr(base, k) for k, v in names.items()}
    return base.replace(**sig, **lims, name=str(getattr(gains, "plant_kind", "") or "generic"))


# ----------------------------------------------------------------------------- reference


def reference_signal(ref: Reference, n: int, h: float, base_dir: str = ".") -> np.ndarray:
    """Samples (n,) of one reference in display units: "zero"; "step" (amplitude from start_s);
    "ramp" (slope per second from start_s); "trapezoid" (Section V-D: 0 until start_s, ramp to
    +amplitude in ramp_s, then between +amplitude and -amplitude with ramps of ramp_s every
    hold_s + ramp_s); "sine" (amplitude sin(2 pi (t - start_s) / period_s) from start_s);
    "csv" (column ``column`` or the last of ``file``, columns t [s] and value, held between
    samples, the last value after the end)."""
    t = np.arange(n) * h
    tt = t - ref.start_s
    r = np.zeros(n)
    if ref.type == "zero":
        return r
    if ref.type == "step":
        r[tt >= 0] = ref.amplitude
    elif ref.type == "ramp":
        r[tt >= 0] = ref.slope * tt[tt >= 0]
    elif ref.type == "sine":
        r[tt >= 0] = ref.amplitude * np.sin(2 * math.pi * tt[tt >= 0] / ref.period_s)
    elif ref.type == "trapezoid":
        amp, ramp_s, hold_s = ref.amplitude, ref.ramp_s, ref.hold_s
        first = (tt >= 0) & (tt < ramp_s)
        r[first] = amp * tt[first] / ramp_s
        per = hold_s + ramp_s
        after = tt >= ramp_s
        s = tt[after] - ramp_s
        cyc = np.floor(s / per)
        ph = s - cyc * per
        sign = np.where(cyc % 2 == 0, 1.0, -1.0)
        r[after] = np.where(ph < hold_s, sign * amp,
                            sign * amp - sign * 2 * amp * (ph - hold_s) / ramp_s)
    elif ref.type == "csv":
        r = _csv_reference(ref, t, base_dir)
    else:
        raise InputError(f"reference type {ref.type!r}; expected one of {', '.join(REFERENCE_TYPES)}")
    return r


def _csv_reference(ref: Reference, t: np.ndarray, base_dir: str) -> np.ndarray:
    import csv
    from pathlib import Path

    from ..errors import DataError

    p = Path(ref.file)
    if not p.is_absolute():
        p = Path(base_dir) / p
    try:
        rows = list(csv.reader(p.read_text().splitlines()))
    except OSError as e:
        raise DataError(f"cannot read the reference file ({e.strerror})", file=str(p)) from None
    if len(rows) < 2:
        raise DataError("expected a header (t, value) and at least one row", file=str(p))
    head = [h.strip() for h in rows[0]]
    col = head.index(ref.column) if ref.column in head else len(head) - 1
    if ref.column and ref.column not in head:
        raise DataError(f"no column {ref.column!r}; columns are {head}", file=str(p))
    try:
        ts = np.array([float(r[0]) for r in rows[1:]])
        vs = np.array([float(r[col]) for r in rows[1:]])
    except (ValueError, IndexError):
        raise DataError("expected numbers in every row (t [s], value)", file=str(p)) from None
    idx = np.searchsorted(ts, t + 1e-12, side="right") - 1
    return np.where(idx >= 0, vs[np.clip(idx, 0, None)], 0.0)


def reference_matrix(setup: SimSetup, n: int, h: float, base_dir: str = ".") -> np.ndarray:
    """The reference of every tracked output in model units: (n,) for one, (n, q) for several."""
    cols = [reference_signal(r, n, h, base_dir) * s.per_unit
            for r, s in zip(setup.reference, setup.tracked, strict=True)]
    return cols[0] if len(cols) == 1 else np.column_stack(cols)


# ----------------------------------------------------------------------------- from a spec

#: keys of ``simulation.reference[i]`` (display units of the tracked output; times in s)
REFERENCE_KEYS = _schema.keys("simulation.reference[]")


def setup_from_spec(spec: Any) -> SimSetup:
    """The simulation setup of a loaded spec (``spec.loader.SystemSpec``): names and units from
    ``plant`` (states, inputs, outputs, tracked, units, nodes, u_min/u_max/u_rate), and from
    ``simulation``: ``reference`` (one mapping per tracked output, see :func:`reference_signal`),
    ``noise`` (one half-width per output, display units), ``diverge`` (one limit per output,
    display units; null = not checked). Defaults: the paper's for the pendulum, else those of
    :func:`generic_setup`. Raises SpecError naming the field."""
    pl = spec.plant
    paper = pl.kind == "pendulum_manipulator" and tuple(pl.outputs) == ("theta", "alpha") \
        and tuple(pl.tracked) == ("theta",)
    base = paper_setup() if paper else generic_setup(pl.build())
    sig = lambda names: _signals(names, pl.units)  # noqa: E731
    outputs = sig(pl.outputs)
    tracked = _signals(pl.tracked, {t: pl.units.get(_tracked_state(pl, j), "")
                                    for j, t in enumerate(pl.tracked)} | pl.units)
    sim = spec.simulation or {}
    p, q = len(pl.outputs), len(pl.tracked)
    ref = base.reference if len(base.reference) == q else generic_setup(pl.build()).reference
    if "reference" in sim:
        v = sim["reference"]
        v = [v] if isinstance(v, dict) else v
        if not isinstance(v, list) or len(v) != q:
            raise spec.error("simulation.reference", f"expected one mapping per tracked output "
                                                     f"{list(pl.tracked)} (keys {sorted(REFERENCE_KEYS)})")
        ref = tuple(_reference(spec, f"simulation.reference[{i}]", r) for i, r in enumerate(v))
    noise = _per_output(spec, sim, "noise", p, base.noise if paper else np.zeros(p), pl.outputs)
    div = _per_output(spec, sim, "diverge", p, base.diverge if paper else np.full(p, 100.0),
                      pl.outputs)
    return SimSetup(states=sig(pl.states), inputs=sig(pl.inputs), outputs=outputs,
                    tracked=tracked, node_rows=tuple(pl.node_rows), reference=ref, noise=noise,
                    diverge=div, u_min=pl.u_min, u_max=pl.u_max, u_rate=pl.u_rate,
                    name=str(spec.raw.get("name", pl.kind)),
                    extra={"base_dir": str(spec.path.parent)})


def _tracked_state(pl: Any, j: int) -> str:
    row = np.asarray(pl.C_track)[j]
    hit = np.flatnonzero(row)
    return pl.states[hit[0]] if len(hit) == 1 else ""


def _per_output(spec: Any, sim: dict, key: str, p: int, dflt: np.ndarray,
                outputs: Sequence[str]) -> np.ndarray:
    if key not in sim:
        return np.asarray(dflt, float).copy()
    v = sim[key]
    v = [v] * p if isinstance(v, (int, float)) and not isinstance(v, bool) else v
    if not isinstance(v, list) or len(v) != p:
        raise spec.error(f"simulation.{key}", f"expected a number or a list of {p} numbers "
                                              f"(one per output {list(outputs)}), got {sim[key]!r}")
    out = []
    for i, x in enumerate(v):
        if x is None and key == "diverge":
            out.append(math.inf)
        elif isinstance(x, (int, float)) and not isinstance(x, bool) and x >= 0:
            out.append(float(x))
        else:
            raise spec.error(f"simulation.{key}[{i}]", "expected a number >= 0"
                             + (" or null (not checked)" if key == "diverge" else "") + f", got {x!r}")
    return np.array(out)


def _reference(spec: Any, path: str, r: Any) -> Reference:
    if not isinstance(r, dict):
        raise spec.error(path, f"expected a mapping with type: one of {', '.join(REFERENCE_TYPES)}")
    bad = set(r) - REFERENCE_KEYS
    if bad:
        raise spec.error(f"{path}.{sorted(bad)[0]}", f"unknown key; expected one of "
                                                     f"{sorted(REFERENCE_KEYS)}")
    t = r.get("type")
    if t not in REFERENCE_TYPES:
        raise spec.error(f"{path}.type", f"expected one of {', '.join(REFERENCE_TYPES)}, got {t!r}")
    kw: dict[str, Any] = {"type": t}
    for k in ("amplitude", "start_s", "ramp_s", "hold_s", "period_s", "slope"):
        if k in r:
            x = r[k]
            if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
                raise spec.error(f"{path}.{k}", f"expected a number, got {x!r}")
            if k in ("ramp_s", "hold_s", "period_s") and x <= 0:
                raise spec.error(f"{path}.{k}", f"expected a positive number [s], got {x!r}")
            kw[k] = float(x)
    if t == "trapezoid":
        kw.setdefault("amplitude", 1.0)
    if t == "csv":
        if not isinstance(r.get("file"), str):
            raise spec.error(f"{path}.file", "expected a CSV file path (columns t [s], value)")
        kw["file"] = r["file"]
        kw["column"] = str(r.get("column", ""))
    return Reference(**kw)

"""The gain file (HDF5, schema ``wncs-gains/1``): the one contract between design and runtime.

Layout
------
root datasets  Ad (n, n), Bd (n, m), C (p, n) measured outputs, C_track (q, n),
               F0 (m, n), F1 (q, n), G (m, q), H0 (m, q), K (n, p)
               output_bounds (p,), optional: |y_i| above it is implausible (the runtime
               rejects it; from the spec's plant.output_bounds; older files lack it)
               u_min, u_max (m,), u_rate (m,) [per tick], optional: actuator limits in the
               model's units of u (plant.u_min/u_max/u_rate; absent: none)
root attrs     schema = "wncs-gains/1", h [s], L [samples], d_m, d_M [samples] (integers in
               0..MAX_DELAY_SAMPLES = 10,000, ``_util.limits``)
groups         certificate/ (criterion, d_m, d_M, certified, margin, solver facts ...),
               tuning/ (G search result), provenance/ (spec file and SHA-256, tool version,
               solver and status, time), running_loop/ (one subgroup per law "A".."D": the
               certificate of the loop the runtime runs, in the network's terms: certified (bool,
               numpy re-verified), rtt_min_samples / rtt_max_samples (per node, the certified box),
               the criterion, its margin and the matrices needed to re-verify it),
               signals/ (optional; files before it lack it and read with empty names: the
               readers' defaults x1.., u1.., y1..): attrs states, inputs, outputs, tracked (names),
               plant_kind (the spec's plant.type), subgroups units/ (attr per signal name) and
               nodes/ (datasets "0", "1", ...: rows of C carried by each network node)
Inside the groups: str/int/float/bool values are attributes, arrays are datasets, dicts are
subgroups. Writes are atomic; reads check the schema, the shapes and finiteness.

This module imports only numpy and h5py (the runtime controller loads it).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from .._util.atomic import atomic_path
from .._util.limits import MAX_DELAY_SAMPLES, MAX_FACT_DEPTH, MAX_FACT_ELEMENTS, real_values, text_attr
from ..errors import DataError

SCHEMA = "wncs-gains/1"
MATRICES = ("Ad", "Bd", "C", "C_track", "F0", "F1", "G", "H0", "K")
GROUPS = ("certificate", "tuning", "provenance", "running_loop")
#: optional (m,) actuator-limit datasets at the root (model units of u; u_rate per tick)
LIMITS = ("u_min", "u_max", "u_rate")
#: the name lists of the optional ``signals`` group, with the default prefix of each
NAMES = {"states": "x", "inputs": "u", "outputs": "y", "tracked": "r"}


@dataclass(frozen=True)
class GainSet:
    """Everything the runtime and the analyses need: the gain file ``wncs-gains/1`` in memory.

    n states, m inputs, p measured outputs, q tracked outputs. Frozen: change fields with
    :meth:`replace`.

    Parameters
    ----------
    Ad : (n, n) ndarray
        Discrete plant matrix, ZOH (5) of period h.
    Bd : (n, m) ndarray
        Discrete input matrix.
    C : (p, n) ndarray
        Measured outputs, in node order (Sensor1, Sensor2, ...).
    C_track : (q, n) ndarray
        Tracked outputs of the servo.
    F0 : (m, n) ndarray
        State feedback, certified for loop delays d(k) in [d_m, d_M] (14).
    F1 : (q, n) ndarray
        F1 = C_track (Ad + Bd F0 - I)^-1 (10).
    G : (m, q) ndarray
        Integral gain of the two-DOF servo (9), tuned on rho(Phi(d)) (15).
    H0 : (m, q) ndarray
        Feed-forward gain (11).
    K : (n, p) ndarray
        Kalman gain of the estimator (16).
    h : float
        Sample time [s].
    L : int
        Constant input delay [samples].
    d_m, d_M : int
        Certified loop-delay interval [samples] (d includes L).
    certificate, tuning, provenance : dict
        The file's groups: the LMI certificate facts, the G search, where the gains came from.
    running_loop : dict
        Per law ("A".."D"), the certificate of the loop the runtime runs: ``certified`` (bool,
        numpy re-verified), ``rtt_min_samples`` / ``rtt_max_samples`` (per node), the criterion,
        its margin and the matrices to re-verify it. Empty when none was computed.
    output_bounds : ndarray or None
        (p,) bound on |y_i| per row of C beyond which the runtime rejects a measurement as
        implausible (from the spec's ``plant.output_bounds``); None: the runtime's fallback.
    states, inputs, outputs, tracked : tuple of str
        Names of the n states, m inputs, p measured outputs (rows of C) and q tracked outputs
        (the spec's ``plant``); empty: unknown (:meth:`names` gives x1.., u1.., y1.., r1..).
    units : dict
        Display unit per signal name (``plant.units``; e.g. {"theta": "deg"}).
    node_rows : tuple of tuple of int
        Rows of C carried by each network node, node 0 first (``plant.nodes``); empty: one
        node per row.
    u_min, u_max, u_rate : ndarray or None
        (m,) actuator saturation and maximum |u[k] - u[k-1]| per tick, in the model's units of
        u (``plant.u_min`` ...); None: no limit.
    plant_kind : str
        The spec's ``plant.type`` ("pendulum_manipulator", "state_space", ...); "" if unknown.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    C_track: np.ndarray
    F0: np.ndarray
    F1: np.ndarray
    G: np.ndarray
    H0: np.ndarray
    K: np.ndarray
    h: float
    L: int
    d_m: int
    d_M: int
    certificate: dict = field(default_factory=dict)
    tuning: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    running_loop: dict = field(default_factory=dict)
    output_bounds: np.ndarray | None = None
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    tracked: tuple[str, ...] = ()
    units: dict = field(default_factory=dict)
    node_rows: tuple[tuple[int, ...], ...] = ()
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    u_rate: np.ndarray | None = None
    plant_kind: str = ""

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    @property
    def m(self) -> int:
        return self.Bd.shape[1]

    def names(self, which: str) -> tuple[str, ...]:
        """The names of ``which`` ("states", "inputs", "outputs", "tracked"): the file's, else
        the defaults x1.., u1.., y1.., r1.. (a file written before names were stored)."""
        own = getattr(self, which)
        if own:
            return tuple(own)
        count = {"states": self.n, "inputs": self.m, "outputs": np.shape(self.C)[0],
                 "tracked": np.shape(self.C_track)[0]}[which]
        return tuple(f"{NAMES[which]}{i + 1}" for i in range(count))

    def unit(self, name: str) -> str:
        """The display unit of signal ``name`` ("" if none is stored)."""
        return str(self.units.get(name, ""))

    def nodes(self) -> tuple[tuple[int, ...], ...]:
        """Rows of C per network node: the file's, else one node per row."""
        return self.node_rows or tuple((i,) for i in range(np.shape(self.C)[0]))

    def replace(self, **changes: Any) -> GainSet:
        """A copy with some fields changed (matrices as arrays, groups as dicts)."""
        return replace(self, **changes)

    def matrices(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in MATRICES}


def expected_shapes(n: int, m: int, p: int, q: int) -> dict[str, tuple[int, int]]:
    return {"Ad": (n, n), "Bd": (n, m), "C": (p, n), "C_track": (q, n), "F0": (m, n),
            "F1": (q, n), "G": (m, q), "H0": (m, q), "K": (n, p)}


def check_gainset(gs: GainSet, file: str | None = None) -> GainSet:
    """Validate shapes and finiteness; returns ``gs`` with float arrays, else raises DataError."""
    mats = {}
    for k in MATRICES:
        a = np.asarray(getattr(gs, k), dtype=float)
        if a.ndim == 0:
            a = a.reshape(1, 1)
        if a.ndim != 2:
            raise DataError(f"expected a 2-D matrix, got {a.ndim}-D", file=file, field=k)
        if not np.all(np.isfinite(a)):
            raise DataError("contains non-finite values (NaN or inf)", file=file, field=k)
        mats[k] = a
    n, m = mats["Bd"].shape
    p, q = mats["C"].shape[0], mats["C_track"].shape[0]
    for k, shape in expected_shapes(n, m, p, q).items():
        if mats[k].shape != shape:
            raise DataError(
                f"expected shape {shape} (n={n}, m={m}, p={p}, q={q}), got {mats[k].shape}",
                file=file, field=k,
            )
    for k in ("h",):
        v = float(getattr(gs, k))
        if not np.isfinite(v) or v <= 0:
            raise DataError(f"expected a positive sample time, got {v}", file=file, field=k)
    for k in ("L", "d_m", "d_M"):
        v = getattr(gs, k)
        if not (0 <= v <= MAX_DELAY_SAMPLES and int(v) == v):   # (NaN, inf: False first)
            raise DataError(f"expected an integer number of samples in 0..{MAX_DELAY_SAMPLES}, "
                            f"got {v}", file=file, field=k)
    ob = gs.output_bounds
    if ob is not None:
        ob = np.asarray(ob, dtype=float)
        if ob.shape != (p,) or not np.all(np.isfinite(ob)) or not np.all(ob > 0):
            raise DataError(f"expected {p} positive finite bounds (one per row of C), got "
                            f"shape {ob.shape}", file=file, field="output_bounds")
    if gs.d_M < gs.d_m:
        raise DataError(f"expected d_M >= d_m, got d_m={gs.d_m}, d_M={gs.d_M}", file=file,
                        field="d_M")
    return replace(gs, **mats, h=float(gs.h), L=int(gs.L), d_m=int(gs.d_m), d_M=int(gs.d_M),
                   output_bounds=ob, **_check_signals(gs, n, m, p, q, file))


def _check_signals(gs: GainSet, n: int, m: int, p: int, q: int, file: str | None) -> dict:
    """The names, units, nodes and actuator limits of ``gs``, validated against its shapes."""
    out: dict[str, Any] = {}
    for k, count in (("states", n), ("inputs", m), ("outputs", p), ("tracked", q)):
        v = tuple(str(x) for x in (getattr(gs, k) or ()))
        if v and len(v) != count:
            raise DataError(f"expected {count} names, got {len(v)}", file=file, field=f"signals/{k}")
        out[k] = v
    out["units"] = {str(k): str(v) for k, v in dict(gs.units or {}).items()}
    rows = tuple(tuple(int(i) for i in r) for r in (gs.node_rows or ()))
    if rows and sorted(i for r in rows for i in r) != list(range(p)):
        raise DataError(f"expected every row 0..{p - 1} of C on exactly one node, got {rows}",
                        file=file, field="signals/nodes")
    out["node_rows"] = rows
    for k in LIMITS:
        v = getattr(gs, k)
        if v is not None:
            v = np.asarray(v, dtype=float).reshape(-1)
            if v.shape != (m,) or np.any(np.isnan(v)) or (k == "u_rate" and np.any(v <= 0)):
                raise DataError(f"expected {m} numbers (one per input)"
                                + (", each > 0" if k == "u_rate" else "") + f", got {v}",
                                file=file, field=k)
        out[k] = v
    if out["u_min"] is not None and out["u_max"] is not None and np.any(out["u_min"] >= out["u_max"]):
        raise DataError("expected u_min < u_max for every input", file=file, field="u_max")
    out["plant_kind"] = str(gs.plant_kind or "")
    return out


def _signals_facts(gs: GainSet) -> dict:
    """The ``signals`` group of ``gs`` (only what is known)."""
    d: dict[str, Any] = {k: list(getattr(gs, k)) for k in NAMES if getattr(gs, k)}
    if gs.plant_kind:
        d["plant_kind"] = gs.plant_kind
    if gs.units:
        d["units"] = dict(gs.units)
    if gs.node_rows:
        d["nodes"] = {str(i): np.asarray(r, dtype=np.int64) for i, r in enumerate(gs.node_rows)}
    return d


def _signals_from_facts(d: dict, file: str) -> dict:
    """Inverse of :func:`_signals_facts` (DataError naming the field on a malformed group)."""
    out: dict[str, Any] = {}
    for k in NAMES:
        v = d.get(k, [])
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise DataError("expected a list of names", file=file, field=f"signals/{k}")
        out[k] = tuple(v)
    kind = d.get("plant_kind", "")
    units = d.get("units", {})
    nodes = d.get("nodes", {})
    if not isinstance(kind, str):
        raise DataError("expected a string", file=file, field="signals/plant_kind")
    if not isinstance(units, dict) or not all(isinstance(u, str) for u in units.values()):
        raise DataError("expected one unit string per signal name", file=file, field="signals/units")
    if not isinstance(nodes, dict) or not all(k.isdigit() for k in nodes):
        raise DataError('expected datasets "0", "1", ... (rows of C per node)', file=file,
                        field="signals/nodes")
    try:
        rows = tuple(tuple(int(i) for i in np.asarray(nodes[str(j)]).reshape(-1))
                     for j in range(len(nodes)))
    except (KeyError, TypeError, ValueError):
        raise DataError('expected datasets "0", "1", ... of row indices', file=file,
                        field="signals/nodes") from None
    out.update(plant_kind=kind, units=units, node_rows=rows)
    return out


# ----------------------------------------------------------------------------- dict <-> HDF5
def write_facts(g: h5py.Group, d: dict) -> None:
    """Store a facts dict: scalars and strings as attributes, numeric arrays and lists as
    datasets, dicts as subgroups; lists of anything else become subgroups keyed "0", "1", ..."""
    for k, v in d.items():
        k = str(k)
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, dict):
            write_facts(g.create_group(k), v)
        elif v is None:
            g.attrs[k] = "none"
        elif isinstance(v, str):
            g.attrs[k] = str(v)  # a str subclass (torch's version) would become a '<U' array
        elif isinstance(v, (bool, int, float)):
            g.attrs[k] = v
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
            g.attrs[k] = np.array(v, dtype=h5py.string_dtype())
        elif isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
            g.create_dataset(k, data=v)
        elif isinstance(v, (list, tuple)) and all(
            isinstance(x, (int, float, np.number)) and not isinstance(x, bool) for x in v
        ):
            g.create_dataset(k, data=np.asarray(v, dtype=float))
        elif isinstance(v, (list, tuple, np.ndarray)):
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                write_facts(g.create_group(k), {str(i): x for i, x in enumerate(v)})
            else:
                g.create_dataset(k, data=arr)
        else:
            g.attrs[k] = str(v)


def _check_dataset(ds: h5py.Dataset, file: str | None, max_ndim: int = 8) -> None:
    """Refuse, before reading it, a dataset too large or of too many dimensions."""
    if ds.ndim > max_ndim or ds.size > MAX_FACT_ELEMENTS:
        raise DataError(f"dataset of shape {ds.shape} exceeds the limits ({max_ndim} dimensions, "
                        f"{MAX_FACT_ELEMENTS} elements)", file=file, field=ds.name.lstrip("/"))


def read_facts(g: h5py.Group, *, file: str | None = None, _depth: int = 0) -> dict:
    """Inverse of :func:`write_facts` ("none" attributes read back as None). Groups nested
    deeper than ``MAX_FACT_DEPTH`` and datasets above ``MAX_FACT_ELEMENTS`` raise DataError
    before anything of them is read."""
    if not isinstance(g, h5py.Group):
        raise DataError("expected a group", file=file, field=g.name.lstrip("/"))
    if _depth > MAX_FACT_DEPTH:
        raise DataError(f"groups nested too deep (more than {MAX_FACT_DEPTH} levels)",
                        file=file, field=g.name.lstrip("/"))
    out: dict[str, Any] = {}
    for k, v in g.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.ndarray) and v.dtype.kind in "OS":
            v = [x.decode() if isinstance(x, bytes) else str(x) for x in v]
        elif isinstance(v, np.bool_):
            v = bool(v)
        elif isinstance(v, np.integer):
            v = int(v)
        elif isinstance(v, np.floating):
            v = float(v)
        out[k] = None if isinstance(v, str) and v == "none" else v
    for k, item in g.items():
        if isinstance(item, h5py.Group):
            out[k] = read_facts(item, file=file, _depth=_depth + 1)
        elif isinstance(item, h5py.Dataset):
            _check_dataset(item, file)
            out[k] = item[()]
    return out


# ----------------------------------------------------------------------------- write / read
def provenance(spec: Any = None, **facts: Any) -> dict:
    """Provenance facts: tool version, time (UTC), host, and the spec file with its SHA-256.

    ``spec`` is a :class:`~wncs_design.spec.loader.SystemSpec` or a path; extra ``facts`` are kept.
    """
    out: dict[str, Any] = {
        "tool": "wncs",
        "tool_version": __version__,
        "time_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
    }
    if spec is not None:
        path = getattr(spec, "path", spec)
        out["spec_file"] = str(path)
        sha = getattr(spec, "sha256", None)
        if sha is None and Path(path).is_file():
            sha = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        if sha:
            out["spec_sha256"] = sha
    out.update(facts)
    return out


def write_gains(path: str | os.PathLike, gs: GainSet) -> Path:
    """Validate and write a gain set atomically to an HDF5 gain file (``wncs-gains/1``).

    Parameters
    ----------
    path : str or PathLike
        The file to write (replaced atomically: readers never see a partial file).
    gs : GainSet
        The gains; shapes and finiteness are checked first.

    Returns
    -------
    Path
        ``path``.
    """
    gs = check_gainset(gs)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            for k in ("h", "L", "d_m", "d_M"):
                f.attrs[k] = getattr(gs, k)
            for k in MATRICES:
                f.create_dataset(k, data=getattr(gs, k))
            if gs.output_bounds is not None:
                f.create_dataset("output_bounds", data=gs.output_bounds)
            for k in LIMITS:
                if getattr(gs, k) is not None:
                    f.create_dataset(k, data=getattr(gs, k))
            for grp in GROUPS:
                write_facts(f.create_group(grp), getattr(gs, grp) or {})
            sig = _signals_facts(gs)
            if sig:
                write_facts(f.create_group("signals"), sig)
    return Path(path)


def read_gains(path: str | os.PathLike) -> GainSet:
    """Read and validate a gain file (``wncs-gains/1``).

    Parameters
    ----------
    path : str or PathLike
        An HDF5 gain file (``wncs synth``, ``wncs run``, :func:`write_gains`).

    Returns
    -------
    GainSet
        The matrices (shapes as in :class:`GainSet`), h, L, d_m, d_M and the groups.

    Raises
    ------
    DataError
        Naming the file and the field: missing, wrong schema, shape or a non-finite entry.
    """
    file = str(path)
    if not Path(path).exists():
        raise DataError("no such file (expected a wncs gain file, HDF5)", file=file)
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise DataError("not an HDF5 file, or corrupted (expected a wncs gain file)",
                        file=file) from None
    with f:
        schema = text_attr(f.attrs.get("schema"))
        if schema != SCHEMA:
            raise DataError(f"expected schema {SCHEMA!r}, got {schema!r} (not a wncs gain file?)",
                            file=file, field="schema")
        vals: dict[str, Any] = {}
        for k in MATRICES:
            if k not in f or not isinstance(f[k], h5py.Dataset):
                raise DataError("missing dataset", file=file, field=k)
            ds = f[k]
            if ds.ndim > 2 or ds.size > MAX_FACT_ELEMENTS:
                raise DataError(f"expected a matrix, got a dataset of shape {ds.shape}",
                                file=file, field=k)
            vals[k] = real_values(ds, file=file, field=k)
        if "output_bounds" in f:
            ds = f["output_bounds"]
            if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.shape[0] > 4096:
                raise DataError("expected a 1-D dataset (one bound per row of C)", file=file,
                                field="output_bounds")
            vals["output_bounds"] = real_values(ds, file=file, field="output_bounds")
        for k in LIMITS:
            if k in f:
                ds = f[k]
                if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.shape[0] > 4096:
                    raise DataError("expected a 1-D dataset (one limit per input)", file=file, field=k)
                vals[k] = real_values(ds, file=file, field=k)
        if "signals" in f:
            if not isinstance(f["signals"], h5py.Group):
                raise DataError("expected a group", file=file, field="signals")
            try:
                sig = read_facts(f["signals"], file=file)
            except (OSError, TypeError, ValueError) as e:
                raise DataError(f"unreadable ({e})", file=file, field="signals") from None
            vals.update(_signals_from_facts(sig, file))
        for k in ("h", "L", "d_m", "d_M"):
            if k not in f.attrs:
                raise DataError("missing root attribute", file=file, field=k)
            vals[k] = f.attrs[k]
        for grp in GROUPS:
            if grp in f and not isinstance(f[grp], h5py.Group):
                raise DataError("expected a group", file=file, field=grp)
            try:
                vals[grp] = read_facts(f[grp], file=file) if grp in f else {}
            except (OSError, TypeError, ValueError) as e:
                raise DataError(f"unreadable ({e})", file=file, field=grp) from None
    try:            # numbers here; check_gainset judges their values (integers, range)
        for k in ("h", "L", "d_m", "d_M"):
            vals[k] = float(vals[k])
    except (TypeError, ValueError):
        raise DataError("root attributes h, L, d_m, d_M must be numbers", file=file) from None
    known = {f.name for f in fields(GainSet)}
    return check_gainset(GainSet(**{k: v for k, v in vals.items() if k in known}), file=file)

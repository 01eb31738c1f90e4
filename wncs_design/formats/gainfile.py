"""The gain file (HDF5, schema ``wncs-gains/1``): the one contract between design and runtime.

Layout
------
root datasets  Ad (n, n), Bd (n, m), C (p, n) measured outputs, C_track (q, n),
               F0 (m, n), F1 (q, n), G (m, q), H0 (m, q), K (n, p)
               output_bounds (p,), optional: |y_i| above it is implausible (the runtime
               rejects it; from the spec's plant.output_bounds; older files lack it)
root attrs     schema = "wncs-gains/1", h [s], L [samples], d_m, d_M [samples]
groups         certificate/ (criterion, d_m, d_M, certified, margin, solver facts ...),
               tuning/ (G search result), provenance/ (spec file and SHA-256, tool version,
               solver and status, time), running_loop/ (one subgroup per law "A".."D": the
               certificate of the loop the runtime runs, in the network's terms: certified (bool,
               numpy re-verified), rtt_min_samples / rtt_max_samples (per node, the certified box),
               the criterion, its margin and the matrices needed to re-verify it)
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
from .._util.limits import MAX_FACT_DEPTH, MAX_FACT_ELEMENTS, real_values, text_attr
from ..errors import DataError

SCHEMA = "wncs-gains/1"
MATRICES = ("Ad", "Bd", "C", "C_track", "F0", "F1", "G", "H0", "K")
GROUPS = ("certificate", "tuning", "provenance", "running_loop")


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

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    @property
    def m(self) -> int:
        return self.Bd.shape[1]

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
        if int(v) != v or v < 0:
            raise DataError(f"expected a non-negative integer, got {v}", file=file, field=k)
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
                   output_bounds=ob)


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
            for grp in GROUPS:
                write_facts(f.create_group(grp), getattr(gs, grp) or {})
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
    try:
        vals["h"] = float(vals["h"])
        for k in ("L", "d_m", "d_M"):
            x = float(vals[k])
            if x != int(x):
                raise ValueError
            vals[k] = int(x)
    except (TypeError, ValueError):
        raise DataError("root attributes h, L, d_m, d_M must be numbers", file=file) from None
    known = {f.name for f in fields(GainSet)}
    return check_gainset(GainSet(**{k: v for k, v in vals.items() if k in known}), file=file)

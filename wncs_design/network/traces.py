"""RTT traces: one in-memory form (:class:`Trace`), two file forms (CSV, HDF5), and the turning of
round-trip times into the delays, in samples, that the controller sees (eq. (2)-(3)).

File forms
- CSV: optional ``#`` comment lines first (``# wncs-trace/1``, ``# h=0.005``,
  ``# indexing=send``, ``# meta={json}``), then the header ``t,rtt1,rtt2,...`` and one row per
  sample: time [s], then RTT per node [ms]; an empty field or ``nan`` is a lost packet. Columns
  named ``aux.<name>`` are auxiliary series (e.g. ``aux.tau1_ms``), kept in ``Trace.aux``.
- HDF5, schema ``wncs-trace/1``: datasets ``t`` (N,), ``rtt_ms`` (N, nodes), optional group
  ``aux``; attributes ``schema``, ``names`` (JSON list), ``h`` (NaN when unset), ``meta`` (JSON).

Indexing (``meta["indexing"]``)
- ``"send"`` (default; generator, relay and ``wncs measure`` output): ``rtt_ms[k]`` is the round
  trip of the packet *sent* at ``t[k]``; NaN = that packet never came back.
- ``"receive"``: ``rtt_ms[k]`` is the RTT the controller *observed* in interval k (the paper's
  Fig. 2 view, e.g. :func:`resample_rtt_sequence`); NaN = no packet received in that interval.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.atomic import atomic_path
from .._util.limits import check_samples, real_values
from ..errors import DataError

SCHEMA = "wncs-trace/1"
_CLOCK_TOL_S = 1e-6  # t must sit on k*h to 1 us (CSV floats are printed with 9 decimals)


@dataclass
class Trace:
    """An RTT trace.

    t: (N,) seconds, strictly increasing; uniform ``t[0] + k*h`` when ``h`` is set.
    rtt_ms: (N, nodes) milliseconds, NaN = lost packet.
    names: column names, e.g. ``["rtt1", "rtt2"]`` (RTT1 = controller-Sensor1, RTT2 = Sensor2).
    h: control period [s] or None (not on a clock).
    meta: free facts (``indexing``, ``model``, ``seed``, ``rtt1_doubled``, ...); JSON-able.
    aux: optional extra (N,) series, e.g. ``tau1_ms``, ``tau2_ms`` from ``wncs measure``.
    """

    t: np.ndarray
    rtt_ms: np.ndarray
    names: list[str]
    h: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    aux: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        r = np.asarray(self.rtt_ms, dtype=float)
        if r.ndim == 1:
            r = r[:, None]
        self.rtt_ms = r
        self.names = [str(n) for n in self.names]
        if r.shape != (self.t.size, len(self.names)):
            raise DataError(
                f"rtt_ms has shape {r.shape}, expected ({self.t.size}, {len(self.names)})",
                field="rtt_ms")
        self.aux = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in self.aux.items()}
        for k, v in self.aux.items():
            if v.size != self.t.size:
                raise DataError(f"aux series has {v.size} values, expected {self.t.size}",
                                field=f"aux.{k}")

    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.t.size)

    @property
    def indexing(self) -> str:
        """``"send"`` or ``"receive"`` (see module docstring); default ``"send"``."""
        return str(self.meta.get("indexing", "send"))

    def column(self, name: str) -> np.ndarray:
        """RTT series [ms] of column ``name`` (N,)."""
        if name not in self.names:
            raise DataError(f"no column {name!r}; columns are {self.names}", field="column")
        return self.rtt_ms[:, self.names.index(name)]

    def select(self, names: list[str]) -> Trace:
        """A trace with only the given columns (in that order)."""
        cols = [self.names.index(n) if n in self.names else -1 for n in names]
        for n, c in zip(names, cols, strict=True):
            if c < 0:
                raise DataError(f"no column {n!r}; columns are {self.names}", field="column")
        return Trace(self.t.copy(), self.rtt_ms[:, cols].copy(), list(names), self.h,
                     dict(self.meta), {k: v.copy() for k, v in self.aux.items()})


# ----------------------------------------------------------------------------- validation


def validate_trace(trace: Trace, file: str | None = None) -> Trace:
    """Check the invariants of a trace; DataError naming file and field otherwise."""
    t, r = trace.t, trace.rtt_ms
    if t.size == 0:
        raise DataError("trace has no samples", file=file)
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DataError(f"sample {k}: time is not finite", file=file, field="t")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError(f"sample {k}: time {float(t[k])!r} does not increase "
                        f"(previous {float(t[k - 1])!r})", file=file, field="t")
    if np.any(np.isinf(r)):
        k, c = np.argwhere(np.isinf(r))[0]
        raise DataError(f"sample {k}: RTT is infinite (use NaN for a lost packet)",
                        file=file, field=trace.names[c])
    if np.any(r < 0):
        k, c = np.argwhere(r < 0)[0]
        raise DataError(f"sample {k}: negative RTT {r[k, c]!r} ms", file=file,
                        field=trace.names[c])
    if len(set(trace.names)) != len(trace.names) or any(not n for n in trace.names):
        raise DataError(f"column names must be unique and non-empty, got {trace.names}",
                        file=file, field="names")
    if trace.h is not None:
        h = float(trace.h)
        if not (h > 0 and math.isfinite(h)):
            raise DataError(f"h must be a positive number of seconds, got {trace.h!r}",
                            file=file, field="h")
        dev = np.abs(t - t[0] - h * np.arange(t.size))
        if np.any(dev > _CLOCK_TOL_S + 1e-12 * np.abs(t)):
            k = int(np.flatnonzero(dev > _CLOCK_TOL_S)[0])
            raise DataError(f"sample {k}: time {float(t[k])!r} is not on the h = {h} s clock",
                            file=file, field="t")
    if trace.indexing not in ("send", "receive"):
        raise DataError(f"meta indexing must be 'send' or 'receive', got {trace.indexing!r}",
                        file=file, field="meta.indexing")
    return trace


def _infer_h(t: np.ndarray) -> float | None:
    if t.size < 2:
        return None
    dt = np.diff(t)
    h = float(np.median(dt))
    if h > 0 and np.all(np.abs(t - t[0] - h * np.arange(t.size)) <= _CLOCK_TOL_S):
        return h
    return None


# ----------------------------------------------------------------------------- reading


def read_trace(path: str | os.PathLike) -> Trace:
    """Read an RTT trace and validate it.

    Parameters
    ----------
    path : str or PathLike
        A CSV (``.csv``/``.txt``: a time column [s] and one RTT column [ms] per node) or HDF5
        (``.h5``/``.hdf5``) trace.

    Returns
    -------
    Trace
        t (N,) [s], rtt_ms (N, nodes) [ms] (NaN: lost), names, h [s] or None, meta.

    Raises
    ------
    DataError
        Naming the file and the line or field.
    """
    p = Path(path)
    if not p.exists():
        raise DataError("no such file", file=str(p))
    suffix = p.suffix.lower()
    if suffix in (".h5", ".hdf5"):
        return _read_h5(p)
    return _read_csv(p)


def _read_csv(p: Path) -> Trace:
    f = str(p)
    try:
        text = p.read_text()
    except UnicodeDecodeError as e:
        raise DataError(f"not a text CSV trace ({e.reason})", file=f) from None
    lines = text.splitlines()
    meta: dict[str, Any] = {}
    h: float | None = None
    h_given = False
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        c = lines[i].lstrip("#").strip()
        if c.startswith("h="):
            v = c[2:].strip()
            try:
                h = None if v.lower() in ("none", "nan", "") else float(v)
                h_given = True
            except ValueError:
                raise DataError(f"h={v!r} is not a number", file=f, line=i + 1,
                                field="h") from None
        elif c.startswith("indexing="):
            meta["indexing"] = c.split("=", 1)[1].strip()
        elif c.startswith("meta="):
            try:
                m = json.loads(c[5:])
            except json.JSONDecodeError as e:
                raise DataError(f"meta is not valid JSON ({e.msg})", file=f, line=i + 1,
                                field="meta") from None
            if not isinstance(m, dict):
                raise DataError("meta must be a JSON object", file=f, line=i + 1, field="meta")
            meta = {**m, **meta}
        i += 1
    if i >= len(lines):
        raise DataError("no header line; expected 't,rtt1,rtt2,...'", file=f)
    header_line = i + 1
    header = [s.strip() for s in next(csv.reader([lines[i]]))]
    if len(header) < 2 or header[0] != "t":
        hint = ""
        try:
            float(header[0])
            hint = " (a headerless one-RTT-per-line sequence? read it with read_rtt_sequence)"
        except ValueError:
            pass
        raise DataError(f"header is {lines[i]!r}; expected 't,rtt1,rtt2,...' (time [s], then "
                        f"RTT per node [ms]){hint}", file=f, line=header_line, field="header")
    cols = header[1:]
    if any(not c for c in cols) or len(set(cols)) != len(cols):
        raise DataError(f"column names must be unique and non-empty, got {cols}", file=f,
                        line=header_line, field="header")
    ncol = len(header)
    rows = []
    for j, row in enumerate(csv.reader(lines[i + 1:])):
        lineno = header_line + 1 + j
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        if len(row) != ncol:
            raise DataError(f"{len(row)} fields, expected {ncol} ({','.join(header)})",
                            file=f, line=lineno)
        vals = []
        for name, s in zip(header, row, strict=True):
            s = s.strip()
            if s == "" or s.lower() == "nan":
                if name == "t":
                    raise DataError("time is empty", file=f, line=lineno, field="t")
                vals.append(math.nan)
                continue
            try:
                v = float(s)
            except ValueError:
                raise DataError(f"{s!r} is not a number", file=f, line=lineno,
                                field=name) from None
            if name != "t" and v < 0:
                raise DataError(f"negative RTT {v!r} ms", file=f, line=lineno, field=name)
            if not math.isfinite(v):
                raise DataError(f"{s!r} is not finite", file=f, line=lineno, field=name)
            vals.append(v)
        if rows and vals[0] <= rows[-1][1][0]:
            raise DataError(f"time {vals[0]!r} does not increase (previous "
                            f"{rows[-1][1][0]!r})", file=f, line=lineno, field="t")
        rows.append((lineno, vals))
    if not rows:
        raise DataError("trace has no samples", file=f)
    arr = np.array([v for _, v in rows], dtype=float)
    t = arr[:, 0]
    rtt_names = [c for c in cols if not c.startswith("aux.")]
    aux = {c[4:]: arr[:, 1 + cols.index(c)] for c in cols if c.startswith("aux.")}
    if not rtt_names:
        raise DataError("no RTT column in header", file=f, line=header_line, field="header")
    r = arr[:, [1 + cols.index(c) for c in rtt_names]]
    if not h_given:
        h = _infer_h(t)
    elif h is not None:
        dev = np.abs(t - t[0] - h * np.arange(t.size))
        if np.any(dev > _CLOCK_TOL_S):
            k = int(np.flatnonzero(dev > _CLOCK_TOL_S)[0])
            raise DataError(f"time {float(t[k])!r} is not on the h = {h} s clock", file=f,
                            line=rows[k][0], field="t")
    tr = Trace(t, r, rtt_names, h, meta, aux)
    return validate_trace(tr, file=f)


def _read_h5(p: Path) -> Trace:
    import h5py

    f = str(p)
    try:
        hf = h5py.File(p, "r")
    except OSError as e:
        raise DataError(f"not a readable HDF5 file ({e})", file=f) from None
    with hf:
        schema = hf.attrs.get("schema")
        if isinstance(schema, bytes):
            schema = schema.decode()
        if schema != SCHEMA:
            raise DataError(f"schema is {schema!r}, expected {SCHEMA!r}", file=f,
                            field="schema")
        for key in ("t", "rtt_ms"):
            if key not in hf or not isinstance(hf[key], h5py.Dataset):
                raise DataError("missing dataset", file=f, field=key)
            if hf[key].ndim > 2:
                raise DataError(f"expected 1-D or 2-D, got shape {hf[key].shape}", file=f,
                                field=key)
            check_samples(hf[key].shape[0] if hf[key].ndim else 1, "dataset", file=f, field=key)
            if hf[key].size > 64 * max(hf[key].shape[0] if hf[key].ndim else 1, 1):
                raise DataError(f"too many columns: shape {hf[key].shape}", file=f, field=key)
        t = real_values(hf["t"], file=f, field="t")
        r = real_values(hf["rtt_ms"], file=f, field="rtt_ms")
        try:
            names = json.loads(hf.attrs.get("names", "[]"))
            meta = json.loads(hf.attrs.get("meta", "{}"))
        except (json.JSONDecodeError, TypeError) as e:
            raise DataError(f"attribute is not valid JSON ({e})", file=f,
                            field="names/meta") from None
        try:
            hv = float(hf.attrs.get("h", math.nan))
        except (TypeError, ValueError):
            raise DataError(f"expected a number, got {hf.attrs.get('h')!r}", file=f,
                            field="h") from None
        aux = {}
        if "aux" in hf:
            for k, v in hf["aux"].items():
                if not isinstance(v, h5py.Dataset) or v.ndim != 1:
                    raise DataError("expected a 1-D dataset", file=f, field=f"aux/{k}")
                check_samples(v.size, "dataset", file=f, field=f"aux/{k}")
            try:
                aux = {k: np.asarray(v[()], dtype=float) for k, v in hf["aux"].items()}
            except (TypeError, ValueError, OSError):
                raise DataError("expected numeric datasets", file=f, field="aux") from None
    if r.ndim != 2 or t.ndim != 1 or r.shape[0] != t.size or r.shape[1] != len(names):
        raise DataError(f"rtt_ms has shape {r.shape}, t {t.shape}, names {names}; expected "
                        "rtt_ms (N, len(names)) and t (N,)", file=f, field="rtt_ms")
    try:
        tr = Trace(t, r, names, None if math.isnan(hv) else hv, meta, aux)
    except DataError as e:
        raise DataError(e.message, file=f) from None
    return validate_trace(tr, file=f)


def read_rtt_sequence(path: str | os.PathLike) -> np.ndarray:
    """Read a per-round-trip RTT sequence: one RTT [ms] per line, no header (e.g. the shared
    ``wifi_rtt_ms_ros2_static.csv``). Blank lines and ``#`` lines are skipped; NaN is a lost
    round trip. Returns (M,) float ms. DataError naming file and line otherwise."""
    p = Path(path)
    if not p.exists():
        raise DataError("no such file", file=str(p))
    out = []
    for i, line in enumerate(p.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        s = s.split(",")[0].strip()
        try:
            v = float(s)
        except ValueError:
            raise DataError(f"{s!r} is not a number (expected one RTT in ms per line)",
                            file=str(p), line=i) from None
        if v < 0 or math.isinf(v):
            raise DataError(f"RTT {v!r} ms is not a non-negative finite number",
                            file=str(p), line=i)
        out.append(v)
    if not out:
        raise DataError("no RTT values", file=str(p))
    return np.asarray(out, dtype=float)


# ----------------------------------------------------------------------------- writing


def write_trace(path: str | os.PathLike, trace: Trace) -> Path:
    """Validate and write an RTT trace atomically; the format follows the suffix.

    Parameters
    ----------
    path : str or PathLike
        ``.csv``/``.txt`` or ``.h5``/``.hdf5``.
    trace : Trace
        t (N,) [s], rtt_ms (N, nodes) [ms].

    Returns
    -------
    Path
        ``path``.
    """
    p = Path(path)
    validate_trace(trace)
    suffix = p.suffix.lower()
    if suffix in (".h5", ".hdf5"):
        _write_h5(p, trace)
    elif suffix in (".csv", ".txt"):
        _write_csv(p, trace)
    else:
        raise DataError("unknown trace format; use a .csv or .h5 suffix", file=str(p))
    return p


def _write_csv(p: Path, trace: Trace) -> None:
    buf = io.StringIO()
    buf.write(f"# {SCHEMA}\n")
    buf.write(f"# h={'none' if trace.h is None else repr(float(trace.h))}\n")
    buf.write(f"# indexing={trace.indexing}\n")
    meta = {k: v for k, v in trace.meta.items() if k != "indexing"}
    if meta:
        buf.write(f"# meta={json.dumps(meta, default=_json_default)}\n")
    aux_names = list(trace.aux)
    buf.write(",".join(["t", *trace.names, *[f"aux.{a}" for a in aux_names]]) + "\n")
    cols = [trace.t[:, None], trace.rtt_ms, *[trace.aux[a][:, None] for a in aux_names]]
    data = np.hstack(cols)
    for row in data:
        buf.write(f"{row[0]:.9f}")
        for v in row[1:]:
            buf.write("," if math.isnan(v) else f",{v:.6g}")
        buf.write("\n")
    with atomic_path(p) as tmp:
        tmp.write_text(buf.getvalue())


def _write_h5(p: Path, trace: Trace) -> None:
    import h5py

    with atomic_path(p) as tmp:
        with h5py.File(tmp, "w") as hf:
            hf.attrs["schema"] = SCHEMA
            hf.attrs["names"] = json.dumps(trace.names)
            hf.attrs["h"] = math.nan if trace.h is None else float(trace.h)
            hf.attrs["meta"] = json.dumps({"indexing": trace.indexing, **trace.meta},
                                          default=_json_default)
            hf.create_dataset("t", data=trace.t, compression="gzip")
            hf.create_dataset("rtt_ms", data=trace.rtt_ms, compression="gzip")
            if trace.aux:
                g = hf.create_group("aux")
                for k, v in trace.aux.items():
                    g.create_dataset(k, data=v, compression="gzip")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


# ----------------------------------------------------------------------------- delays in samples


def quantize(rtt_ms: np.ndarray, h: float) -> np.ndarray:
    """Eq. (2): the smallest integer d with d*h >= RTT (ceil), i.e. the first control instant at
    which the packet is available. NaN stays NaN (float array). A 1e-6 relative guard keeps an
    RTT of exactly d*h at d despite float rounding."""
    x = np.asarray(rtt_ms, dtype=float) / (1000.0 * h)
    return np.maximum(np.ceil(x - 1e-6), 0.0)


def to_samples(trace: Trace, h: float | None = None) -> np.ndarray:
    """Delays seen by the controller, in samples, with the hold rule of eq. (3). (N, nodes) int64.

    Quantization is ceil (:func:`quantize`): a packet whose RTT is 11 ms at h = 5 ms is first
    usable 3 samples after it was sent.

    - ``indexing == "send"``: packet k (sent at step k) has ``d_k = ceil(rtt_k / h)`` and arrives
      at step ``k + d_k``; lost packets never arrive. The controller uses the freshest packet it
      holds, so ``dbar_k = min(dbar_{k-1} + 1, min{d_j : j + d_j = k})``: eq. (3) with "no packet
      received" meaning no (fresher) packet arrived at step k. A delay step from 3 to 30 shows as
      the ramp 3, 4, ..., 30 that the controller actually sees.
    - ``indexing == "receive"``: ``dbar_k = ceil(rtt_k / h)`` where finite, else
      ``dbar_{k-1} + 1`` (eq. (3) literally).

    Before the first packet arrives the link is taken to have been in steady state with the first
    received delay. ``h`` defaults to ``trace.h``; it must match the trace's clock.
    """
    if h is None:
        h = trace.h
    if h is None:
        raise DataError("trace has no control period h; pass h or resample it first", field="h")
    h = float(h)
    if trace.h is not None and abs(trace.h - h) > 1e-9 * max(1.0, h):
        raise DataError(f"trace is on an h = {trace.h} s clock, not h = {h} s; resample it "
                        "(resample_trace) first", field="h")
    if trace.h is None:
        validate_trace(Trace(trace.t, trace.rtt_ms, trace.names, h, trace.meta))
    n, m = trace.rtt_ms.shape
    d = quantize(trace.rtt_ms, h)
    out = np.empty((n, m), dtype=np.int64)
    k = np.arange(n)
    for c in range(m):
        dc = d[:, c]
        ok = np.flatnonzero(np.isfinite(dc))
        if ok.size == 0:
            raise DataError(f"column {trace.names[c]!r} has no received packet", field="rtt_ms")
        first = dc[ok[0]]
        if trace.indexing == "send":
            best = np.full(n, np.inf)
            arr = ok + dc[ok].astype(np.int64)
            keep = arr < n
            np.minimum.at(best, arr[keep], dc[ok][keep])
            lead = int(min(first, n))
            best[:lead] = np.minimum(best[:lead], first)  # virtual pre-trace packets
            # dbar_k = min_{i<=k} best_i + (k - i)  =  k + cummin(best_i - i)
            out[:, c] = (k + np.minimum.accumulate(best - k)).astype(np.int64)
        else:
            last = np.where(np.isfinite(dc), k, -1)
            last = np.maximum.accumulate(last)
            lead = last < 0
            val = np.where(lead, first, dc[np.maximum(last, 0)] + (k - last))
            out[:, c] = val.astype(np.int64)
    return out


def resample_rtt_sequence(rtt_ms: np.ndarray, h: float, *, name: str = "rtt1",
                          meta: dict[str, Any] | None = None) -> Trace:
    """Put a per-round-trip RTT sequence (one RTT after another, not on a clock) onto the h clock.

    Round trip i is taken to start when round trip i-1 completed (back to back, as in a
    ping-pong measurement); NaN entries (lost) are skipped. At each control instant
    ``t_k = t_0 + k*h`` the trace holds the RTT of the last round trip completed by ``t_k``
    (Section II-A: "we used the preceding packet"); ``t_0`` is the completion of the first one.
    Returns a ``receive``-indexed Trace (no NaN) with ``meta["source"] = "rtt_sequence"``.
    """
    x = np.asarray(rtt_ms, dtype=float).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        raise DataError("RTT sequence has no finite values")
    if np.any(x < 0):
        raise DataError("RTT sequence has negative values")
    h = float(h)
    done = np.cumsum(x) / 1000.0  # completion times [s]
    t0 = done[0]
    n = check_samples(math.floor((done[-1] - t0) / h + 1e-9) + 1, "resampled RTT sequence")
    t = t0 + h * np.arange(n)
    idx = np.searchsorted(done, t + 1e-12, side="right") - 1
    m = {"indexing": "receive", "source": "rtt_sequence", "round_trips": int(x.size)}
    m.update(meta or {})
    return Trace(t - t0, x[idx][:, None], [name], h, m)


def sequence_as_packets(rtt_ms: np.ndarray, h: float, *, name: str = "rtt1") -> Trace:
    """A per-round-trip sequence taken as one packet per control step (``send``-indexed,
    ``t = k*h``): the view in which each round trip weighs once, used to *fit* a per-packet
    model to a ping-pong measurement. (The controller's view is :func:`resample_rtt_sequence`.)
    """
    x = np.asarray(rtt_ms, dtype=float).reshape(-1)
    return Trace(h * np.arange(x.size), x[:, None], [name], float(h),
                 {"indexing": "send", "source": "rtt_sequence_as_packets"})


def resample_trace(trace: Trace, h: float, duration_s: float | None = None) -> Trace:
    """Hold-last resampling of a trace onto a new h clock starting at ``trace.t[0]``.

    Sample k takes the value of the last source sample at or before ``t_0 + k*h``. The result is
    ``receive``-indexed unless the source was on the same clock. ``duration_s`` sets the
    length (past the source's end its last sample is held: check ``trace.t[-1]`` first if
    that matters).
    """
    if trace.h is not None and abs(trace.h - h) <= 1e-9 * max(1.0, h) and duration_s is None:
        return trace
    end = trace.t[-1] if duration_s is None else trace.t[0] + duration_s - h / 2
    n = check_samples(math.floor((end - trace.t[0]) / h + 1e-9) + 1,
                      f"resampling {trace.t[0]:.6g}..{end:.6g} s at h = {h:.6g} s")
    t = trace.t[0] + h * np.arange(max(n, 1))
    idx = np.searchsorted(trace.t, t + 1e-12, side="right") - 1
    idx = np.clip(idx, 0, trace.n - 1)
    meta = dict(trace.meta)
    if trace.h is None or abs(trace.h - h) > 1e-9 * max(1.0, h):
        meta["indexing"] = "receive"
    return Trace(t, trace.rtt_ms[idx], list(trace.names), h, meta,
                 {k: v[idx] for k, v in trace.aux.items()})

"""Input/output logs of identification experiments: read, validate, resample, write.

Formats
- CSV: optional ``#`` comment lines, then a header row naming the columns, e.g. ``t,u,theta``
  (t in s, u and outputs in rad), then one row per sample.
- HDF5: one 1-D dataset per column at the file's root, named like the CSV columns.

Columns: ``t`` and ``u`` are required, plus the outputs the caller requires (``theta`` for the
joint model (31)); other outputs named in the spec (``plant.outputs``, e.g. ``alpha``) are
allowed; any other column is an error. Validation raises :class:`DataError` naming the file and
the line (CSV) or the dataset and sample (HDF5): non-increasing or non-uniform time (resampled
onto the uniform grid only when asked), a sample time other than the spec's, NaN / missing /
non-numeric values, logs too short.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._util.atomic import atomic_path
from .._util.hashing import sha256_bytes
from .._util.limits import check_samples
from ..errors import DataError

#: Relative tolerance on each time step against the sample time before a log counts as
#: non-uniform (CSV time stamps written with 6+ significant digits stay far inside it).
DT_RTOL = 1e-3

#: Fewest samples a log may have at all (identify asks for more, depending on L).
MIN_LOG_SAMPLES = 10


@dataclass
class IOLog:
    """A validated log: t (N,) [s] uniform with step h, u (N,) [rad], outputs name -> (N,)."""

    path: str
    t: np.ndarray
    u: np.ndarray
    outputs: dict
    h: float
    sha256: str
    resampled: bool = False
    notes: list = field(default_factory=list)

    @property
    def N(self) -> int:
        return self.t.size

    def experiment(self, output: str = "theta"):
        """The :class:`Experiment` of (u, output)."""
        if output not in self.outputs:
            raise DataError(f"no column {output!r} (columns: t, u, {', '.join(self.outputs)})",
                            file=self.path)
        return Experiment(self.u, self.outputs[output], self.h, self.path)


@dataclass
class Experiment:
    """One identification experiment: u (N,), theta (N,) [rad] sampled at h [s]."""

    u: np.ndarray
    theta: np.ndarray
    h: float
    name: str = "log"

    def __post_init__(self) -> None:
        self.u = np.asarray(self.u, dtype=float).ravel()
        self.theta = np.asarray(self.theta, dtype=float).ravel()
        if self.u.shape != self.theta.shape:
            raise DataError(f"u has {self.u.size} samples but theta has {self.theta.size}",
                            file=self.name)

    @property
    def N(self) -> int:
        return self.u.size

    def split(self, holdout: float) -> tuple[Experiment, int]:
        """Estimation part (first 1 - holdout of the samples) and the index where it ends."""
        n_est = self.N if holdout <= 0 else int(round(self.N * (1.0 - holdout)))
        return Experiment(self.u[:n_est], self.theta[:n_est], self.h, self.name), n_est


def _check_columns(path: str, names: Sequence[str], required: Sequence[str],
                   allowed: Sequence[str], line: int | None) -> None:
    seen = set()
    for c in names:
        if c in seen:
            raise DataError(f"duplicate column {c!r}", file=path, line=line)
        seen.add(c)
    expected = list(dict.fromkeys(["t", "u", *required, *allowed]))
    for c in names:
        if c not in expected:
            raise DataError(f"unknown column {c!r}; expected columns {', '.join(expected)}",
                            file=path, line=line)
    for c in ["t", "u", *required]:
        if c not in seen:
            raise DataError(f"missing column {c!r}; the header must name {', '.join(expected)}"
                            f" (got {', '.join(names) or 'nothing'})", file=path, line=line)


def _read_csv(path: str, data: bytes, required, allowed):
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataError("not a UTF-8 text file (expected CSV)", file=path) from None
    header = None
    header_line = None
    rows: list[list[float]] = []
    lines_of: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in s.split(",")]
        if header is None:
            header, header_line = fields, lineno
            _check_columns(path, header, required, allowed, lineno)
            continue
        if len(fields) != len(header):
            raise DataError(f"expected {len(header)} values ({','.join(header)}), got "
                            f"{len(fields)}", file=path, line=lineno)
        row = []
        for name, f in zip(header, fields, strict=True):
            if f == "":
                raise DataError(f"missing value in column {name!r}", file=path, line=lineno,
                                field=None)
            try:
                x = float(f)
            except ValueError:
                raise DataError(f"column {name!r}: expected a number, got {f!r}", file=path,
                                line=lineno) from None
            if not math.isfinite(x):
                raise DataError(f"column {name!r}: {f} is not a finite number (NaN or inf)",
                                file=path, line=lineno)
            row.append(x)
        rows.append(row)
        lines_of.append(lineno)
    if header is None:
        raise DataError("empty log: no header row (expected e.g. t,u,theta)", file=path)
    arr = np.array(rows, dtype=float).reshape(len(rows), len(header))
    cols = {name: arr[:, j] for j, name in enumerate(header)}
    return cols, np.array(lines_of, dtype=int), header_line


def _read_h5(path: str, required, allowed):
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - h5py is a hard dependency
        from ..errors import DependencyError

        raise DependencyError("reading HDF5 logs needs h5py: pip install h5py") from exc
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DataError(f"not a readable HDF5 file ({e})", file=path) from None
    with f:
        names = [k for k in f if isinstance(f[k], h5py.Dataset)]
        _check_columns(path, names, required, allowed, None)
        cols = {}
        n = None
        for k in names:
            d = f[k]
            if d.ndim != 1:
                raise DataError(f"expected a 1-D dataset, got shape {d.shape}", file=path,
                                field=k)
            check_samples(d.size, "dataset", file=path, field=k)   # before reading it
            try:
                a = np.asarray(d[()], dtype=float)
            except (TypeError, ValueError):
                raise DataError(f"expected numbers, got dtype {d.dtype}", file=path,
                                field=k) from None
            if n is None:
                n = a.size
            elif a.size != n:
                raise DataError(f"has {a.size} samples but {names[0]!r} has {n}", file=path,
                                field=k)
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise DataError(f"NaN or inf at sample {int(bad[0])} (0-based)", file=path,
                                field=k)
            cols[k] = a
    return cols, None, None


def _where(lines: np.ndarray | None, i: int) -> tuple[int | None, str]:
    """CSV line of sample i, or a 'sample i' phrase for HDF5."""
    if lines is not None:
        return int(lines[i]), ""
    return None, f" at sample {i} (0-based)"


def read_log(
    path: str | Path,
    *,
    required: Sequence[str] = ("theta",),
    allowed: Sequence[str] = (),
    h: float | None = None,
    resample: bool = False,
    min_samples: int = MIN_LOG_SAMPLES,
) -> IOLog:
    """Read and validate a CSV or HDF5 log (format by suffix: .h5/.hdf5 or anything else = CSV).

    required : output columns that must be present besides t and u. allowed : further output
    columns that may be present (the spec's plant.outputs). h : the expected sample time [s]
    (plant.h); without it the median step is used. resample : put a non-uniform log (or one at
    another sample time) on the uniform grid t0 + k h: linear interpolation for outputs,
    zero-order hold (previous value) for the input u, which is a held command.
    """
    p = Path(path)
    spath = str(p)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise DataError("no such file", file=spath) from None
    except IsADirectoryError:
        raise DataError("is a directory, expected a log file", file=spath) from None
    if p.suffix.lower() in (".h5", ".hdf5", ".hdf"):
        cols, lines, _ = _read_h5(spath, required, allowed)
    else:
        cols, lines, _ = _read_csv(spath, data, required, allowed)
    t = cols.pop("t")
    u = cols.pop("u")
    N = t.size
    if N < min_samples:
        raise DataError(f"too short: {N} samples, need at least {min_samples}", file=spath)
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        line, where = _where(lines, i)
        raise DataError(f"time is not increasing{where}: t = {t[i]:.9g} s after "
                        f"{t[i - 1]:.9g} s", file=spath, line=line, field="t" if where else None)
    h_log = float(np.median(dt))
    h_use = float(h) if h is not None else h_log
    notes = []
    off = np.flatnonzero(np.abs(dt - h_use) > DT_RTOL * h_use)
    resampled = False
    if off.size:
        if not resample:
            i = int(off[0]) + 1
            line, where = _where(lines, i)
            if h is not None and abs(h_log - h_use) > DT_RTOL * h_use:
                msg = (f"sample time {h_log:.6g} s differs from the spec's plant.h = {h_use:.6g}"
                       " s; pass --resample to interpolate onto the spec's grid")
                raise DataError(msg, file=spath)
            raise DataError(f"non-uniform time{where}: step {dt[i - 1]:.6g} s, expected "
                            f"{h_use:.6g} s; pass --resample to interpolate onto a uniform grid",
                            file=spath, line=line, field="t" if where else None)
        n_new = check_samples(math.floor((t[-1] - t[0]) / h_use + 1e-9) + 1,
                              "resampled grid", file=spath, field="t")
        t_new = t[0] + h_use * np.arange(n_new)
        idx = np.clip(np.searchsorted(t, t_new + 1e-9 * h_use, side="right") - 1, 0, N - 1)
        u = u[idx]
        cols = {k: np.interp(t_new, t, v) for k, v in cols.items()}
        notes.append(f"resampled {N} samples onto {n_new} at h = {h_use:.6g} s "
                     "(outputs linear, u zero-order hold)")
        t = t_new
        resampled = True
        if t.size < min_samples:
            raise DataError(f"too short after resampling: {t.size} samples, need at least "
                            f"{min_samples}", file=spath)
    return IOLog(path=spath, t=t, u=u, outputs=cols, h=h_use, sha256=sha256_bytes(data),
                 resampled=resampled, notes=notes)


def write_log_csv(path: str | Path, t: np.ndarray, u: np.ndarray, outputs: dict,
                  comments: Sequence[str] = ()) -> None:
    """Write a CSV log atomically: ``# comment`` lines, header ``t,u,<outputs>``, the rows."""
    names = list(outputs)
    cols = [np.asarray(t, float), np.asarray(u, float)] + [np.asarray(outputs[k], float)
                                                           for k in names]
    n = cols[0].size
    if any(c.size != n for c in cols):
        raise ValueError("all columns must have the same length")
    M = np.column_stack(cols)
    with atomic_path(path, suffix=".csv") as tmp:
        with open(tmp, "w") as fh:
            for c in comments:
                fh.write(f"# {c}\n")
            fh.write(",".join(["t", "u", *names]) + "\n")
            np.savetxt(fh, M, delimiter=",", fmt=["%.9g"] + ["%.12g"] * (M.shape[1] - 1))


def write_log_h5(path: str | Path, t: np.ndarray, u: np.ndarray, outputs: dict,
                 attrs: dict | None = None) -> None:
    """Write an HDF5 log atomically: root datasets t, u and one per output."""
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("t", data=np.asarray(t, float))
            f.create_dataset("u", data=np.asarray(u, float))
            for k, v in outputs.items():
                f.create_dataset(k, data=np.asarray(v, float))
            for k, v in (attrs or {}).items():
                f.attrs[k] = v

"""The (d, H) stability sweep: rho(Phi(d)) of eq. (15) and rho(Phi'(d, H)) of eq. (41) over a
grid of loop delays d and prediction horizons H, run through ``executor.map_tasks`` (one task
per delay), stored in HDF5 (schema ``wncs-sweep/1``) and read back by ``read_sweep``.

Sweep file layout (schema "wncs-sweep/1"; all delays and horizons in samples, d includes L)
----------------------------------------------------------------------------------------
/ attrs               schema = "wncs-sweep/1", method ("structured" | "dense"),
                      threshold = 1.0 (stable means rho < threshold), gains_file, gains_sha256
/axes/d      (nd,)    int64   loop delays d
/axes/H      (nh,)    int64   prediction horizons H
/phi/rho     (nd,)    float64 rho(Phi(d)), eq. (15)
/phi/stable  (nd,)    bool    rho(Phi(d)) < 1
/phi attrs            max_stable_d: largest d of the axis with every d' <= d on the axis stable
                      (-1: the first is unstable)
/phi_pred/rho    (nd, nh) float64 rho(Phi'(d, H)), eq. (41); NaN where H > d (undefined)
/phi_pred/valid  (nd, nh) bool    H <= d
/phi_pred/stable (nd, nh) bool    valid and rho < 1 (the stability region)
/phi_pred/H_min_stable, H_max_stable (nd,) int64  smallest / largest stabilising H per d (-1: none)
/phi_pred/n_stable (nd,) int64    number of stabilising H per d (all of them: stable[i] row)
/phi_pred attrs       max_stable_d: largest d with some stabilising H for every d' <= d (-1: none)
/gains                datasets Ad, Bd, F0, F1, G, H0 (as analyzed); attrs h, L, d_m, d_M
/provenance           this analysis: tool, version, time, ...; subgroup gains/ = the gain
                      file's own provenance group, copied
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.executor import map_tasks
from .._util.limits import dataset_values, text_attr
from ..errors import DataError, InputError
from ..formats.gainfile import read_facts, write_facts
from ..lti.spectra import METHODS, rho_phi, rho_phi_pred_many

SCHEMA = "wncs-sweep/1"
THRESHOLD = 1.0
GAIN_KEYS = ("Ad", "Bd", "F0", "F1", "G", "H0")

__all__ = ["SCHEMA", "Sweep", "parse_span", "run_sweep", "write_sweep", "read_sweep"]


@dataclass
class Sweep:
    """A (d, H) sweep. d (nd,), H (nh,); rho_phi (nd,); rho_pred (nd, nh), NaN where H > d."""

    d: np.ndarray
    H: np.ndarray
    rho_phi: np.ndarray
    rho_pred: np.ndarray
    method: str = "structured"
    gains: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    path: str | None = None

    @property
    def valid(self) -> np.ndarray:
        """(nd, nh) bool: H <= d (Phi' defined)."""
        return self.H[None, :] <= self.d[:, None]

    @property
    def stable_phi(self) -> np.ndarray:
        return self.rho_phi < THRESHOLD

    @property
    def stable_pred(self) -> np.ndarray:
        """(nd, nh) bool: the stability region of Phi' (False where H > d)."""
        with np.errstate(invalid="ignore"):
            return self.valid & (np.nan_to_num(self.rho_pred, nan=np.inf) < THRESHOLD)

    @property
    def H_stabilising(self) -> list[np.ndarray]:
        """For each d, the horizons H of the axis with rho(Phi'(d, H)) < 1."""
        return [self.H[row] for row in self.stable_pred]

    @property
    def H_min_stable(self) -> np.ndarray:
        return np.array([h.min() if h.size else -1 for h in self.H_stabilising], dtype=np.int64)

    @property
    def H_max_stable(self) -> np.ndarray:
        return np.array([h.max() if h.size else -1 for h in self.H_stabilising], dtype=np.int64)

    @property
    def n_stable(self) -> np.ndarray:
        return self.stable_pred.sum(axis=1).astype(np.int64)

    @staticmethod
    def _max_prefix(d: np.ndarray, ok: np.ndarray) -> int:
        order = np.argsort(d)
        best = -1
        for i in order:
            if not ok[i]:
                break
            best = int(d[i])
        return best

    @property
    def max_stable_d_phi(self) -> int:
        """Largest d on the axis with Phi(d') Schur for every d' <= d on the axis (-1: none)."""
        return self._max_prefix(self.d, self.stable_phi)

    @property
    def max_stable_d_pred(self) -> int:
        """Largest d on the axis such that every d' <= d has a stabilising H (-1: none)."""
        return self._max_prefix(self.d, self.n_stable > 0)

    def rho_at(self, d: int, H: int | None = None) -> float:
        """rho(Phi(d)) (H None) or rho(Phi'(d, H)) from the grid; KeyError when not on it."""
        i = np.flatnonzero(self.d == d)
        if i.size == 0:
            raise KeyError(f"d = {d} not on the sweep's delay axis")
        if H is None:
            return float(self.rho_phi[i[0]])
        j = np.flatnonzero(self.H == H)
        if j.size == 0:
            raise KeyError(f"H = {H} not on the sweep's horizon axis")
        return float(self.rho_pred[i[0], j[0]])

    def to_json(self) -> dict[str, Any]:
        """The CLI's --json summary (NaN -> None by _util.jsonio.jsonable)."""
        return {
            "phi": {"d": self.d, "rho": self.rho_phi, "stable": self.stable_phi,
                    "max_stable_d": self.max_stable_d_phi},
            "phi_pred": {"d": self.d, "H": self.H, "rho": self.rho_pred,
                         "H_stabilising": self.H_stabilising,
                         "max_stable_d": self.max_stable_d_pred},
            "method": self.method,
        }


def parse_span(text: str, what: str = "range") -> np.ndarray:
    """'a:b' -> a..b inclusive, 'a' -> [a], 'a:b:s' -> a, a+s, .. <= b (integers >= 0)."""
    try:
        parts = [int(p) for p in str(text).split(":")]
    except ValueError:
        raise InputError(f"{what}: expected integers a:b (inclusive), got {text!r}") from None
    if len(parts) == 1:
        parts = [parts[0], parts[0]]
    if len(parts) not in (2, 3):
        raise InputError(f"{what}: expected a:b or a:b:step, got {text!r}")
    a, b = parts[0], parts[1]
    s = parts[2] if len(parts) == 3 else 1
    if a < 0 or b < a or s < 1:
        raise InputError(f"{what}: expected 0 <= a <= b and step >= 1, got {text!r}")
    return np.arange(a, b + 1, s, dtype=np.int64)


def _row(task: tuple) -> tuple[float, np.ndarray]:
    """One delay: rho(Phi(d)) and rho(Phi'(d, H)) for every H of the axis (NaN for H > d)."""
    Ad, Bd, F0, F1, G, d, horizons, method = task
    r = rho_phi(Ad, Bd, F0, F1, G, d, method=method)
    return r, rho_phi_pred_many(Ad, Bd, F0, F1, G, d, horizons, method=method)


def run_sweep(
    Ad, Bd, F0, F1, G, delays, horizons, *,
    method: str = "structured",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    desc: str | None = "analyze (d, H)",
) -> Sweep:
    """rho(Phi(d)) of (15) and rho(Phi'(d, H)) of (41) over a grid of delays and horizons.

    One task per delay through ``executor.map_tasks`` (local pool, or Dask at ``scheduler``).

    Parameters
    ----------
    Ad : (n, n) array_like
        Discrete plant matrix.
    Bd : (n, m) array_like
        Discrete input matrix.
    F0 : (m, n) array_like
        State feedback.
    F1 : (q, n) array_like
        Tracked-output map (10).
    G : (m, q) array_like
        Integral gain (9).
    delays : iterable of int
        Loop delays d [samples] (include L), >= 0.
    horizons : iterable of int
        Prediction horizons H [samples], >= 0; entries with H > d are NaN.
    method : str
        How the spectral radii are computed (``wncs_design.lti.spectra``).
    scheduler : str, optional
        A Dask scheduler address; None: a local process pool.
    workers : int, optional
        Local pool size (default: the CPUs).
    progress : bool, optional
        Show a progress bar (None: when on a terminal).
    desc : str, optional
        The progress bar's label.

    Returns
    -------
    Sweep
        d (D,), H (K,), rho_phi (D,), rho_pred (D, K), method and the gains.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    d = np.asarray(list(delays), dtype=np.int64)
    H = np.asarray(list(horizons), dtype=np.int64)
    if d.size == 0 or H.size == 0:
        raise InputError("the sweep needs at least one delay and one horizon")
    if (d < 0).any() or (H < 0).any():
        raise InputError("delays and horizons must be >= 0 [samples]")
    mats = tuple(np.asarray(x, dtype=float) for x in (Ad, Bd, F0, F1, G))
    order = np.argsort(-d, kind="stable")  # largest (costliest) delays first: better balance
    tasks = [(*mats, int(d[i]), H.tolist(), method) for i in order]
    done = map_tasks(_row, tasks, scheduler=scheduler, workers=workers, desc=desc,
                     progress=progress)
    out: list = [None] * len(d)
    for k, i in enumerate(order):
        out[i] = done[k]
    rho_phi_ = np.array([o[0] for o in out], dtype=float)
    rho_pred = np.vstack([o[1] for o in out]).astype(float)
    gains = dict(zip(("Ad", "Bd", "F0", "F1", "G"), mats, strict=True))
    return Sweep(d=d, H=H, rho_phi=rho_phi_, rho_pred=rho_pred, method=method, gains=gains)


def write_sweep(path: str | os.PathLike, sw: Sweep) -> Path:
    """Write ``sw`` atomically to ``path`` in the layout of the module docstring."""
    import h5py

    from .._util.atomic import atomic_path

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["method"] = sw.method
            f.attrs["threshold"] = THRESHOLD
            for k, v in sw.attrs.items():
                if k not in ("schema", "method", "threshold"):
                    f.attrs[k] = "none" if v is None else v
            ax = f.create_group("axes")
            ax.create_dataset("d", data=sw.d.astype(np.int64))
            ax.create_dataset("H", data=sw.H.astype(np.int64))
            p = f.create_group("phi")
            p.create_dataset("rho", data=sw.rho_phi)
            p.create_dataset("stable", data=sw.stable_phi)
            p.attrs["max_stable_d"] = sw.max_stable_d_phi
            q = f.create_group("phi_pred")
            q.create_dataset("rho", data=sw.rho_pred)
            q.create_dataset("valid", data=sw.valid)
            q.create_dataset("stable", data=sw.stable_pred)
            q.create_dataset("H_min_stable", data=sw.H_min_stable)
            q.create_dataset("H_max_stable", data=sw.H_max_stable)
            q.create_dataset("n_stable", data=sw.n_stable)
            q.attrs["max_stable_d"] = sw.max_stable_d_pred
            write_facts(f.create_group("gains"), sw.gains)
            write_facts(f.create_group("provenance"), sw.provenance)
    return Path(path)


def read_sweep(path: str | os.PathLike) -> Sweep:
    """Read a sweep file (schema "wncs-sweep/1") into a :class:`Sweep`; DataError if invalid."""
    import h5py

    file = str(path)
    if not Path(path).exists():
        raise DataError("no such file (expected a wncs sweep file, HDF5)", file=file)
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise DataError("not an HDF5 file, or corrupted (expected a wncs sweep file)",
                        file=file) from None
    with f:
        try:
            attrs = _read_dict_attrs(f)
        except (OSError, TypeError, ValueError) as e:
            raise DataError(f"unreadable attribute ({e})", file=file) from None
        if text_attr(attrs.get("schema")) != SCHEMA:
            raise DataError(f"expected schema {SCHEMA!r}, got {attrs.get('schema')!r} "
                            "(not a wncs sweep file?)", file=file, field="schema")
        axes = {k: dataset_values(f, k, file=file).ravel() for k in ("axes/d", "axes/H")}
        for k, v in axes.items():
            if not np.all((v == np.round(v)) & (np.abs(v) < 2**62)):
                raise DataError("expected integers [samples]", file=file, field=k)
        d, H = (axes[k].astype(np.int64) for k in ("axes/d", "axes/H"))
        rp = dataset_values(f, "phi/rho", file=file).ravel()
        rq = dataset_values(f, "phi_pred/rho", file=file)
        try:
            gains = read_facts(f["gains"], file=file) if "gains" in f else {}
            prov = read_facts(f["provenance"], file=file) if "provenance" in f else {}
        except (OSError, TypeError, ValueError) as e:
            raise DataError(f"unreadable group ({e})", file=file, field="gains") from None
    if rp.shape != d.shape:
        raise DataError(f"shape {rp.shape} does not match axes/d {d.shape}", file=file,
                        field="phi/rho")
    if rq.shape != (d.size, H.size):
        raise DataError(f"shape {rq.shape} does not match (axes/d, axes/H) = "
                        f"{(d.size, H.size)}", file=file, field="phi_pred/rho")
    valid = H[None, :] <= d[:, None]
    if not np.all(np.isfinite(rp)) or not np.all(np.isfinite(rq[valid])):
        raise DataError("non-finite spectral radius where H <= d", file=file,
                        field="phi_pred/rho")
    method = attrs.get("method", "structured")
    return Sweep(d=d, H=H, rho_phi=rp, rho_pred=rq, method=str(method), gains=gains,
                 provenance=prov, attrs=attrs, path=file)


def _read_dict_attrs(f) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in f.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out

"""Certify a given delay system: maximal d_M per criterion, and the gain-file certificate dict.

A DELAYSPEC is a YAML file with ``A`` (n, n), either ``A_d`` (n, n) or ``Bd`` (n, m) and ``F0``
(m, n) (then A_d = Bd F0, eq. 14), ``d_m`` (int >= 0) and optionally ``d_M_max`` (search cap,
default 200). A gain file (HDF5, schema wncs-gains/1) gives A = Ad, A_d = Bd F0 and d_m.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from . import analysis, criteria, verify


@dataclass(frozen=True)
class DelayProblem:
    """x[k+1] = A x[k] + A_d x[k - d(k)], d(k) in [d_m, d_M], d_M searched up to d_M_max."""

    A: np.ndarray
    A_d: np.ndarray
    d_m: int
    d_M_max: int = 200
    source: str = ""


def is_hdf5(path: Path) -> bool:
    """The file starts with the HDF5 signature (a gain file), read without h5py."""
    with open(path, "rb") as f:
        return f.read(8) == b"\x89HDF\r\n\x1a\n"


def _matrix(file: str, d: dict, key: str, shape: tuple[int | None, int | None] | None = None
            ) -> np.ndarray:
    if key not in d:
        raise DataError("missing field; expected a matrix (list of rows)", file=file, field=key)
    try:
        M = np.atleast_2d(np.asarray(d[key], dtype=float))
    except (TypeError, ValueError):
        raise DataError("expected a numeric matrix (list of rows)", file=file, field=key) from None
    if M.ndim != 2 or not np.all(np.isfinite(M)):
        raise DataError("expected a finite 2-D matrix", file=file, field=key)
    if shape is not None:
        for got, want in zip(M.shape, shape, strict=True):
            if want is not None and got != want:
                raise DataError(f"expected shape {shape}, got {M.shape}", file=file, field=key)
    return M


def load_delay_problem(path: str | Path) -> DelayProblem:
    """Read a DELAYSPEC YAML or a gain file. Bad input raises DataError naming file and field."""
    path = Path(path)
    file = str(path)
    if is_hdf5(path):
        from ..formats.gainfile import read_gains

        gs = read_gains(path)
        return DelayProblem(gs.Ad, gs.Bd @ gs.F0, int(gs.d_m), 200, file)
    import yaml

    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        line = getattr(getattr(e, "problem_mark", None), "line", None)
        raise DataError(f"not valid YAML ({e.__class__.__name__})", file=file,
                        line=None if line is None else line + 1) from None
    if not isinstance(d, dict):
        raise DataError("expected a mapping with A, A_d (or Bd and F0), d_m", file=file)
    A = _matrix(file, d, "A")
    n = A.shape[0]
    if A.shape != (n, n):
        raise DataError(f"expected a square matrix, got shape {A.shape}", file=file, field="A")
    if "A_d" in d:
        A_d = _matrix(file, d, "A_d", (n, n))
    elif "Bd" in d and "F0" in d:
        Bd = _matrix(file, d, "Bd")
        if Bd.shape[0] != n:
            Bd = Bd.T
        if Bd.shape[0] != n:
            raise DataError(f"expected {n} rows", file=file, field="Bd")
        F0 = _matrix(file, d, "F0", (Bd.shape[1], n))
        A_d = Bd @ F0
    else:
        raise DataError("missing field; expected A_d, or Bd and F0", file=file, field="A_d")
    d_m = d.get("d_m")
    if not isinstance(d_m, int) or isinstance(d_m, bool) or d_m < 0:
        raise DataError(f"expected an integer >= 0, got {d_m!r}", file=file, field="d_m")
    d_M_max = d.get("d_M_max", 200)
    if not isinstance(d_M_max, int) or isinstance(d_M_max, bool) or d_M_max <= d_m:
        raise DataError(f"expected an integer > d_m, got {d_M_max!r}", file=file,
                        field="d_M_max")
    return DelayProblem(A, A_d, d_m, d_M_max, file)


def certify_all(problem: DelayProblem, which: tuple[str, ...] = criteria.CRITERIA) -> list[dict]:
    """Maximal certified d_M for each criterion in ``which`` (bisection, verified; Jensen's
    result is the others' start hint, ``analysis.max_certified_dM_all``)."""
    res = analysis.max_certified_dM_all(problem.A, problem.A_d, problem.d_m, tuple(which),
                                        d_cap=problem.d_M_max)
    return [r.summary() for r in res.values()]


def certificate_dict(r: analysis.MaxDelayResult, A: np.ndarray, A_d: np.ndarray) -> dict:
    """The gain file's ``certificate`` group for a verified maximal-d_M result."""
    c = r.certificate
    if c is None:
        return {"criterion": r.criterion, "d_m": r.d_m, "d_M": -1, "certified": False,
                "constant_delay_max_stable": r.constant_delay_max_stable}
    ver = c.verification.as_dict() if c.verification else {}
    return {
        "criterion": r.criterion,
        "d_m": int(r.d_m),
        "d_M": int(r.d_M) if r.d_M is not None else -1,
        "certified": bool(c.certified),
        "margin": float(c.margin),
        "solver": c.solver,
        "solver_status": c.status,
        "solver_margin_t": float(c.t),
        "solver_attempts": {str(i): a for i, a in enumerate(c.attempts)},
        "verification": ver,
        "balancing_scales": (np.asarray(c.scales, float) if c.scales is not None
                             else np.ones(1)).tolist(),
        # the equilibration D_b of each block (powers of two): with the balancing scales and
        # the difference basis, what verify.verify_certificate needs to re-check the margin
        "block_scales": {k: np.asarray(v, float).tolist()
                         for k, v in (c.block_scales or {}).items()},
        # the solver's matrices (balanced coordinates): a reader re-verifies the certificate in
        # numpy (analysis.check.reverify_stored) without solving the SDP again
        "values": {k: np.asarray(v, float) for k, v in (c.values or {}).items()},
        "constant_delay_max_stable": int(r.constant_delay_max_stable),
        "constant_delay_scanned_to": int(r.constant_delay_scanned_to),
        "constant_delay_radius_at_d_M": float(verify.constant_delay_scan(A, A_d).radius(
            int(r.d_M))) if r.d_M is not None else float("nan"),
        "bisection": {str(k): bool(v) for k, v in sorted(r.tried.items())},
    }

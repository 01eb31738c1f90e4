"""RTT series for training and evaluation: what the controller sees per tick, in ms.

The predictor's input is the delay the controller observes at each control instant under the
hold rule of eq. (2)-(3), d_k * h in ms (:func:`wncs_design.network.traces.to_samples`): causal
(known at tick k) and what the runtime feeds ``GruPredictor.update``. A per-round-trip sequence
(one RTT per line, e.g. the real WiFi trace) is first put onto the h clock by holding the last
completed round trip (:func:`wncs_design.network.traces.resample_rtt_sequence`).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError


@dataclass(frozen=True)
class RttSeries:
    """One node's per-tick RTT [ms] on the h clock, with where it came from."""

    x_ms: np.ndarray
    h_s: float
    source: str
    column: str
    doubled: bool = False
    sha256: str = ""


def _is_plain_sequence(p: Path) -> bool:
    with p.open("r", errors="replace") as f:
        for line in f:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            try:
                float(s.split(",")[0])
                return "," not in s
            except ValueError:
                return False
    return False


def load_series(path: str | os.PathLike, node: int | None = None, h_s: float = 0.005
                ) -> list[RttSeries]:
    """Series of a trace file: every RTT column (node=None) or node ``node`` (1-based).

    Trace files (CSV/HDF5 of :mod:`wncs_design.network.traces`) give d_k * h per column; a
    plain one-RTT-per-line file is resampled onto h first (then node must be None or 1).
    """
    from ..network.traces import read_rtt_sequence, read_trace, resample_rtt_sequence, to_samples

    p = Path(path)
    if not p.is_file():
        raise DataError("no such trace file", file=str(p))
    sha = hashlib.sha256(p.read_bytes()).hexdigest()
    if p.suffix.lower() not in (".h5", ".hdf5") and _is_plain_sequence(p):
        tr = resample_rtt_sequence(read_rtt_sequence(p), h_s, name="rtt1")
    else:
        tr = read_trace(p)
        if tr.h is None:
            from ..network.traces import resample_trace
            tr = resample_trace(tr, h_s)
    h = float(tr.h)
    d = to_samples(tr, h)
    cols = range(len(tr.names)) if node is None else [node - 1]
    out = []
    for c in cols:
        if not 0 <= c < len(tr.names):
            raise DataError(f"node {c + 1} not in trace (columns {', '.join(tr.names)})",
                            file=str(p), field="node")
        doubled = bool(tr.meta.get("rtt1_doubled", False)) and c == 0
        out.append(RttSeries(d[:, c].astype(np.float64) * 1000.0 * h, h, str(p), tr.names[c],
                             doubled, sha))
    return out


def series_from_trace(trace, node: int = 1) -> RttSeries:
    """Series of an in-memory Trace column (1-based node)."""
    from ..network.traces import to_samples

    d = to_samples(trace, trace.h)
    c = node - 1
    return RttSeries(d[:, c].astype(np.float64) * 1000.0 * trace.h, float(trace.h), "memory",
                     trace.names[c], bool(trace.meta.get("rtt1_doubled", False)) and c == 0)


def split_index(n: int, train_fraction: float = 0.8) -> int:
    """First index of the held-out part of an n-sample series (chronological split)."""
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction}")
    return int(round(train_fraction * n))

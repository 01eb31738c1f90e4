"""Size limits of the readers: a file or a request never makes a reader allocate without bound.

``MAX_SAMPLES`` caps the samples of one column a reader reads or a resampling produces:
20,000,000 (27.8 h at h = 5 ms; 160 MB per float64 column). ``MAX_FACT_DEPTH`` and
``MAX_FACT_ELEMENTS`` bound the facts groups of a gain file (nesting depth, elements of one
dataset).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DataError

MAX_SAMPLES = 20_000_000
MAX_FACT_DEPTH = 16
MAX_FACT_ELEMENTS = 1_000_000


def check_samples(n: float, what: str, file: str | None = None, field: str | None = None) -> int:
    """``n`` as an int if 0 <= n <= MAX_SAMPLES, else a DataError naming ``what``."""
    if not n <= MAX_SAMPLES:   # also NaN
        raise DataError(f"{what}: {n:.4g} samples exceed the limit of {MAX_SAMPLES} "
                        f"(wncs_design._util.limits.MAX_SAMPLES)", file=file, field=field)
    return int(n)


def real_values(ds: Any, file: str | None = None, field: str | None = None) -> np.ndarray:
    """An HDF5 dataset's values as a float64 array, only if its type is real (bool, integer or
    float): a complex dataset would lose its imaginary part to ``astype(float)`` silently, and a
    string one is no number. DataError otherwise."""
    kind = getattr(getattr(ds, "dtype", None), "kind", None)
    if kind not in ("b", "i", "u", "f"):
        raise DataError(f"expected real numbers, got a dataset of type {getattr(ds, 'dtype', '?')}",
                        file=file, field=field)
    try:
        return np.asarray(ds[()], dtype=float)
    except (TypeError, ValueError, OSError):
        raise DataError("unreadable or non-numeric dataset", file=file, field=field) from None

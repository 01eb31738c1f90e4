"""Size limits of the readers: a file or a request never makes a reader allocate without bound.

``MAX_SAMPLES`` caps the samples of one column a reader reads or a resampling produces:
20,000,000 (27.8 h at h = 5 ms; 160 MB per float64 column). ``MAX_FACT_DEPTH`` and
``MAX_FACT_ELEMENTS`` bound the facts groups of a gain file (nesting depth, elements of one
dataset). ``MAX_DELAY_SAMPLES`` caps a gain file's L, d_m and d_M: 10,000 samples (50 s at
h = 5 ms; the runtime sizes its prediction tables by them, and a fuzzed L of 33,554,429 made
``Controller`` fill 3.4e7 matrix powers, tens of GB).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DataError

MAX_SAMPLES = 20_000_000
MAX_FACT_DEPTH = 16
MAX_FACT_ELEMENTS = 1_000_000
MAX_DELAY_SAMPLES = 10_000


def check_samples(n: float, what: str, file: str | None = None, field: str | None = None) -> int:
    """``n`` as an int if 0 <= n <= MAX_SAMPLES, else a DataError naming ``what``."""
    if not n <= MAX_SAMPLES:   # also NaN
        raise DataError(f"{what}: {n:.4g} samples exceed the limit of {MAX_SAMPLES} "
                        f"(wncs_design._util.limits.MAX_SAMPLES)", file=file, field=field)
    return int(n)


def real_values(ds: Any, file: str | None = None, field: str | None = None,
                as_float: bool = True) -> np.ndarray:
    """An HDF5 dataset's values as a float64 array (``as_float``; else in their own type), only if
    its type is real (bool, integer or float): a complex dataset would lose its imaginary part to
    ``astype(float)`` silently, and a string one is no number. DataError otherwise."""
    kind = getattr(getattr(ds, "dtype", None), "kind", None)
    if kind not in ("b", "i", "u", "f"):
        raise DataError(f"expected real numbers, got a dataset of type {getattr(ds, 'dtype', '?')}",
                        file=file, field=field)
    try:
        return np.asarray(ds[()], dtype=float if as_float else None)
    except (TypeError, ValueError, OSError):
        raise DataError("unreadable or non-numeric dataset", file=file, field=field) from None


def text_attr(v: Any) -> str | None:
    """An HDF5 attribute as text (str or UTF-8 bytes), else None (an array, a number: no text)."""
    if isinstance(v, bytes | np.bytes_):
        try:
            return bytes(v).decode()
        except UnicodeDecodeError:
            return None
    return str(v) if isinstance(v, str) else None


def dataset_values(node: Any, key: str, file: str | None = None, field: str | None = None,
                   max_size: int = MAX_SAMPLES, as_float: bool = True) -> np.ndarray:
    """``node[key]`` as a float64 array (``as_float``; else in its own bool/integer/float type):
    a dataset of real numbers with at most ``max_size`` elements (checked before reading), else
    a DataError naming ``field`` (default ``key``)."""
    import h5py

    field = key if field is None else field
    ds = node.get(key) if hasattr(node, "get") else None
    if not isinstance(ds, h5py.Dataset):
        raise DataError("missing dataset" if ds is None else "expected a dataset", file=file,
                        field=field)
    if ds.size > max_size:
        raise DataError(f"dataset of shape {ds.shape} exceeds the limit of {max_size} elements",
                        file=file, field=field)
    return real_values(ds, file=file, field=field, as_float=as_float)

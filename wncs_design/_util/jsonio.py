"""JSON for command outputs and file metadata: numpy scalars and arrays as plain numbers."""

from __future__ import annotations

import math
from pathlib import PurePath
from typing import Any

import numpy as np


def jsonable(o: Any) -> Any:
    """``o`` with dict keys as strings, tuples and arrays as lists, numpy scalars as Python
    numbers, paths as strings and non-finite floats as None (JSON has no NaN)."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, PurePath):
        return str(o)
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o

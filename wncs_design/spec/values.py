"""The YAML reader that keeps line numbers, and the located value parsers every spec section uses
(numbers, integers, matrices, pairs, names), each raising a ``file:line: field:`` SpecError."""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import yaml

from ..errors import SpecError
from . import schema as _schema


# ----------------------------------------------------------------------------- YAML with lines
class _Located:
    """Parsed YAML value plus a map from field path to 1-based line number."""

    def __init__(self, value: Any, lines: dict[str, int]) -> None:
        self.value = value
        self.lines = lines


def _problem(e: Exception) -> str:
    """A yaml error's problem, one line (its text also quotes the offending source lines)."""
    return getattr(e, "problem", None) or str(e).splitlines()[0]


def _compose(text: str, file: str) -> _Located:
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise SpecError(f"malformed YAML: {_problem(e)}", file=file, line=line) from None
    lines: dict[str, int] = {}
    loader = yaml.SafeLoader("")

    def build(n: yaml.Node, path: str) -> Any:
        lines[path] = n.start_mark.line + 1
        if isinstance(n, yaml.MappingNode):
            out: dict[str, Any] = {}
            for k, v in n.value:
                try:                    # a tagged key (e.g. !!binary with bad base64) can fail
                    key = loader.construct_object(k)
                except yaml.YAMLError as e:
                    raise SpecError(f"bad key: {_problem(e)}", file=file,
                                    line=k.start_mark.line + 1) from None
                if not isinstance(key, str):
                    raise SpecError(
                        f"keys must be strings, got {key!r}", file=file, line=k.start_mark.line + 1
                    )
                sub = f"{path}.{key}" if path else key
                if key in out:
                    raise SpecError(
                        "duplicate key", file=file, line=k.start_mark.line + 1, field=sub
                    )
                lines[sub] = k.start_mark.line + 1
                out[key] = build(v, sub)
                lines.setdefault(sub, k.start_mark.line + 1)
            return out
        if isinstance(n, yaml.SequenceNode):
            return [build(v, f"{path}[{i}]") for i, v in enumerate(n.value)]
        try:
            return loader.construct_object(n, deep=True)
        except yaml.YAMLError as e:
            raise SpecError(f"bad value: {_problem(e)}", file=file,
                            line=n.start_mark.line + 1) from None

    if node is None:
        return _Located({}, {})
    return _Located(build(node, ""), lines)


class _Ctx:
    """Validation context: the file and its line map, for errors that name file:line: field."""

    def __init__(self, file: str, lines: dict[str, int]) -> None:
        self.file = file
        self.lines = lines

    def line_of(self, path: str) -> int | None:
        p = path
        while p:
            if p in self.lines:
                return self.lines[p]
            p = p.rsplit(".", 1)[0] if "." in p else (p.rsplit("[", 1)[0] if "[" in p else "")
        return None

    def error(self, path: str, message: str) -> SpecError:
        return SpecError(message, file=self.file, line=self.line_of(path), field=path or None)


def _check_keys(ctx: _Ctx, path: str, d: Any, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(d, dict):
        raise ctx.error(path, f"expected a mapping, got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            hint = difflib.get_close_matches(k, sorted(allowed), n=1)
            msg = f"unknown key {k!r}"
            msg += f" (did you mean {hint[0]!r}?)" if hint else f"; expected one of {sorted(allowed)}"
            raise ctx.error(f"{path}.{k}" if path else k, msg)
    for k in sorted(required):
        if k not in d:
            hint = FIELD_HINTS.get(f"{path}.{k}" if path else k) or _schema.hint(
                re.sub(r"\[\d+\]", "[]", path), k)
            raise ctx.error(path, f"missing required field {k!r}" + (f" ({hint})" if hint else ""))
    return d


#: what a missing required field expects (appended to "missing required field ..." errors)
FIELD_HINTS = {
    "plant": "a mapping with type: pendulum_manipulator or state_space",
    "plant.h": "the sample time [s], a positive number",
    "plant.L": "the constant input delay [samples], an integer >= 0",
    "plant.A": "the (n, n) state matrix, a list of n rows",
    "plant.B": "the (n, m) input matrix, a list of n rows of m numbers",
    "plant.C": "the (p, n) measured-output matrix, a list of p rows of n numbers",
    "plant.params": "the pendulum's parameters m1, l1, J1, L0, a1, a2, b1 (g, D optional)",
}


def _yaml12_float(v: Any) -> Any:
    """PyYAML follows YAML 1.1, where ``1e-3`` (no dot) is a string; accept it as YAML 1.2 does."""
    if isinstance(v, str) and _FLOAT_RE.fullmatch(v.strip()):
        return float(v)
    return v


_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)")


def _number(ctx: _Ctx, path: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    v = _yaml12_float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.error(path, f"expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ctx.error(path, f"expected a finite number, got {v!r}")
    if positive and x <= 0:
        raise ctx.error(path, f"expected a positive number, got {v!r}")
    if nonneg and x < 0:
        raise ctx.error(path, f"expected a non-negative number, got {v!r}")
    return x


def _integer(ctx: _Ctx, path: str, v: Any, *, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ctx.error(path, f"expected an integer, got {v!r}")
    if minimum is not None and v < minimum:
        raise ctx.error(path, f"expected an integer >= {minimum}, got {v}")
    return int(v)


def _matrix(
    ctx: _Ctx, path: str, v: Any, shape: tuple[int | None, int | None] | None = None,
    *, diag_ok: bool = False,
) -> np.ndarray:
    """A matrix from a list of rows; with ``diag_ok`` a flat list is a diagonal and a scalar s
    is s * I (when the square size is known)."""
    v = _yaml12_float(v)
    if diag_ok and shape is not None and shape[0] is not None and shape[0] == shape[1]:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return _number(ctx, path, v) * np.eye(shape[0])
        if isinstance(v, list) and v and all(not isinstance(r, list) for r in v):
            d = np.array([_number(ctx, f"{path}[{i}]", x) for i, x in enumerate(v)])
            if d.size != shape[0]:
                raise ctx.error(path, f"expected {shape[0]} diagonal entries, got {d.size}")
            return np.diag(d)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [[v]]
    if not isinstance(v, list) or not v:
        raise ctx.error(path, f"expected a matrix (a list of rows), got {v!r}")
    rows = v if all(isinstance(r, list) for r in v) else None
    if rows is None:
        if shape is not None and shape[1] == 1:
            rows = [[x] for x in v]  # a column written as a flat list
        elif shape is not None and shape[0] == 1:
            rows = [v]
        else:
            raise ctx.error(path, "expected a list of rows (a matrix), got a flat list")
    width = len(rows[0])
    out = np.empty((len(rows), width))
    for i, r in enumerate(rows):
        if len(r) != width:
            raise ctx.error(f"{path}[{i}]", f"row has {len(r)} entries, expected {width}")
        for j, x in enumerate(r):
            out[i, j] = _number(ctx, f"{path}[{i}][{j}]", x)
    if shape is not None:
        r0, c0 = shape
        if (r0 is not None and out.shape[0] != r0) or (c0 is not None and out.shape[1] != c0):
            want = f"{r0 if r0 is not None else 'any'} x {c0 if c0 is not None else 'any'}"
            raise ctx.error(path, f"expected a {want} matrix, got {out.shape[0]} x {out.shape[1]}")
    return out


def _pair(ctx: _Ctx, path: str, v: Any, conv: Callable) -> tuple:
    if not isinstance(v, list) or len(v) != 2:
        raise ctx.error(path, f"expected a pair [low, high], got {v!r}")
    lo, hi = conv(ctx, f"{path}[0]", v[0]), conv(ctx, f"{path}[1]", v[1])
    if lo > hi:
        raise ctx.error(path, f"expected low <= high, got [{lo}, {hi}]")
    return lo, hi


def _names(ctx: _Ctx, path: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v) or not v:
        raise ctx.error(path, f"expected a non-empty list of names, got {v!r}")
    return tuple(v)


#: display units of the pendulum's signals (the model is in rad, rad/s; "deg" shows rad x 180/pi)

"""The spec's ``rtt`` section: how ``wncs run`` picks the RTT predictor of laws B/C (issue 20;
the keys and their defaults are in :mod:`wncs_design.spec.schema`)."""

from __future__ import annotations

from typing import Any

from . import schema as _schema
from .values import _check_keys, _Ctx, _integer, _number

#: predictors the selection compares, cheapest first (rtt.select.CANDIDATES)
CANDIDATES = ("persistence", "rfc6298", "markov", "ar", "gru")
DEFAULTS: dict[str, Any] = {"select": True, "candidates": CANDIDATES, "duration": 60.0,
                            "seed": None, "closed_loop_runs": 2, "closed_loop_duration": 6.0}


def parse_rtt(ctx: _Ctx, d: Any) -> dict:
    """The ``rtt`` section with its defaults (``seed`` None: the network's seed + 1)."""
    d = {} if d is None else d
    _check_keys(ctx, "rtt", d, _schema.keys("rtt"), set())
    out = dict(DEFAULTS)
    if "select" in d:
        if not isinstance(d["select"], bool):
            raise ctx.error("rtt.select", f"expected true or false, got {d['select']!r}")
        out["select"] = d["select"]
    if "candidates" in d:
        c = d["candidates"]
        if (not isinstance(c, list) or not c
                or not all(isinstance(x, str) and x in CANDIDATES for x in c)):
            raise ctx.error("rtt.candidates", f"expected a non-empty list of {', '.join(CANDIDATES)},"
                                              f" got {c!r}")
        out["candidates"] = tuple(dict.fromkeys(c))
    if "duration" in d:
        out["duration"] = _number(ctx, "rtt.duration", d["duration"], positive=True)
    if "seed" in d:
        out["seed"] = _integer(ctx, "rtt.seed", d["seed"], minimum=0)
    if "closed_loop_runs" in d:
        out["closed_loop_runs"] = _integer(ctx, "rtt.closed_loop_runs", d["closed_loop_runs"],
                                           minimum=0)
    if "closed_loop_duration" in d:
        out["closed_loop_duration"] = _number(ctx, "rtt.closed_loop_duration",
                                              d["closed_loop_duration"], positive=True)
    return out

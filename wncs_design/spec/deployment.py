"""The spec's ``deployment`` section: the law the runtime runs and law T's lags
(``runtime.lawt``; keys in ``spec.schema``)."""

from __future__ import annotations

from typing import Any

from . import schema as _schema
from .values import _check_keys, _Ctx

#: deployment.kalman: law T's K chosen for its certified input margin, or the spec's own
KALMAN_CHOICES = ("margin", "spec")


def parse_deployment(ctx: _Ctx | None, d: Any) -> dict:
    """``deployment: {law: A..D | T, t_rtt_max: R, kalman: margin | spec}`` -> {"law",
    "t_rtt_max", "t_lags", "kalman"}: the law the runtime runs, law T's lags (La, Ls) =
    ``runtime.lawt.lags_for_box(R, R)`` and how law T's K is chosen (``design.kalman_margin``)."""
    from ..runtime.controller import LAWS as CONTROLLER_LAWS
    from ..runtime.lawt import DEFAULT_RTT_BOX, lags_for_box

    d = {} if d is None else d
    if ctx is not None:
        _check_keys(ctx, "deployment", d, _schema.keys("deployment"), set())
    law = d.get("law", "A")
    if law not in CONTROLLER_LAWS:
        raise ctx.error("deployment.law", f"expected one of {', '.join(CONTROLLER_LAWS)}, "
                                          f"got {law!r}")
    R = d.get("t_rtt_max", DEFAULT_RTT_BOX)
    if isinstance(R, bool) or not isinstance(R, int) or R < 0:
        raise ctx.error("deployment.t_rtt_max", f"expected an integer >= 0 [samples], got {R!r}")
    kal = d.get("kalman", KALMAN_CHOICES[0])
    if kal not in KALMAN_CHOICES:
        raise ctx.error("deployment.kalman", f"expected one of {', '.join(KALMAN_CHOICES)}, "
                                             f"got {kal!r}")
    return {"law": law, "t_rtt_max": R, "t_lags": lags_for_box(R, R), "kalman": kal}

"""The spec's ``deployment`` section: the law the runtime runs and law T's lags
(``runtime.lawt``; keys in ``spec.schema``)."""

from __future__ import annotations

from typing import Any

from . import schema as _schema
from .values import _check_keys, _Ctx

#: deployment.kalman: law T's K chosen for its certified input margin, or the spec's own
KALMAN_CHOICES = ("margin", "spec")
#: deployment.tune: what the synthesis tunes for law T's running loop: K alone (F0 and G stay
#: the idealised models' designs), or F0, G and K together (``design.law_t_joint``)
TUNE_CHOICES = ("kalman", "joint")
#: deployment.joint_evals: the joint search's default budget, in margin evaluations (about
#: 0.03 s each at lags (10, 20) on a 2-core machine)
DEFAULT_JOINT_EVALS = 400


def parse_deployment(ctx: _Ctx | None, d: Any) -> dict:
    """``deployment: {law: A..D | T, t_rtt_max: R, kalman: margin | spec, tune: kalman | joint,
    joint_evals: N}`` -> {"law", "t_rtt_max", "t_lags", "kalman", "tune", "joint_evals"}: the
    law the runtime runs, law T's lags (La, Ls) = ``runtime.lawt.lags_for_box(R, R)``, how law
    T's K is chosen (``design.kalman_margin``) and whether F0 and G are tuned with it, in how
    many margin evaluations (``design.law_t_joint``)."""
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
    tune = d.get("tune", TUNE_CHOICES[0])
    if tune not in TUNE_CHOICES:
        raise ctx.error("deployment.tune", f"expected one of {', '.join(TUNE_CHOICES)}, "
                                           f"got {tune!r}")
    N = d.get("joint_evals", DEFAULT_JOINT_EVALS)
    if isinstance(N, bool) or not isinstance(N, int) or not 0 <= N <= 100_000:
        raise ctx.error("deployment.joint_evals", f"expected an integer in 0..100000 "
                                                  f"[margin evaluations], got {N!r}")
    return {"law": law, "t_rtt_max": R, "t_lags": lags_for_box(R, R), "kalman": kal,
            "tune": tune, "joint_evals": N}

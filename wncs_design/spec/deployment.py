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
#: deployment.t_rtt_max: auto: the widest band whose certified input margin is at least
#: min_margin (``design.law_t_band``), searched up to t_rtt_cap samples
DEFAULT_MIN_MARGIN = 0.10
DEFAULT_RTT_CAP = 60
MAX_RTT_CAP = 400


def parse_deployment(ctx: _Ctx | None, d: Any) -> dict:
    """``deployment: {law: A..D | T, t_rtt_max: R | auto, min_margin: r, t_rtt_cap: N,
    kalman: margin | spec, tune: kalman | joint, joint_evals: N}`` -> {"law", "t_rtt_max",
    "t_lags", "min_margin", "t_rtt_cap", "kalman", "tune", "joint_evals"}: the law the runtime
    runs, law T's lags (La, Ls) = ``runtime.lawt.lags_for_box(R, R)`` (None with ``auto``: the
    kalman stage chooses R, ``design.law_t_band``), how law T's K is chosen
    (``design.kalman_margin``) and whether F0 and G are tuned with it, in how many margin
    evaluations (``design.law_t_joint``)."""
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
    if R != "auto" and (isinstance(R, bool) or not isinstance(R, int) or R < 0):
        raise ctx.error("deployment.t_rtt_max", f"expected an integer >= 0 [samples] or auto, "
                                                f"got {R!r}")
    r = d.get("min_margin", DEFAULT_MIN_MARGIN)
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 < float(r) < 1.0:
        raise ctx.error("deployment.min_margin", f"expected a number in (0, 1) [a fraction of "
                                                 f"the command], got {r!r}")
    cap = d.get("t_rtt_cap", DEFAULT_RTT_CAP)
    if isinstance(cap, bool) or not isinstance(cap, int) or not 1 <= cap <= MAX_RTT_CAP:
        raise ctx.error("deployment.t_rtt_cap", f"expected an integer in 1..{MAX_RTT_CAP} "
                                                f"[samples], got {cap!r}")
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
    return {"law": law, "t_rtt_max": R,
            "t_lags": None if R == "auto" else lags_for_box(R, R), "min_margin": float(r),
            "t_rtt_cap": cap, "kalman": kal, "tune": tune, "joint_evals": N}

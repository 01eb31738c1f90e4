"""`wncs check`'s running-loop items: the gain file's stored certificates of the loop the runtime
runs (``running_loop/<law>``, written by ``wncs certify GAINS -o`` or the pipeline's kalman
stage), each re-verified in numpy (``lmi.running_loop.verify_entry``; no solver), judged against
the spec's deployed law and against the baseline's certified RTT box.

Rules: a stored entry that claims "certified" and does not re-verify FAILS; the deployed law T
(``deployment.law``) without a re-verified certificate FAILS (law T exists to be certified); a
certified box smaller than the baseline's on either link FAILS, and so does law T's certified
input margin (``lmi.law_t.input_margin``) below the baseline's; anything else is information
("not certified" laws A-D are the paper's, certified only as the idealised model (14)).
"""

from __future__ import annotations

from ..lmi import running_loop as rl
from .items import CheckItem


def _box(entry: dict) -> list[int] | None:
    import numpy as np

    try:
        return [int(v) for v in np.asarray(entry["rtt_max_samples"]).ravel()]
    except (KeyError, TypeError, ValueError):
        return None


def _describe(box: list[int] | None, h: float) -> str:
    if not box:
        return "no box"
    return ", ".join(f"rtt{i + 1} <= {r} ({r * 1000.0 * h:g} ms)" for i, r in enumerate(box))


def loop_items(gs, baseline=None, deployed_law: str | None = None) -> list:
    """CheckItems of the running-loop certificates of ``gs`` (a GainSet).

    Parameters
    ----------
    gs : GainSet
        The gains checked; their ``running_loop`` entries are re-verified in numpy.
    baseline : GainSet, optional
        Its re-verified boxes are the floor of the same law's box in ``gs``.
    deployed_law : str, optional
        The spec's ``deployment.law``: named in the item, and required certified when "T".

    Returns
    -------
    list of CheckItem
        One item per stored law (and one for the deployed law when nothing is stored for it),
        plus one per law whose baseline box is certified.
    """
    items = []
    stored = dict(gs.running_loop or {})
    laws = sorted(stored) + ([deployed_law] if deployed_law and deployed_law not in stored else [])
    base_boxes, base_margins = {}, {}
    if baseline is not None:
        for law, entry in (baseline.running_loop or {}).items():
            bchk = rl.verify_entry(baseline, law, entry)
            if bchk.ok:
                base_boxes[law] = _box(entry)
                base_margins[law] = bchk.input_margin
    for law in laws:
        tag = " (deployed)" if law == deployed_law else ""
        name = f"running loop {law}{tag}"
        entry = stored.get(law)
        if entry is None:
            ok = law != "T"
            items.append(CheckItem(name, ok, None, kind="threshold" if law == "T" else "info",
                                   message=f"no stored certificate of law {law}'s running loop "
                                           f"(`wncs certify GAINS --law {law} -o GAINS`)"))
            continue
        chk = rl.verify_entry(gs, law, entry)
        box = _box(entry) if chk.ok else None
        claimed = bool(entry.get("certified"))
        if chk.ok:
            msg = (f"certified {_describe(box, gs.h)}, any delay sequence inside, re-verified in "
                   f"numpy (margin {chk.margin:.3g})")
            if chk.input_margin is not None:
                msg += (f"; robust to actuator gain errors within +-{100 * chk.input_margin:.2f} "
                        "% (small gain, re-verified)")
            items.append(CheckItem(name, True, box, message=msg))
        elif claimed or law == "T" and law == deployed_law:
            items.append(CheckItem(name, False, None,
                                   message=f"stored certificate does not re-verify: {chk.message}"))
        else:
            items.append(CheckItem(name, True, None, kind="info",
                                   message=f"not certified ({chk.message})"))
        if law in base_boxes and base_boxes[law]:
            bb = base_boxes[law]
            ok = box is not None and len(box) == len(bb) and all(a >= b for a, b in zip(box, bb, strict=True))
            items.append(CheckItem(f"running loop {law} vs baseline", ok, box, baseline=bb,
                                   kind="baseline",
                                   message=f"certified box {_describe(bb, gs.h)} -> "
                                           f"{_describe(box, gs.h)}"))
        if base_margins.get(law) is not None:
            bm = float(base_margins[law])
            now = chk.input_margin if chk.ok else None
            # the same gains give the same margin to ~1e-10 (a fresh synthesis differs from the
            # baseline's in the 12th digit); a real regression is far larger than 1e-6 relative
            ok = now is not None and now >= bm * (1.0 - 1e-6)
            items.append(CheckItem(f"running loop {law} input margin vs baseline", ok, now,
                                   baseline=bm, kind="baseline",
                                   message=f"certified actuator gain error +-{100 * bm:.3f} % -> "
                                           + ("none" if now is None else f"+-{100 * now:.3f} %")))
    return items

"""`wncs check`'s running-loop items (analysis.loop_check): a stored certificate is re-verified
in numpy; a tampered one, a deployed law T without one, and a box smaller than the baseline's
each fail; the paper's laws without a certificate are information only."""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.analysis.loop_check import loop_items
from wncs_design.formats.gainfile import read_gains
from wncs_design.lmi import running_loop as rl
from wncs_design.runtime.lawt import lags_for_box

BASE = "tests/data/baseline_default.h5"


@pytest.fixture(scope="module")
def gs():
    return read_gains(BASE)


def _with_t(gs, R):
    reg = rl.certified_region(gs, "T", lags=lags_for_box(R, R))
    assert reg.certified
    return gs.replace(running_loop={"T": rl.certificate_entry(reg, gs.h)})


def _by_name(items):
    return {i.name: i for i in items}


def test_the_baseline_stores_law_t_and_it_reverifies(gs):
    items = _by_name(loop_items(gs, gs, "T"))
    it = items["running loop T (deployed)"]
    assert it.ok and it.kind == "threshold" and it.value == [21, 20]
    assert "105 ms" in it.message and "100 ms" in it.message
    assert items["running loop T vs baseline"].ok


def test_a_tampered_certificate_fails(gs):
    entry = {k: v for k, v in gs.running_loop["T"].items()}
    P = np.array(entry["matrices"]["P"], float)
    entry["matrices"] = dict(entry["matrices"], P=P * np.diag(np.linspace(1.0, 1.5, len(P))))
    bad = gs.replace(running_loop={"T": entry})
    it = _by_name(loop_items(bad, None, "T"))["running loop T (deployed)"]
    assert not it.ok and "does not re-verify" in it.message


def test_deployed_law_t_without_a_certificate_fails_other_laws_are_information(gs):
    bare = gs.replace(running_loop={})
    assert not _by_name(loop_items(bare, None, "T"))["running loop T (deployed)"].ok
    it = _by_name(loop_items(bare, None, "A"))["running loop A (deployed)"]
    assert it.ok and it.kind == "info"


def test_a_smaller_box_than_the_baseline_fails(gs):
    small = _with_t(gs, 10)
    items = _by_name(loop_items(small, gs, "T"))
    assert items["running loop T (deployed)"].ok
    vs = items["running loop T vs baseline"]
    assert not vs.ok and vs.baseline == [21, 20] and vs.value == [11, 10]
    assert _by_name(loop_items(gs, small, "T"))["running loop T vs baseline"].ok

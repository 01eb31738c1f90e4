"""The report re-verifies the gain file's stored certificate in numpy instead of solving the SDP
again (issue 19, item 5): the stored matrices pass the same numpy check as a fresh solve, and
gains they do not certify fall back to the SDP.

Inputs: the paper's gains at d_M = 14 (certified, see tests/test_check.py), certified once here
with CLARABEL; the certificate group is written by lmi.certify.certificate_dict, as synth-lmi does.
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.analysis import check as C
from wncs_design.formats.gainfile import read_gains, write_gains
from wncs_design.lmi import analysis
from wncs_design.lmi.certify import certificate_dict


@pytest.fixture(scope="module")
def stored(paper_gains_file, tmp_path_factory):
    gs = read_gains(paper_gains_file).replace(d_M=14)
    cert = C.certify(gs, 14, "wirtinger", ("CLARABEL",))
    assert cert.certified
    res = analysis.MaxDelayResult("wirtinger", gs.d_m, 14, cert, 14, {14: True})
    p = tmp_path_factory.mktemp("reuse") / "gains.h5"
    write_gains(p, gs.replace(certificate=certificate_dict(res, gs.Ad, gs.Bd @ gs.F0)))
    return p, cert


def test_stored_matrices_reverify_like_a_fresh_solve(stored):
    p, fresh = stored
    gs = read_gains(p)  # through the file: the matrices survive the HDF5 round trip
    again = C.reverify_stored(gs, 14, "wirtinger")
    assert again is not None and again.certified
    assert again.attempts[0]["solver"] == "stored matrices"
    assert again.margin == pytest.approx(fresh.margin, rel=1e-9)
    # the report's check takes that path and reaches the same verdict as the SDP path
    fast = C.run_check(p, requirements={"min_d_M": 14}, reuse=True)
    assert fast.ok and fast.margins.certified
    assert fast.margins.certificate["attempts"][0]["solver"] == "stored matrices"


def test_stored_matrices_do_not_certify_other_gains(stored):
    p, _ = stored
    gs = read_gains(p)
    assert C.reverify_stored(gs, 15, "wirtinger") is None      # another range
    assert C.reverify_stored(gs, 14, "jensen") is None         # another criterion
    worse = gs.replace(F0=gs.F0 * 3.0)                          # a much stronger gain
    assert C.reverify_stored(worse, 14, "wirtinger") is None
    bad = gs.replace(certificate={**gs.certificate, "values": {
        k: np.asarray(v) * 0 for k, v in gs.certificate["values"].items()}})
    assert C.reverify_stored(bad, 14, "wirtinger") is None     # zero matrices prove nothing

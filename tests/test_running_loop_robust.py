"""The running-loop region search with the one-block robust LMI form (lmi.multidelay
robust_blocks, the default of running_loop.certified_region) and the vertex SDP at the edge
(--exact-edge), on a small 2-state loop (two nodes, integrator, Kalman filter, L = 1)."""

from __future__ import annotations

import numpy as np

from wncs_design.formats.gainfile import GainSet
from wncs_design.lmi import running_loop as rl


def test_robust_search_then_exact_edge_and_stored_check():
    gs = GainSet(Ad=np.array([[0.9, 0.05], [0.0, 0.8]]), Bd=np.array([[0.1], [0.1]]),
                 C=np.eye(2), C_track=np.array([[1.0, 0.0]]), F0=np.array([[-1.0, -0.5]]),
                 F1=np.array([[0.2, 0.0]]), G=np.array([[0.1]]), H0=np.array([[0.0]]),
                 K=0.3 * np.eye(2), h=0.005, L=1, d_m=0, d_M=0)
    reg = rl.certified_region(gs, "A", r_cap=12, tradeoff_points=0, exact_edge=True)
    assert reg.certified and reg.criterion == "wirtinger"
    R = reg.box[0]
    assert 1 <= R <= reg.necessary_limit
    # the robust form's search stopped at R; the vertex SDP then failed on R + 1 too
    assert f"{R + 1},{R + 1} (exact)" in reg.tried and not reg.tried[f"{R + 1},{R + 1} (exact)"]
    # what the gain file stores re-checks on the vertex blocks, in numpy, and only for its box
    e = rl.certificate_entry(reg, gs.h)
    assert not any(k.startswith("lam_") for k in e["matrices"])
    chk = rl.verify_entry(gs, "A", e)
    assert chk.ok and chk.margin > 0
    wider = dict(e, rtt_max_samples=np.asarray(e["rtt_max_samples"]) + 1)
    assert not rl.verify_entry(gs, "A", wider).ok

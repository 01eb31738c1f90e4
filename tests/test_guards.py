"""Hostile values on a closed loop (issue 17, item 1): each test drives ``Controller.step`` with a
hostile sequence on the paper's plant (35) and shows that u stays bounded, the state recovers
once good data returns (here: the commands equal those of an undisturbed twin), and the
counters in ``Controller.state`` say what happened."""

from __future__ import annotations

import numpy as np
import pytest
from test_runtime import AD, BD, C2, paper_gains

from wncs_design.runtime import Arrival, Controller, PersistencePredictor
from wncs_design.runtime.packets import decode_measurement, encode_measurement

D_SC = 3  # sensor -> controller delay of both nodes [ticks]


class Loop:
    """The plant (35) with input delay L and measurement delay D_SC, closed by a controller."""

    def __init__(self, law="C", k0=0, **kw):
        gs = paper_gains()
        self.c = Controller(gs, [PersistencePredictor(gs.h), PersistencePredictor(gs.h)], law,
                            **kw)
        self.L = gs.L
        self.k0 = k0
        self.X = [np.array([0.0, 0.01, 0.0, 0.0])]
        self.U = []

    def tick(self, i, r=0.0, extra=(), drop=False, wire=False, sample_shift=0):
        """Tick i of the run (controller tick k0 + i); ``extra``: hostile arrivals, built by a
        function of k; drop: no packet this tick; wire: ts through the u32 packet format."""
        k = self.k0 + i
        arr = []
        if not drop and i >= D_SC:
            x = self.X[i - D_SC]
            for node in (0, 1):
                ts, s = k - D_SC, k - D_SC + sample_shift
                a = Arrival(node, ts, float(C2[node] @ x), s)
                if wire:
                    a = decode_measurement(encode_measurement(node, ts, a.value, s))
                arr.append(a)
        arr += list(extra(k)) if callable(extra) else list(extra)
        u = self.c.step(k, arr, r)
        self.c.prepare_next()
        self.U.append(u.copy())
        ud = self.U[i - self.L] if i >= self.L else np.zeros(1)
        self.X.append(AD @ self.X[i] + BD @ ud)
        return u


def _ref(i):
    return 0.05 if i >= 50 else 0.0


def test_absurd_finite_measurement_rejected_and_counted():
    good, bad = Loop(), Loop()
    for i in range(400):
        hostile = [Arrival(1, i, 3e38, i)] if i == 100 else []
        # a 3e38 alpha with a current timestamp: must not reach y, the estimator or w
        ug = good.tick(i, _ref(i))
        ub = bad.tick(i, _ref(i), extra=hostile)
        np.testing.assert_array_equal(ub, ug)
    s = bad.c.state
    assert s["implausible"] == 1 and s["rejected"] == 1
    assert np.abs(np.array(bad.U)).max() < 1.0
    np.testing.assert_array_equal(bad.c.xhat, good.c.xhat)


def test_output_bounds_from_gains_and_argument():
    from wncs_design.runtime.guards import DEFAULT_OUTPUT_BOUND

    c = Controller(paper_gains(), [PersistencePredictor(0.005)] * 2, "C")
    np.testing.assert_array_equal(c.guards.bounds, [DEFAULT_OUTPUT_BOUND] * 2)
    gs = paper_gains().replace(output_bounds=np.array([2.0, 0.5]))
    c = Controller(gs, [PersistencePredictor(0.005)] * 2, "C")
    c.step(0, [Arrival(0, 0, 1.5, 0), Arrival(1, 0, 0.6, 0)])
    assert c.state["implausible"] == 1 and c.have.tolist() == [True, False]
    c = Controller(gs, [PersistencePredictor(0.005)] * 2, "C", output_bounds=[1.0, 1.0])
    c.step(0, [Arrival(0, 0, 1.5, 0), Arrival(1, 0, 0.6, 0)])
    assert c.state["implausible"] == 1 and c.have.tolist() == [False, True]
    with pytest.raises(ValueError):
        Controller(gs, [PersistencePredictor(0.005)] * 2, "C", output_bounds=[1.0, -1.0])


@pytest.mark.parametrize("bad_r", [float("nan"), float("inf"), 1e30])
def test_hostile_reference_held_at_the_last_good_one(bad_r):
    """A NaN reference used to make w NaN and force u = 0 for good."""
    good, bad = Loop(), Loop()
    for i in range(600):
        r = _ref(i)
        ug = good.tick(i, r)
        ub = bad.tick(i, bad_r if 200 <= i < 210 else r)   # r = 0.05 held through the burst
        np.testing.assert_array_equal(ub, ug)
    assert bad.c.state["bad_reference"] == 10
    assert np.all(np.isfinite(bad.c.w))
    # and it tracks: theta -> r
    assert abs(bad.X[-1][2] - 0.05) < 0.01


def test_integrator_frozen_during_an_outage():
    """The same stale error used to be added to w every tick of an outage (wind-up)."""
    age = 20
    lp = Loop(integrator_max_age=age)
    ws = {}
    for i in range(1400):
        lp.tick(i, _ref(i), drop=300 <= i < 340)
        ws[i] = lp.c.w.copy()
    s = lp.c.state
    # the last packet before the outage (tick 299) echoes ts 296: from the tick its RTT
    # exceeds `age` until packets return (tick 340), w stays put
    first = 299 - D_SC + age + 1
    assert not np.array_equal(ws[first - 1], ws[first - 2])
    for i in range(first, 340):
        np.testing.assert_array_equal(ws[i], ws[first - 1])
    assert s["integrator_frozen"] == 340 - first
    assert not np.array_equal(ws[341], ws[340])
    assert np.abs(np.array(lp.U)).max() < 1.0
    assert abs(lp.X[-1][2] - 0.05) < 5e-3   # recovered: theta tracks r again


def test_law_d_late_duplicate_does_not_overwrite_a_stored_sample():
    good, bad = Loop("D"), Loop("D")
    for i in range(300):
        ug = good.tick(i, _ref(i))
        # at tick 120, after node 1's packet, a duplicate of it with another value
        dup = [Arrival(1, 120 - D_SC, 0.3, 120 - D_SC)] if i == 120 else []
        ub = bad.tick(i, _ref(i), extra=dup)
        np.testing.assert_array_equal(ub, ug)
    assert bad.c.state["stale"] == 1


@pytest.mark.parametrize("law", ["A", "C", "D"])
def test_node_clock_one_tick_ahead_tolerated(law):
    """A node whose sample clock runs a tick ahead had every packet rejected."""
    ahead = Loop(law)
    for i in range(400):
        ahead.tick(i, _ref(i), sample_shift=D_SC + 1)   # sample = k + 1
    s = ahead.c.state
    assert s["rejected"] == 0 and s["clock_ahead"] == 0
    assert ahead.c.have.all()
    assert abs(ahead.X[-1][2] - 0.05) < 0.01 and np.abs(np.array(ahead.U)).max() < 1.0
    far = Loop(law)
    for i in range(20):
        far.tick(i, 0.0, sample_shift=D_SC + 5)         # 5 ticks ahead: beyond the tolerance
    assert far.c.state["clock_ahead"] == 2 * (20 - D_SC) and not far.c.have.any()


@pytest.mark.parametrize("bad_ts", [float("nan"), float("inf"), 2.5, "7", None])
def test_non_integral_timestamp_rejected_before_anything_moves(bad_ts):
    good, bad = Loop(), Loop()
    for i in range(100):
        hostile = [Arrival(0, bad_ts, 0.01, 10)] if i == 50 else []
        ug = good.tick(i)
        ub = bad.tick(i, extra=hostile)
        np.testing.assert_array_equal(ub, ug)
    assert bad.c.state["bad_ts"] == 1 and bad.c.k == 99


def test_serial_unwrap():
    from wncs_design.runtime.guards import unwrap_serial

    assert unwrap_serial(5, 10) == 5
    assert unwrap_serial(11, 10) == 11
    assert unwrap_serial((2**32 + 3) % 2**32, 2**32 + 10) == 2**32 + 3
    assert unwrap_serial(2**32 - 2, 2**32 + 1) == 2**32 - 2


def test_timestamp_wraparound_keeps_the_loop():
    """The echoed u32 ts wraps after 2**32 ticks (248 days at 5 ms): every packet was then stale."""
    base, wrap = Loop(k0=1000), Loop(k0=2**32 - 100)
    for i in range(500):
        ub = base.tick(i, _ref(i), wire=True)
        uw = wrap.tick(i, _ref(i), wire=True)
        np.testing.assert_allclose(uw, ub, rtol=0, atol=1e-12)
        if i > D_SC:
            assert list(wrap.c.rtt) == [D_SC, D_SC]
    assert wrap.c.state["stale"] == 0 and wrap.c.state["rejected"] == 0


def test_output_bounds_travel_spec_to_gain_file_to_controller(tmp_path):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.formats.gainfile import read_gains, write_gains
    from wncs_design.spec.loader import default_spec_path, load_spec

    spec = load_spec(default_spec_path())
    p = write_gains(tmp_path / "g.h5", nominal_gainset(spec))
    gs = read_gains(p)
    np.testing.assert_array_equal(gs.output_bounds, spec.plant.output_bounds)
    c = Controller.from_files(str(p), ["persistence", "persistence"], "C")
    np.testing.assert_array_equal(c.guards.bounds, spec.plant.output_bounds)
    # an old file without the dataset reads as None (the runtime's default)
    assert read_gains(write_gains(tmp_path / "o.h5", gs.replace(output_bounds=None))).output_bounds is None

"""Runtime controller: import isolation, packet handling (eq. (3)), laws A-D, and the
consistency of the runtime with the analysis: growth rate of the closed loop under a constant
loop delay d equals rho(Phi(d)) (15), and with law C and horizon H equals rho(Phi'(d, H)) (41)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from wncs_design.formats.gainfile import GainSet
from wncs_design.runtime import Arrival, ConstantPredictor, Controller, PersistencePredictor
from wncs_design.sim.simulate import run_constant_delay

# Section V-B, eq. (35) and the printed gains
AD = np.array([[1.0003, 0.0050, 0.0091, 0.0009], [0.1238, 1.0003, 3.5527, 0.3547],
               [0, 0, 0.9957, 0.0046], [0, 0, -1.6559, 0.8347]])
BD = np.array([[-0.0091], [-3.5527], [0.0043], [1.6559]])
F0 = np.array([[1.9624, 0.3927, 2.4459, 0.7679]])
F1 = np.array([[-53.643, -10.832, -92.426, -22.881]])
G = np.array([[-0.002]])
H0 = np.array([[-1.4459]])
K = np.array([[-0.3316, 0.7418], [-18.6057, 40.4547], [0.1814, -0.3322], [8.7146, -18.7541]])
C2 = np.array([[0, 0, 1.0, 0], [1.0, 0, 0, 0]])  # Sensor1 = theta, Sensor2 = alpha
CT = np.array([[0, 0, 1.0, 0]])


def paper_gains(full_state: bool = False) -> GainSet:
    C = np.eye(4) if full_state else C2
    return GainSet(Ad=AD, Bd=BD, C=C, C_track=CT, F0=F0, F1=F1, G=G, H0=H0,
                   K=np.zeros((4, 4)) if full_state else K, h=0.005, L=5, d_m=5, d_M=17)


def test_runtime_imports_numpy_only():
    code = ("import sys, wncs_design.runtime, wncs_design.runtime.packets\n"
            "bad = [m for m in ('torch', 'cvxpy', 'casadi', 'matplotlib', 'click', 'scipy')"
            " if m in sys.modules]\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"runtime pulled in {out.stdout.strip()}"


# ------------------------------------------------------------------ consistency (15), (41)


def _growth(X: np.ndarray, window: int, span: int) -> float:
    """exp(slope) of a least-squares line through log |X_k| over the last ``span`` ticks, X_k the
    last ``window`` states: -> rho as the dominant mode takes over (the line averages out the
    oscillation of a complex dominant pair)."""
    T = X[-(span + window):]  # the tail only: a cumulative sum over decayed states cancels
    s2 = np.concatenate([[0.0], np.cumsum(np.sum(T**2, axis=1))])
    k = np.arange(window, len(T))
    y = 0.5 * np.log(s2[k + 1] - s2[k + 1 - window])
    return float(np.exp(np.polyfit(k, y, 1)[0]))


# (law, d, H, steps). Steps long enough for the dominant mode to dominate: the stable cases
# share a slow real mode at 0.99865 with the next modes <= 0.9973, and (0.9973/0.99865)^N is
# below 1e-5 for N >= 8000; the unstable ones are separated by > 0.5 %.
CASES = [("A", 6, 0, 5000), ("A", 17, 0, 5000), ("A", 30, 0, 3000), ("A", 50, 0, 2500),
         ("C", 30, 16, 9000), ("C", 50, 23, 2500), ("C", 30, 5, 3000), ("C", 20, 7, 5000),
         ("B", 12, 9, 5000)]


@pytest.mark.parametrize("law,d,H,steps", CASES)
def test_growth_rate_equals_spectral_radius(law, d, H, steps):
    from wncs_design.lti.spectra import rho_phi, rho_phi_pred

    gs = paper_gains(full_state=True)
    preds = [ConstantPredictor(H)]
    # output_bounds inf: the linear growth of an unstable loop is what is measured
    c = Controller(gs, preds, law, estimator="direct", node_rows=[[0, 1, 2, 3]],
                   horizon_floor=0, output_bounds=np.inf)
    x0 = np.random.default_rng(d * 100 + H).normal(size=4) * 1e-2
    X = run_constant_delay(c, AD, BD, gs.L, d - gs.L, x0, steps)
    g = _growth(X, max(d, H) + 1, steps // 3)
    if law == "A":
        rho = rho_phi(AD, BD, F0, F1, G, d)
    else:
        rho = rho_phi_pred(AD, BD, F0, F1, G, d, H)
    # 3e-4: measured residuals <= 1.5e-4 (the slowest transient, C d=50 H=23); distinct cases
    # differ by >= 4e-3 (e.g. 1.0075 vs 0.9987), so a wrong law or delay fails.
    assert abs(g - rho) < 3e-4, f"{law} d={d} H={H}: growth {g:.5f} vs rho {rho:.5f}"


@pytest.mark.parametrize("law,d,H", [("A", 30, 0), ("C", 30, 16), ("C", 50, 23)])
def test_growth_rate_with_kalman_observer(law, d, H):
    """With the observer (16) on the two sensors (theta, alpha), its model input delayed by the
    loop delay d (so xhat[k] estimates x[k - d_sc] consistently), the closed loop is block
    triangular: spectrum = spec(Phi) (or Phi') u spec(Ad - K C); rho(Ad - K C) = 0.9864 for
    the printed K, below every rho tested, so the growth rate is still rho(Phi(d)) / rho(Phi')."""
    from wncs_design.lti.spectra import rho_phi, rho_phi_pred

    gs = paper_gains()
    assert max(abs(np.linalg.eigvals(AD - K @ C2))) < 0.99
    c = Controller(gs, [ConstantPredictor(H), ConstantPredictor(H)], law, horizon_floor=0,
                   kalman_input_delay=d, output_bounds=np.inf)
    steps = 9000 if (law, d) == ("C", 30) else 3000
    X = run_constant_delay(c, AD, BD, gs.L, d - gs.L, np.full(4, 1e-2), steps)
    g = _growth(X, max(d, H) + 1, steps // 3)
    rho = rho_phi(AD, BD, F0, F1, G, d) if law == "A" else rho_phi_pred(AD, BD, F0, F1, G, d, H)
    assert abs(g - rho) < 3e-4, f"{law} d={d} H={H}: growth {g:.5f} vs rho {rho:.5f}"


def test_printed_rhos_reproduced_by_runtime():
    """Section V-E: |lambda| of Phi(30) = 1.0077 (A unstable) but Phi'(30, 16) = 0.9986."""
    gs = paper_gains(full_state=True)
    out = {}
    for law, H in (("A", 0), ("C", 16)):
        c = Controller(gs, [ConstantPredictor(H)], law, estimator="direct",
                       node_rows=[[0, 1, 2, 3]], horizon_floor=0, output_bounds=np.inf)
        X = run_constant_delay(c, AD, BD, 5, 25, np.full(4, 1e-2), 6000)
        out[law] = _growth(X, 31, 2000)
    # printed to 4 decimals from rounded gains: 3e-3 covers the rounding (rho(Phi(30)) from the
    # printed gains is 1.00746) and the growth-rate estimate.
    assert abs(out["A"] - 1.0077) < 3e-3 and out["A"] > 1.004
    assert abs(out["C"] - 0.9986) < 1e-3 and out["C"] < 1.0


# ------------------------------------------------------------------ (19) and the laws


def test_prediction_19_matches_brute_force():
    gs = paper_gains()
    c = Controller(gs, [ConstantPredictor(9), ConstantPredictor(3)], "C")
    rng = np.random.default_rng(1)
    sent = {}  # the command step() returned at each tick
    for k in range(40):
        sent[k] = c.step(k, [Arrival(0, max(k - 2, 0), rng.normal() * 0.01, None),
                             Arrival(1, max(k - 2, 0), rng.normal() * 0.01, None)], 0.0)
    x = c.xhat.copy()
    H = c.H
    assert H == 9
    U = [sent[j][0] for j in range(c.k - H, c.k)]
    xp = np.linalg.matrix_power(AD, H) @ x
    for i, j in enumerate(range(c.k - H, c.k)):
        xp = xp + np.linalg.matrix_power(AD, c.k - j - 1) @ BD[:, 0] * U[i]
    np.testing.assert_allclose(c.xlaw, xp, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("law,h1,h2,expect", [("B", 9, 30, 9), ("B", 2, 30, 5),
                                                ("C", 9, 30, 30), ("C", 2, 3, 5),
                                                ("C", 12, 7, 12), ("A", 9, 30, 0)])
def test_horizon_rules(law, h1, h2, expect):
    """(B) uses Sensor1's predictor only; (C) the worse of the two (20); both floored at L."""
    c = Controller(paper_gains(), [ConstantPredictor(h1), ConstantPredictor(h2)], law)
    c.step(0, [], 0.0)
    assert c.H == expect


# ------------------------------------------------------------------ packets and eq. (3)


def _ctrl(law="C"):
    gs = paper_gains()
    return Controller(gs, [PersistencePredictor(gs.h), PersistencePredictor(gs.h)], law)


def test_rtt_follows_eq3_hold_rule():
    c = _ctrl()
    c.step(0, [])
    c.step(1, [])
    c.step(3, [Arrival(0, 1, 0.01, 2), Arrival(1, 0, 0.02, 1)])
    assert list(c.rtt) == [2, 3]
    for k in range(4, 8):  # no packet: dbar = previous + 1
        c.step(k, [])
        assert list(c.rtt) == [k - 1, k]


def test_out_of_order_duplicate_and_late_packets_do_not_replace_newer():
    c = _ctrl()
    c.step(0, [])
    c.step(5, [Arrival(0, 4, 0.10, 4)])
    y = c.y.copy()
    c.step(6, [Arrival(0, 2, 0.50, 2), Arrival(0, 4, 0.10, 4)])  # older + duplicate
    assert c.stale == 2
    np.testing.assert_array_equal(c.y, y)
    assert c.rtt[0] == 2


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "x", [1.0, 2.0]])
def test_bad_values_rejected_without_corrupting_state(bad):
    c = _ctrl("C")
    ref = _ctrl("C")
    for k in range(20):
        arr = [Arrival(0, k, 0.01 * k, k), Arrival(1, k, -0.005, k)]
        u1 = c.step(k, arr + [Arrival(1, k, bad, k)])
        u2 = ref.step(k, arr)
        np.testing.assert_array_equal(u1, u2)
    assert c.rejected == 20
    np.testing.assert_array_equal(c.xhat, ref.xhat)


def test_future_timestamp_and_unknown_node_rejected():
    c = _ctrl()
    c.step(3, [Arrival(0, 9, 0.1, None), Arrival(7, 1, 0.1, None), Arrival(0, 2, 0.1, 1)])
    assert c.rejected == 3 and not c.have.any()


def test_ticks_must_increase():
    c = _ctrl()
    c.step(3, [])
    with pytest.raises(ValueError):
        c.step(3, [])


def test_state_snapshot_is_loggable():
    c = _ctrl("D")
    c.step(0, [])
    s = c.state
    assert set(s) >= {"k", "xhat", "xlaw", "H", "Hhat", "rtt", "zeta", "u"}
    assert np.all(np.isfinite(s["u"]))


def test_law_d_predicts_the_state_when_its_command_acts():
    """Noise-free, constant delays: D's x_T equals the true x[k + d_ca + L] (the Kalman (16)
    fused in plant time converges, the inputs in between are known from the echoes)."""
    from wncs_design.sim.simulate import LinkDelays, reference_profile, simulate_loops

    gs = paper_gains()
    n, ca = 1600, 2
    d = LinkDelays.constant(n, ca=ca, sc1=3, cs2=1, sc2=9)
    c = Controller(gs, [], "D")
    loops = simulate_loops({"D": c}, AD, BD, C2, 5, d, reference_profile(n, 0.005),
                           np.zeros(n))
    lp = loops["D"]
    k = np.arange(1000, n - 20)
    err = lp.XL[k] - lp.X[k + ca + 5]
    # exact up to round-off once the filter has converged (no noise, exact model)
    assert np.abs(err).max() < 1e-9 * max(1.0, np.abs(lp.X).max())


# ------------------------------------------------------------------ wire format


def test_packets_round_trip_and_sizes():
    from wncs_design.runtime import packets as pk

    b = pk.encode_command(123456, 0.0871)
    assert len(b) == 9  # Section VI-A: [TS, u, C], 9 bytes
    ts, u = pk.decode_command(b)
    assert ts == 123456 and abs(u - 0.0871) < 1e-7  # float32 on the wire
    assert len(pk.encode_poll(7)) == 5 and pk.decode_poll(pk.encode_poll(7)) == 7
    a = pk.decode_measurement(pk.encode_measurement(1, 40, -0.01, 44))
    assert (a.node, a.ts, a.sample) == (1, 40, 44) and abs(a.value + 0.01) < 1e-8
    assert pk.decode_measurement(pk.encode_measurement(0, 3, 0.5)).sample is None


@pytest.mark.parametrize("data", [b"", b"U123", b"Y" + b"\0" * 20, b"X" + b"\0" * 13])
def test_malformed_packets_raise_data_error(data):
    from wncs_design.errors import DataError
    from wncs_design.runtime import packets as pk

    with pytest.raises(DataError, match="packet"):
        pk.decode_measurement(data)


def test_nan_packet_decodes_and_is_rejected_by_controller():
    from wncs_design.runtime import packets as pk

    c = _ctrl()
    a = pk.decode_measurement(pk.encode_measurement(1, 0, float("nan"), 0))
    c.step(1, [a])
    assert c.rejected == 1 and not c.have.any()


def test_from_files(tmp_path):
    from wncs_design.formats.gainfile import write_gains

    p = tmp_path / "g.h5"
    write_gains(p, paper_gains())
    c = Controller.from_files(str(p), ["persistence", "const:9"], "C")
    c.step(0, [Arrival(0, 0, 0.01, 0)])
    assert c.H == 9 and c.law == "C"
    np.testing.assert_array_equal(c.F0, F0)


def test_prepare_next_leaves_the_commands_unchanged():
    # prepare_next() (called by `wncs hil` after u is sent) only moves the next tick's GRU
    # recurrent products off the latency path: law C gives the same commands, bit for bit
    from wncs_design.formats.predictor import default_predictor_path
    from wncs_design.runtime.gru import GruPredictor

    if not default_predictor_path().exists():
        pytest.skip("shipped predictor not built")
    rng = np.random.default_rng(1)
    rtt = rng.integers(2, 12, size=(400, 2))
    th, al = rng.normal(size=400) * 1e-2, rng.normal(size=400) * 1e-2
    runs = []
    for prepare in (False, True):
        c = Controller(paper_gains(), GruPredictor.from_default(), "C")
        us = []
        for k in range(400):
            arr = [Arrival(0, max(k - int(rtt[k, 0]), 0), float(th[k])),
                   Arrival(1, max(k - int(rtt[k, 1]), 0), float(al[k]))]
            us.append(float(c.step(k, arr, 0.05)[0]))
            if prepare:
                c.prepare_next()
        runs.append(us)
    assert runs[0] == runs[1]
    assert np.ptp(runs[0]) > 0


def test_kalman_update_fused_product_equals_16():
    # once every row has been received the controller runs (16) as one product
    # [Ad - K C | Bd | K] [x; u; Y]; it must be (16) itself (to rounding: ~1e-15 relative)
    from wncs_design.runtime.estimator import KalmanEstimator

    rng = np.random.default_rng(3)
    a, b = KalmanEstimator(AD, BD, C2, K, 5), KalmanEstimator(AD, BD, C2, K, 5)
    have = np.ones(2, dtype=bool)
    for _ in range(50):
        y, u = rng.normal(size=2), rng.normal(size=1)
        a.update(y, have, u, have_all=True)
        b.update(y, have, u)
        x16 = b.x
        np.testing.assert_allclose(a.x, x16, rtol=1e-12, atol=1e-12 * np.abs(x16).max())
        a.x = b.x.copy()                         # compare one step at a time
    assert np.abs(b.x).max() > 1e-3

"""Generator/fitter round trip and a fit to the real WiFi trace (wncs_design.network.fit)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import WIFI_SEQUENCES

from wncs_design.network.fit import ROUND_TRIP_TOL, fit_column, fit_trace, within_tolerance
from wncs_design.network.generate import generate
from wncs_design.network.models import PRESETS, node_rtt, state_path
from wncs_design.network.netspec import Network, Node, preset_network
from wncs_design.network.traces import read_rtt_sequence, resample_rtt_sequence, sequence_as_packets

H = 0.005


@pytest.mark.parametrize("name,seed", [("wifi-5ghz", 21), ("wifi-2.4ghz", 22)])
def test_round_trip_recovers_parameters(name, seed):
    # one hour of a preset; the RTT1 column is doubled (Section V-D) and fit_trace undoes it
    tr = generate(preset_network(name, seed=seed, rtt1_doubled=True), 3600.0, H)
    fits = fit_trace(tr)
    for col in ("rtt1", "rtt2"):
        p, diag = fits[col]
        res = within_tolerance(p, PRESETS[name])
        bad = {k: v for k, v in res.items() if not v[2]}
        assert not bad, f"{col}: outside ROUND_TRIP_TOL: {bad}"
    assert "rtt1_doubled" in fits["rtt1"][1]
    assert set(ROUND_TRIP_TOL) == set(PRESETS[name].to_dict())  # every parameter is checked


def test_round_trip_of_modified_parameters():
    # parameters away from the presets (not a fixed point of the fitter's initial guesses)
    p = PRESETS["wifi-5ghz"]
    q = type(p)(**{**p.to_dict(), "rtt_median_ms": 12.0, "rtt_sigma": 0.25, "spike_prob": 0.05,
                   "cong_lo_ms": 60.0, "cong_hi_ms": 90.0, "gap_mean_s": 15.0,
                   "episode_min_s": 1.0, "episode_max_s": 3.0, "tail_alpha": 3.0})
    rng = np.random.default_rng(4)
    n = int(1800 / H)
    x = node_rtt(q, state_path(q, n, H, rng), rng)
    fitted, _ = fit_column(x, H)
    res = within_tolerance(fitted, q)
    bad = {k: v for k, v in res.items() if not v[2]}
    assert not bad, bad


def test_held_trace_is_fitted_on_its_round_trips():
    # a per-round-trip sequence held onto the clock fits like the sequence itself
    p = PRESETS["wifi-5ghz"]
    rng = np.random.default_rng(8)
    x = node_rtt(type(p)(**{**p.to_dict(), "loss_normal": 0.0, "loss_congested": 0.0}),
                 state_path(p, 200_000, H, rng), rng)
    held = resample_rtt_sequence(x, H)
    a, diag = fit_trace(held)["rtt1"]
    b, _ = fit_column(x, H)
    assert "warning" in diag
    # equal up to the few round trips that complete in the same 5 ms interval as the next one
    # (the held view never shows those): 0.1 % relative
    for k in ("rtt_median_ms", "rtt_sigma", "spike_prob", "cong_lo_ms", "tail_alpha"):
        assert getattr(a, k) == pytest.approx(getattr(b, k), rel=1e-3)


@pytest.mark.parametrize("path", WIFI_SEQUENCES)
def test_fit_wifi_trace_regenerates_its_quantiles(path):
    # each round trip of the ping-pong measurement weighs once (sequence_as_packets); its
    # spikes are isolated packets, so no merging of gaps between congested samples (merge_s=0)
    x = read_rtt_sequence(path)
    p, diag = fit_trace(sequence_as_packets(x, H), merge_s=0.0)["rtt1"]
    net = Network([Node("sensor1", p, "fitted")], correlated=False, rtt1_doubled=False, seed=1)
    sim = generate(net, 50 * x.size * H, H).column("rtt1")
    sim = sim[np.isfinite(sim)]
    # a lognormal normal state under a few % of spikes: median and p90 within 10 %/15 % of the
    # measured ones, p99 (the spikes of tens of ms) within 25 %; measured on this trace:
    # p50 4.57 -> 4.98, p90 7.69 -> 8.14, p99 59.9 -> 60.2 ms
    for q, tol in ((0.5, 0.10), (0.9, 0.15), (0.99, 0.25)):
        assert np.quantile(sim, q) == pytest.approx(np.quantile(x, q), rel=tol)
    assert p.max_ms == pytest.approx(x.max())

"""Markov-modulated RTT models: presets reproduce Section II-A's claims; network specs; episode
traces for Monte Carlo (wncs_design.network.models / netspec)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from wncs_design.errors import SpecError
from wncs_design.network.generate import generate
from wncs_design.network.models import PRESET_CLAIMS, PRESETS, SEVERITY, episode_trace
from wncs_design.network.netspec import load_network, preset_network
from wncs_design.network.stats import runs, segment, summary
from wncs_design.network.traces import to_samples, write_trace

H = 0.005
SPEC = Path(__file__).resolve().parents[1] / "specs" / "pendulum_manipulator.yaml"


@lru_cache(maxsize=4)
def _long(preset: str, correlated: bool = True):
    # one hour at h = 5 ms: ~75 (5 GHz) / ~100 (2.4 GHz) congestion episodes, 720k packets
    return generate(preset_network(preset, correlated=correlated, rtt1_doubled=False, seed=11),
                    3600.0, H)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_reproduces_its_claims(name):
    p, claim = PRESETS[name], PRESET_CLAIMS[name]
    tr = _long(name)
    s = summary(tr)["columns"]["rtt2"]
    # normally 2-3 samples at h = 5 ms (Section II-A / V-D)
    lo, hi = claim["normal_samples"]
    share = sum(v for k, v in s["normal"]["samples_share"].items() if lo <= k <= hi)
    assert share >= claim["normal_share_min"]
    # congestion episodes of 6-7 s (complete ones; durations are whole samples: +-h)
    x = tr.column("rtt2")
    ep = segment(x, H)
    complete = [(b - a) * H for a, b in runs(ep >= 0) if a > 0 and b < x.size]
    assert len(complete) > 50
    e_lo, e_hi = claim["episode_s"]
    assert e_lo - H <= min(complete) and max(complete) <= e_hi + H
    # delays of 100-150 ms during congestion, peaks to (and capped at) 250 ms
    c_lo, c_hi = claim["congested_median_ms"]
    assert c_lo <= s["congestion"]["median_ms"] <= c_hi
    assert s["max_ms"] == pytest.approx(claim["peak_ms"])
    assert s["quantiles_ms"]["p99.9"] < claim["peak_ms"]  # peaks are one-sample events
    # mean normal sojourn within 3 standard errors (~1/sqrt(episodes))
    assert s["congestion"]["gap_mean_s"] == pytest.approx(p.gap_mean_s, rel=0.35)
    # losses per state: binomial counts of >= 1,000 events, 15 % is > 4 sigma
    assert s["normal"]["loss_fraction"] == pytest.approx(p.loss_normal, rel=0.15)
    assert s["congestion"]["loss_fraction"] == pytest.approx(p.loss_congested, rel=0.15)
    # one-sample protuberances: the rate of packets above both neighbours by > spike_ms / 2
    # matches an independent brute-force draw of the stated normal-state law (lognormal jitter
    # plus a Bernoulli(spike_prob) protuberance of spike_ms); 15 % is > 4 sigma at these counts
    nm = (ep < 0) & np.isfinite(x)
    xc = np.where(nm, x, np.nan)

    def rate(v):
        up = (v[1:-1] - v[:-2] > p.spike_ms / 2) & (v[1:-1] - v[2:] > p.spike_ms / 2)
        return up.sum() / np.isfinite(v).sum()

    rng = np.random.default_rng(123)
    ref = rng.lognormal(np.log(p.rtt_median_ms), p.rtt_sigma, 600_000)
    ref += p.spike_ms * (rng.random(ref.size) < p.spike_prob)
    assert rate(xc) == pytest.approx(rate(ref), rel=0.15)
    assert rate(xc) > 0.5 * p.spike_prob


def test_24ghz_perturbed_more_often_than_5ghz():
    s5 = summary(_long("wifi-5ghz"))["columns"]["rtt2"]
    s24 = summary(_long("wifi-2.4ghz"))["columns"]["rtt2"]
    assert s24["normal"]["perturbation_rate"] > 2 * s5["normal"]["perturbation_rate"]
    assert s24["normal"]["protuberance_rate"] > s5["normal"]["protuberance_rate"]
    assert s24["congestion"]["episodes"] > s5["congestion"]["episodes"]
    # "no significant difference between the largest delays in the two bands"
    assert s24["max_ms"] == s5["max_ms"]


def test_correlated_nodes_congest_together():
    def overlap(tr):
        a = segment(tr.column("rtt1"), H) >= 0
        b = segment(tr.column("rtt2"), H) >= 0
        return (a & b).sum() / (a | b).sum()

    assert overlap(_long("wifi-5ghz", True)) > 0.99
    # independent paths: Jaccard ~ p / (2 - p) with p ~ 0.14 congested
    assert overlap(_long("wifi-5ghz", False)) < 0.2


def test_rtt1_doubling_rule_and_seeds():
    a = generate(preset_network(rtt1_doubled=False, seed=5), 20.0, H)
    b = generate(preset_network(rtt1_doubled=True, seed=5), 20.0, H)
    np.testing.assert_array_equal(b.column("rtt1"), 2 * a.column("rtt1"))
    np.testing.assert_array_equal(b.column("rtt2"), a.column("rtt2"))
    c = generate(preset_network(seed=5), 20.0, H, seed=6)
    assert not np.array_equal(c.rtt_ms, b.rtt_ms, equal_nan=True)
    assert b.meta["rtt1_doubled"] and b.meta["seed"] == 5 and b.indexing == "send"


def test_generate_from_packaged_spec():
    tr = generate(SPEC, 10.0, H)
    assert tr.names == ["rtt1", "rtt2"] and tr.meta["nodes"] == ["sensor1", "sensor2"]
    assert tr.n == 2000 and tr.h == H
    assert tr.meta["rtt1_doubled"] is True and tr.meta["seed"] == 0


@pytest.mark.parametrize("severity", sorted(SEVERITY))
def test_episode_trace_severity(severity):
    lo, hi = SEVERITY[severity]
    for seed in range(6):
        tr = episode_trace(severity, seed=seed)
        e = tr.meta["episode"]
        d = to_samples(tr)
        assert lo <= e["peak_samples"] <= hi
        assert d[:, 1].max() == e["peak_samples"]  # the controller sees exactly that peak
        assert 0.5 - H <= e["duration_s"] <= 1.5 + H
        k0 = int(round(e["start_s"] / H))
        assert d[:k0, 1].max() <= 4 and d[:, 0].max() <= 4  # elsewhere normal (2-3, +1 spike)
        # first-in-first-out: no packet overtakes its predecessor on the congested link
        arr = np.arange(tr.n) * 5.0 + tr.column("rtt2")
        assert np.all(np.diff(arr) >= -1e-9)
    with pytest.raises(SpecError, match="severity"):
        episode_trace("extreme")


def test_episode_trace_on_both_links():
    tr = episode_trace("moderate", peak_samples=30, rtt1_peak_samples=12, seed=1)
    d = to_samples(tr)
    assert d[:, 1].max() == 30 and d[:, 0].max() == 12
    both = episode_trace((10, 10), rtt1_peak_samples=12, rtt1_doubled=True, seed=1)
    # Section V-D doubling after the episode: 2 x (12 - 0.5) h = 23 h
    assert to_samples(both)[:, 0].max() == 23


def test_netspec_errors_name_file_line_field(tmp_path):
    p = tmp_path / "net.yaml"
    p.write_text("nodes:\n  - name: sensor1\n    model: {preset: wifi-6ghz}\n")
    with pytest.raises(SpecError) as e:
        load_network(p)
    assert f"{p}:3:" in str(e.value) and "preset" in str(e.value)
    p.write_text("nodes:\n  - name: sensor1\n    model:\n      params: {rtt_mediam_ms: 3}\n")
    with pytest.raises(SpecError, match=r"net.yaml:4: .*rtt_mediam_ms: unknown parameter"):
        load_network(p)
    p.write_text("nodes:\n  - name: sensor1\n    model:\n      params: {spike_prob: 2}\n")
    with pytest.raises(SpecError, match=r"spike_prob: expected a probability"):
        load_network(p)
    p.write_text("nodes:\n  - name: s\n    trace: {file: nothere.csv}\n")
    with pytest.raises(SpecError, match=r"net.yaml:3: .*trace.file: no such trace file"):
        load_network(p)


def test_trace_nodes_from_files(tmp_path):
    src = generate(preset_network(seed=1, rtt1_doubled=False), 5.0, H)
    write_trace(tmp_path / "rec.csv", src)
    (tmp_path / "seq.txt").write_text("\n".join(["4.5"] * 3000))
    p = tmp_path / "net.yaml"
    p.write_text("network:\n  nodes:\n    - name: sensor1\n      trace: {file: rec.csv, column:"
                 " rtt2}\n    - name: sensor2\n      trace: {file: seq.txt}\n"
                 "  rtt1_doubled: false\n")
    tr = generate(p, 4.0, H)
    np.testing.assert_allclose(tr.column("rtt1"), src.column("rtt2")[:800], rtol=1e-5,
                               equal_nan=True)
    assert np.all(tr.column("rtt2") == 4.5)
    with pytest.raises(Exception, match="covers"):
        generate(p, 60.0, H)


def test_generate_accepts_loaded_system_spec_and_dict():
    from wncs_design.spec.loader import load_spec

    a = generate(load_spec(SPEC), 2.0, H, seed=9)
    b = generate(SPEC, 2.0, H, seed=9)
    np.testing.assert_array_equal(a.rtt_ms, b.rtt_ms)
    c = generate({"network": {"nodes": [{"name": "sensor1", "model": {"preset": "wifi-5ghz"}},
                                        {"name": "sensor2", "model": {"preset": "wifi-5ghz"}}],
                              "correlated": True, "rtt1_doubled": True, "seed": 0}}, 2.0, H,
                 seed=9)
    np.testing.assert_array_equal(a.rtt_ms, c.rtt_ms)  # same network, same seed, same trace


@pytest.mark.parametrize("rho", [0.002, 0.3, 0.95])
def test_ar1_is_stationary_with_its_correlation(rho):
    from wncs_design.network.models import ar1

    a = ar1(200_000, rho, 5.0, np.random.default_rng(1))
    # standard errors at 200k samples: sd ~1 % (rho = 0.95: ~3 %), lag-1 correlation ~0.003
    assert a.std() == pytest.approx(5.0, rel=0.05)
    assert np.corrcoef(a[1:], a[:-1])[0, 1] == pytest.approx(rho, abs=0.01)

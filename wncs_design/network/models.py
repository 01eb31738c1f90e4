"""Markov-modulated WiFi RTT models (Section II-A) that generate traces on the control clock h.

Model (per node; all RTTs in ms, one packet sent per control step, ``send``-indexed traces):

- **State** (Gilbert-Elliott-style, semi-Markov): *normal* sojourns are ``GAP_MIN_S`` (1 s)
  plus a geometric number of steps, mean ``gap_mean_s`` in all; *congested* episodes last
  ``U[episode_min_s, episode_max_s]`` (Section II-A: 6-7 s). Correlated nodes share one state path
  ("both directions / both links congest together").
- **Normal delay**: ``LogNormal(ln rtt_median_ms, rtt_sigma)`` plus, with probability
  ``spike_prob``, a protuberance of ``spike_ms`` (one sample at h = 5 ms).
- **Congested delay**: ``L_e + A_k + S_k`` with the episode level ``L_e ~ U[cong_lo_ms,
  cong_hi_ms]`` (100-150 ms), ``A_k`` a stationary AR(1) (``cong_rho``, sd ``cong_sd_ms``) and
  ``S_k`` heavy-tailed one-sample peaks: with probability ``tail_prob`` a Pareto excess
  (scale ``tail_scale_ms``, shape ``tail_alpha``). All RTTs are capped at ``max_ms`` (250 ms).
- **Loss**: i.i.d. with probability ``loss_normal`` / ``loss_congested`` by state (NaN).

Quantization to multiples of h is eq. (2) (:func:`wncs_design.network.traces.quantize`); the
hold rule of eq. (3) is :func:`wncs_design.network.traces.to_samples`.

Python API used by the simulator: :func:`generate` (network spec -> Trace) and
:func:`episode_trace` (a short trace with one Sensor2 congestion episode of a chosen severity).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from ..errors import SpecError
from .traces import Trace, quantize


@dataclass(frozen=True)
class GEParams:
    """Parameters of the Markov-modulated RTT model (see module docstring); ms and s."""

    rtt_median_ms: float = 8.5
    rtt_sigma: float = 0.12
    spike_prob: float = 0.01
    spike_ms: float = 5.0
    loss_normal: float = 0.002
    loss_congested: float = 0.03
    gap_mean_s: float = 40.0
    episode_min_s: float = 6.0
    episode_max_s: float = 7.0
    cong_lo_ms: float = 100.0
    cong_hi_ms: float = 150.0
    cong_sd_ms: float = 8.0
    cong_rho: float = 0.95
    tail_prob: float = 0.02
    tail_scale_ms: float = 20.0
    tail_alpha: float = 2.0
    max_ms: float = 250.0

    def validate(self, where: str = "params", file: str | None = None) -> GEParams:
        """Range checks; SpecError naming the field otherwise."""
        def bad(name: str, what: str) -> SpecError:
            return SpecError(f"expected {what}, got {getattr(self, name)!r}", file=file,
                             field=f"{where}.{name}")

        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise bad(f.name, "a finite number")
        for name in ("spike_prob", "loss_normal", "loss_congested", "tail_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise bad(name, "a probability in [0, 1]")
        for name in ("rtt_median_ms", "gap_mean_s", "tail_scale_ms", "tail_alpha", "max_ms"):
            if getattr(self, name) <= 0:
                raise bad(name, "a positive number")
        for name in ("rtt_sigma", "spike_ms", "cong_sd_ms", "episode_min_s", "cong_lo_ms"):
            if getattr(self, name) < 0:
                raise bad(name, "a non-negative number")
        if not 0.0 <= self.cong_rho < 1.0:
            raise bad("cong_rho", "a number in [0, 1)")
        if self.episode_max_s < self.episode_min_s:
            raise bad("episode_max_s", f">= episode_min_s = {self.episode_min_s}")
        if self.cong_hi_ms < self.cong_lo_ms:
            raise bad("cong_hi_ms", f">= cong_lo_ms = {self.cong_lo_ms}")
        return self

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


# Presets: Section II-A, h = 5 ms. "wifi-5ghz": 802.11ac; normally 2-3 samples (RTT 8.5 ms
# median: 91 % at 2 samples, 9 % at 3), a one-sample protuberance in 1 % of steps, a 6-7 s
# congestion episode every ~45 s at 100-150 ms with one-sample peaks up to the 250 ms cap.
# "wifi-2.4ghz": 802.11n; same largest delays ("no significant difference between the largest
# delays") but perturbations more frequent: wider jitter, 4x the protuberances, more losses and
# congestion ~1.4x as often.
PRESETS: dict[str, GEParams] = {
    "wifi-5ghz": GEParams(),
    "wifi-2.4ghz": GEParams(rtt_median_ms=9.0, rtt_sigma=0.2, spike_prob=0.04,
                            loss_normal=0.005, loss_congested=0.05, gap_mean_s=30.0,
                            tail_prob=0.03),
}
DEFAULT_PRESET = "wifi-5ghz"

# Claimed statistics of each preset at h = 5 ms, checked by tests/test_network_models.py on long
# generated traces: normal-state delays (ceil, samples) and their shares, congestion episode
# lengths, congested RTT range and peak.
PRESET_CLAIMS: dict[str, dict[str, Any]] = {
    "wifi-5ghz": {"normal_samples": (2, 3), "normal_share_min": 0.995, "episode_s": (6.0, 7.0),
                  "congested_median_ms": (100.0, 150.0), "peak_ms": 250.0},
    "wifi-2.4ghz": {"normal_samples": (2, 3), "normal_share_min": 0.97, "episode_s": (6.0, 7.0),
                    "congested_median_ms": (100.0, 150.0), "peak_ms": 250.0},
}


def preset(name: str, **overrides: float) -> GEParams:
    """A preset's parameters with optional overrides; SpecError for an unknown name."""
    if name not in PRESETS:
        raise SpecError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}",
                        field="model.preset")
    return params_from_dict(overrides, base=PRESETS[name])


def params_from_dict(d: dict[str, Any] | None, base: GEParams | None = None,
                     where: str = "params", file: str | None = None) -> GEParams:
    """Build GEParams from a dict of overrides on ``base``; unknown keys are a SpecError."""
    base = base or PRESETS[DEFAULT_PRESET]
    d = dict(d or {})
    known = {f.name for f in fields(GEParams)}
    for k in d:
        if k not in known:
            raise SpecError(f"unknown parameter; expected one of {sorted(known)}", file=file,
                            field=f"{where}.{k}")
    vals = {}
    for k, v in d.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(f"expected a number, got {v!r}", file=file, field=f"{where}.{k}")
        vals[k] = float(v)
    return replace(base, **vals).validate(where, file)


# ----------------------------------------------------------------------------- state paths


# Shortest normal sojourn between two episodes (or half gap_mean_s if that is smaller): two
# episodes closer than this would be one episode to any observer (and to the fitter).
GAP_MIN_S = 1.0


def state_path(p: GEParams, n: int, h: float, rng: np.random.Generator) -> np.ndarray:
    """Congestion episode id per step: -1 in the normal state, 0, 1, ... during episodes. (n,)."""
    ep = np.full(n, -1, dtype=np.int64)
    gmin = max(int(round(min(GAP_MIN_S, p.gap_mean_s / 2) / h)), 0)
    q = min(1.0, h / max(p.gap_mean_s - gmin * h, h))
    k, e = 0, 0
    while k < n:
        k += gmin + int(rng.geometric(q))  # normal sojourn: gmin + geometric, mean gap_mean_s
        if k >= n:
            break
        dur = int(round(rng.uniform(p.episode_min_s, p.episode_max_s) / h))
        dur = max(dur, 1)
        ep[k:k + dur] = e
        k += dur
        e += 1
    return ep


def ar1(n: int, rho: float, sd: float, rng: np.random.Generator, block: int = 128) -> np.ndarray:
    """Stationary AR(1) ``a_k = rho a_{k-1} + sd sqrt(1 - rho^2) w_k``, vectorised in blocks
    (``a_k = rho^k (a_0 + sum_j rho^-j b w_j)`` within a block; rho^-block stays finite). (n,)."""
    out = np.empty(n)
    if n == 0:
        return out
    b = sd * math.sqrt(max(0.0, 1.0 - rho * rho))
    w = b * rng.standard_normal(n)
    prev = sd * rng.standard_normal()
    if rho < 1e-3:
        return w
    # keep rho^-block <= 1e12 so the block sums stay well inside float range and precision
    block = int(min(block, max(1, math.floor(27.6 / -math.log(rho)))))
    j = np.arange(1, block + 1)
    pw, ipw = rho ** j, rho ** (-j.astype(float))
    for s in range(0, n, block):
        m = min(block, n - s)
        out[s:s + m] = pw[:m] * (prev + np.cumsum(ipw[:m] * w[s:s + m]))
        prev = out[s + m - 1]
    return out


def node_rtt(p: GEParams, ep: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """RTT [ms] per step for one node given its episode path ``ep`` (state_path). (n,)."""
    n = ep.size
    cong = ep >= 0
    normal = np.exp(math.log(p.rtt_median_ms) + p.rtt_sigma * rng.standard_normal(n))
    normal += p.spike_ms * (rng.random(n) < p.spike_prob)
    rtt = normal
    n_ep = int(ep.max()) + 1 if n else 0
    if n_ep > 0:
        level = rng.uniform(p.cong_lo_ms, p.cong_hi_ms, size=n_ep)
        ar = ar1(n, p.cong_rho, p.cong_sd_ms, rng)
        peaks = np.zeros(n)
        hit = np.flatnonzero(rng.random(n) < p.tail_prob)
        peaks[hit] = p.tail_scale_ms * (rng.pareto(p.tail_alpha, size=hit.size) + 1.0)
        c = level[np.maximum(ep, 0)] + ar + peaks
        rtt = np.where(cong, np.maximum(c, normal), normal)
    rtt = np.minimum(rtt, p.max_ms)
    loss = rng.random(n) < np.where(cong, p.loss_congested, p.loss_normal)
    rtt[loss] = np.nan
    return rtt


# ----------------------------------------------------------------------------- episode traces

# Severity bands of an RTT2 congestion episode, as the peak delay seen by the controller
# (to_samples, samples at h): mild, moderate, severe (Section V-D: RTT2 up to ~30 samples,
# RTT1 up to 50).
SEVERITY: dict[str, tuple[int, int]] = {"mild": (10, 20), "moderate": (20, 35),
                                        "severe": (35, 50)}


def episode_trace(severity: str | tuple[int, int] = "moderate", *, h: float = 0.005,
                  duration_s: float = 4.0, start_s: float = 1.0,
                  episode_s: float | tuple[float, float] = (0.5, 1.5),
                  peak_samples: int | None = None, base: str | GEParams = DEFAULT_PRESET,
                  rtt1_doubled: bool = False, loss: bool = False,
                  rtt1_peak_samples: int | None = None, seed: int | None = None) -> Trace:
    """A two-node trace (``rtt1``, ``rtt2``) with one congestion episode on the Sensor2 link.

    Both links follow ``base``'s normal state (no random congestion). On RTT2 an episode starts
    at ``start_s`` and lasts ``episode_s`` (a number, or a range drawn uniformly; default
    0.5-1.5 s). Its RTT rises along a sqrt-sine hump to the peak ``peak_samples * h`` (drawn
    uniformly from the severity band when None: mild 10-20, moderate 20-35, severe 35-50) and
    back, with AR jitter, kept first-in-first-out (``rtt_k >= rtt_{k-1} - h``, as a queue
    delivers), so that ``to_samples(trace)[:, 1].max() == peak_samples`` exactly.
    ``loss`` keeps the base preset's normal-state losses (off by default: a clean episode).
    ``rtt1_peak_samples`` also congests RTT1 (same window and shape, that peak; before the
    ``rtt1_doubled`` factor), the "both links congest together" case.
    Returns a ``send``-indexed Trace; ``meta["episode"]`` holds start_s, duration_s,
    peak_samples, severity.
    """
    rng = np.random.default_rng(seed)
    p = PRESETS[base] if isinstance(base, str) else base
    if isinstance(severity, str):
        if severity not in SEVERITY:
            raise SpecError(f"unknown severity {severity!r}; expected one of "
                            f"{sorted(SEVERITY)} or a (lo, hi) range of samples",
                            field="severity")
        band = SEVERITY[severity]
    else:
        band = (int(severity[0]), int(severity[1]))
    if peak_samples is None:
        peak_samples = int(rng.integers(band[0], band[1] + 1))
    if isinstance(episode_s, (tuple, list)):
        episode_s = float(rng.uniform(episode_s[0], episode_s[1]))
    n = int(round(duration_s / h))
    k0, m = int(round(start_s / h)), max(int(round(episode_s / h)), 3)
    if k0 + m > n:
        raise SpecError(f"episode [{start_s}, {start_s + episode_s:.3f}] s does not fit in "
                        f"{duration_s} s", field="duration_s")
    quiet = replace(p, loss_normal=p.loss_normal if loss else 0.0)
    ep = np.full(n, -1, dtype=np.int64)
    rtt1 = node_rtt(quiet, ep, rng)
    rtt2 = node_rtt(quiet, ep, rng)
    hm = 1000.0 * h
    u = (np.arange(m) + 0.5) / m
    shape = np.sqrt(np.sin(np.pi * u))
    wobble = np.sin(2 * np.pi * rng.uniform(2, 5) * u + rng.uniform(0, 2 * np.pi))

    def congest(x: np.ndarray, peak: int) -> np.ndarray:
        peak_ms = (peak - 0.5) * hm  # ceil -> peak samples
        seg = np.maximum(x[k0:k0 + m], shape * peak_ms + 0.05 * peak_ms * wobble * shape)
        seg = np.minimum(seg, peak_ms)
        seg[int(np.argmax(shape))] = peak_ms
        x = x.copy()
        x[k0:k0 + m] = seg
        # FIFO over the whole link: a packet cannot overtake its predecessor
        t_arr = np.arange(n) * hm + np.nan_to_num(x, nan=-np.inf)
        fifo = np.maximum.accumulate(t_arr) - np.arange(n) * hm
        x = np.where(np.isnan(x), np.nan, np.maximum(x, fifo))
        return np.where(np.isnan(x), np.nan, np.minimum(x, peak_ms))

    rtt2 = congest(rtt2, peak_samples)
    if rtt1_peak_samples is not None:
        rtt1 = congest(rtt1, int(rtt1_peak_samples))
    if rtt1_doubled:
        rtt1 = 2.0 * rtt1
    meta = {"indexing": "send", "generator": "wncs_design.network.models.episode_trace",
            "episode": {"start_s": k0 * h, "duration_s": m * h, "peak_samples": peak_samples,
                        "severity": severity if isinstance(severity, str) else list(band),
                        "rtt1_peak_samples": rtt1_peak_samples},
            "base": base if isinstance(base, str) else "custom", "seed": seed,
            "rtt1_doubled": rtt1_doubled}
    return Trace(h * np.arange(n), np.column_stack([rtt1, rtt2]), ["rtt1", "rtt2"], h, meta)


def delays_in_samples(rtt_ms: np.ndarray, h: float) -> np.ndarray:
    """Eq. (2) per packet (ceil); NaN stays NaN. Re-exported for the simulator."""
    return quantize(rtt_ms, h)

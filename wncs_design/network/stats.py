"""Summary statistics of RTT traces (quantiles, congestion episodes, protuberances) and a plot.

Congestion segmentation (:func:`segment`): a sample is congested when its RTT exceeds
``threshold_ms`` (default 50 ms, 10 samples at h = 5 ms, far above the normal 2-3 samples);
a lost packet takes the state of the previous sample; normal gaps shorter than ``merge_s``
between congested runs are merged into the episode.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .traces import Trace, quantize, to_samples

DEFAULT_THRESHOLD_MS = 50.0
DEFAULT_MERGE_S = 0.25
QUANTILES = (0.01, 0.05, 0.5, 0.9, 0.99, 0.999)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a boolean array as (start, stop) index pairs."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    dm = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(dm == 1).tolist(), np.flatnonzero(dm == -1).tolist(),
                    strict=True))


def segment(rtt_ms: np.ndarray, h: float, threshold_ms: float = DEFAULT_THRESHOLD_MS,
            merge_s: float = DEFAULT_MERGE_S) -> np.ndarray:
    """Episode id per sample (-1 = normal, 0, 1, ... congested), see module docstring. (N,)."""
    x = np.asarray(rtt_ms, dtype=float)
    n = x.size
    fin = np.isfinite(x)
    state = np.where(fin, x > threshold_ms, False)
    idx = np.where(fin, np.arange(n), -1)
    idx = np.maximum.accumulate(idx)  # NaN inherits the previous sample's state
    state = np.where(idx >= 0, state[np.maximum(idx, 0)], False)
    gap = max(int(round(merge_s / h)), 0)
    if gap > 0:
        r = runs(~state)
        for a, b in r:
            if a > 0 and b < n and b - a < gap:
                state[a:b] = True
    ep = np.full(n, -1, dtype=np.int64)
    for i, (a, b) in enumerate(runs(state)):
        ep[a:b] = i
    return ep


def column_summary(x: np.ndarray, h: float, *, threshold_ms: float = DEFAULT_THRESHOLD_MS,
                   merge_s: float = DEFAULT_MERGE_S, dbar: np.ndarray | None = None
                   ) -> dict[str, Any]:
    """Statistics of one send-indexed RTT column [ms] at period h [s]."""
    n = x.size
    fin = np.isfinite(x)
    ep = segment(x, h, threshold_ms, merge_s)
    cong = ep >= 0
    rr = runs(cong)
    durs = np.array([(b - a) * h for a, b in rr])
    interior = np.array([(b - a) * h for a, b in rr if a > 0 and b < n])
    d = quantize(x, h)
    xf = x[fin]
    out: dict[str, Any] = {
        "samples": int(n),
        "duration_s": float(n * h),
        "loss_fraction": float(1.0 - fin.mean()),
        "quantiles_ms": {f"p{100 * q:g}": float(np.quantile(xf, q)) for q in QUANTILES},
        "max_ms": float(xf.max()) if xf.size else float("nan"),
        "congestion": {
            "threshold_ms": threshold_ms,
            "episodes": len(rr),
            "congested_fraction": float(cong.mean()),
            "episode_s": _describe(interior if interior.size else durs),
            "gap_mean_s": float((~cong).sum() * h / max(len(rr), 1)),
            "median_ms": float(np.nanmedian(x[cong])) if cong.any() and fin[cong].any()
            else None,
            "loss_fraction": float(1.0 - fin[cong].mean()) if cong.any() else None,
        },
    }
    nm = ~cong & fin
    if nm.any():
        dn = d[nm].astype(np.int64)
        vals, counts = np.unique(dn, return_counts=True)
        mode = int(vals[np.argmax(counts)])
        # one-sample protuberance: packet k one sample above both neighbours (normal state)
        dd = np.where(~cong & fin, d, np.nan)
        prot = (dd[1:-1] == dd[:-2] + 1) & (dd[1:-1] == dd[2:] + 1)
        out["normal"] = {
            "median_ms": float(np.median(x[nm])),
            "samples_share": {int(v): float(c / dn.size) for v, c in zip(vals, counts,
                                                                          strict=True)},
            "mode_samples": mode,
            "perturbation_rate": float(np.mean(dn != mode)),
            "protuberance_rate": float(prot.sum() / max(nm.sum(), 1)),
            "loss_fraction": float(1.0 - fin[~cong].mean()),
        }
    if dbar is not None:
        out["seen_samples"] = {
            "quantiles": {f"p{100 * q:g}": float(np.quantile(dbar, q)) for q in QUANTILES},
            "max": int(dbar.max()),
        }
    return out


def _describe(v: np.ndarray) -> dict[str, Any]:
    if v.size == 0:
        return {"count": 0}
    return {"count": int(v.size), "mean": float(v.mean()), "min": float(v.min()),
            "max": float(v.max()), "p50": float(np.median(v))}


def summary(trace: Trace, h: float | None = None, *, threshold_ms: float = DEFAULT_THRESHOLD_MS,
            merge_s: float = DEFAULT_MERGE_S) -> dict[str, Any]:
    """Per-column statistics (``column_summary``) plus the controller-seen delays of eq. (3)."""
    h = float(h if h is not None else (trace.h or 0.0))
    if h <= 0:
        from ..errors import DataError

        raise DataError("trace has no control period; pass --h", field="h")
    dbar = to_samples(trace, h)
    return {
        "h": h,
        "indexing": trace.indexing,
        "columns": {name: column_summary(trace.rtt_ms[:, i], h, threshold_ms=threshold_ms,
                                         merge_s=merge_s, dbar=dbar[:, i])
                    for i, name in enumerate(trace.names)},
    }


def plot_trace(trace: Trace, path: str | os.PathLike, h: float | None = None,
               *, max_points: int = 200_000) -> None:
    """Save a figure (RTT [ms] vs time with the eq. (3) delays in samples, and a histogram)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    from .._util.atomic import atomic_path

    h = float(h if h is not None else (trace.h or 0.005))
    dbar = to_samples(trace, h)
    m = len(trace.names)
    fig = Figure(figsize=(12, 3.2 * m))
    axes = fig.subplots(m, 2, squeeze=False, gridspec_kw={"width_ratios": [3, 1]})
    step = max(1, trace.n // max_points)
    for i, name in enumerate(trace.names):
        ax, axh = axes[i]
        ax.plot(trace.t[::step], trace.rtt_ms[::step, i], lw=0.5, label=f"{name} [ms]")
        ax.step(trace.t[::step], 1000 * h * dbar[::step, i], lw=0.5, where="post",
                label="eq. (3) delay x h [ms]", alpha=0.7)
        ax.set_ylabel("RTT [ms]")
        ax.legend(loc="upper right", fontsize=8)
        x = trace.rtt_ms[:, i]
        x = x[np.isfinite(x)]
        axh.hist(x, bins=np.logspace(np.log10(max(x.min(), 0.1)), np.log10(x.max() + 1), 60))
        axh.set_xscale("log")
        axh.set_yscale("log")
        axh.set_xlabel(f"{name} [ms]")
    axes[-1][0].set_xlabel("t [s]")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)


def region_stats(trace: Trace, box_lo: Any, box_hi: Any, h: float | None = None
                 ) -> dict[str, Any]:
    """How much of ``trace`` lies inside a certified running-loop box (``wncs net stats --gains``).

    Link i (trace column i; a one-column trace is taken for link 1 only, the other links
    then count as inside) is inside at tick k when the eq. (3) age the controller sees,
    dbar_i[k] = ``to_samples`` (the round trip of the newest packet held, ceil of (2), growing by
    one per tick while no fresher packet arrives, so a loss shows as a ramp), lies in
    [box_lo[i], box_hi[i]] samples: the per-link round-trip band of the certificate
    (``lmi.running_loop``). A tick is inside when every link is.
    Returns the fraction of ticks inside, the number outside, and the longest excursion
    (consecutive ticks outside): its length [samples, ms], first tick and time [s], and the
    largest age seen per link during it.
    """
    h = float(h if h is not None else (trace.h or 0.0))
    if h <= 0:
        from ..errors import DataError

        raise DataError("trace has no control period; pass --h", field="h")
    dbar = to_samples(trace, h)
    lo = [int(v) for v in np.atleast_1d(box_lo)]
    hi = [int(v) for v in np.atleast_1d(box_hi)]
    n = dbar.shape[0]
    links = min(dbar.shape[1], len(hi))
    per_link = []
    inside = np.ones(n, dtype=bool)
    for i in range(links):
        a, b = lo[min(i, len(lo) - 1)], hi[i]
        ok = (dbar[:, i] >= a) & (dbar[:, i] <= b)
        inside &= ok
        per_link.append({"column": trace.names[i], "rtt_min_samples": a, "rtt_max_samples": b,
                         "inside_fraction": float(ok.mean()) if n else float("nan")})
    out_runs = runs(~inside)
    longest: dict[str, Any] | None = None
    if out_runs:
        a, b = max(out_runs, key=lambda r: (r[1] - r[0], -r[0]))
        longest = {"samples": int(b - a), "ms": float((b - a) * h * 1000.0), "start_tick": int(a),
                   "start_s": float(trace.t[a]),
                   "max_age_samples": [int(dbar[a:b, i].max()) for i in range(links)]}
    return {"h": h, "ticks": int(n), "links_checked": links,
            "inside_fraction": float(inside.mean()) if n else float("nan"),
            "outside_ticks": int((~inside).sum()), "excursions": len(out_runs),
            "longest_excursion": longest, "per_link": per_link,
            "rule": "tick inside when every link's eq. (3) age (samples) lies in its "
                    "certified round-trip band"}

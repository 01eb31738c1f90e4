"""Monte Carlo of the Section V-D experiment: probability of stability per controller, with
Wilson score intervals, over generated traces with one congestion episode on the Sensor2 link
(``network.models.episode_trace``; severities mild / moderate / severe = RTT2 peaks of 10-20,
20-35, 35-50 samples, episodes 0.5-1.5 s) or calm traces ("calm": the same links, no episode).

Runs go through ``wncs_design._util.executor.map_tasks`` (local process pool, or a Dask cluster).
Each run is seeded (seed + run index): trace, noise and episode are reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util.executor import map_tasks

SEVERITIES = ("calm", "mild", "moderate", "severe")


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (default 95 %). (0, 1) when n = 0."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, center - half), min(1.0, center + half))


def make_trace(severity: str, seed: int, duration_s: float, h: float, start_s: float):
    """A two-link trace: 'calm' or an episode of the given severity on the Sensor2 link."""
    from dataclasses import replace

    from ..network import models
    from ..network.traces import Trace

    if severity == "calm":
        rng = np.random.default_rng(seed)
        p = replace(models.PRESETS[models.DEFAULT_PRESET], loss_normal=0.0)
        n = int(round(duration_s / h))
        ep = np.full(n, -1, dtype=np.int64)
        cols = [models.node_rtt(p, ep, rng), models.node_rtt(p, ep, rng)]
        return Trace(h * np.arange(n), np.column_stack(cols), ["rtt1", "rtt2"], h,
                     {"indexing": "send", "generator": "montecarlo.calm", "seed": seed})
    return models.episode_trace(severity, h=h, duration_s=duration_s, start_s=start_s,
                                seed=seed)


@dataclass(frozen=True)
class McTask:
    """One Monte Carlo run (picklable)."""

    gains: Any
    severity: str
    seed: int
    controllers: tuple[str, ...]
    duration_s: float
    start_s: float
    predictors: str
    split2: str
    diverge_deg: float | None
    setup: Any = None


def run_task(t: McTask) -> dict[str, Any]:
    """Simulate one generated trace; returns per-controller summaries and the trace peak."""
    from .setup import default_setup
    from .simulate import LinkDelays, run_simulation

    su = t.setup or default_setup(t.gains)
    nn = len(su.node_rows)
    tr = make_trace(t.severity, t.seed, t.duration_s, t.gains.h, t.start_s)
    if nn == 1:  # one node: its link carries the episode (the generated Sensor2 link)
        from dataclasses import replace

        tr = replace(tr, rtt_ms=np.asarray(tr.rtt_ms)[:, 1:2], names=["rtt1"])
    d = LinkDelays.from_trace(tr, t.gains.h, t.split2, nnodes=nn)
    res = run_simulation(t.gains, d, t.controllers, seed=t.seed, predictors=t.predictors,
                         diverge_deg=t.diverge_deg, setup=su)
    ep = d.down[:, -1] + d.up[:, -1]
    return {"severity": t.severity, "seed": t.seed,
            "peak_rtt2_samples": int(np.max(ep)),
            "episode": tr.meta.get("episode"),
            "runs": res.summary()}


def monte_carlo(
    gains: Any,
    severities: Sequence[str] = ("mild", "moderate", "severe"),
    runs: int = 20,
    controllers: Sequence[str] = ("A", "B", "C"),
    *,
    seed: int = 0,
    duration_s: float = 8.0,
    start_s: float = 3.0,
    predictors: str = "persistence",
    split2: str = "uplink",
    diverge_deg: float | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    setup: Any = None,
) -> dict[str, Any]:
    """P(stable) per severity and controller with 95 % Wilson intervals, and the raw runs.
    ``setup``: the simulation setup (``sim.setup``; default: ``default_setup(gains)``); the
    episode is on the last node's link (the paper's Sensor2)."""
    for s in severities:
        if s not in SEVERITIES:
            from ..errors import InputError

            raise InputError(f"unknown severity {s!r}; expected one of {', '.join(SEVERITIES)}")
    tasks = [McTask(gains, s, seed + i, tuple(controllers), duration_s, start_s, predictors,
                    split2, diverge_deg, setup)
             for s in severities for i in range(runs)]
    out = map_tasks(run_task, tasks, scheduler=scheduler, workers=workers,
                    desc="monte carlo", progress=progress)
    table: dict[str, dict[str, Any]] = {}
    for s in severities:
        rows = [o for o in out if o["severity"] == s]
        table[s] = {}
        for c in controllers:
            k = sum(1 for o in rows if o["runs"][c]["stable"])
            lo, hi = wilson_interval(k, len(rows))
            table[s][c] = {"stable": k, "runs": len(rows), "p_stable": k / max(len(rows), 1),
                           "ci95": [lo, hi]}
        # paired comparison on the same traces: runs where one holds and the other fails
        pairs = {}
        for a in controllers:
            for b in controllers:
                if a < b:
                    only_a = sum(1 for o in rows if o["runs"][a]["stable"]
                                 and not o["runs"][b]["stable"])
                    only_b = sum(1 for o in rows if o["runs"][b]["stable"]
                                 and not o["runs"][a]["stable"])
                    pairs[f"{a}>{b}"] = only_a
                    pairs[f"{b}>{a}"] = only_b
        table[s]["_paired"] = pairs
    return {"table": table, "runs": out,
            "settings": {"severities": list(severities), "runs": runs,
                         "controllers": list(controllers), "seed": seed,
                         "duration_s": duration_s, "start_s": start_s, "predictors": predictors,
                         "split2": split2, "diverge_deg": diverge_deg}}


def t_interval(v: Sequence[float], conf: float = 0.95) -> tuple[float, float, float]:
    """(mean, lo, hi): Student-t interval of the mean of the finite values (nan if < 2)."""
    a = np.asarray([x for x in v if np.isfinite(x)], dtype=float)
    if a.size < 2:
        m = float(a.mean()) if a.size else float("nan")
        return (m, float("nan"), float("nan"))
    from scipy.stats import t as student_t

    half = float(student_t.ppf(0.5 + conf / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return (float(a.mean()), float(a.mean()) - half, float(a.mean()) + half)


def _rms(run: dict[str, Any]) -> float:
    """The (first) RMS tracking figure of a run summary."""
    return next((v for k, v in run.items() if k.startswith("rms_tracking")), float("nan"))


def monte_carlo_predictors(gains: Any, predictors: dict[str, str], law: str = "C",
                           severities: Sequence[str] = ("mild", "moderate", "severe"),
                           runs: int = 20, **kw) -> dict[str, Any]:
    """One law with each RTT predictor on the same generated traces (issue 20's closed loop).

    predictors : label -> predictor kind of ``sim.predictors.make_predictors`` ("gru",
        "persistence", "oracle", a predictor file). Every predictor runs on the same traces,
        noise and seeds (one simulation per trace, controllers "LAW:kind").
    Returns ``table[severity][label]``: P(stable) with its 95 % Wilson interval, the RMS
    tracking error over the stable runs (mean with a 95 % Student-t interval, the setup's
    display units) and, paired on the same traces, the RMS difference to the first predictor
    (``rms_minus_<first>``: mean and t-interval over the runs both kept stable), plus the raw
    ``monte_carlo`` result; ``kw`` goes to :func:`monte_carlo`.
    """
    ctrl = {label: f"{law}:{kind}" for label, kind in predictors.items()}
    mc = monte_carlo(gains, severities, runs, tuple(ctrl.values()), **kw)
    table: dict[str, dict[str, Any]] = {}
    for s in severities:
        rows = [o for o in mc["runs"] if o["severity"] == s]
        table[s] = {}
        for label, c in ctrl.items():
            cell = dict(mc["table"][s][c])
            rms = [_rms(o["runs"][c]) for o in rows if o["runs"][c]["stable"]]
            m, lo, hi = t_interval(rms)
            cell.update(rms_tracking_mean=m, rms_tracking_ci95=[lo, hi], rms_runs=len(rms))
            c0 = next(iter(ctrl.values()))
            d = [_rms(o["runs"][c]) - _rms(o["runs"][c0]) for o in rows
                 if o["runs"][c]["stable"] and o["runs"][c0]["stable"]]
            dm, dlo, dhi = t_interval(d)
            cell[f"rms_minus_{next(iter(ctrl))}"] = {"mean": dm, "ci95": [dlo, dhi],
                                                      "runs": len(d)}
            table[s][label] = cell
    units = next((k for k in (mc["runs"][0]["runs"][next(iter(ctrl.values()))] if mc["runs"]
                              else {}) if k.startswith("rms_tracking")), "rms_tracking")
    return {"table": table, "law": law, "predictors": dict(predictors), "rms_key": units,
            "settings": mc["settings"], "monte_carlo": mc}

"""Benchmark: the runtime controller's full step at the paper's settings (Section IV-B, V-C).

Law C with two GRU predictors (tau = 50, H = 7, 120 hidden, smoother (27)-(30)), the Kalman
filter (16), the prediction (19) and the law (20); packets from both nodes every tick. Prints
p50 / p99 / max in microseconds (target: p99 < 500 us, a tenth of h = 5 ms). Uses the shipped
GRU predictor if present, else random weights of the same shapes (same cost). Also laws A and
D and the controller alone (no predictors) for reference.

Two timings: back to back (the usual hot loop: tick after tick, caches warm) and *paced* at the
control period h (``--paced-ticks``; the process waits between ticks, as `wncs hil` does: it
sleeps, then spins the last 0.3 ms). On this 2-core VM the paced step is about 1.5-2x slower
than the hot one: in 5 ms the caches lose the step's code and data even while the process spins
(a pure ALU loop is not slowed, so it is not the clock frequency). The paced figure is the one a
real-time loop sees.

    .venv/bin/python benchmarks/bench_runtime.py [--ticks N] [--paced-ticks N]
"""

from __future__ import annotations

import os

# One BLAS thread: a 5 ms control loop must not fan its 120x360 GRU products out over a pool
# (with the default pool on this 2-core machine a step takes ~100x longer). Set before numpy.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_runtime import paper_gains  # noqa: E402

from wncs_design.runtime import Arrival, Controller, PersistencePredictor  # noqa: E402


def gru_predictor():
    from wncs_design.formats.predictor import NodeModel, default_predictor_path
    from wncs_design.runtime.gru import GruPredictor
    from wncs_design.runtime.gru_cell import GruParams

    if default_predictor_path().exists():
        return GruPredictor.from_default(), "shipped GRU"
    models = [NodeModel(f"sensor{i + 1}", GruParams.random(120, 5, seed=i, scale=0.1), tau=50,
                        offset_ms=10.0, scale_ms=10.0, node=i) for i in range(2)]
    return GruPredictor(models, horizon=7), "random GRU weights (120 hidden, tau 50, H 7)"


def _wait_until(t: float) -> None:
    """Sleep to 0.3 ms before t (perf_counter seconds), then spin (as `wncs hil` waits)."""
    while time.perf_counter() < t - 3e-4:
        time.sleep(2e-4)
    while time.perf_counter() < t:
        pass


def bench(ctrl: Controller, ticks: int, prepare: bool = False,
          prep_us: list | None = None, period_s: float = 0.0) -> np.ndarray:
    """Time ``ctrl.step`` per tick; with ``prepare``, ``ctrl.prepare_next()`` runs between
    ticks (as `wncs hil` does after sending u), timed separately into ``prep_us``; with
    ``period_s`` the ticks start every period_s seconds (paced), else back to back."""
    rng = np.random.default_rng(0)
    th = rng.normal(size=ticks) * 1e-2
    al = rng.normal(size=ticks) * 1e-2
    out = np.empty(ticks)
    t_next = time.perf_counter()
    for k in range(ticks):
        if period_s:
            t_next += period_s
            _wait_until(t_next)
        arr = [Arrival(0, max(k - 2, 0), float(th[k]), max(k - 1, 0)),
               Arrival(1, max(k - 3, 0), float(al[k]), max(k - 2, 0))]
        t0 = time.perf_counter_ns()
        ctrl.step(k, arr, 0.05)
        out[k] = time.perf_counter_ns() - t0
        if prepare:
            t1 = time.perf_counter_ns()
            ctrl.prepare_next()
            if prep_us is not None and k >= 200:
                prep_us.append((time.perf_counter_ns() - t1) / 1000.0)
    return out[200:] / 1000.0  # us, after warm-up (the first update fills the GRU windows)


def report(name: str, us: np.ndarray) -> None:
    print(f"{name:48s} p50 {np.percentile(us, 50):7.1f} us   p99 {np.percentile(us, 99):7.1f} us"
          f"   max {us.max():8.1f} us   (n = {us.size})")


def monitor_cost(gs, ticks: int, rounds: int = 5) -> None:
    """The runtime monitor's cost on the latency path: law A's step with a certified region
    (the monitor compares both nodes' ages every tick) against the same step with
    ``Monitor.check`` replaced by a constant (no monitor), interleaved over ``rounds``; and
    ``Monitor.check`` alone."""
    import timeit

    from wncs_design.runtime.monitor import Monitor

    box = {"certified": True, "rtt_min_samples": [0, 0], "rtt_max_samples": [20, 20]}
    g = gs.replace(running_loop={"A": box})
    on, off = [], []
    for _ in range(rounds):
        on.append(np.median(bench(Controller(g, [], "A"), ticks)))
        c = Controller(g, [], "A")
        c.monitor.check = lambda k, ts: True  # noqa: ARG005 - the step without the monitor
        off.append(np.median(bench(c, ticks)))
    m = Monitor(box, 2)
    ts = [996, 995]
    ns = min(timeit.repeat(lambda: m.check(1000, ts), number=20000, repeat=5)) / 20000
    ns0 = min(timeit.repeat(lambda: None, number=20000, repeat=5)) / 20000
    print(f"runtime monitor: law A step p50 {np.median(on):.2f} us with, {np.median(off):.2f} us "
          f"without (medians of {rounds} interleaved runs of {ticks} ticks; difference "
          f"{np.median(on) - np.median(off):+.2f} us); Monitor.check alone {1e9 * ns:.0f} ns "
          f"(an empty Python call: {1e9 * ns0:.0f} ns)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=6000)
    ap.add_argument("--paced-ticks", type=int, default=2400,
                    help="ticks of each paced run at h (0: skip); 2400 ticks = 12 s at 5 ms")
    a = ap.parse_args()
    gs = paper_gains()
    pred, what = gru_predictor()
    print(f"predictor: {what}, rollout engine {getattr(pred, 'engine', '?')}")
    c = Controller(gs, pred, "C")
    us = bench(c, a.ticks)
    report("law C full step (2 GRU, Kalman, (19), (20))", us)
    p99 = np.percentile(us, 99)
    print(f"target p99 < 500 us: {'met' if p99 < 500 else 'NOT met'} (whole tick in step)")
    prep: list = []
    c = Controller(gs, pred, "C")
    us2 = bench(c, a.ticks, prepare=True, prep_us=prep)
    report("law C step, prepare_next() between ticks", us2)
    report("  prepare_next() (after u is sent)", np.array(prep))
    print(f"target p99 < 500 us: {'met' if np.percentile(us2, 99) < 500 else 'NOT met'} "
          f"(latency path: step with the products prepared after the previous tick)")
    if a.paced_ticks:
        h = float(gs.h)
        us3 = bench(Controller(gs, pred, "C"), a.paced_ticks, period_s=h)
        report(f"law C full step, paced at h = {1e3 * h:g} ms", us3)
        prep3: list = []
        us4 = bench(Controller(gs, pred, "C"), a.paced_ticks, prepare=True, prep_us=prep3,
                    period_s=h)
        report("law C step, paced, prepare_next() after u", us4)
        report("  prepare_next(), paced", np.array(prep3))
        print(f"target p99 < 500 us at the real period: full step "
              f"{'met' if np.percentile(us3, 99) < 500 else 'NOT met'}, latency path "
              f"{'met' if np.percentile(us4, 99) < 500 else 'NOT met'}")
    report("law C, persistence predictors", bench(
        Controller(gs, [PersistencePredictor(gs.h), PersistencePredictor(gs.h)], "C"), a.ticks))
    report("law A (Kalman + law only)", bench(Controller(gs, [], "A"), a.ticks))
    report("law D (timestamp-aware fusion)", bench(Controller(gs, [], "D"), a.ticks))
    monitor_cost(gs, min(a.ticks, 3000))
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()

"""Per-tick cost of the RTT predictor in the runtime path (Section IV-B settings).

Paper settings: 2 nodes, tau = 50, H = 7, 120 hidden units. Prints p50/p99 (and max)
microseconds per tick of ``GruPredictor.update`` (rollout + smoother + rounding for both nodes)
with each rollout engine: the compiled float32 kernel (``CompiledRollout``, the runtime default
when it was built), numpy float32 and numpy float64 (``FastRollout``), the bare engines' step,
plus the literal loop (``rollout_reference``) for scale, the float32-float64 difference of the
rollout (scaled units), and whether the two give the same horizons. The compiled update is
also timed against nodes whose input is relative to a running level (``level_alpha`` 1) and,
where this CPU gets the AVX-512 build (``_gru_v4``), its step against the baseline build's,
each tick by tick in turn. Measured once and not built: an x86-64-v3 (AVX2 + FMA) build of the
same source, on this VM's AVX2-only AMD EPYC, was 2.5 times slower than the SSE2 baseline
(1.97-2.22 ms against 0.79-1.13 ms per step, 4 interleaved runs; presumably the 16-float
vectors need more registers than AVX2 has). Both wall-clock time and the thread's CPU time are
printed: on a shared machine the wall figure includes time the CPU was taken away (steal, other
processes); the CPU figure is the predictor's own cost. The load average is printed before and
after each figure. ``--paced-ticks`` also times the compiled update paced at the control period
(5 ms; sleep, then spin the last 0.3 ms, as `wncs hil` waits): on this VM a paced tick costs
about 1.3-1.6x a back-to-back one (caches lose the predictor's data in 5 ms; see
bench_runtime.py). Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_rtt.py``
(``--blas-threads`` also times one against the default BLAS thread count inside the process).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np


def _percentiles(us: np.ndarray) -> str:
    return (f"p50 {np.percentile(us, 50):8.1f} us   p99 {np.percentile(us, 99):8.1f} us   "
            f"max {us.max():8.1f} us")


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _time(fn, xs, warm: int = 50, period_s: float = 0.0):
    for x in xs[:warm]:
        fn(x)
    wall, cpu = [], []
    t_next = time.perf_counter()
    for x in xs[warm:]:
        if period_s:                    # paced: sleep to 0.3 ms before the tick, then spin
            t_next += period_s
            while time.perf_counter() < t_next - 3e-4:
                time.sleep(2e-4)
            while time.perf_counter() < t_next:
                pass
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        fn(x)
        c1, w1 = time.thread_time_ns(), time.perf_counter_ns()
        wall.append(w1 - w0)
        cpu.append(c1 - c0)
    return np.array(wall) / 1e3, np.array(cpu) / 1e3


def _report(label: str, fn, xs, warm: int = 50, period_s: float = 0.0) -> None:
    before = _load()
    wall, cpu = _time(fn, xs, warm, period_s)
    print(f"  {label:34s} wall: {_percentiles(wall)}   ({before} -> {_load()})")
    print(f"  {'':34s}  cpu: {_percentiles(cpu)}")


def _ab(label: str, fa, fb, xs, warm: int = 50) -> None:
    """Two update functions timed tick by tick in turn (same load, caches and clock for both)."""
    for x in xs[:warm]:
        fa(x)
        fb(x)
    ta, tb = [], []
    for x in xs[warm:]:
        t0 = time.thread_time_ns()
        fa(x)
        t1 = time.thread_time_ns()
        fb(x)
        t2 = time.thread_time_ns()
        ta.append(t1 - t0)
        tb.append(t2 - t1)
    a, b = np.array(ta) / 1e3, np.array(tb) / 1e3
    print(f"{label}\n    cpu a: {_percentiles(a)}\n    cpu b: {_percentiles(b)}\n"
          f"    b - a: p50 {np.percentile(b, 50) - np.percentile(a, 50):+.1f} us, "
          f"p99 {np.percentile(b, 99) - np.percentile(a, 99):+.1f} us")


def _bench_baselines(H: int, ticks: int) -> None:
    """Per-tick cost of the runtime baselines (runtime/baselines.py), 1 and 2 nodes (the
    controller passes a list of RTTs, as here)."""
    from wncs_design.network.generate import generate
    from wncs_design.rtt.baselines import LinearAR, MarkovChain
    from wncs_design.rtt.series import series_from_trace
    from wncs_design.runtime.baselines import (
        ArPredictor,
        HoldPredictor,
        MarkovPredictor,
        NodeSetPredictor,
        SrttPredictor,
    )

    tr = generate("wifi-2.4ghz", (ticks + 50) * 0.005, seed=1)
    xs = np.stack([series_from_trace(tr, i).x_ms for i in (1, 2)], axis=1)
    ar = [LinearAR(5).fit(xs[:, i]) for i in (0, 1)]
    mc = [MarkovChain(5.0).fit(xs[:, i]) for i in (0, 1)]
    print(f"Runtime baseline predictors, 2 nodes, H = {H}, {ticks} ticks of a wifi-2.4ghz trace")
    for label, preds in [
            ("ArPredictor (AR(5))", [ArPredictor(a.coef, H) for a in ar]),
            ("MarkovPredictor", [MarkovPredictor(m.P, m.mean, 5.0, H) for m in mc]),
            ("SrttPredictor (RFC 6298)", [SrttPredictor(1 / 8, H) for _ in mc]),
            ("HoldPredictor (persistence)", [HoldPredictor(H) for _ in mc])]:
        _report(f"{label}, 2 nodes", NodeSetPredictor(preds).update, xs.tolist())
        one = preds[0]
        _report(f"{label}, 1 node", one.update, xs[:, 0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--hidden", type=int, default=120)
    ap.add_argument("--tau", type=int, default=50)
    ap.add_argument("--horizon", type=int, default=7)
    ap.add_argument("--naive-ticks", type=int, default=30)
    ap.add_argument("--paced-ticks", type=int, default=2000,
                    help="ticks of the paced run at 5 ms (0: skip); 2000 = 10 s")
    ap.add_argument("--baselines-only", action="store_true",
                    help="only the AR / Markov / RFC 6298 / persistence runtime predictors")
    ap.add_argument("--blas-threads", action="store_true",
                    help="also time with BLAS pinned to 1 thread vs the default, in-process")
    args = ap.parse_args()

    from wncs_design.formats.predictor import NodeModel
    from wncs_design.runtime.gru import DEFAULT_DTYPE, GruPredictor
    from wncs_design.runtime.gru_cell import GruParams
    from wncs_design.runtime.gru_rollout import (
        CompiledRollout,
        FastRollout,
        compiled_available,
        rollout_reference,
    )

    n, tau, H = args.hidden, args.tau, args.horizon
    _bench_baselines(H, args.ticks)
    if args.baselines_only:
        return
    models = [NodeModel(name=f"rtt{i + 1}", params=GruParams.random(n, seed=i, scale=2.0),
                        tau=tau, offset_ms=20.0, scale_ms=40.0) for i in range(2)]
    rng = np.random.default_rng(0)
    xs = 5.0 * rng.integers(2, 30, size=(args.ticks + 50, 2)).astype(float)
    print(f"RTT predictor per-tick cost: 2 nodes, tau = {tau}, H = {H}, hidden = {n}, "
          f"{args.ticks} ticks; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
          f"{_load()} on {os.cpu_count()} CPUs; runtime default dtype "
          f"{np.dtype(DEFAULT_DTYPE).name}, default engine "
          f"{GruPredictor(models, horizon=H).engine}")

    if compiled_available():
        pred = GruPredictor(models, horizon=H, engine="compiled")
        _report("GruPredictor.update compiled f32", pred.update, xs)
        # the same weights with inputs relative to a running level (level_alpha 1, clip 8)
        rel = [replace(m, level_alpha=1.0, input_clip=8.0, offset_ms=0.0) for m in models]
        _ab("  fixed offset vs running level (a = 1), interleaved", GruPredictor(
            models, horizon=H, engine="compiled").update, GruPredictor(
            rel, horizon=H, engine="compiled").update, xs)
        cr = CompiledRollout([m.params for m in models], tau=tau, horizon=H)
        _report("CompiledRollout.step", cr.step, (xs - 20.0) / 40.0)
        # the kernel this CPU gets against the baseline build (x86-64: SSE2), tick by tick
        import importlib

        from wncs_design.runtime.gru_rollout import kernel

        chosen = kernel()
        if chosen.__name__ != "wncs_design.runtime._gru":
            base = importlib.import_module("wncs_design.runtime._gru")
            _ab(f"  CompiledRollout.step, baseline _gru vs {chosen.__name__.rsplit('.', 1)[1]}",
                CompiledRollout([m.params for m in models], tau=tau, horizon=H,
                                kernel=base).step,
                CompiledRollout([m.params for m in models], tau=tau, horizon=H).step,
                (xs - 20.0) / 40.0)
        # the real-time split: update() timed with prepare() run after each tick (untimed),
        # then prepare() timed on its own
        pp = GruPredictor(models, horizon=H, engine="compiled")
        for x in xs[:50]:
            pp.update(x)
            pp.prepare()
        lat, prep = [], []
        for x in xs[50:]:
            w0 = time.perf_counter_ns()
            pp.update(x)
            w1 = time.perf_counter_ns()
            pp.prepare()
            prep.append(time.perf_counter_ns() - w1)
            lat.append(w1 - w0)
        print(f"  {'update after prepare() (latency)':34s} wall: {_percentiles(np.array(lat) / 1e3)}")
        print(f"  {'prepare() between ticks':34s} wall: {_percentiles(np.array(prep) / 1e3)}")
        if args.paced_ticks:
            pz = GruPredictor(models, horizon=H, engine="compiled")
            _report("update compiled, paced at 5 ms", pz.update, xs[: args.paced_ticks + 50],
                    period_s=0.005)
    else:
        print("  compiled rollout not built (no C compiler at install): numpy only")
    for dt in (np.float32, np.float64):
        name = np.dtype(dt).name
        pred = GruPredictor(models, horizon=H, dtype=dt, engine="numpy")
        _report(f"GruPredictor.update numpy {name}", pred.update, xs)
        fr = FastRollout([m.params for m in models], tau=tau, horizon=H, dtype=dt)
        _report(f"FastRollout.step {name}", fr.step, (xs - 20.0) / 40.0)

    if args.blas_threads:
        from wncs_design._util.executor import blas_threads

        prev = blas_threads(None)
        for k in (1, prev):
            blas_threads(k)
            pred = GruPredictor(models, horizon=H)
            _report(f"update, BLAS threads {k}", pred.update, xs)
        blas_threads(prev)

    # float32 vs float64: rollout difference (scaled units) and horizons (what the loop uses)
    p32 = GruPredictor(models, horizon=H, dtype=np.float32)
    p64 = GruPredictor(models, horizon=H, dtype=np.float64)
    diff, same = 0.0, 0
    for x in xs:
        h32, h64 = p32.update(x), p64.update(x)
        same += int(np.array_equal(h32, h64))
        d = (p32.last_rollout_ms - p64.last_rollout_ms) / np.array([[m.scale_ms] for m in models])
        diff = max(diff, float(np.max(np.abs(d))))
    print(f"  float32 vs float64 rollout: max |diff| {diff:.2e} (scaled units); horizons equal "
          f"on {same} / {len(xs)} ticks")

    buf = rng.standard_normal(tau + 4)

    def naive(_x):
        for m in models:
            rollout_reference(m.params, buf, H, tau)

    _report("literal loop (float64)", naive, xs[: args.naive_ticks + 5], warm=5)


if __name__ == "__main__":
    main()

"""GRU variants against the baselines on held-out data (issue 20's acceptance), and training cost.

For each series (the shared real WiFi trace where present, a generated trace of each preset):
fit/train on the first 80 %, score the last 20 % through the runtime predictors
(``wncs_design.rtt.select.select_series``): 7-step RMSE and the horizon under-prediction rate
per candidate, and per GRU variant its training wall and CPU seconds per epoch. Budgets are in
epochs and windows (seeded), so the figures repeat up to the timing. Run (2 shared cores: minutes):

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/compare_rtt.py --epochs 4 \\
        --max-windows 4096 --variants paper,rollout,rollout-asym --hidden 50 -o cmp.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "wifi_rtt_ros2_static.csv"
VARIANTS = {"paper": {}, "rollout": {"rollout": 7}, "rollout-asym": {"rollout": 7, "under_weight": 3.0},
            "asym": {"under_weight": 3.0}, "mean-std": {"scaling": "mean-std", "clip": None}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--max-windows", type=int, default=4096)
    ap.add_argument("--hidden", default="50", help="comma-separated hidden sizes (Table 2: 50,85,120)")
    ap.add_argument("--variants", default="paper,rollout,rollout-asym")
    ap.add_argument("--duration", type=float, default=120.0, help="generated traces [s]")
    ap.add_argument("--series", default="real,wifi-5ghz,wifi-2.4ghz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", default=None)
    args = ap.parse_args()

    from dataclasses import replace

    from wncs_design.network.generate import generate
    from wncs_design.rtt.select import select_series
    from wncs_design.rtt.series import load_series, series_from_trace
    from wncs_design.rtt.train import TrainConfig

    series = []
    for name in args.series.split(","):
        if name == "real":
            if REAL.exists():
                series.append(("real", load_series(REAL)[0]))
            continue
        tr = generate(name, args.duration, seed=1)
        for node in (1, 2):
            s = series_from_trace(tr, node)
            series.append((f"{name}:rtt{node}", replace(s, source=name)))
    out = []
    for label, s in series:
        base = select_series(s, 1, ("persistence", "rfc6298", "markov", "ar"))
        rows = {r["kind"]: r for r in base["table"]}
        best = min(rows.values(), key=lambda r: r["rmse_ms"])
        print(f"{label}: {len(s.x_ms)} ticks; best baseline {best['kind']} RMSE "
              f"{best['rmse_ms']:.3f} ms, under {best['h_under']:.2%}", flush=True)
        for k, r in rows.items():
            print(f"    {k:<12} RMSE {r['rmse_ms']:7.3f}  under {r['h_under']:6.2%}  exact "
                  f"{r['h_exact']:6.2%}", flush=True)
        rec = {"series": label, "ticks": len(s.x_ms), "baselines": rows, "best_baseline": best["kind"],
               "gru": []}
        for hidden in [int(h) for h in args.hidden.split(",")]:
            for v in args.variants.split(","):
                cfg = TrainConfig(hidden=hidden, epochs=args.epochs, max_train_windows=args.max_windows,
                                  seed=args.seed, threads=1, patience=args.epochs, **VARIANTS[v])
                w0, c0 = time.perf_counter(), time.process_time()
                res = select_series(s, 1, ("gru",), gru_cfg=cfg, progress=False)
                wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                g = res["table"][0]
                m = res["_model"]
                ep = m.training["epochs_run"]
                vs = (g["rmse_ms"] / best["rmse_ms"] - 1.0)
                print(f"    gru h{hidden} {v:<13} RMSE {g['rmse_ms']:7.3f} ({vs:+.1%} vs best) under "
                      f"{g['h_under']:6.2%}  exact {g['h_exact']:6.2%}; {ep} epochs, "
                      f"{m.training['wall_s'] / ep:.1f} s/epoch train wall, run {wall:.0f} s wall "
                      f"{cpu:.0f} s CPU", flush=True)
                rec["gru"].append({"hidden": hidden, "variant": v, **g, "epochs": ep,
                                   "best_epoch": m.training["best_epoch"],
                                   "train_wall_s": m.training["wall_s"], "run_wall_s": wall,
                                   "run_cpu_s": cpu, "vs_best_rmse": vs})
        out.append(rec)
    if args.output:
        Path(args.output).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()

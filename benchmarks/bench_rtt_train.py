"""GRU training cost per epoch (wall and CPU seconds), next-sample loss and 7-step rollout loss.

One torch thread, a generated ``wifi-5ghz`` trace (60 s, seed 1, rtt2), ``--windows`` training
windows per epoch (seeded), tau = 50. Wall time on a shared machine includes time the CPU was
taken away; the process CPU time is the training's own cost. Run:
``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_rtt_train.py --hidden 50,120``
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hidden", default="50,120")
    ap.add_argument("--rollout", default="0,7")
    ap.add_argument("--windows", type=int, default=1024)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()

    from wncs_design.network.generate import generate
    from wncs_design.rtt.series import series_from_trace
    from wncs_design.rtt.train import TrainConfig, train_node

    s = series_from_trace(generate("wifi-5ghz", 60.0, seed=1), 2)
    print(f"GRU training per epoch: {args.windows} windows, tau 50, 1 torch thread, "
          f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for hidden in [int(h) for h in args.hidden.split(",")]:
        for H in [int(r) for r in args.rollout.split(",")]:
            walls, cpus = [], []
            for rep in range(args.repeats):
                cfg = TrainConfig(hidden=hidden, epochs=args.epochs, patience=args.epochs,
                                  max_train_windows=args.windows, threads=1, rollout=H, seed=rep,
                                  max_val_windows=1024)
                w0, c0 = time.perf_counter(), time.process_time()
                m = train_node([s], cfg, progress=False)
                ep = m.training["epochs_run"]
                walls.append((time.perf_counter() - w0) / ep)
                cpus.append((time.process_time() - c0) / ep)
            print(f"  hidden {hidden:4d}, {'rollout ' + str(H) if H else 'next sample':>11}: "
                  f"wall {min(walls):6.2f}-{max(walls):6.2f} s/epoch, CPU {min(cpus):6.2f}-"
                  f"{max(cpus):6.2f} s/epoch ({args.repeats} runs x {ep} epochs, incl. validation)",
                  flush=True)


if __name__ == "__main__":
    main()

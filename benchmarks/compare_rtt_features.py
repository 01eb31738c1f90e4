"""Issue 20, item 2: do input features beside the RTT lags help the paper's GRU cell?

The features the issue names, computed per tick from what the controller sees (the hold rule of
eq. (2)-(3): x[k] = d_k * h, the age of the newest echoed timestamp):
- ``stale[k]`` = 1 when no fresh round trip completed at tick k (x[k] = x[k-1] + h: the packet
  is lost or late, the controller holds the last one), else 0: the loss indicator;
- ``since[k]`` = ticks since the last fresh round trip (0 at a fresh one), over 10, at most 5:
  the time since the last packet.
Both are functions of the RTT history the cell already sees, so the question is whether the
cell finds them by itself.

Protocol, per series (held-out last 20 %, 7-step horizon: the target of tick k is x[k + 8], as
``rtt.evaluate.held_out``): the paper's cell (21)-(25), hidden 50, windows of tau = 50 ticks,
each step's input the 5 newest scaled lags R[k] = [x[k], ..., x[k-4]] (robust scaling and
clipping to +-8 scales, as ``rtt.train``), with or without [stale[k], since[k]] appended;
trained on the target x[k + 8] directly (the same direct target for both, so that the rollout
cannot feed back features the model would have to predict), MSE, Adam (amsgrad, lr 1e-3),
batches of 256, at most 8 epochs of 4096 random windows, early stopping on the last 10 % of the
training part (patience 3). Seeds 0, 1 and 2 (torch's and the window sampler's), so that the
difference between the two inputs can be read against the spread over seeds. Baselines on the
same ticks: persistence (x[k]) and the runtime's Markov chain fitted on the training part
(``rtt.select.fit_candidate``). Series: the shared real WiFi trace where present and 120 s
generated wifi-5ghz and wifi-2.4ghz traces, seed 1 (rtt1 and rtt2 each).

Run (minutes on 2 cores): ``OPENBLAS_NUM_THREADS=1 .venv/bin/python
benchmarks/compare_rtt_features.py [--seeds N] [--quick]`` (``--quick``: one preset series,
one seed; a check that it runs).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_rtt_shift import H, _real, _score, _series  # noqa: E402

TAU, LAGS, HIDDEN, EPOCHS, WINDOWS, BATCH, PATIENCE = 50, 5, 50, 8, 4096, 256, 3
LEAD = H + 1
#: (relative, with_features): the paper's input and the differences, each without and with
VARIANTS = ((False, False), (False, True), (True, False), (True, True))


def _name(relative: bool, feat: bool) -> str:
    return f"gru {'diff ' if relative else ''}lags{'+features' if feat else ''}"


def features(x: np.ndarray, h_ms: float) -> np.ndarray:
    """(N, 2): stale[k] (no fresh round trip at tick k) and since[k] / 10 (at most 5)."""
    stale = np.zeros(len(x))
    stale[1:] = np.abs(x[1:] - (x[:-1] + h_ms)) < 1e-6 * h_ms
    since = np.zeros(len(x))
    for k in range(1, len(x)):
        since[k] = since[k - 1] + 1.0 if stale[k] else 0.0
    return np.stack([stale, np.minimum(since / 10.0, 5.0)], axis=1)


def inputs(s, fit_end: int, with_features: bool, relative: bool
           ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(N, n_in) per-tick input rows (lags newest first, then the features), the scaled target
    of each tick (NaN where x[k + LEAD] is beyond the series), offset, scale. ``relative``: the
    cell sees the differences x[k] - x[k-1] (the running level of ``rtt.train`` with a = 1)
    and the target is x[k + LEAD] - x[k]."""
    from wncs_design.rtt.train import input_scaling

    x, h_ms = s.x_ms, 1000.0 * s.h_s
    v = np.diff(x, prepend=x[0]) if relative else x
    off, sc = input_scaling(v[:fit_end], "robust", h_ms)
    z = np.clip((v - off) / sc, -8.0, 8.0)
    lags = np.stack([np.concatenate([np.full(i, z[0]), z[: len(z) - i]]) for i in range(LAGS)], 1)
    rows = np.concatenate([lags, features(x, h_ms)], 1) if with_features else lags
    zt = np.full(len(x), np.nan)
    ahead = x[LEAD:] - (x[:-LEAD] if relative else 0.0)
    zt[: len(x) - LEAD] = np.clip((ahead - off) / sc, -8.0, 8.0)
    return rows.astype(np.float32), zt, off, sc


def train_direct(rows: np.ndarray, zt: np.ndarray, fit_end: int, seed: int):
    """The paper's window GRU trained on target zt[k] = z[k + LEAD] from rows[k - TAU + 1 .. k]."""
    import torch

    from wncs_design.rtt.train import paper_gru_classes

    torch.manual_seed(seed)
    gen = np.random.default_rng(seed)
    _, Net = paper_gru_classes()
    net = Net(rows.shape[1], HIDDEN)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, amsgrad=True)
    X, y = torch.from_numpy(rows), torch.from_numpy(zt.astype(np.float32))
    first, last = TAU + LAGS, fit_end - LEAD          # targets inside the training part
    cut = first + int(0.9 * (last - first))
    tr, va = np.arange(first, cut), np.arange(cut, last)
    offs = torch.arange(-TAU + 1, 1)

    def win(idx):
        idx = torch.from_numpy(idx)
        return X[idx[:, None] + offs[None]], y[idx]

    def val() -> float:
        with torch.no_grad():
            Xb, yb = win(va)
            return float(((net(Xb) - yb) ** 2).mean())

    best, state, bad = np.inf, None, 0
    for _ in range(EPOCHS):
        perm = gen.permutation(tr)[:WINDOWS]
        for i in range(0, len(perm), BATCH):
            Xb, yb = win(perm[i:i + BATCH])
            opt.zero_grad()
            loss = ((net(Xb) - yb) ** 2).mean()
            loss.backward()
            opt.step()
        v = val()
        if v < best:
            best, bad = v, 0
            state = {k: t.detach().clone() for k, t in net.state_dict().items()}
        else:
            bad += 1
            if bad >= PATIENCE:
                break
    net.load_state_dict(state)
    return net


def predict(net, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
    import torch

    X = torch.from_numpy(rows)
    offs = torch.arange(-TAU + 1, 1)
    out = []
    with torch.no_grad():
        for i in range(0, len(t), 4096):
            idx = torch.from_numpy(t[i:i + 4096])
            out.append(net(X[idx[:, None] + offs[None]]).numpy())
    return np.concatenate(out).astype(np.float64)


def main() -> None:
    import torch

    from wncs_design.rtt.evaluate import held_out, score
    from wncs_design.rtt.select import FLOOR_SAMPLES, fit_candidate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t_all = time.perf_counter()
    evals = _series(1)[:1] if args.quick else _real() + _series(1)
    seeds = range(1 if args.quick else args.seeds)
    print(f"direct {H}-step target, hidden {HIDDEN}, tau {TAU}, at most {EPOCHS} epochs of "
          f"{WINDOWS} windows; seeds {list(seeds)}; RMSE ms on the held-out 20 % (horizon "
          f"under-prediction rate)")
    for name, s in evals:
        t0 = time.perf_counter()
        fit_end, t, target = held_out(s, H, 0.8)
        h_ms = 1000.0 * s.h_s
        row = {"persistence": score(s.x_ms[t], target, h_ms, FLOOR_SAMPLES)}
        y, _, _ = _score(fit_candidate("markov", s, fit_end, 1), s, False)
        row["markov"] = score(y, target, h_ms, FLOOR_SAMPLES)
        frac = float(features(s.x_ms, h_ms)[fit_end:, 0].mean())
        for rel, feat in VARIANTS:
            rows, zt, off, sc = inputs(s, fit_end, feat, rel)
            res = []
            for seed in seeds:
                net = train_direct(rows, zt, fit_end, seed)
                p = predict(net, rows, t) * sc + off + (s.x_ms[t] if rel else 0.0)
                res.append(score(p, target, h_ms, FLOOR_SAMPLES))
            row[_name(rel, feat)] = res
        base = row["markov"]["rmse_ms"]
        parts = [f"{k} {v['rmse_ms']:.3f} ({v['h_under']:.1%})" for k, v in row.items()
                 if isinstance(v, dict)]
        for k in (_name(*v) for v in VARIANTS):
            r = [v["rmse_ms"] for v in row[k]]
            u = [v["h_under"] for v in row[k]]
            parts.append(f"{k} {min(r):.3f}..{max(r):.3f} ({100 * (min(r) / base - 1):+.1f}.."
                         f"{100 * (max(r) / base - 1):+.1f} % vs markov; under "
                         f"{min(u):.1%}..{max(u):.1%})")
        print(f"{name}:{s.column} (stale ticks held out {frac:.1%}, {time.perf_counter() - t0:.0f}"
              f" s): " + "; ".join(parts), flush=True)
    print(f"total {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    warnings.filterwarnings("ignore")
    main()

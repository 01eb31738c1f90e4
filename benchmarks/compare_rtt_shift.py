"""Issue 20: the GRU on level shifts its training part never saw, more training data, and
ensembles of the baselines (wncs_design/data/rtt_predictor_default.md, "Level shifts").

Series: the shared real WiFi trace (where present) and 120 s generated wifi-5ghz and
wifi-2.4ghz traces, seed 2 (their congestion episodes fall mostly in the held-out last 20 %).
Each is scored on its held-out last 20 % through the runtime predictors, 7 steps ahead
(``rtt.select``'s protocol):
- the Markov chain, fitted on the series' first 80 %;
- a GRU trained on that part alone (hidden 50, 6 epochs of 4096 windows, patience 3);
- the same GRU with its input relative to the running level (``level_alpha`` 1: the cell sees
  the differences of the RTT, ``wncs_design.formats.predictor``);
- one GRU trained on the training parts of every series, plus 120 s seed 1 traces of both
  presets (at most 12 epochs of 8192 windows, early stopping on the validation parts,
  patience 3).
With ``--seed1``, the Markov chain and both single-series GRUs on the seed 1 traces instead
(their congestion episodes too fall mostly in the held-out part; no pooled GRU: they are in its
training data).
With ``--ensembles``, instead, the pairwise and triple means of the AR, Markov, RFC 6298 and
persistence predictions against the best single baseline. Seeds fixed; minutes on 2 cores:

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/compare_rtt_shift.py \
        [--ensembles | --seed1]
"""

from __future__ import annotations

import itertools
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "wifi_rtt_ros2_static.csv"
H = 7


def _real() -> list:
    from wncs_design.rtt.series import load_series

    return [("real", s) for s in load_series(str(REAL), None)] if REAL.exists() else []


def _series(seed: int, real: bool = False) -> list:
    """(name, series) of both presets' 120 s traces of ``seed`` (with ``real``: the real trace
    first)."""
    from wncs_design.network.generate import generate
    from wncs_design.network.traces import write_trace
    from wncs_design.rtt.series import load_series

    out = _real() if real else []
    with tempfile.TemporaryDirectory() as d:
        for preset in ("wifi-5ghz", "wifi-2.4ghz"):
            p = Path(d) / f"{preset}.h5"
            write_trace(p, generate(preset, 120.0, seed=seed))
            out += [(f"{preset} s{seed}", s) for s in load_series(str(p), None)]
    return out


def _score(model, s, gru: bool):
    from wncs_design.rtt.evaluate import held_out, score, stream_predictions
    from wncs_design.rtt.select import FLOOR_SAMPLES

    fit_end, t, target = held_out(s, H, 0.8)
    y, _ = stream_predictions(model, s.x_ms, max(0, fit_end - 500) if gru else 0, H, FLOOR_SAMPLES)
    return y[t], target, score(y[t], target, 1000.0 * s.h_s, FLOOR_SAMPLES)


def shift(seed1: bool = False) -> None:
    from wncs_design.rtt.evaluate import held_out
    from wncs_design.rtt.select import fit_candidate
    from wncs_design.rtt.train import TrainConfig, train_node

    evals = _series(1) if seed1 else _series(2, real=True)
    alone = TrainConfig(hidden=50, epochs=6, patience=3, max_train_windows=4096, seed=0, threads=1)
    relative = replace(alone, level_alpha=1.0)
    pool = TrainConfig(hidden=50, epochs=12, patience=3, max_train_windows=8192, seed=0, threads=1)
    pooled = None
    if not seed1:
        parts = [replace(s, x_ms=s.x_ms[:held_out(s, H, 0.8)[0]]) for _, s in evals]
        t0 = time.perf_counter()
        pooled = train_node(parts + [s for _, s in _series(1)], pool, name="pooled",
                            progress=False)
        print(f"pooled GRU trained on {len(parts) + 4} series in {time.perf_counter() - t0:.0f} s")
    for name, s in evals:
        fit_end = held_out(s, H, 0.8)[0]
        rows = {"markov": _score(fit_candidate("markov", s, fit_end, 1), s, False)[2],
                "gru alone": _score(fit_candidate("gru", s, fit_end, 1, gru_cfg=alone), s, True)[2],
                "gru relative": _score(fit_candidate("gru", s, fit_end, 1, gru_cfg=relative), s,
                                       True)[2]}
        if pooled is not None:
            rows["gru pooled"] = _score(replace(pooled, name=s.column), s, True)[2]
        b = rows["markov"]["rmse_ms"]
        print(f"{name}:{s.column}: " + ", ".join(
            f"{k} {r['rmse_ms']:.3f} ms ({100 * (r['rmse_ms'] / b - 1):+.1f} %, under "
            f"{r['h_under']:.2%})" for k, r in rows.items()), flush=True)


def ensembles() -> None:
    from wncs_design.rtt.evaluate import held_out, score
    from wncs_design.rtt.select import FLOOR_SAMPLES, fit_candidate

    kinds = ("ar", "markov", "rfc6298", "persistence")
    for name, s in _series(1, real=True):
        fit_end = held_out(s, H, 0.8)[0]
        pred, target = {}, None
        for k in kinds:
            pred[k], target, _ = _score(fit_candidate(k, s, fit_end, 1), s, False)
        h_ms = 1000.0 * s.h_s
        rows = {k: score(v, target, h_ms, FLOOR_SAMPLES) for k, v in pred.items()}
        for n in (2, 3):
            for combo in itertools.combinations(kinds, n):
                rows["+".join(combo)] = score(sum(pred[k] for k in combo) / n, target, h_ms,
                                              FLOOR_SAMPLES)
        best = min(kinds, key=lambda k: rows[k]["rmse_ms"])
        b = rows[best]["rmse_ms"]
        mix = min((k for k in rows if "+" in k), key=lambda k: rows[k]["rmse_ms"])
        print(f"{name}:{s.column}: best single {best} {b:.3f} ms; best ensemble {mix} "
              f"{rows[mix]['rmse_ms']:.3f} ms ({100 * (rows[mix]['rmse_ms'] / b - 1):+.1f} %)")


if __name__ == "__main__":
    warnings.filterwarnings("ignore")
    ensembles() if "--ensembles" in sys.argv else shift("--seed1" in sys.argv)

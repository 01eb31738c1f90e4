"""Cost of packet authentication (runtime.auth) on the law-C latency path.

Per tick: two measurement datagrams decoded (and, with auth, opened: HMAC-SHA256 check, sequence
and address checks), ``Controller.step`` (law C, persistence predictors: the controller's own
cost), the command encoded (and sealed). Prints p50/p99 of the thread's CPU time per tick
[us] with authentication off and on, interleaved in blocks so that host load hits both alike.
Run: ``.venv/bin/python benchmarks/bench_auth.py [--ticks N]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    from test_runtime import paper_gains

    from wncs_design.runtime import Controller, PersistencePredictor
    from wncs_design.runtime.auth import PacketAuth
    from wncs_design.runtime.packets import decode_measurement, encode_command, encode_measurement

    key = b"benchmark-key-0123456789"
    gs = paper_gains()
    res = {False: [], True: []}
    ctrls = {a: Controller(gs, [PersistencePredictor(gs.h)] * 2, "C") for a in (False, True)}
    nodes = [PacketAuth(key, sender=i) for i in range(2)]
    rx, tx = PacketAuth(key), PacketAuth(key, sender=255)
    k = {False: 0, True: 0}
    block = 200
    for b in range(args.ticks // block):
        for auth in (False, True) if b % 2 == 0 else (True, False):
            c = ctrls[auth]
            for _ in range(block):
                kk = k[auth]
                raw = [encode_measurement(i, max(kk - 3, 0), 0.01, max(kk - 3, 0)) for i in (0, 1)]
                if auth:
                    raw = [nodes[i].seal(p) for i, p in enumerate(raw)]
                t0 = time.thread_time_ns()
                if auth:
                    arr = [decode_measurement(p) for p in (rx.open(d, i) for i, d in enumerate(raw))
                           if p is not None]
                else:
                    arr = [decode_measurement(d) for d in raw]
                u = c.step(kk, arr, 0.0)
                cmd = encode_command(kk, float(u[0]))
                if auth:
                    cmd = tx.seal(cmd)
                res[auth].append(time.thread_time_ns() - t0)
                c.prepare_next()
                k[auth] += 1
    for auth in (False, True):
        us = np.array(res[auth][1000:]) / 1e3
        print(f"law C tick, auth {'on ' if auth else 'off'}: cpu p50 {np.percentile(us, 50):6.1f} us"
              f"   p99 {np.percentile(us, 99):6.1f} us   ({us.size} ticks)")
    assert rx.counts["ok"] == 2 * k[True]


if __name__ == "__main__":
    main()

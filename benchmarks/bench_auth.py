"""Cost of packet authentication (runtime.auth) on the law-C latency path.

Per tick: two measurement datagrams decoded (and, with auth, opened: HMAC-SHA256 check, sequence
and address checks; opened and decoded in one call, ``PacketAuth.open(datagram, addr,
decode_measurement)``, as the controller of ``wncs hil`` does), ``Controller.step`` (law C,
persistence predictors: the controller's own cost), the command encoded (and sealed). Also the
latency path of ``wncs hil``, which opens datagrams as they arrive during the tick: step and
seal only. Prints p50/p99 of the thread's CPU time per tick [us] with authentication off and
on, interleaved in blocks so that host load hits both alike, and the added cost (p50 and p99
difference), per round and as a range over the rounds.
Then the cost of one 8-byte tag of a 19-byte body by correct constructions of HMAC-SHA256:
``hmac.digest`` (one shot), a keyed ``hmac.new`` object ``copy()``-ed per packet, precomputed
inner/outer SHA-256 states ``copy()``-ed per packet with OpenSSL's (``hashlib``) and CPython's
built-in SHA-256 (what ``PacketAuth`` uses where importable), each checked against ``hmac.new``;
the other parts of ``open`` (``compare_digest``, the trailer's unpacking), and ``open`` whole,
alone and with the measurement's decoding (two calls, and one).
Run: ``.venv/bin/python benchmarks/bench_auth.py [--ticks N] [--rounds R]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _cpu_us(f, n: int, repeat: int = 7) -> float:
    """us of thread CPU time per call of f (best of ``repeat`` runs of n calls)."""
    import timeit

    return min(timeit.Timer(f, timer=time.thread_time).repeat(number=n, repeat=repeat)) / n * 1e6


def constructions(n: int = 50000) -> None:
    """us per tag of the constructions and of open's other parts (thread CPU time)."""
    import hashlib
    import hmac
    import struct

    from wncs_design.runtime import auth
    from wncs_design.runtime.packets import decode_measurement, encode_measurement

    key, body = b"benchmark-key-0123456789", bytes(range(19))
    ref = hmac.new(key, body, "sha256").digest()[:8]
    keyed = hmac.new(key, digestmod="sha256")
    kb = key.ljust(64, b"\0")

    def states(ctor):
        inner = ctor(bytes(b ^ 0x36 for b in kb))
        outer = ctor(bytes(b ^ 0x5C for b in kb))

        def states_copy() -> bytes:
            i = inner.copy()
            i.update(body)
            o = outer.copy()
            o.update(i.digest())
            return o.digest()[:8]
        return states_copy

    def one_shot() -> bytes:
        return hmac.digest(key, body, "sha256")[:8]

    def hmac_copy() -> bytes:
        h = keyed.copy()
        h.update(body)
        return h.digest()[:8]

    trailer = struct.Struct("<BI")
    meas = encode_measurement(0, 5, 0.25, 5)
    dgram = body + ref

    rows = [("hmac.digest (one shot)", one_shot), ("hmac.new(key).copy()", hmac_copy),
            ("states, hashlib (OpenSSL)", states(hashlib.sha256)),
            (f"states, {auth._sha256.__module__}.sha256 (PacketAuth)", states(auth._sha256))]
    for name, f in rows:
        assert f() == ref
        print(f"  tag by {name:40s} {_cpu_us(f, n):5.2f} us")
    cmp = _cpu_us(lambda: hmac.compare_digest(ref, ref), n)
    print(f"  hmac.compare_digest of 8 bytes {'':17s} {cmp:5.2f} us")
    print(f"  trailer unpack_from {'':28s} {_cpu_us(lambda: trailer.unpack_from(dgram, 14), n):5.2f} us")
    a, rx = auth.PacketAuth(key, sender=0), auth.PacketAuth(key)
    sealed = [a.seal(body[:14]) for _ in range(n * 7)]
    it = iter(sealed)
    op = _cpu_us(lambda: rx.open(next(it), "A"), n)
    print(f"  PacketAuth.open (whole, in order) {'':14s} {op:5.2f} us")
    sealed = [a.seal(meas) for _ in range(n * 7)]
    it = iter(sealed)
    op = _cpu_us(lambda: decode_measurement(rx.open(next(it), "A")), n)
    print(f"  decode_measurement(open(datagram)) {'':13s} {op:5.2f} us")
    it = iter([a.seal(meas) for _ in range(n * 7)])
    op = _cpu_us(lambda: rx.open(next(it), "A", decode_measurement), n)
    print(f"  open(datagram, addr, decode_measurement) {'':7s} {op:5.2f} us")
    assert rx.dropped == 0 and rx.counts["ok"] == 3 * 7 * n   # every open timed accepted
    print(f"  PacketAuth.seal (whole) {'':24s} {_cpu_us(lambda: a.seal(body[:14]), n):5.2f} us")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    t0, c0 = time.perf_counter(), time.process_time()
    added = []
    for r in range(args.rounds):
        print(f"round {r + 1}:")
        added.append(tick_cost(args.ticks))
    a = np.array(added)      # rounds x (tick p50, tick p99, path p50, path p99)
    print(f"added by auth over {args.rounds} rounds [us]: whole tick p50 {a[:, 0].min():+.1f} .. "
          f"{a[:, 0].max():+.1f}, p99 {a[:, 1].min():+.1f} .. {a[:, 1].max():+.1f}; hil latency "
          f"path p50 {a[:, 2].min():+.1f} .. {a[:, 2].max():+.1f}, p99 {a[:, 3].min():+.1f} .. "
          f"{a[:, 3].max():+.1f} (target < 10 us)")
    print("one tag (19-byte body), thread CPU time:")
    constructions()
    print(f"bench: {time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU; "
          f"load average {os.getloadavg()[0]:.1f}")


def tick_cost(ticks: int) -> tuple[float, float, float, float]:
    """One interleaved round; prints and returns the added p50/p99 [us] of the whole tick and of
    the hil latency path."""
    from test_runtime import paper_gains

    from wncs_design.runtime import Controller, PersistencePredictor
    from wncs_design.runtime.auth import PacketAuth
    from wncs_design.runtime.packets import decode_measurement, encode_command, encode_measurement

    key = b"benchmark-key-0123456789"
    gs = paper_gains()
    res = {False: [], True: []}
    path = {False: [], True: []}    # without the opens: `wncs hil` checks datagrams on arrival
    ctrls = {a: Controller(gs, [PersistencePredictor(gs.h)] * 2, "C") for a in (False, True)}
    nodes = [PacketAuth(key, sender=i) for i in range(2)]
    rx, tx = PacketAuth(key), PacketAuth(key, sender=255)
    k = {False: 0, True: 0}
    block = 200
    for b in range(ticks // block):
        for auth in (False, True) if b % 2 == 0 else (True, False):
            c = ctrls[auth]
            for _ in range(block):
                kk = k[auth]
                raw = [encode_measurement(i, max(kk - 3, 0), 0.01, max(kk - 3, 0)) for i in (0, 1)]
                if auth:
                    raw = [nodes[i].seal(p) for i, p in enumerate(raw)]
                t0 = time.thread_time_ns()
                if auth:    # opened and decoded in one call, as wncs hil's controller does
                    arr = [a for a in (rx.open(d, i, decode_measurement) for i, d in enumerate(raw))
                           if a is not None]
                else:
                    arr = [decode_measurement(d) for d in raw]
                t1 = time.thread_time_ns()
                u = c.step(kk, arr, 0.0)
                cmd = encode_command(kk, float(u[0]))
                if auth:
                    cmd = tx.seal(cmd)
                t2 = time.thread_time_ns()
                res[auth].append(t2 - t0)
                path[auth].append(t2 - t1)
                c.prepare_next()
                k[auth] += 1
    q = {}
    for auth in (False, True):
        us = np.array(res[auth][1000:]) / 1e3
        q[auth] = np.percentile(us, [50, 99])
        print(f"  law C tick, auth {'on ' if auth else 'off'}: cpu p50 {q[auth][0]:6.1f} us"
              f"   p99 {q[auth][1]:6.1f} us   ({us.size} ticks)")
    d = q[True] - q[False]
    print(f"  added by auth (2 opens + 1 seal): p50 {d[0]:+5.1f} us, p99 {d[1]:+5.1f} us "
          f"(target < 10 us)")
    qp = {a: np.percentile(np.array(path[a][1000:]) / 1e3, [50, 99]) for a in (False, True)}
    dp = qp[True] - qp[False]
    print(f"  latency path as in wncs hil (datagrams opened on arrival; step + seal): off "
          f"p50/p99 {qp[False][0]:.1f}/{qp[False][1]:.1f} us, on {qp[True][0]:.1f}/{qp[True][1]:.1f}"
          f" us, added p50 {dp[0]:+5.1f} us, p99 {dp[1]:+5.1f} us")
    assert rx.counts["ok"] == 2 * k[True]
    return float(d[0]), float(d[1]), float(dp[0]), float(dp[1])


if __name__ == "__main__":
    main()

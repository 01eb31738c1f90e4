"""Authenticated packets (issue 17, item 2; library part): HMAC-SHA256 tag, per-sender
sequence numbers, bad tag / unknown node / replay / wrong address dropped and counted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from wncs_design.errors import DataError
from wncs_design.runtime.auth import SEQ_MOD, TAG_LEN, WINDOW, PacketAuth, load_key
from wncs_design.runtime.packets import decode_measurement, encode_measurement

KEY = b"0123456789abcdef-shared"


def test_round_trip_and_format():
    node, ctrl = PacketAuth(KEY, sender=1), PacketAuth(KEY, sender=255)
    p = encode_measurement(1, 5, 0.25, 6)
    d = node.seal(p)
    assert len(d) == len(p) + 5 + TAG_LEN
    assert ctrl.open(d, ("127.0.0.1", 1)) == p and ctrl.counts["ok"] == 1


def test_bad_tag_unknown_node_replay_and_address_dropped():
    node, ctrl = PacketAuth(KEY, sender=1), PacketAuth(KEY)
    d1, d2 = node.seal(b"a" * 14), node.seal(b"b" * 14)
    forged = PacketAuth(b"another key of 16+ bytes", sender=1).seal(b"c" * 14)
    flipped = bytearray(d1)
    flipped[3] ^= 1
    stranger = PacketAuth(KEY, sender=7).seal(b"d" * 14)
    assert ctrl.open(forged) is None and ctrl.open(bytes(flipped)) is None
    assert ctrl.open(b"short") is None
    assert ctrl.open(stranger) is None
    assert ctrl.open(d2, "A") == b"b" * 14
    assert ctrl.open(d2, "A") is None          # the same again: replay
    assert ctrl.open(d1, "A") == b"a" * 14     # reordered by the network: passes once
    assert ctrl.open(d1, "A") is None          # and only once
    assert ctrl.open(node.seal(b"e" * 14), "B") is None   # node 1 is bound to address A
    assert ctrl.counts == {"ok": 2, "bad_tag": 3, "unknown_node": 1, "replay": 2,
                           "wrong_address": 1}


def test_tag_is_hmac_sha256_and_window_bounds_replays():
    """The precomputed-state tag equals Python's hmac (short and long keys); a datagram older
    than the window is a replay even if never seen; sequence numbers wrap (serial arithmetic)."""
    import hmac

    for key in (KEY, bytes(range(100))):
        a = PacketAuth(key, sender=3)
        d = a.seal(b"payload")
        assert d[-TAG_LEN:] == hmac.new(key, d[:-TAG_LEN], "sha256").digest()[:TAG_LEN]
    node, ctrl = PacketAuth(KEY, sender=0), PacketAuth(KEY, n_nodes=1)
    old = node.seal(b"x")
    for _ in range(WINDOW):
        assert ctrl.open(node.seal(b"y")) is not None
    assert ctrl.open(old) is None and ctrl.counts["replay"] == 1
    wrap, rx = PacketAuth(KEY, sender=0, seq_start=SEQ_MOD - 2), PacketAuth(KEY, n_nodes=1)
    assert all(rx.open(wrap.seal(b"z")) is not None for _ in range(5))   # across 2^32


def test_spoofed_packet_does_not_reach_the_controller():
    """Without auth a spoofed packet with ts = k was accepted and read RTT 0."""
    from test_guards import Loop

    node, ctrl = PacketAuth(KEY, sender=1), PacketAuth(KEY)
    spoof = PacketAuth(b"attacker's guess, 16+", sender=1)

    def hostile(k):
        out = []
        for d in (node.seal(encode_measurement(1, k - 3, 0.0, k - 3)),
                  spoof.seal(encode_measurement(1, k, 0.2, k))):
            p = ctrl.open(d, "node1")
            if p is not None:
                out.append(decode_measurement(p))
        return out

    lp = Loop()
    for i in range(200):
        lp.tick(i, 0.0, extra=hostile(i) if i > 50 else ())
    assert ctrl.counts["bad_tag"] == 149 and ctrl.counts["ok"] == 149
    assert lp.c.rtt[1] == 3
    assert np.abs(np.array(lp.U)).max() < 1.0


def test_load_key(tmp_path, monkeypatch):
    p = tmp_path / "k"
    p.write_bytes(KEY + b"\n")
    assert load_key(key_file=str(p)) == KEY
    monkeypatch.setenv("WNCS_TEST_KEY", KEY.decode())
    assert load_key(key_env="WNCS_TEST_KEY") == KEY
    monkeypatch.setenv("WNCS_TEST_KEY", "short")
    with pytest.raises(DataError, match="too short"):
        load_key(key_env="WNCS_TEST_KEY")
    with pytest.raises(DataError):
        load_key(key_file=str(tmp_path / "missing"))


@given(st.binary(max_size=64))
def test_open_arbitrary_bytes_is_dropped_never_raises(data):
    ctrl = PacketAuth(KEY)
    assert ctrl.open(data, "A") is None and ctrl.dropped == 1


@given(st.integers(0, 26), st.integers(1, 255))
def test_every_altered_byte_of_a_sealed_datagram_is_a_bad_tag(i, x):
    d = bytearray(PacketAuth(KEY, sender=1).seal(encode_measurement(1, 5, 0.25, 6)))
    d[i] ^= x
    ctrl = PacketAuth(KEY)
    assert ctrl.open(bytes(d), "A") is None and ctrl.counts["bad_tag"] == 1


def test_seal_is_hmac_sha256_of_commands_and_polls():
    """``seal``: HMAC-SHA256 by ``hmac`` of packet | sender | seq, seq advancing mod 2^32."""
    import hmac

    from wncs_design.runtime.packets import encode_command, encode_poll

    a = PacketAuth(KEY, seq_start=SEQ_MOD - 2)
    for k in (5, 6, 2**32 + 7):
        for p in (encode_poll(k + 1), encode_command(k, 0.125 * k)):
            d = a.seal(p)
            assert d[:len(p)] == p and d[len(p)] == 255
            assert d[-TAG_LEN:] == hmac.new(KEY, d[:-TAG_LEN], "sha256").digest()[:TAG_LEN]
    assert a.seq == 4
    rx = PacketAuth(KEY, known=(255,))
    assert rx.open(a.seal(encode_command(9, 1.0))) == encode_command(9, 1.0)
    with pytest.raises(ValueError):
        PacketAuth(KEY, sender=256)


class _Reference:
    """``PacketAuth.open`` as first written (issue 17): the model the tests hold it to."""

    def __init__(self, key, known):
        import hmac

        self.key, self.known, self.hmac = key, frozenset(known), hmac
        self.newest, self.seen, self.addr = {}, {}, {}
        self.counts = dict.fromkeys(("ok", "bad_tag", "unknown_node", "replay", "wrong_address"), 0)

    def open(self, datagram, addr=None):
        import struct

        c, n = self.counts, len(datagram) - TAG_LEN
        if n < 5:
            c["bad_tag"] += 1
            return None
        body = datagram[:n]
        tag = self.hmac.new(self.key, body, "sha256").digest()[:TAG_LEN]
        if not self.hmac.compare_digest(tag, datagram[n:]):
            c["bad_tag"] += 1
            return None
        node, seq = struct.unpack_from("<BI", body, n - 5)
        if node not in self.known:
            c["unknown_node"] += 1
            return None
        last = self.newest.get(node)
        ahead = 1 if last is None else (seq - last) % SEQ_MOD
        fresh = 0 < ahead < SEQ_MOD // 2
        if not fresh:
            behind = SEQ_MOD - ahead
            if behind >= WINDOW or self.seen[node] >> behind & 1:
                c["replay"] += 1
                return None
        if addr is not None and self.addr.setdefault(node, addr) != addr:
            c["wrong_address"] += 1
            return None
        if fresh:
            self.newest[node] = seq
            self.seen[node] = ((self.seen.get(node, 0) << ahead) | 1) & ((1 << WINDOW) - 1)
        else:
            self.seen[node] |= 1 << behind
        c["ok"] += 1
        return body[:n - 5]


def _decoded(f, *args):
    try:
        return f(*args)
    except DataError:
        return "DataError"


@given(st.lists(st.tuples(st.sampled_from([0, 1, 0, 1, 2]), st.integers(0, 200), st.integers(0, 7),
                          st.sampled_from(["A", "A", "B", None]), st.integers(0, 9)),
                min_size=20, max_size=80),
       st.integers(0, SEQ_MOD - 1))
@example([(0, 0, 0, "A", 4), (0, 0, 1, "A", 0), (0, 0, 2, "A", 5), (0, 0, 0, "B", 9),
          (1, 160, 6, None, 4), (1, 0, 0, "B", 0), (1, 0, 0, "B", 5)], SEQ_MOD - 1)
def test_open_and_its_decode_path_match_the_reference(ops, seq0):
    """Random traffic (senders 0-2 of which 0 and 1 are known, sequence numbers that jump ahead,
    datagrams delivered late (reordered) and again (replayed), a wrong key, two addresses,
    measurement and other packets, across 2^32): ``open``, ``open(.., decode_measurement)`` and
    the reference model give the same packets (decoded as ``decode_measurement`` would), drops,
    counts and window state."""
    from wncs_design.runtime.packets import encode_command

    tx = {i: PacketAuth(KEY, sender=i, seq_start=seq0) for i in range(3)}
    forger = PacketAuth(b"another key of 16+ bytes", sender=0)
    plain, fused, ref = (PacketAuth(KEY, known=(0, 1)), PacketAuth(KEY, known=(0, 1)),
                         _Reference(KEY, (0, 1)))
    sent: list[bytes] = []
    held: list[bytes] = []
    for node, jump, kind, addr, replay in ops:
        if replay > 6 and sent:                        # an old datagram again
            d = sent[-min((replay - 6) * 5, len(sent))]
        elif replay > 4 and held:                      # one held back: reordered, late
            d = held.pop(0)
        else:
            tx[node].seq = (tx[node].seq + jump * (jump > 150)) % SEQ_MOD   # some lost
            p = (encode_measurement(node, jump, 0.5 * jump, None if kind == 1 else jump)
                 if kind < 6 else encode_command(jump, 0.25))
            d = forger.seal(p) if kind == 7 else tx[node].seal(p)
            sent.append(d)
            if replay == 4:
                held.append(d)
                continue
        r = ref.open(d, addr)
        assert plain.open(d, addr) == r
        want = None if r is None else _decoded(decode_measurement, r)
        assert _decoded(fused.open, d, addr, decode_measurement) == want
    for a in (plain, fused):
        assert (a.counts, a.newest, a.seen, a.addr) == (ref.counts, ref.newest, ref.seen, ref.addr)


def test_open_with_decode_takes_multi_row_and_counts_malformed_as_authentic():
    """``open(.., decode)`` with ``wncs hil``'s decoder: a 2-row measurement datagram decoded by
    it; one row by the fused unpacking (the same Arrival); a non-measurement packet raises the
    decoder's DataError but is authentic (counted ok, its sequence number used)."""
    from wncs_design.runtime.packets import encode_command
    from wncs_design.sim.hil_nodes import decode_measurement as hil_decode
    from wncs_design.sim.hil_nodes import encode_measurement as hil_encode

    node, rx = PacketAuth(KEY, sender=1), PacketAuth(KEY)
    two = hil_encode(1, 7, [0.5, -0.25], 8)
    a = rx.open(node.seal(two), "A", hil_decode)
    assert a == hil_decode(two) and a.value == [0.5, -0.25]
    one = encode_measurement(1, 9, 0.125)
    assert rx.open(node.seal(one), "A", hil_decode) == decode_measurement(one)
    d = node.seal(encode_command(3, 1.0))
    with pytest.raises(DataError):
        rx.open(d, "A", hil_decode)
    assert rx.open(d, "A", hil_decode) is None          # replayed: dropped before decoding
    assert rx.counts == {"ok": 3, "bad_tag": 0, "unknown_node": 0, "replay": 1,
                         "wrong_address": 0}

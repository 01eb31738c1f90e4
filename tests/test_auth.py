"""Authenticated packets (issue 17, item 2; library part): HMAC-SHA256 tag, per-sender
sequence numbers, bad tag / unknown node / replay / wrong address dropped and counted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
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


def test_prepared_seal_is_the_same_datagram():
    """``prepare(head)`` before the tick, then ``seal``: the datagram (tag included) equals the
    one sealed in full, and HMAC-SHA256 by ``hmac``; a packet without that head is sealed in full
    and the prepared state waits for the one with it."""
    import hmac

    from wncs_design.runtime.packets import encode_command, encode_poll

    a, b = PacketAuth(KEY, seq_start=40), PacketAuth(KEY, seq_start=40)
    for k in (5, 6, 2**32 + 7):
        cmd = encode_command(k, 0.125 * k)
        a.prepare(cmd[:5])
        poll = encode_poll(k + 1)
        assert a.seal(poll) == b.seal(poll)            # another head: sealed in full
        d = a.seal(cmd)
        assert d == b.seal(cmd)
        assert d[-TAG_LEN:] == hmac.new(KEY, d[:-TAG_LEN], "sha256").digest()[:TAG_LEN]
        assert a._pre is None
    rx = PacketAuth(KEY, known=(255,))
    assert rx.open(a.seal(encode_command(9, 1.0))) == encode_command(9, 1.0)
    with pytest.raises(ValueError):
        PacketAuth(KEY, sender=256)

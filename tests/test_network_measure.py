"""Wire format and the leader/follower measurement: malformed, truncated, duplicated and
reordered packets are counted and never stop it (loopback 127.0.0.1 only)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from wncs_design.network.measure import Follower, Leader, parse_addr
from wncs_design.network.packets import (
    REP_LEN,
    REQ_LEN,
    PacketError,
    decode_reply,
    decode_request,
    encode_reply,
    encode_request,
    us_diff,
)

pytestmark = pytest.mark.network
LO = "127.0.0.1"


def test_packet_round_trip_and_lengths():
    req = encode_request(7, 123456)
    assert len(req) == REQ_LEN == 24
    r = decode_request(req)
    assert (r.counter, r.t_us) == (7, 123456)
    rep = encode_reply(req, 3, 2**32 + 5)  # follower clock wraps mod 2^32
    assert len(rep) == REP_LEN == 24 and rep[:12] == req[:12]
    d = decode_reply(rep)
    assert (d.counter, d.t_leader_us, d.f_counter, d.f_recv_us) == (7, 123456, 3, 5)
    assert us_diff(5, 2**32 - 10) == 15 and us_diff(2**32 - 10, 5) == -15


@pytest.mark.parametrize("mangle, reason", [
    (lambda b: b[:11], "length"),
    (lambda b: b + b"\0", "length"),
    (lambda b: bytes([b[0] ^ 1]) + b[1:], "checksum"),
    (lambda b: b[:5] + bytes([b[5] ^ 0x80]) + b[6:], "checksum"),
])
def test_malformed_requests_detected(mangle, reason):
    with pytest.raises(PacketError) as e:
        decode_request(mangle(encode_request(1, 2)))
    assert e.value.reason == reason


def test_wrong_magic_detected_even_with_valid_checksum():
    import struct
    import zlib

    body = struct.pack(">HII", 0x1234, 1, 2)
    with pytest.raises(PacketError) as e:
        decode_request(body + struct.pack(">H", zlib.crc32(body) & 0xFFFF) + bytes(12))
    assert e.value.reason == "magic"
    rep = bytearray(encode_reply(encode_request(1, 2), 0, 0))
    rep[20] ^= 0xFF  # a bit of the follower's time: checksum
    with pytest.raises(PacketError):
        decode_reply(bytes(rep))


def test_parse_addr():
    assert parse_addr("127.0.0.1:9000") == ("127.0.0.1", 9000)
    for bad in ("nohost", ":80", "h:x", "h:70000"):
        with pytest.raises(Exception, match="HOST:PORT|port"):
            parse_addr(bad)


def test_follower_counts_bad_packets_and_keeps_answering():
    f = Follower((LO, 0), idle_s=None, duration_s=10)
    th = threading.Thread(target=f.run, daemon=True)
    th.start()
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.bind((LO, 0))
    c.settimeout(2.0)
    good = [encode_request(k, 1000 + k) for k in range(4)]
    sends = [good[0], good[0], good[2], good[1],  # duplicate of 0, 1 after 2 (reordered)
             good[3][:7], b"", b"\xff" * 24,  # truncated, empty, garbage (magic/checksum)
             good[3]]
    for s in sends:
        c.sendto(s, f.addr)
        time.sleep(0.002)
    replies = []
    for _ in range(5):
        replies.append(decode_reply(c.recv(64)))
    f.stop()
    th.join(2)
    c.close()
    assert [r.counter for r in replies] == [0, 0, 2, 1, 3]
    assert [r.f_counter for r in replies] == [0, 1, 2, 3, 4]
    k = f.counters
    assert (k.received, k.valid, k.malformed, k.duplicate, k.reordered) == (8, 5, 3, 1, 1)
    assert k.malformed_by_reason == {"length": 2, "checksum": 1}


def _fake_follower(sock: socket.socket, stop: threading.Event) -> None:
    """Answers like a follower, with faults: every 10th packet k%10==3 is held back and sent
    after k+1 (reordering), k%10==5 answered twice (duplicate), k%10==7 preceded by a truncated
    and a corrupted reply, k == 50 followed by a reply for a counter never sent."""
    held = None
    n = 0
    sock.settimeout(0.05)
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(64)
        except TimeoutError:
            continue
        req = decode_request(data)
        rep = encode_reply(data, n, 0)
        n += 1
        k = req.counter
        if k % 10 == 3:
            held = rep
            continue
        if k % 10 == 7:
            sock.sendto(rep[:13], addr)
            sock.sendto(rep[:23] + bytes([rep[23] ^ 1]), addr)
        sock.sendto(rep, addr)
        if held is not None:
            sock.sendto(held, addr)
            held = None
        if k % 10 == 5:
            sock.sendto(rep, addr)
        if k == 50:
            sock.sendto(encode_reply(encode_request(999_999, 0), n, 0), addr)


def test_leader_counts_faulty_replies_and_finishes():
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind((LO, 0))
    stop = threading.Event()
    th = threading.Thread(target=_fake_follower, args=(srv, stop), daemon=True)
    th.start()
    ld = Leader(srv.getsockname(), h=0.002, count=100, bind=(LO, 0), drain_s=0.5)
    tr = ld.run()
    stop.set()
    th.join(2)
    srv.close()
    k = tr.meta["counters"]
    assert k["sent"] == 100
    assert np.isfinite(tr.rtt_ms).all()  # every packet answered once, in spite of the faults
    assert k["reordered"] == 10 and k["duplicate"] == 10 and k["unknown"] == 1
    assert k["malformed"] == 20 and k["malformed_by_reason"] == {"length": 10, "checksum": 10}
    assert tr.aux["tau1_ms"].shape == (100,) and np.isfinite(tr.aux["held_rtt_ms"][5:]).all()


def test_held_rtt_is_section_2a_hold_rule():
    # per receive interval: the freshest reply received in it, else the preceding interval's
    ld = Leader((LO, 9), h=0.005, count=6, bind=(LO, 0))
    ld.sock.close()
    ld.rtt_ms[:] = [12.0, 7.0, np.nan, 30.0, 6.0, np.nan]
    ld.recv_slot[:] = [2, 1, -1, 6, 4, -1]  # packet 3 arrives after the end
    np.testing.assert_array_equal(ld.held_rtt(), [np.nan, 7.0, 12.0, 12.0, 6.0, 6.0])


def test_leader_with_no_follower_finishes_with_all_lost():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LO, 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    tr = Leader((LO, port), h=0.001, count=20, bind=(LO, 0), drain_s=0.1).run()
    assert np.isnan(tr.rtt_ms).all() and tr.meta["lost"] == 20
    assert tr.meta["counters"]["sent"] == 20

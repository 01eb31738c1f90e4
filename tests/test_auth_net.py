"""Authenticated packets on real loopback UDP (issue 17, item 2): the follower of `wncs measure`,
the relay and `wncs hil` drop and count forged, replayed, wrong-key, unknown-node and
wrong-address datagrams; a keyed run is unchanged otherwise (no drops, the loop stable)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from wncs_design.network.measure import Follower, Leader
from wncs_design.network.packets import REQ_LEN, decode_reply, encode_request
from wncs_design.network.relay import Relay
from wncs_design.runtime.auth import CONTROLLER, TAG_LEN, PacketAuth

KEY = b"a shared key for the tests, 16+"
pytestmark = pytest.mark.network


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def _replies(s: socket.socket) -> list[bytes]:
    out = []
    s.settimeout(0.3)
    try:
        while True:
            out.append(s.recv(256))
    except TimeoutError:
        return out


def _serve(server, seconds: float) -> threading.Thread:
    server.duration_s = seconds
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    return t


def test_follower_drops_forged_replayed_wrong_key_unknown_and_wrong_address():
    f = Follower(auth=PacketAuth(KEY, sender=0, known=(CONTROLLER,)), idle_s=None)
    th = _serve(f, 3.0)
    a, b = _sock(), _sock()
    leader = PacketAuth(KEY, sender=CONTROLLER, known=(0,))
    good = leader.seal(encode_request(1, 100))
    forged = bytearray(leader.seal(encode_request(2, 200)))
    forged[3] ^= 1                                                   # altered payload
    wrong_key = PacketAuth(b"not the shared key at all", sender=CONTROLLER).seal(
        encode_request(3, 300))
    stranger = PacketAuth(KEY, sender=9).seal(encode_request(4, 400))   # valid tag, no such node
    for d in (good, good, bytes(forged), wrong_key, stranger):       # good twice: a replay
        a.sendto(d, f.addr)
    b.sendto(leader.seal(encode_request(5, 500)), f.addr)           # the leader's id, another address
    got_a, got_b = _replies(a), _replies(b)
    f.stop()
    th.join(5)
    assert f.counters.auth.counts == {"ok": 1, "bad_tag": 2, "unknown_node": 1, "replay": 1,
                                      "wrong_address": 1}
    assert len(got_a) == 1 and not got_b and f.counters.sent == 1 and f.counters.valid == 1
    rep = leader.open(got_a[0], f.addr)                              # the reply is sealed too
    assert rep is not None and len(got_a[0]) == REQ_LEN + 5 + TAG_LEN
    assert decode_reply(rep).counter == 1
    assert f.counters.as_dict()["auth"]["bad_tag"] == 2


@pytest.mark.parametrize("follower_key", [KEY, b"the follower has another key!"])
def test_leader_and_follower_with_key(follower_key):
    f = Follower(auth=PacketAuth(follower_key, sender=0, known=(CONTROLLER,)), idle_s=None)
    th = _serve(f, 4.0)
    ld = Leader(f.addr, h=0.005, count=60, drain_s=0.5,
                auth=PacketAuth(KEY, sender=CONTROLLER, known=(0,)))
    tr = ld.run()
    f.stop()
    th.join(5)
    got = np.isfinite(tr.rtt_ms[:, 0]).sum()
    if follower_key == KEY:
        assert got >= 55 and tr.meta["counters"]["auth"]["ok"] == got   # a loaded host may lose a few
        assert f.counters.auth.dropped == 0 and ld.counters.auth.dropped == 0
    else:                                   # wrong key: every request dropped, nothing answered
        assert got == 0 and f.counters.auth.counts["bad_tag"] == 60 and f.counters.sent == 0


def test_relay_checks_tags_and_forwards_authentic_datagrams():
    up = _sock()
    r = Relay(("127.0.0.1", 0), up.getsockname(), np.zeros(4), index="count",
              auth=PacketAuth(KEY, known=tuple(range(256))))
    th = _serve(r, 3.0)
    c = _sock()
    node = PacketAuth(KEY, sender=0)
    good = node.seal(b"Y" * 14)
    c.sendto(good, r.addr)
    c.sendto(good, r.addr)                                          # replay
    c.sendto(PacketAuth(b"an attacker's own key, 16+", sender=0).seal(b"Y" * 14), r.addr)
    got = _replies(up)
    time.sleep(0.05)
    r.stop()
    th.join(5)
    assert got == [good]                                            # forwarded unchanged
    assert r.stats.as_dict()["auth"] == {"ok": 1, "bad_tag": 1, "unknown_node": 0,
                                         "replay": 1, "wrong_address": 0}

"""Bounded everything (issue 17, item 4): receive limits, capped relay state, a sliding window of
seen counters, loopback binds by default, replies only to the configured peer, no reply larger
than its request, readers that check sizes before reading, durable atomic writes, clean errors."""

from __future__ import annotations

import os
import socket

import h5py
import numpy as np
import pytest

from wncs_design.errors import DataError

LO = "127.0.0.1"


def _sock():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LO, 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return s


# ------------------------------------------------------------------ UDP
def test_drain_reads_at_most_limit_per_call():
    from wncs_design.network._udp import DRAIN_LIMIT, drain

    rx, tx = _sock(), _sock()
    for i in range(300):
        tx.sendto(b"%d" % i, rx.getsockname())
    got = []
    assert drain(rx, lambda d, _a, _t: got.append(d), limit=100) == 100
    assert drain(rx, lambda d, _a, _t: got.append(d), limit=100) == 100
    assert drain(rx, lambda d, _a, _t: got.append(d)) == 100    # the rest, < DRAIN_LIMIT
    assert got == [b"%d" % i for i in range(300)] and DRAIN_LIMIT <= 1024
    rx.close()
    tx.close()


def _relay(**kw):
    from wncs_design.network.relay import Relay

    return Relay((LO, 0), (LO, 9), np.array([1e6]), **kw)   # 1000 s delay: all pending


def test_relay_heap_and_log_capped():
    r = _relay(max_pending=100, keep_log=True, max_log=50)
    for _i in range(1000):
        r._forward(b"x", (LO, 5555), 0)
    assert len(r._heap) == 100 and r.stats.overflow == 900
    r.close()
    from wncs_design.network.relay import Relay

    r = Relay((LO, 0), (LO, 9), np.array([np.nan]), keep_log=True, max_log=50)
    for _i in range(1000):
        r._forward(b"x", (LO, 5555), 0)
    assert r.stats.dropped == 1000 and len(r.stats.log) == 50 and r.stats.log_dropped == 950
    assert {"overflow", "log_dropped", "foreign"} <= set(r.stats.as_dict())
    r.close()


def test_relay_binds_its_first_client_and_checks_the_whole_upstream_address():
    r = _relay()
    r._forward(b"a", (LO, 5555), 0)
    r._forward(b"b", (LO, 6666), 0)            # another sender: not made the client
    assert len(r._heap) == 1 and r._client == (LO, 5555) and r.stats.foreign == 1
    r._reverse(b"c", ("127.0.0.2", 9), 0)      # the upstream's port on another host
    r._reverse(b"d", (LO, 9), 0)
    assert len(r._heap) == 2 and r.stats.foreign == 2
    r.close()
    r = _relay(client=(LO, 7777))
    r._forward(b"a", (LO, 5555), 0)
    assert not r._heap and r.stats.foreign == 1
    r.close()


def test_follower_remembers_a_sliding_window_of_counters():
    from wncs_design.network.measure import Follower
    from wncs_design.network.packets import encode_request

    f = Follower((LO, 0), idle_s=None)
    peer = _sock()
    for k in range(3 * f.window):
        f.handle(encode_request(k, 0), peer.getsockname(), 0)
    assert len(f._seen) <= f.window
    f.handle(encode_request(3 * f.window - 2, 0), peer.getsockname(), 0)   # recent: duplicate
    assert f.counters.duplicate == 1
    f.close()
    peer.close()


def test_follower_reply_is_no_larger_than_the_request():
    from wncs_design.network.measure import Follower
    from wncs_design.network.packets import REQ_LEN, PacketError, decode_reply, decode_request, encode_request

    f = Follower((LO, 0), idle_s=None)
    peer = _sock()
    req = encode_request(1, 2)
    f.handle(req, peer.getsockname(), 0)
    import select

    select.select([peer], [], [], 2.0)
    rep = peer.recv(64)
    assert len(rep) <= len(req) == REQ_LEN and decode_reply(rep).counter == 1
    with pytest.raises(PacketError):
        decode_request(req[:12])              # an unpadded request would amplify: refused
    f.close()
    peer.close()


def test_leader_takes_replies_only_from_its_peer():
    import time

    from wncs_design.network.measure import Follower, Leader
    from wncs_design.network.packets import encode_reply, encode_request

    ld = Leader((LO, 9), h=0.005, count=4, bind=(LO, 0))
    ld.send_ns[0] = time.time_ns()
    rep = encode_reply(encode_request(0, 0), 0, 0)
    ld._on_datagram(rep, ("127.0.0.2", 9), time.time_ns())
    assert ld.counters.foreign == 1 and np.isnan(ld.rtt_ms[0])
    ld._on_datagram(rep, (LO, 9), time.time_ns())
    assert np.isfinite(ld.rtt_ms[0])
    ld.sock.close()
    assert Follower.__init__.__defaults__[0] == (LO, 0)


def _wncs(capsys, *args):
    from wncs_cli.main import main

    with pytest.raises(SystemExit) as e:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return e.value.code, out.out + out.err


def test_listening_commands_bind_loopback_unless_opened(capsys):
    code, out = _wncs(capsys, "measure", "follower", "--listen", "0.0.0.0:0", "--duration", 0.05)
    assert code == 2 and "--open" in out
    code, out = _wncs(capsys, "measure", "follower", "--listen", "0", "--duration", 0.05)
    assert code == 0 and "listening on 127.0.0.1:" in out, out
    code, out = _wncs(capsys, "measure", "follower", "--listen", "0.0.0.0:0", "--open",
                      "--duration", 0.05)
    assert code == 0, out
    code, out = _wncs(capsys, "net", "relay", "--listen", "0.0.0.0:0", "--upstream",
                      "127.0.0.1:9", "--netspec", "x.yaml")
    assert code == 2 and "--open" in out
    code, out = _wncs(capsys, "measure", "leader", "--peer", "10.1.2.3:9", "--count", 1)
    assert code == 2 and "--open" in out


# ------------------------------------------------------------------ readers
def _gains(tmp_path, **kw):
    from test_runtime import paper_gains

    from wncs_design.formats.gainfile import write_gains

    return write_gains(tmp_path / "g.h5", paper_gains().replace(**kw))


def test_read_gains_checks_shapes_before_reading(tmp_path):
    from wncs_design.formats.gainfile import read_gains

    p = _gains(tmp_path)
    with h5py.File(p, "a") as f:
        del f["K"]
        f.create_dataset("K", shape=(200_000, 200_000), dtype="f8")   # 320 GB if read
    with pytest.raises(DataError, match="K"):
        read_gains(p)
    p = _gains(tmp_path)
    with h5py.File(p, "a") as f:
        f["certificate"].create_dataset("big", shape=(200_000, 200_000), dtype="f8")
    with pytest.raises(DataError, match="certificate"):
        read_gains(p)


@pytest.mark.parametrize("key, value", [("L", 33_554_429.0), ("d_M", 10_001), ("L", float("inf")),
                                        ("d_m", 1e300)])
def test_read_gains_bounds_the_delays_the_runtime_sizes_its_tables_by(tmp_path, key, value):
    """A fuzzed gain file with L = 33,554,429 (an integral float) passed the reader, and a
    Controller built on it filled 3.4e7 matrix powers (tens of GB, killed by the OOM killer);
    inf gave an OverflowError. Now a located DataError with the allowed range."""
    from wncs_design.formats.gainfile import read_gains

    p = _gains(tmp_path)
    with h5py.File(p, "a") as f:
        f.attrs[key] = value
    with pytest.raises(DataError, match=f"{key}: .*0..10000"):
        read_gains(p)


def test_controller_refuses_a_prediction_table_beyond_its_limit():
    from test_runtime import paper_gains

    from wncs_design.runtime.controller import MAX_TABLE_ELEMENTS, Controller

    gs = paper_gains()
    n = gs.Ad.shape[0]
    with pytest.raises(ValueError, match="limit"):
        Controller(gs, (), "A", horizon_max=MAX_TABLE_ELEMENTS // (n * n), buffer=4 * 10**7)
    assert Controller(gs, (), "A", horizon_max=10_000, buffer=20_000).Apow.shape == (10_001, n, n)


def test_read_facts_refuses_deep_nesting(tmp_path):
    from wncs_design.formats.gainfile import read_gains

    p = _gains(tmp_path)
    with h5py.File(p, "a") as f:
        g = f["tuning"]
        for _i in range(60):
            g = g.create_group("g")
    with pytest.raises(DataError, match="deep"):
        read_gains(p)


def test_unknown_certificate_criterion_is_a_clean_error(tmp_path, capsys):
    p = _gains(tmp_path, certificate={"criterion": "bogus", "certified": True})
    code, out = _wncs(capsys, "check", p)
    assert code == 2, out
    assert "certificate.criterion" in out and "jensen" in out and "Traceback" not in out


def test_resample_refuses_a_grid_above_the_cap():
    from wncs_design._util.limits import MAX_SAMPLES
    from wncs_design.network.traces import Trace, resample_rtt_sequence, resample_trace

    tr = Trace(np.array([0.0, 1e9]), np.array([[1.0], [2.0]]), ["rtt1"], None, {})
    with pytest.raises(DataError, match="samples"):
        resample_trace(tr, 0.005)
    with pytest.raises(DataError, match="samples"):
        resample_rtt_sequence(np.array([1.0, 1e12]), 0.005)
    assert MAX_SAMPLES >= 10_000_000


def test_h5_trace_and_log_readers_check_sizes_before_reading(tmp_path):
    from wncs_design.formats.iolog import read_log
    from wncs_design.network.traces import SCHEMA, read_trace

    p = tmp_path / "t.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = SCHEMA
        f.attrs["names"] = '["rtt1"]'
        f.create_dataset("t", shape=(10**11,), dtype="f8")
        f.create_dataset("rtt_ms", shape=(10**11, 1), dtype="f8")
    with pytest.raises(DataError, match="samples"):
        read_trace(p)
    p = tmp_path / "l.h5"
    with h5py.File(p, "w") as f:
        for k in ("t", "u", "theta"):
            f.create_dataset(k, shape=(10**11,), dtype="f8")
    with pytest.raises(DataError, match="samples"):
        read_log(p)


# ------------------------------------------------------------------ atomic writes
def test_atomic_write_is_durable_and_leaves_the_umask_alone(tmp_path, monkeypatch):
    from wncs_design._util import atomic

    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(os.path.realpath(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    def no_umask(*_a):
        raise AssertionError("os.umask changes the process-wide mask")

    old = os.umask(0o027)
    os.umask(old)
    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "umask", no_umask)
    target = tmp_path / "out.txt"
    atomic.write_text(target, "x")
    assert target.read_text() == "x"
    assert str(tmp_path) in synced and any(s.startswith(str(tmp_path / ".out.txt.")) for s in synced)
    assert (target.stat().st_mode & 0o777) == 0o666 & ~old


# ------------------------------------------------------------------ hil
def test_hil_sensor2_survives_a_malformed_packet():
    from wncs_design.runtime import packets
    from wncs_design.sim.hil import Sensor2State

    st = Sensor2State()
    for data in (b"Y\x00", b"P", b"Yxxxxxxxxxxxxx" * 3, b"", b"\xff" * 14):
        st.on_datagram(data, (LO, 1))
    st.on_datagram(packets.encode_measurement(9, 0, 0.25, 7), (LO, 1))
    st.on_datagram(packets.encode_poll(3), (LO, 2))
    assert st.malformed == 5 and st.alpha == 0.25 and st.a_tick == 7 and st.poll_ts == 3
    assert st.relay_addr == (LO, 2)

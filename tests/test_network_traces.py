"""Trace files, validation, and the eq. (2)-(3) delays in samples (wncs_design.network.traces)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_WIFI, WIFI_SEQUENCES

from wncs_design.errors import DataError
from wncs_design.network.traces import (
    Trace,
    quantize,
    read_rtt_sequence,
    read_trace,
    resample_rtt_sequence,
    to_samples,
    write_trace,
)

H = 0.005


def _trace(rtt, indexing="send"):
    r = np.asarray(rtt, float)
    return Trace(H * np.arange(r.shape[0]), r, [f"rtt{i + 1}" for i in range(r.shape[1])], H,
                 {"indexing": indexing})


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(0)
    r = rng.uniform(1, 200, size=(500, 2))
    r[rng.random(r.shape) < 0.05] = np.nan
    tr = _trace(r)
    tr.meta["seed"] = 3
    tr.aux["tau1_ms"] = rng.uniform(0, 5, 500)
    p = tmp_path / f"x{suffix}"
    write_trace(p, tr)
    back = read_trace(p)
    assert back.names == ["rtt1", "rtt2"] and back.h == H and back.meta["seed"] == 3
    assert back.indexing == "send"
    # CSV keeps 6 significant digits of the RTT: 1e-5 relative is the format's precision
    np.testing.assert_allclose(back.rtt_ms, r, rtol=1e-5, equal_nan=True)
    np.testing.assert_allclose(back.aux["tau1_ms"], tr.aux["tau1_ms"], rtol=1e-5)
    np.testing.assert_allclose(back.t, tr.t, atol=1e-9)


def test_plain_csv_infers_h(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t,rtt1,rtt2\n0.000,10,7\n0.005,,7.5\n0.010,12,nan\n")
    tr = read_trace(p)
    assert tr.h == pytest.approx(H) and np.isnan(tr.rtt_ms[1, 0]) and np.isnan(tr.rtt_ms[2, 1])


@pytest.mark.parametrize("text, where", [
    ("time,rtt1\n0,1\n", ":1: header:"),
    ("t,rtt1\n0,1\n0.005,abc\n", ":3: rtt1: 'abc' is not a number"),
    ("t,rtt1\n0,1\n0.005,2\n0.005,3\n", ":4: t: time 0.005 does not increase"),
    ("t,rtt1\n0,1\n0.005,-2\n", ":3: rtt1: negative RTT"),
    ("t,rtt1\n0,1\n0.005,2,3\n", ":3: 3 fields, expected 2"),
    ("# h=0.005\nt,rtt1\n0,1\n0.007,2\n", ":4: t: time 0.007 is not on the h = 0.005 s clock"),
])
def test_bad_csv_names_file_line_field(tmp_path, text, where):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DataError) as e:
        read_trace(p)
    assert str(p) in str(e.value) and where in str(e.value)


def test_bad_h5(tmp_path):
    import h5py

    p = tmp_path / "bad.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = "other/1"
    with pytest.raises(DataError, match="schema"):
        read_trace(p)
    with pytest.raises(DataError, match="no such file"):
        read_trace(tmp_path / "missing.csv")


def test_quantise_is_ceil():
    # eq. (2): first control instant at or after arrival; exact multiples stay put
    np.testing.assert_array_equal(quantize(np.array([0.0, 4.9, 5.0, 5.01, 10.0, 11.0]), H),
                                  [0, 1, 1, 2, 2, 3])


def test_to_samples_send_indexed_by_hand():
    # packets: d = 3, 3, 30, lost, 4, 3, 3, ... (samples). Arrivals: k=3 (pkt0), 4 (pkt1),
    # 32 (pkt2), 8 (pkt4 d=4 and pkt5 d=3). Before k=3 the link is in steady state with d=3.
    r = np.full((40, 1), 11.0)  # 11 ms -> 3 samples
    r[2, 0], r[3, 0], r[4, 0] = 150.0, np.nan, 20.0
    d = to_samples(_trace(r))[:, 0]
    np.testing.assert_array_equal(d[:12], [3, 3, 3, 3, 3, 4, 5, 6, 3, 3, 3, 3])
    # a late packet (pkt2, d=30, arriving at 32) is older than what the controller holds
    assert d[32] == 3


def test_to_samples_ramp_during_congestion():
    # a step from 3 to 30 samples is seen as the ramp 3, 4, ..., 30 (hold rule, eq. (3))
    r = np.concatenate([np.full(50, 11.0), np.full(100, 148.0)])[:, None]
    d = to_samples(_trace(r))[:, 0]
    # packets 0..49 arrive by k = 52; packet 50 (d = 30) arrives at k = 80
    np.testing.assert_array_equal(d[50:53], [3, 3, 3])
    np.testing.assert_array_equal(d[53:80], np.arange(4, 31))
    assert np.all(d[80:] == 30)


def test_to_samples_receive_indexed_is_eq3_literally():
    r = np.array([[7.0], [np.nan], [np.nan], [12.0], [np.nan]])
    np.testing.assert_array_equal(to_samples(_trace(r, "receive"))[:, 0], [2, 3, 4, 3, 4])
    with pytest.raises(DataError, match="h = 0.01"):
        to_samples(_trace(r), 0.01)


def test_resample_rtt_sequence_by_hand():
    # round trips back to back complete at 4, 6, 20, 23, 24 ms, i.e. 0, 2, 16, 19, 20 ms after
    # the first; the clock samples 0, 5, 10, 15, 20 ms hold the last completed one
    x = np.array([4.0, 2.0, 14.0, 3.0, 1.0])
    tr = resample_rtt_sequence(x, H)
    np.testing.assert_array_equal(tr.rtt_ms[:, 0], [4.0, 2.0, 2.0, 2.0, 1.0])
    assert tr.indexing == "receive" and tr.h == H


def test_read_rtt_sequence_errors(tmp_path):
    p = tmp_path / "seq.csv"
    p.write_text("1.5\n2.5\nx\n")
    with pytest.raises(DataError, match=r"seq.csv:3: 'x' is not a number"):
        read_rtt_sequence(p)


@pytest.mark.skipif(not SHARED_WIFI.exists(), reason=f"shared real WiFi trace {SHARED_WIFI} is absent: "
                    "its published facts not checked")
def test_real_wifi_sequence_facts():
    x = read_rtt_sequence(SHARED_WIFI)
    assert x.size == 8958  # data README: 8,958 round trips
    assert np.median(x) == pytest.approx(4.6, abs=0.1)  # README: median about 4.6 ms


@pytest.mark.parametrize("path", WIFI_SEQUENCES)
def test_wifi_sequence_on_5ms_clock(path):
    x = read_rtt_sequence(path)
    tr = resample_rtt_sequence(x, H)
    # the clock covers the sum of all round trips
    assert tr.t[-1] == pytest.approx((x.sum() - x[0]) / 1000.0, abs=H)
    d = to_samples(tr)[:, 0]
    assert np.bincount(d).argmax() == 1  # ~4.6 ms RTT is one 5 ms sample
    assert d.max() >= 100  # "a few [spikes] of seconds"


def test_complex_trace_dataset_is_refused(tmp_path):
    import h5py

    p = tmp_path / "t.h5"
    write_trace(p, Trace(np.arange(4) * H, np.full((4, 1), 5.0), ["rtt1"], H, {}))
    with h5py.File(p, "a") as f:
        r = f["rtt_ms"][()]
        del f["rtt_ms"]
        f["rtt_ms"] = r + 1j
    with pytest.raises(DataError, match=r"rtt_ms.*expected real numbers"):
        read_trace(p)

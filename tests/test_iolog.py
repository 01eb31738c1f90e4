"""I/O logs for identification (wncs_design.formats.iolog): formats, validation errors, resampling."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from wncs_design.errors import DataError
from wncs_design.formats.iolog import read_log, write_log_csv, write_log_h5

H = 0.005


def _arrays(n=200):
    t = np.arange(n) * H
    u = np.where((np.arange(n) // 20) % 2 == 0, 0.2, -0.2)
    theta = np.sin(t * 3.0)
    return t, u, theta


def _csv(path, rows, header="t,u,theta", comments=()):
    path.write_text("".join(f"# {c}\n" for c in comments) + header + "\n"
                    + "".join(r + "\n" for r in rows))
    return path


def _good_rows(n=50):
    t, u, th = _arrays(n)
    return [f"{a:.6f},{b},{c:.9f}" for a, b, c in zip(t, u, th, strict=True)]


def test_csv_round_trip(tmp_path):
    t, u, th = _arrays()
    p = tmp_path / "log.csv"
    write_log_csv(p, t, u, {"theta": th, "alpha": 0.1 * th}, comments=["made by a test"])
    lg = read_log(p, allowed=("alpha",), h=H)
    assert lg.N == 200 and lg.h == pytest.approx(H) and not lg.resampled
    np.testing.assert_allclose(lg.u, u)
    np.testing.assert_allclose(lg.outputs["theta"], th, rtol=1e-11)
    assert set(lg.outputs) == {"theta", "alpha"} and len(lg.sha256) == 64
    assert not list(tmp_path.glob(".log.csv*"))  # atomic: no temporary left behind


def test_h5_round_trip(tmp_path):
    t, u, th = _arrays()
    p = tmp_path / "log.h5"
    write_log_h5(p, t, u, {"theta": th}, attrs={"source": "test"})
    lg = read_log(p, h=H)
    np.testing.assert_array_equal(lg.outputs["theta"], th)
    ex = lg.experiment("theta")
    assert ex.N == 200 and ex.h == pytest.approx(H)


def test_columns_in_any_order_with_spaces_and_comments(tmp_path):
    rows = [f"{th:.6f} , {t:.6f} ,{u}" for t, u, th in zip(*_arrays(30), strict=True)]
    p = _csv(tmp_path / "a.csv", rows, header="theta, t ,u", comments=["x", "y"])
    lg = read_log(p)
    np.testing.assert_allclose(lg.t, _arrays(30)[0], atol=1e-9)


@pytest.mark.parametrize(
    ("header", "pattern"),
    [
        ("t,u,theta,beta", r"unknown column 'beta'; expected columns t, u, theta"),
        ("t,u", r"missing column 'theta'"),
        ("t,u,theta,theta", r"duplicate column 'theta'"),
        ("time,u,theta", r"unknown column 'time'"),
    ],
)
def test_column_errors_name_the_header_line(tmp_path, header, pattern):
    n = len(header.split(","))
    p = _csv(tmp_path / "c.csv", [",".join(["0"] * n)] * 20, header=header, comments=["c"])
    with pytest.raises(DataError, match=rf"c\.csv:2: {pattern}"):
        read_log(p)


def test_value_errors_name_the_line(tmp_path):
    rows = _good_rows()
    cases = {
        7: ("0.03,0.2,nan", r":9: column 'theta': nan is not a finite number"),
        10: ("0.045,,0.1", r":12: missing value in column 'u'"),
        12: ("0.055,0.2,abc", r":14: column 'theta': expected a number, got 'abc'"),
        14: ("0.065,0.2", r":16: expected 3 values \(t,u,theta\), got 2"),
    }
    for i, (row, pattern) in cases.items():
        bad = list(rows)
        bad[i] = row
        p = _csv(tmp_path / "v.csv", bad)  # header is line 1, row i is line i + 2
        with pytest.raises(DataError, match=rf"v\.csv{pattern}"):
            read_log(p)


def test_time_not_increasing(tmp_path):
    rows = _good_rows()
    rows[20], rows[21] = rows[21], rows[20]
    p = _csv(tmp_path / "m.csv", rows)
    with pytest.raises(DataError, match=r"m\.csv:23: time is not increasing: t = 0\.1 s after "
                                        r"0\.105 s"):
        read_log(p)


def test_non_uniform_time_is_an_error_unless_resampling(tmp_path):
    t, u, th = _arrays(100)
    t2 = t.copy()
    t2[40:] += 0.5 * H  # one step of 1.5 h
    rows = [f"{a:.6f},{b},{np.sin(3 * a):.12f}" for a, b in zip(t2, u, strict=True)]
    p = _csv(tmp_path / "nu.csv", rows)
    with pytest.raises(DataError, match=r"nu\.csv:42: non-uniform time: step 0\.0075 s, "
                                        r"expected 0\.005 s; pass --resample"):
        read_log(p, h=H)
    lg = read_log(p, h=H, resample=True)
    assert lg.resampled and np.allclose(np.diff(lg.t), H) and lg.notes
    # outputs are interpolated linearly: sin(3 t) to within the chord error dt^2 max|f''| / 8
    # on the longest step dt = 1.5 h (f'' <= 9), plus the 12-digit CSV rounding
    np.testing.assert_allclose(lg.outputs["theta"], np.sin(3 * lg.t),
                               rtol=0, atol=(1.5 * H) ** 2 * 9 / 8 + 1e-9)
    # the input is held (ZOH): every resampled value is the last sample at or before it
    idx = np.searchsorted(t2, lg.t + 1e-12, side="right") - 1
    np.testing.assert_array_equal(lg.u, u[idx])


def test_sample_time_other_than_the_spec(tmp_path):
    t, u, th = _arrays(100)
    p = tmp_path / "h.csv"
    write_log_csv(p, 2 * t, u, {"theta": th})  # 10 ms log, 5 ms spec
    with pytest.raises(DataError, match=r"h\.csv: sample time 0\.01 s differs from the spec's "
                                        r"plant\.h = 0\.005 s"):
        read_log(p, h=H)
    lg = read_log(p, h=H, resample=True)
    assert lg.N == 199 and lg.h == H


def test_too_short_and_empty(tmp_path):
    with pytest.raises(DataError, match=r"s\.csv: too short: 5 samples, need at least 10"):
        read_log(_csv(tmp_path / "s.csv", _good_rows(5)))
    (tmp_path / "e.csv").write_text("# only a comment\n")
    with pytest.raises(DataError, match=r"e\.csv: empty log: no header row"):
        read_log(tmp_path / "e.csv")
    with pytest.raises(DataError, match=r"nope\.csv: no such file"):
        read_log(tmp_path / "nope.csv")


def test_h5_errors_name_the_dataset(tmp_path):
    t, u, th = _arrays(50)
    p = tmp_path / "b.h5"
    th = th.copy()
    th[17] = np.nan
    with h5py.File(p, "w") as f:
        f["t"], f["u"], f["theta"] = t, u, th
    with pytest.raises(DataError, match=r"b\.h5: theta: NaN or inf at sample 17"):
        read_log(p)
    with h5py.File(p, "w") as f:
        f["t"], f["u"], f["theta"], f["gamma"] = t, u, t, t
    with pytest.raises(DataError, match=r"b\.h5: unknown column 'gamma'"):
        read_log(p)
    with h5py.File(p, "w") as f:
        f["t"], f["u"], f["theta"] = t, u[:40], t
    with pytest.raises(DataError, match=r"b\.h5: u: has 40 samples"):
        read_log(p)
    (tmp_path / "x.h5").write_text("not hdf5")
    with pytest.raises(DataError, match=r"x\.h5: not a readable HDF5 file"):
        read_log(tmp_path / "x.h5")

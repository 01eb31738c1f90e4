"""The gain file: round trip, atomic writes, and validation on read."""

import h5py
import numpy as np
import pytest
from conftest import PAPER_F0, PAPER_F1, PAPER_H0, SPECS

from wncs_design.design.importer import import_gains
from wncs_design.errors import DataError
from wncs_design.formats.gainfile import SCHEMA, read_gains, write_gains


@pytest.fixture()
def gs():
    return import_gains(SPECS / "paper_gains.yaml")


def test_round_trip(tmp_path, gs):
    p = tmp_path / "g.h5"
    write_gains(p, gs.replace(certificate={"criterion": "x", "d_M": 30, "certified": True,
                                           "margin": 1e-6, "detail": {"P": np.eye(2)}}))
    back = read_gains(p)
    for k, v in gs.matrices().items():
        assert np.array_equal(getattr(back, k), v)
    assert back.certificate["certified"] is True and back.certificate["d_M"] == 30
    assert np.array_equal(back.certificate["detail"]["P"], np.eye(2))
    assert back.provenance["spec_sha256"] == gs.provenance["spec_sha256"]
    with h5py.File(p) as f:
        assert f.attrs["schema"] == SCHEMA and set(f) >= {"Ad", "F0", "K", "certificate"}


def test_paper_gains_import_keeps_printed_and_derives_when_absent(tmp_path, gs):
    assert np.array_equal(gs.F1, PAPER_F1) and np.array_equal(gs.H0, PAPER_H0)
    text = (SPECS / "paper_gains.yaml").read_text()
    stripped = "\n".join(line for line in text.splitlines()
                         if not line.startswith(("F1:", "H0:")))
    y = tmp_path / "g.yaml"
    y.write_text(stripped.replace("plant_spec: pendulum_manipulator.yaml",
                                  f"plant_spec: {SPECS / 'pendulum_manipulator.yaml'}"))
    derived = import_gains(y)
    assert np.abs(derived.F1 - PAPER_F1).max() <= 0.5e-3  # printed to 3 decimals
    assert np.abs(derived.H0 - PAPER_H0).max() <= 0.5e-4
    assert derived.provenance["F1_origin"] == "derived (11)"
    assert np.array_equal(derived.F0, PAPER_F0)


def test_mat_import(tmp_path, gs):
    from scipy.io import savemat

    m = tmp_path / "g.mat"
    savemat(m, {"F0": gs.F0, "G": gs.G, "K": gs.K, "Ad": gs.Ad, "Bd": gs.Bd, "C": gs.C,
                "C_track": gs.C_track, "h": gs.h, "L": gs.L})
    back = import_gains(m)
    assert np.allclose(back.F1, gs.F1, rtol=1e-4)


def test_failed_write_leaves_no_file(tmp_path, gs):
    p = tmp_path / "g.h5"
    with pytest.raises(DataError):
        write_gains(p, gs.replace(F0=np.array([[np.nan, 0, 0, 0]])))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("corrupt,match", [
    ("foreign", "schema"),
    ("garbage", "not an HDF5 file"),
    ("shape", "expected shape"),
    ("nan", "non-finite"),
    ("missing", "missing dataset"),
])
def test_bad_gain_files(tmp_path, gs, corrupt, match):
    p = tmp_path / "g.h5"
    write_gains(p, gs)
    if corrupt == "garbage":
        p.write_bytes(b"\x00not hdf5 at all" * 10)
    else:
        with h5py.File(p, "r+") as f:
            if corrupt == "foreign":
                f.attrs["schema"] = "something-else/2"
            elif corrupt == "shape":
                del f["F0"]
                f["F0"] = np.zeros((1, 3))
            elif corrupt == "nan":
                f["K"][0, 0] = np.nan
            elif corrupt == "missing":
                del f["G"]
    with pytest.raises(DataError, match=match) as e:
        read_gains(p)
    assert str(p) in str(e.value)


def test_complex_dataset_is_refused_not_truncated(tmp_path, gs):
    # astype(float) would drop the imaginary part of a complex F0 silently (found by fuzzing)
    p = write_gains(tmp_path / "g.h5", gs)
    with h5py.File(p, "a") as f:
        F0 = f["F0"][()]
        del f["F0"]
        f["F0"] = F0 + 1j
    with pytest.raises(DataError, match=r"F0.*expected real numbers, got a dataset of type complex"):
        read_gains(p)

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


# ----------------------------------------------------------------------------- names, units, limits
GALLERY = SPECS / "examples"


@pytest.fixture()
def three_tanks():
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.spec.loader import load_spec

    return nominal_gainset(load_spec(GALLERY / "three_tanks.yaml"))


def test_names_units_nodes_limits_round_trip(tmp_path, three_tanks):
    gs = three_tanks
    assert gs.outputs == ("h1", "h2", "h3") and gs.node_rows == ((0, 2), (1,))
    assert gs.units["q1"] == "m3/s" and gs.plant_kind == "state_space"
    back = read_gains(write_gains(tmp_path / "g.h5", gs))
    for k in ("states", "inputs", "outputs", "tracked", "units", "node_rows", "plant_kind"):
        assert getattr(back, k) == getattr(gs, k), k
    for k in ("u_min", "u_max"):
        assert np.array_equal(getattr(back, k), [-2.0, 2.0][k == "u_max"] * np.ones(2))
    assert back.u_rate is None and back.nodes() == ((0, 2), (1,))


def test_file_without_names_reads_with_defaults():
    # written before the signals group and the limits existed
    old = read_gains(SPECS.parent / "tests" / "data" / "baseline_default.h5")
    with h5py.File(SPECS.parent / "tests" / "data" / "baseline_default.h5") as f:
        assert "signals" not in f and "u_min" not in f
    assert old.states == () and old.names("states") == ("x1", "x2", "x3", "x4")
    assert old.names("inputs") == ("u1",) and old.names("outputs") == ("y1", "y2")
    assert old.nodes() == ((0,), (1,)) and old.u_min is old.u_max is old.u_rate is None
    assert old.units == {} and old.unit("theta") == "" and old.plant_kind == ""


@pytest.mark.parametrize("corrupt,match", [
    ("names", r"signals/outputs.*expected 3 names, got 2"),
    ("nodes", r"signals/nodes.*exactly one node"),
    ("limit", r"u_max.*expected 2 numbers"),
    ("order", r"u_max.*u_min < u_max"),
])
def test_bad_signals_group(tmp_path, three_tanks, corrupt, match):
    p = write_gains(tmp_path / "g.h5", three_tanks)
    with h5py.File(p, "r+") as f:
        if corrupt == "names":
            f["signals"].attrs["outputs"] = np.array(["a", "b"], dtype=h5py.string_dtype())
        elif corrupt == "nodes":
            del f["signals/nodes/1"]
        elif corrupt == "limit":
            del f["u_max"]
            f["u_max"] = np.ones(3)
        else:
            f["u_max"][...] = -3.0
    with pytest.raises(DataError, match=match) as e:
        read_gains(p)
    assert str(p) in str(e.value)


def test_controller_from_a_gain_file_applies_its_limits(tmp_path):
    """The runtime Controller, given only a gain file, saturates u at the file's u_min/u_max
    (dc_motor: +-24 V) and takes its nodes; a huge reference step would ask far more."""
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.runtime.controller import Arrival, Controller
    from wncs_design.spec.loader import load_spec

    spec = load_spec(GALLERY / "dc_motor.yaml")
    gs = read_gains(write_gains(tmp_path / "g.h5", nominal_gainset(spec)))
    assert np.array_equal(gs.u_max, [24.0]) and np.array_equal(gs.u_min, [-24.0])
    ctrl = Controller(gs, [], "A")
    assert ctrl.limited and ctrl.node_rows == [list(r) for r in gs.nodes()]
    free = Controller(gs, [], "A", u_min=-np.inf, u_max=np.inf)
    assert not free.limited
    us, us_free = [], []
    for k in range(20):
        for c, out in ((ctrl, us), (free, us_free)):
            arr = [Arrival(i, k - 1, np.zeros(len(r)), k - 1) for i, r in enumerate(c.node_rows)]
            out.append(float(np.ravel(c.step(k, arr, 1e3))[0]))
            c.prepare_next()
    assert np.max(np.abs(us_free)) > 24.0 * 10  # the unlimited law asks for far more
    assert np.max(np.abs(us)) == pytest.approx(24.0)

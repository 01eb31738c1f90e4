"""Property-based fuzzing (issue 17, item 5) of every decoder and reader of outside input: the
runtime packets, the RTT-measurement packets, the spec loader, the trace and I/O-log readers
(CSV and HDF5), the gain-file reader (HDF5 structures and raw bytes), RUN.h5, the predictor file
and the sweep file. Arbitrary bytes and arbitrary mutations of a valid input must give a clean
DataError/SpecError or a valid result (checked: shapes, and the runtime takes it), never another
exception.

Hangs and unbounded memory are excluded by construction (the size limits of
``wncs_design._util.limits`` are checked before reading) and exercised here by the shapes and
lengths the strategies draw. HDF5 inputs are fuzzed at the structure level (datasets of any
shape/dtype, attributes, groups: what h5py hands the reader; for RUN.h5, the predictor and the
sweep file up to four structural edits of a file their own writer wrote), not by flipping bytes
of the container, which would fuzz the HDF5 C library rather than our reader.

Every test runs the ``max_examples`` of the hypothesis profile chosen in conftest.py
(``WNCS_FUZZ_PROFILE``: "ci" = 10,000 cases per test, set by .ci/run, except 2,000 for the
HDF5 readers of the gain file, RUN.h5, the predictor and the sweep file (``HEAVY_CASES``);
"full" = 10,000 for every test; "dev" = 300, the default). Each hypothesis example is a batch
of cases (hypothesis' own per-example cost amortized), so a test runs ceil(cases / batch)
examples; the HDF5 and spec cases of a batch run
in WORKERS forked processes (``_pooled``). The cases actually run are counted in ``CASES``, the
valid/DataError split of the HDF5 mutation tests in ``OUTCOMES``; both are printed at the end of
the session.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import tempfile
import traceback
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_specs import GOOD

from wncs_design.errors import DataError, SpecError

CASES: Counter = Counter()
OUTCOMES: Counter = Counter()   # (reader, "valid" | "DataError") of the HDF5 mutation tests
# case files on tmpfs where there is one (a file per case: the disk's journal costs more than the
# reader), removed at exit; names carry the process id (the pool's workers write at once)
_TMP = Path(tempfile.mkdtemp(prefix="wncs-fuzz-", dir="/dev/shm" if os.access("/dev/shm", os.W_OK)
                             else None))
atexit.register(shutil.rmtree, _TMP, True)


def _tmp(name: str) -> Path:
    return _TMP / f"{os.getpid()}-{name}"
N_CASES = settings.default.max_examples
#: cases of the gain-file, RUN.h5, predictor and sweep readers' tests, 5-9 ms of CPU each (h5py's
#: per-object cost: 40-200 us an attribute or object, and a case writes the file it reads): in the
#: "ci" profile a fifth of N_CASES (2,000), so that the fuzz tests stay within 2 minutes on two
#: cores; the "full" profile (WNCS_FUZZ_PROFILE=full) runs 10,000 of every test
HEAVY_CASES = N_CASES // 5 if os.environ.get("WNCS_FUZZ_PROFILE") == "ci" else N_CASES


def fuzz(strategy, batch: int, cases: int | None = None):
    """``@given`` a list of ``batch`` cases, for ceil(cases / batch) examples (N_CASES)."""
    n = N_CASES if cases is None else cases

    def deco(f):
        return settings(max_examples=-(-n // batch))(
            given(st.lists(strategy, min_size=batch, max_size=batch))(f))
    return deco


#: worker processes of the HDF5 readers' and the spec loader's cases (h5py's and YAML's per-object
#: cost): one per core, at most WNCS_FUZZ_WORKERS (default 2); 1 = in this process
WORKERS = max(1, min(os.cpu_count() or 1, int(os.environ.get("WNCS_FUZZ_WORKERS", "2"))))
_POOL: list = []


def _run_cases(fn, cases) -> tuple[Counter, Counter, str | None]:
    """Run ``fn`` on each case (in a worker); the counts it added and the first failure's text."""
    c0, o0 = Counter(CASES), Counter(OUTCOMES)
    err = None
    for case in cases:
        try:
            fn(case)
        except Exception:  # noqa: BLE001 - reported to the main process, which fails the test
            err = f"case {case!r}:\n{traceback.format_exc()}"
            break
    return CASES - c0, OUTCOMES - o0, err


def _pooled(fn, batch: list) -> None:
    """``fn(case)`` for every case of ``batch``, split over WORKERS processes; a failure
    fails the test here with the case and the worker's traceback (hypothesis then shrinks the
    batch as usual, each try running in the pool again)."""
    if WORKERS == 1:
        for case in batch:
            fn(case)
        return
    if not _POOL:
        import multiprocessing as mp
        import threading
        from concurrent.futures import ProcessPoolExecutor

        # fork is cheap, but a process with other threads (an earlier test's) could fork a lock
        # held by one of them: then spawn
        ctx = mp.get_context("fork" if threading.active_count() == 1 else "spawn")
        _POOL.append(ProcessPoolExecutor(WORKERS, mp_context=ctx))
        atexit.register(_POOL[0].shutdown)
    parts = [batch[i::WORKERS] for i in range(WORKERS)]
    errors = []
    for fut in [_POOL[0].submit(_run_cases, fn, part) for part in parts if part]:
        cases, outcomes, err = fut.result(timeout=600)     # a hung worker fails, not hangs
        CASES.update(cases)
        OUTCOMES.update(outcomes)
        if err:
            errors.append(err)
    if errors:
        raise AssertionError("a fuzz case failed in a worker process: " + errors[0])


def _mutations(valid: bytes, max_edits: int = 4):
    """Valid bytes with up to ``max_edits`` edits: overwrite, insert, delete, duplicate a slice."""
    edit = st.tuples(st.sampled_from("oidx"), st.integers(0, max(len(valid), 1)),
                     st.binary(min_size=1, max_size=8), st.integers(1, 16))

    def apply(edits):
        b = bytearray(valid)
        for kind, pos, data, n in edits:
            pos = min(pos, len(b))
            if kind == "o":
                b[pos:pos + len(data)] = data
            elif kind == "i":
                b[pos:pos] = data
            elif kind == "d":
                del b[pos:pos + n]
            else:
                b[pos:pos] = b[pos:pos + n]
        return bytes(b)

    return st.lists(edit, min_size=1, max_size=max_edits).map(apply)


def _bytes_or_mutated(valid: bytes, max_size: int = 64):
    return st.one_of(st.binary(max_size=max_size), _mutations(valid))


# ------------------------------------------------------------------ runtime packets
def _controller():
    from test_runtime import paper_gains

    from wncs_design.runtime import Controller, PersistencePredictor

    gs = paper_gains().replace(output_bounds=np.array([1.0, 1.0]))
    return Controller(gs, [PersistencePredictor(gs.h), PersistencePredictor(gs.h)], "C")


_CTRL = {}


@fuzz(_bytes_or_mutated(b"Y\x01\x05\x00\x00\x00\x06\x00\x00\x00\x00\x00\x80\x3f", 32), 100)
def test_fuzz_runtime_measurement_packets(batch):
    for data in batch:
        _one_measurement(data)


def _one_measurement(data):
    from wncs_design.runtime.packets import decode_measurement

    CASES["runtime.decode_measurement"] += 1
    try:
        a = decode_measurement(data)
    except DataError:
        return
    c = _CTRL.setdefault("c", _controller())
    k = c.k + 1
    u = c.step(k, [a], 0.0)          # whatever decodes, the controller takes it safely
    # (open loop: no plant, so only finiteness and the state's plausibility are checked)
    assert np.all(np.isfinite(u)) and np.all(np.abs(c.y) <= 1.0)


@fuzz(_bytes_or_mutated(b"U\x05\x00\x00\x00\x00\x00\x80\x3f", 24), 100)
def test_fuzz_runtime_command_and_poll_packets(batch):
    for data in batch:
        _one_command(data)


def _one_command(data):
    from wncs_design.runtime.packets import decode_command, decode_poll

    CASES["runtime.decode_command+poll"] += 1
    for dec in (decode_command, decode_poll):
        try:
            dec(data)
        except DataError:
            pass


# ------------------------------------------------------------------ measurement packets
def _valid_reply() -> bytes:
    from wncs_design.network.packets import encode_reply, encode_request

    return encode_reply(encode_request(7, 123), 3, 456)


@fuzz(st.one_of(st.binary(max_size=48), _mutations(_valid_reply())), 100)
def test_fuzz_network_packets(batch):
    for data in batch:
        _one_network(data)


def _one_network(data):
    from wncs_design.network.packets import decode_reply, decode_request

    CASES["network.decode_request+reply"] += 1
    for dec in (decode_request, decode_reply):
        try:
            r = dec(data)
        except DataError:
            continue
        assert 0 <= r.counter < 2**32


# ------------------------------------------------------------------ spec loader
GOOD_SPEC = GOOD.replace("  L: 5\n", "  L: 5\n  output_bounds: [3, 1.5]\n").encode()
YAML_BITS = [b": ", b"- ", b"[", b"]", b"{", b"}", b"\n  ", b"\n", b"~", b"null", b"-1", b"1e999",
             b".nan", b"'x'", b"&a ", b"*a", b"!!binary ", b"? ", b"#", b"0x10", b"true", b"[[1, 2]]"]


def _yaml_mutations():
    tok = st.one_of(st.sampled_from(YAML_BITS), st.binary(min_size=1, max_size=4))
    edit = st.tuples(st.integers(0, len(GOOD_SPEC)), st.integers(0, 6), tok)

    def apply(edits):
        b = bytearray(GOOD_SPEC)
        for pos, n, t in edits:
            pos = min(pos, len(b))
            b[pos:pos + n] = t
        return bytes(b)

    return st.lists(edit, min_size=1, max_size=4).map(apply)


@fuzz(st.one_of(st.binary(max_size=64), _yaml_mutations()), 20)
def test_fuzz_spec_loader(batch):
    _pooled(_one_spec, batch)


def _one_spec(data):
    from wncs_design.spec.loader import load_spec

    CASES["spec.load_spec"] += 1
    p = _tmp("s.yaml")
    p.write_bytes(data)
    try:
        s = load_spec(p)
    except SpecError:
        return
    assert s.plant.Ad.shape[0] == s.plant.Ad.shape[1]


# ------------------------------------------------------------------ trace readers
GOOD_TRACE_CSV = b"# h=0.005\n# indexing=send\nt,rtt1,rtt2\n0,6.1,7.2\n0.005,nan,8\n0.01,5,9.5\n"


@fuzz(st.one_of(st.binary(max_size=64), _mutations(GOOD_TRACE_CSV, 6)), 20)
def test_fuzz_trace_csv_reader(batch):
    for data in batch:
        _one_trace_csv(data)


def _one_trace_csv(data):
    from wncs_design.network.traces import read_trace

    CASES["traces.read_trace(csv)"] += 1
    p = _tmp("t.csv")
    p.write_bytes(data)
    try:
        tr = read_trace(p)
    except DataError:
        return
    assert tr.rtt_ms.shape == (tr.t.size, len(tr.names))


_DTYPES = st.sampled_from(["f8", "f4", "i4", "u1", "S3", "c8", "bool"])
_SHAPES = st.lists(st.integers(0, 5), min_size=0, max_size=3).map(tuple)


def _dataset(f, name, shape, dtype):
    dt = np.dtype(dtype)
    data = np.ones(shape, dtype=dt) if dt.kind != "S" else np.full(shape, b"ab", dtype=dt)
    f.create_dataset(name, data=data)


_ATTR_TEXT = st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)),
                   max_size=12)


@fuzz(st.fixed_dictionaries({
    "schema": st.sampled_from(["wncs-trace/1", "x", ""]),
    "t": st.one_of(st.none(), st.tuples(_SHAPES, _DTYPES)),
    "rtt": st.one_of(st.none(), st.tuples(_SHAPES, _DTYPES)),
    "names": st.one_of(st.just('["rtt1"]'), _ATTR_TEXT,
                       st.lists(_ATTR_TEXT, max_size=3).map(json.dumps)),
    "meta": st.one_of(st.just("{}"), _ATTR_TEXT),
    "h": st.one_of(st.none(), st.floats(allow_nan=True), _ATTR_TEXT),
    "aux": st.one_of(st.none(), st.tuples(_SHAPES, _DTYPES)),
}), 10)
def test_fuzz_trace_h5_reader(batch):
    _pooled(_one_trace_h5, batch)


def _one_trace_h5(d):
    from wncs_design.network.traces import read_trace

    CASES["traces.read_trace(h5)"] += 1
    p = _tmp("t.h5")
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = d["schema"]
        f.attrs["names"] = d["names"]
        f.attrs["meta"] = d["meta"]
        if d["h"] is not None:
            f.attrs["h"] = d["h"]
        for key, v in (("t", d["t"]), ("rtt_ms", d["rtt"])):
            if v is not None:
                _dataset(f, key, *v)
        if d["aux"] is not None:
            _dataset(f.create_group("aux"), "tau1_ms", *d["aux"])
    try:
        tr = read_trace(p)
    except DataError:
        return
    assert tr.rtt_ms.shape == (tr.t.size, len(tr.names))


# ------------------------------------------------------------------ I/O-log readers
GOOD_LOG_CSV = (b"t,u,theta\n" + b"".join(b"%g,%g,%g\n" % (0.005 * i, math.sin(i), 0.1 * i)
                                          for i in range(24)))


@fuzz(st.one_of(st.binary(max_size=64), _mutations(GOOD_LOG_CSV, 6)), 20)
def test_fuzz_iolog_csv_reader(batch):
    for data in batch:
        _one_log_csv(data)


def _one_log_csv(data):
    from wncs_design.formats.iolog import read_log

    CASES["iolog.read_log(csv)"] += 1
    p = _tmp("l.csv")
    p.write_bytes(data)
    try:
        lg = read_log(p, min_samples=4, resample=True)
    except DataError:
        return
    assert lg.t.size == lg.u.size and np.all(np.isfinite(lg.t))


@fuzz(st.tuples(st.lists(st.tuples(st.sampled_from(["t", "u", "theta", "alpha", "x"]), _SHAPES,
                                  _DTYPES, st.floats(-1e3, 1e3)), max_size=4),
                st.booleans()), 10)
def test_fuzz_iolog_h5_reader(batch):
    _pooled(_one_log_h5, batch)


def _one_log_h5(case):
    cols, resample = case
    from wncs_design.formats.iolog import read_log

    CASES["iolog.read_log(h5)"] += 1
    p = _tmp("l.h5")
    with h5py.File(p, "w") as f:
        for name, shape, dtype, step in cols:
            if name in f:
                continue
            dt = np.dtype(dtype)
            if dt.kind in "fiu" and len(shape) == 1:
                data = (np.arange(shape[0]) * step).astype(dt)
            else:
                data = np.ones(shape, dtype=dt) if dt.kind != "S" else np.full(shape, b"x", dt)
            f.create_dataset(name, data=data)
    try:
        lg = read_log(p, min_samples=2, resample=resample)
    except DataError:
        return
    assert lg.t.size == lg.u.size


# ------------------------------------------------------------------ gain file
_FACT = st.recursive(
    st.one_of(st.integers(-5, 5), st.floats(allow_nan=True), _ATTR_TEXT, st.booleans(),
              st.lists(st.floats(-1, 1), max_size=3)),
    lambda ch: st.dictionaries(st.text("abc", min_size=1, max_size=2), ch, max_size=3),
    max_leaves=6)
_MATS = ("Ad", "Bd", "C", "C_track", "F0", "F1", "G", "H0", "K", "output_bounds")


@fuzz(st.fixed_dictionaries({
    "drop": st.sets(st.sampled_from(_MATS), max_size=2),
    "reshape": st.dictionaries(st.sampled_from(_MATS), st.tuples(_SHAPES, _DTYPES), max_size=2),
    "attrs": st.dictionaries(st.sampled_from(["schema", "h", "L", "d_m", "d_M"]),
                             st.one_of(st.integers(-3, 30), st.floats(allow_nan=True),
                                       _ATTR_TEXT), max_size=3),
    "facts": st.dictionaries(st.sampled_from(["certificate", "tuning", "provenance",
                                              "running_loop"]), _FACT, max_size=2),
    "facts_as_dataset": st.booleans(),
}), 10, HEAVY_CASES)
def test_fuzz_gain_file_reader(batch):
    _pooled(_one_gains, batch)


def _gain_template() -> bytes:
    """The valid gain file the cases edit (the paper's gains, output bounds, no facts groups)."""
    from test_runtime import paper_gains

    if "gains" not in _TEMPLATES:
        gs = paper_gains().replace(output_bounds=np.array([1.0, 2.0]))
        p = _tmp("gain-template.h5")
        with h5py.File(p, "w") as f:
            f.attrs["schema"] = "wncs-gains/1"
            for k in ("h", "L", "d_m", "d_M"):
                f.attrs[k] = getattr(gs, k)
            for k in _MATS:
                f.create_dataset(k, data=getattr(gs, k))
        _TEMPLATES["gains"] = p.read_bytes()
    return _TEMPLATES["gains"]


def _one_gains(d):
    from wncs_design.formats.gainfile import read_gains, write_facts
    from wncs_design.runtime import Controller, PersistencePredictor

    CASES["gainfile.read_gains"] += 1
    p = _tmp("g.h5")
    p.write_bytes(_gain_template())          # then the case's edits in place (none: as written)
    if d["attrs"] or d["drop"] or d["reshape"] or d["facts"]:
        with h5py.File(p, "r+") as f:
            for k, v in d["attrs"].items():
                f.attrs[k] = v
            for k in _MATS:
                if k in d["drop"] or k in d["reshape"]:
                    del f[k]
                if k in d["reshape"] and k not in d["drop"]:
                    _dataset(f, k, *d["reshape"][k])
            for grp, facts in d["facts"].items():
                if d["facts_as_dataset"]:
                    f.create_dataset(grp, data=np.zeros(2))
                else:
                    write_facts(f.create_group(grp), facts if isinstance(facts, dict) else {"v": facts})
    try:
        g = read_gains(p)
    except DataError:
        return
    c = Controller(g, [PersistencePredictor(g.h)] * len(g.C), "C", horizon_max=g.L + 1,
                   buffer=2 * g.L + 2)                                # usable by the runtime
    assert np.all(np.isfinite(c.step(0, [], 0.0)))


@fuzz(st.binary(max_size=256), 50)
def test_fuzz_gain_file_reader_bytes(batch):
    for data in batch:
        _one_gain_bytes(data)


def _one_gain_bytes(data):
    from wncs_design.formats.gainfile import read_gains

    CASES["gainfile.read_gains(bytes)"] += 1
    p = _tmp("b.h5")
    p.write_bytes(data)
    with pytest.raises(DataError):
        read_gains(p)


# ------------------------------------------------------------------ HDF5: mutations of a valid file
# A valid file written by the format's own writer, then per case up to four structural edits of
# its objects (what h5py hands the reader): drop an object or attribute, replace a dataset by one
# of another shape/dtype or by a group (or a group by a dataset), overwrite a dataset's values
# (NaN, inf, huge, negative, zero), set an attribute to another value/type. Most cases stay close
# to valid, so the readers' deep paths run (the valid/DataError split is counted in OUTCOMES).
_VALUES = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1.0, 0.0, 2.0**31, 0.5])
_ATTR_VALUE = st.one_of(st.integers(-3, 2**40), st.floats(allow_nan=True), _ATTR_TEXT,
                        st.sampled_from(["none", "[]", "{}", '["A"]', "null", "1e999"]),
                        st.tuples(_SHAPES, _DTYPES))
_H5_EDIT = st.tuples(st.sampled_from("dDrgvaA"), st.integers(0, 1 << 16), _SHAPES, _DTYPES,
                     _VALUES, _ATTR_VALUE)
_H5_EDITS = st.lists(_H5_EDIT, min_size=0, max_size=4)


def _h5_objects(path: Path) -> tuple[list[str], list[str], list[tuple[str, str]]]:
    """The datasets, the groups (root included) and the (object, attribute) pairs of a file."""
    dsets, groups, attrs = [], ["/"], [("/", a) for a in h5py.File(path, "r").attrs]
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            (dsets if isinstance(obj, h5py.Dataset) else groups).append(name)
            attrs.extend((name, a) for a in obj.attrs)
        f.visititems(visit)
    return dsets, groups, attrs


def _mutate_h5(template: tuple[bytes, tuple], edits, p: Path) -> None:
    """Write ``template`` (bytes, objects) to p and apply ``edits`` (see _H5_EDIT) in place."""
    image, (dsets, groups, attrs) = template
    p.write_bytes(image)
    if not edits:
        return
    with h5py.File(p, "r+") as f:
        for kind, i, shape, dtype, value, aval in edits:
            try:
                if kind in "dDrgv":
                    name = dsets[i % len(dsets)] if kind != "D" else groups[1 + i % (len(groups) - 1)]
                    if name not in f:
                        continue
                    if kind == "v" and isinstance(f[name], h5py.Dataset) and f[name].dtype.kind in "fiub":
                        ds = f[name]
                        ds[...] = np.asarray(value).astype(ds.dtype) if ds.dtype.kind == "f" or \
                            np.isfinite(value) and 0 <= value < 2**31 else ds.dtype.type(0)
                        continue
                    del f[name]
                    if kind == "r":
                        _dataset(f, name, shape, dtype)
                    elif kind == "g" or kind == "D" and i % 2:
                        (f.create_group(name) if kind == "g" else _dataset(f, name, shape, dtype))
                else:
                    obj_name, a = attrs[i % len(attrs)]
                    if obj_name not in f:
                        continue
                    obj = f[obj_name]
                    if kind == "A":
                        if a in obj.attrs:
                            del obj.attrs[a]
                    elif isinstance(aval, tuple):
                        dt = np.dtype(aval[1])
                        obj.attrs[a] = np.ones(aval[0], dt) if dt.kind != "S" else np.full(aval[0], b"x", dt)
                    else:
                        obj.attrs[a] = aval
            except (ValueError, TypeError, KeyError):
                continue      # an edit h5py refuses (e.g. an empty-shape attribute): skipped


def _template(make) -> tuple[bytes, tuple]:
    p = _tmp(f"template-{make.__name__}.h5")
    make(p)
    return p.read_bytes(), _h5_objects(p)


_TEMPLATES: dict = {}


def _h5_case(make, reader, edits, check, name: str) -> None:
    """Mutate ``make``'s valid file by ``edits``, read it: a DataError or a valid result."""
    tpl = _TEMPLATES.get(make)
    if tpl is None:
        tpl = _TEMPLATES[make] = _template(make)
    p = _tmp(f"{name}.h5")
    _mutate_h5(tpl, edits, p)
    CASES[name] += 1
    try:
        out = reader(p)
    except DataError:
        OUTCOMES[name, "DataError"] += 1
        return
    OUTCOMES[name, "valid"] += 1
    check(out)


def _make_run(p: Path, reference: np.ndarray | None = None) -> None:
    from types import SimpleNamespace

    from wncs_design.formats.run import DELAY_ARRAYS, RUN_ARRAYS, write_run

    n = 6
    delays = SimpleNamespace(split2="uplink", **{k: np.arange(n) for k in DELAY_ARRAYS[:-1]},
                             rtt_ms=np.ones((n, 2)))
    # two of the RUN_ARRAYS (the writer skips absent ones): the reader reads each alike
    arrays = {k: np.zeros((n, 4)) if k == "x" else np.ones(n) if k == "u" else None
              for k in RUN_ARRAYS}
    run = SimpleNamespace(**arrays, summary=lambda: {"law": "C", "stable": True, "rejected": 0})
    ref = np.zeros(n) if reference is None else reference
    res = SimpleNamespace(h=0.005, L=5, t=np.arange(n) * 0.005, reference=ref, seed=1,
                          diverge_deg=90.0, noise_deg=0.0, delays=delays, runs={"C": run},
                          attrs={"trace": "t.csv", "gains": "g.h5", "predictors": {"C": "gru"}})
    write_run(p, res)


def _check_run(r) -> None:
    assert isinstance(r["attrs"], dict) and r["t"].ndim == 1
    assert r["reference"].ndim in (1, 2) and r["reference"].shape[:1] == r["t"].shape


def test_run_reader_takes_a_reference_per_tracked_output(tmp_path):
    """A plant tracking two outputs (the gallery's three tanks) writes reference (N, 2); the
    reader takes it, and refuses a reference whose length is not t's."""
    from wncs_design.formats.run import read_run

    _make_run(tmp_path / "two.h5", np.arange(12.0).reshape(6, 2))
    r = read_run(tmp_path / "two.h5")
    _check_run(r)
    assert r["reference"].shape == (6, 2) and r["reference"][5, 1] == 11.0
    _make_run(tmp_path / "bad.h5", np.zeros((5, 2)))
    with pytest.raises(DataError, match="reference of shape"):
        read_run(tmp_path / "bad.h5")


@fuzz(_H5_EDITS, 20, HEAVY_CASES)
def test_fuzz_run_h5_reader(batch):
    _pooled(_one_run, batch)


def _one_run(edits):
    from wncs_design.formats.run import read_run

    _h5_case(_make_run, read_run, edits, _check_run, "run.read_run")


def _make_predictor(p: Path) -> None:
    from wncs_design.formats.predictor import GruParams, NodeModel, write_predictor

    # a running-level node (schema /3): the edits reach its attributes as well as the others
    write_predictor(p, [NodeModel(f"rtt{i + 1}", GruParams.random(3, 2, seed=i), tau=4, node=i,
                                  training={"epochs": 2, "loss": [0.5, 0.25]}, level_alpha=0.5,
                                  input_clip=4.0)
                        for i in range(1)], {"tool": "test"})


def _check_predictor(pf) -> None:
    from wncs_design.runtime.gru import GruPredictor

    assert pf.nodes and all(m.tau >= 1 and m.params.hidden >= 1 for m in pf.nodes)
    # the runtime takes what the reader gives (its horizon must be below every tau: a file with
    # tau = 1 is readable, and GruPredictor refuses horizon >= tau with its own ValueError)
    GruPredictor(pf.nodes, horizon=min(2, min(m.tau for m in pf.nodes) - 1))


@fuzz(_H5_EDITS, 20, HEAVY_CASES)
def test_fuzz_predictor_reader(batch):
    _pooled(_one_predictor, batch)


def _one_predictor(edits):
    from wncs_design.formats.predictor import read_predictor

    _h5_case(_make_predictor, read_predictor, edits, _check_predictor, "predictor.read_predictor")


def _make_sweep(p: Path) -> None:
    from wncs_design.analysis.sweep import Sweep, write_sweep

    d, H = np.arange(5, 9), np.arange(0, 3)
    rq = np.where(H[None, :] <= d[:, None], 0.9, np.nan)
    write_sweep(p, Sweep(d=d, H=H, rho_phi=np.linspace(0.8, 1.1, 4), rho_pred=rq,
                         gains={"F0": np.ones((1, 4))}, provenance={"tool": "test"}))


def _check_sweep(sw) -> None:
    assert sw.rho_pred.shape == (sw.d.size, sw.H.size) and sw.rho_phi.shape == sw.d.shape
    sw.max_stable_d_phi, sw.max_stable_d_pred, sw.H_min_stable      # noqa: B018 - the properties run


@fuzz(_H5_EDITS, 20, HEAVY_CASES)
def test_fuzz_sweep_reader(batch):
    _pooled(_one_sweep, batch)


def _one_sweep(edits):
    from wncs_design.analysis.sweep import read_sweep

    _h5_case(_make_sweep, read_sweep, edits, _check_sweep, "sweep.read_sweep")

"""Property-based fuzzing (issue 17, item 5) of every decoder and reader of outside input: the
runtime packets, the RTT-measurement packets, the spec loader, the trace and I/O-log readers
(CSV and HDF5) and the gain-file reader. Arbitrary bytes and arbitrary mutations of a valid input
must give a clean DataError/SpecError or a valid result, never another exception.

Hangs and unbounded memory are excluded by construction (the size limits of
``wncs_design._util.limits`` are checked before reading) and exercised here by the shapes and
lengths the strategies draw. HDF5 inputs are fuzzed at the structure level (datasets of any
shape/dtype, attributes, groups: what h5py hands the reader), not by flipping bytes of the
container, which would fuzz the HDF5 C library rather than our reader.

The number of cases per test is the ``max_examples`` of the hypothesis profile chosen in
conftest.py (``WNCS_FUZZ_PROFILE``: "ci" = 10,000 per test, set by .ci/run; "dev" = 300, the
default); the
HDF5 readers and the spec loader run a fifth of it (``N_SLOW``). Each
hypothesis example is a batch of ``BATCH`` cases (hypothesis' own per-example cost amortized),
so a test runs ceil(cases / BATCH) examples; the cases actually run are counted in ``CASES``
and printed at the end of the session.
"""

from __future__ import annotations

import json
import math
import tempfile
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
_TMP = Path(tempfile.mkdtemp(prefix="wncs-fuzz-"))
N_CASES = settings.default.max_examples
# the HDF5 readers and the spec loader cost 5-100 ms a case on a loaded host (h5py's per-object
# cost, YAML and the spec's ZOH/design parsing): a fifth of the cases, to fit the CI budget
N_SLOW = max(1, N_CASES // 5)


def fuzz(strategy, batch: int, cases: int | None = None):
    """``@given`` a list of ``batch`` cases, for ceil(cases / batch) examples (N_CASES)."""
    n = N_CASES if cases is None else cases

    def deco(f):
        return settings(max_examples=-(-n // batch))(
            given(st.lists(strategy, min_size=batch, max_size=batch))(f))
    return deco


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


@fuzz(st.one_of(st.binary(max_size=64), _yaml_mutations()), 20, N_SLOW)
def test_fuzz_spec_loader(batch):
    for data in batch:
        _one_spec(data)


def _one_spec(data):
    from wncs_design.spec.loader import load_spec

    CASES["spec.load_spec"] += 1
    p = _TMP / "s.yaml"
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
    p = _TMP / "t.csv"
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
}), 10, N_SLOW)
def test_fuzz_trace_h5_reader(batch):
    for d in batch:
        _one_trace_h5(d)


def _one_trace_h5(d):
    from wncs_design.network.traces import read_trace

    CASES["traces.read_trace(h5)"] += 1
    p = _TMP / "t.h5"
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
    p = _TMP / "l.csv"
    p.write_bytes(data)
    try:
        lg = read_log(p, min_samples=4, resample=True)
    except DataError:
        return
    assert lg.t.size == lg.u.size and np.all(np.isfinite(lg.t))


@fuzz(st.tuples(st.lists(st.tuples(st.sampled_from(["t", "u", "theta", "alpha", "x"]), _SHAPES,
                                  _DTYPES, st.floats(-1e3, 1e3)), max_size=4),
                st.booleans()), 10, N_SLOW)
def test_fuzz_iolog_h5_reader(batch):
    for cols, resample in batch:
        _one_log_h5(cols, resample)


def _one_log_h5(cols, resample):
    from wncs_design.formats.iolog import read_log

    CASES["iolog.read_log(h5)"] += 1
    p = _TMP / "l.h5"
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
}), 10, N_SLOW)
def test_fuzz_gain_file_reader(batch):
    for d in batch:
        _one_gains(d)


def _one_gains(d):
    from test_runtime import paper_gains

    from wncs_design.formats.gainfile import read_gains
    from wncs_design.runtime import Controller, PersistencePredictor

    CASES["gainfile.read_gains"] += 1
    gs = paper_gains().replace(output_bounds=np.array([1.0, 2.0]))
    p = _TMP / "g.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = "wncs-gains/1"
        for k in ("h", "L", "d_m", "d_M"):
            f.attrs[k] = getattr(gs, k)
        for k, v in d["attrs"].items():
            f.attrs[k] = v
        for k in _MATS:
            if k in d["drop"]:
                continue
            if k in d["reshape"]:
                _dataset(f, k, *d["reshape"][k])
            else:
                f.create_dataset(k, data=getattr(gs, k))
        for grp, facts in d["facts"].items():
            if d["facts_as_dataset"]:
                f.create_dataset(grp, data=np.zeros(2))
                continue
            from wncs_design.formats.gainfile import write_facts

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
    p = _TMP / "b.h5"
    p.write_bytes(data)
    with pytest.raises(DataError):
        read_gains(p)

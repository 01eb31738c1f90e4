"""RTT predictor, torch side and CLI: numpy == torch, tiny training, missing torch, wncs rtt."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import SHARED_WIFI as REAL

from wncs_design.errors import DependencyError
from wncs_design.rtt.series import RttSeries
from wncs_design.runtime.gru_cell import GruParams, gru_window_batch


def _synthetic_series(n=3000, seed=0):
    """Bursty RTT-like series in ms (5 ms multiples): base 10 ms, congestion bursts ~100 ms."""
    rng = np.random.default_rng(seed)
    x = np.full(n, 10.0) + 5.0 * (rng.random(n) < 0.1)
    k = 0
    while k < n:
        k += int(rng.integers(150, 400))
        m = int(rng.integers(20, 60))
        x[k:k + m] = 5.0 * np.round(rng.uniform(80, 140) / 5.0)
        k += m
    return RttSeries(x, 0.005, "synthetic", "rtt2")


def test_numpy_matches_torch_on_random_inputs():
    torch = pytest.importorskip("torch")
    from wncs_design.rtt.train import torch_window_predict

    p = GruParams.random(120, seed=11, scale=2.0)
    X = np.random.default_rng(0).standard_normal((64, 50, 5)) * 2.0
    ref = gru_window_batch(p, X)
    d64 = np.max(np.abs(torch_window_predict(p, X, double=True) - ref))
    d32 = np.max(np.abs(torch_window_predict(p, X, double=False) - ref))
    assert d64 < 1e-12      # same function in float64: only rounding order differs
    assert d32 < 1e-5       # torch float32 (training precision) vs numpy float64
    assert torch.__version__


def _stream_windows(p, x, dtype):
    """y_GRU[k] of the streaming engine (float32 or float64) and the window inputs it saw."""
    from wncs_design.runtime.gru_cell import lag_matrix
    from wncs_design.runtime.gru_rollout import FastRollout

    fr = FastRollout([p], tau=50, horizon=0, dtype=dtype)
    ys = np.array([fr.step(x[k:k + 1])[0, 0] for k in range(len(x))])[53:]
    return ys, np.array([lag_matrix(x[k - 53:k + 1], 5) for k in range(53, len(x))])


def test_float32_runtime_matches_torch_to_1e6():
    # the acceptance (numpy vs torch to 1e-6, scaled units) for the runtime's float32 path,
    # random weights (x2) and the shipped trained model; measured worst ~5e-7 (vs torch f32)
    pytest.importorskip("torch")
    from wncs_design.formats.predictor import default_predictor_path, read_predictor
    from wncs_design.rtt.train import torch_window_predict

    rng = np.random.default_rng(0)
    cases = [(GruParams.random(120, seed=11, scale=2.0), rng.standard_normal(130) * 2.0)]
    if default_predictor_path().exists():
        for m in read_predictor(default_predictor_path()).nodes:
            cases.append((m.params, m.to_scaled(5.0 * rng.integers(2, 30, 130))))
    for p, x in cases:
        y32, X = _stream_windows(p, x, np.float32)
        assert np.max(np.abs(y32 - torch_window_predict(p, X, double=True))) < 1e-6
        assert np.max(np.abs(y32 - torch_window_predict(p, X, double=False))) < 1e-6
        y64, _ = _stream_windows(p, x, np.float64)
        assert np.max(np.abs(y64 - torch_window_predict(p, X, double=True))) < 1e-12


def test_tiny_training_is_deterministic_and_matches_numpy():
    pytest.importorskip("torch")
    from wncs_design.rtt.train import TrainConfig, torch_window_predict, train_node

    s = _synthetic_series()
    cfg = TrainConfig(hidden=8, tau=10, epochs=3, batch=256, patience=10, threads=1, seed=3)
    m1 = train_node([s], cfg, name="rtt2", node=2, progress=False)
    m2 = train_node([s], cfg, name="rtt2", node=2, progress=False)
    np.testing.assert_array_equal(m1.params.U_h, m2.params.U_h)   # seeded: bit-identical
    h = m1.training["history_val_mse"]
    assert h[-1] < h[0]                                          # it learns something
    # --init: continues from m1 (its shapes and scaling win over the config's)
    from dataclasses import replace
    m3 = train_node([s], replace(cfg, hidden=99, epochs=1), name="rtt2", init=m1,
                    progress=False)
    assert m3.params.hidden == 8 and m3.offset_ms == m1.offset_ms
    assert m3.training["epochs_before"] == m1.training["epochs_run"]
    X = np.random.default_rng(1).standard_normal((32, 10, 5))
    assert np.max(np.abs(torch_window_predict(m1.params, X) - gru_window_batch(m1.params, X))
                  ) < 1e-12
    assert np.max(np.abs(torch_window_predict(m1.params, X, double=False)
                         - gru_window_batch(m1.params, X))) < 1e-6   # trained float32 model


def test_missing_torch_gives_install_hint(monkeypatch):
    import wncs_design.rtt.train as tr

    monkeypatch.setitem(sys.modules, "torch", None)     # import torch -> ImportError
    with pytest.raises(DependencyError, match=r"pip install 'wncs\[rtt\]'"):
        tr.torch_window_predict(GruParams.random(4), np.zeros((1, 3, 1)))


def test_numpy_runtime_does_not_import_torch():
    code = ("import sys; import wncs_design.rtt.evaluate; import wncs_design.formats.predictor as r; "
            "p = r.GruParams.random(4); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


class _Result:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


def _wncs(capsys, *args):
    """Run the CLI in-process (main() does the error-to-exit-status conversion)."""
    from wncs_cli.main import main

    capsys.readouterr()
    try:
        main(list(args))
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out = capsys.readouterr()
    return _Result(code, out.out, out.err)


def test_cli_train_and_evaluate(tmp_path, capsys):
    pytest.importorskip("torch")
    from wncs_design.network.generate import generate
    from wncs_design.network.traces import write_trace

    tr = generate("wifi-5ghz", 20.0, seed=5)
    tfile = tmp_path / "tr.csv"
    write_trace(tfile, tr)
    out = tmp_path / "p.h5"
    r = _wncs(capsys, "rtt", "train", str(tfile), "--hidden", "6", "--tau", "10", "--epochs", "1",
              "--node", "2", "--max-windows", "512", "-o", str(out))
    assert r.returncode == 0, r.stderr
    from wncs_design.formats.predictor import read_predictor
    pf = read_predictor(out)
    assert [m.name for m in pf.nodes] == ["rtt2"] and pf.nodes[0].params.hidden == 6
    assert pf.provenance["tool"] == "wncs rtt train"
    r = _wncs(capsys, "rtt", "evaluate", str(out), str(tfile), "--node", "2", "--horizon", "3",
              "--json", "--plot", str(tmp_path / "f.png"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    meth = res["nodes"][0]["methods"]
    for k in ("gru", "gru_kalman", "gru_horizon", "persistence", "rfc6298_srtt", "linear_ar5",
              "markov_chain"):
        assert np.isfinite(meth[k]["rmse_ms"]), k
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_cli_train_level_alpha_writes_a_level_node_that_evaluate_streams(tmp_path, capsys):
    pytest.importorskip("torch")
    from wncs_design.network.generate import generate
    from wncs_design.network.traces import write_trace

    tfile = tmp_path / "tr.csv"
    write_trace(tfile, generate("wifi-5ghz", 20.0, seed=5))
    out = tmp_path / "p.h5"
    r = _wncs(capsys, "rtt", "train", str(tfile), "--hidden", "6", "--tau", "10",
                         "--epochs", "1", "--node", "2", "--max-windows", "512",
                         "--level-alpha", "1", "-o", str(out))
    assert r.returncode == 0, r.stderr
    import h5py

    from wncs_design.formats.predictor import SCHEMA_LEVEL, read_predictor
    with h5py.File(out, "r") as f:
        assert f.attrs["schema"] == SCHEMA_LEVEL
    m = read_predictor(out).nodes[0]
    assert (m.level_alpha, m.input_clip) == (1.0, 8.0)
    r = _wncs(capsys, "rtt", "evaluate", str(out), str(tfile), "--node", "2",
                          "--horizon", "3", "--json")
    assert r.returncode == 0, r.stderr
    assert np.isfinite(json.loads(r.stdout)["nodes"][0]["methods"]["gru"]["rmse_ms"])
    r = _wncs(capsys, "rtt", "train", str(tfile), "--level-alpha", "2", "-o",
                         str(tmp_path / "q.h5"))
    assert r.returncode == 2 and "--level-alpha" in r.stderr and "Traceback" not in r.stderr


def test_cli_bad_predictor_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_text("nope")
    tfile = tmp_path / "t.csv"
    tfile.write_text("5.0\n" * 100)
    r = _wncs(capsys, "rtt", "evaluate", str(bad), str(tfile))
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and "bad.h5" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_real_wifi_trace_resampled_series():
    if not REAL.exists():
        pytest.skip(f"real WiFi trace not present at {REAL} (../shared/data); not run")
    from wncs_design.rtt.series import load_series

    (s,) = load_series(REAL)
    raw = np.loadtxt(REAL)
    # back-to-back round trips on the 5 ms clock: ~ total duration / 5 ms ticks
    assert abs(len(s.x_ms) - (raw.sum() - raw[0]) / 5.0) <= 2
    assert np.allclose(s.x_ms % 5.0, 0.0)                 # d_k * h, eq. (2)-(3)
    assert s.x_ms.max() >= 5.0 * np.ceil(raw.max() / 5.0) - 5.0

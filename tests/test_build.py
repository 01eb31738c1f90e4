"""Deployable builds (issue 17, item 3): the compiled GRU kernel is built for the architecture's
baseline (no -march=native: a copied environment never dies with SIGILL), with an AVX-512 build
used only where the CPU has it (checked at import); Dask connections use TLS for tls://."""

from __future__ import annotations

import platform
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_setup_builds_no_native_code_by_default():
    src = (ROOT / "setup.py").read_text()
    assert "-march=native" not in re.sub(r"#.*|\"\"\"[\s\S]*?\"\"\"", "", src)
    assert "_gru_v4" in src


def test_kernel_choice_follows_the_cpu_flags():
    from wncs_design.runtime import gru_rollout as gr

    v4 = "avx512f avx512bw avx512cd avx512dq avx512vl avx2 avx fma bmi2 f16c movbe sse4_1 sse4_2 ssse3 popcnt"
    assert gr.cpu_has_v4(f"flags : sse sse2 {v4} xsave")
    assert not gr.cpu_has_v4("flags : sse sse2 avx2 fma bmi2")      # an AVX2-only host
    assert not gr.cpu_has_v4("")                                   # unknown: the baseline


@pytest.mark.skipif(platform.machine() != "x86_64", reason="x86-64 builds")
def test_both_kernels_built_and_give_the_same_numbers():
    import importlib

    from wncs_design.runtime.gru_cell import GruParams
    from wncs_design.runtime.gru_rollout import CompiledRollout

    base = importlib.import_module("wncs_design.runtime._gru")
    ps = [GruParams.random(24, seed=i, scale=2.0) for i in range(2)]
    xs = np.random.default_rng(0).normal(size=(80, 2))
    out = {}
    for mod in [base] + ([importlib.import_module("wncs_design.runtime._gru_v4")]
                         if _have_v4() else []):
        cr = CompiledRollout(ps, tau=10, horizon=3, kernel=mod)
        out[mod.__name__] = np.array([cr.step(x) for x in xs])
    ref = out.pop("wncs_design.runtime._gru")
    for y in out.values():
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-5)


def _have_v4() -> bool:
    from wncs_design.runtime.gru_rollout import cpu_has_v4

    try:
        return cpu_has_v4(Path("/proc/cpuinfo").read_text())
    except OSError:
        return False


# ------------------------------------------------------------------ Dask transport
def test_dask_tls_for_a_tls_address_and_a_warning_for_plain_tcp(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from wncs_design._util.executor import dask_connection_args
    from wncs_design.errors import InputError

    for k in ("WNCS_DASK_TLS_CA", "WNCS_DASK_TLS_CERT", "WNCS_DASK_TLS_KEY"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(InputError, match="WNCS_DASK_TLS_CA"):
        dask_connection_args("tls://10.0.0.5:8786")
    for k in ("ca", "cert", "key"):
        (tmp_path / f"{k}.pem").write_text("x")
    monkeypatch.setenv("WNCS_DASK_TLS_CA", str(tmp_path / "ca.pem"))
    monkeypatch.setenv("WNCS_DASK_TLS_CERT", str(tmp_path / "cert.pem"))
    monkeypatch.setenv("WNCS_DASK_TLS_KEY", str(tmp_path / "key.pem"))
    sec = dask_connection_args("tls://10.0.0.5:8786")["security"]
    assert sec.require_encryption and sec.tls_ca_file == str(tmp_path / "ca.pem")
    with pytest.warns(UserWarning, match="unencrypted"):
        assert dask_connection_args("tcp://10.0.0.5:8786") == {}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert dask_connection_args("tcp://127.0.0.1:8786") == {}   # stays on this host

"""Shared fixtures: the repository's specs, the paper's printed values, a CLI runner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"
SHARED = ROOT.parent / "shared"
#: The real WiFi round-trip trace (8,958 RTTs in ms, see ../shared/data/README.md), found only
#: relative to the repository root. It is not copied into the repository (that README asks so, and
#: it is GPL-3.0 data): the tests that read it are skipped, saying so, where it is absent.
SHARED_WIFI = SHARED / "data" / "wifi_rtt_ros2_static.csv"
#: A synthetic stand-in in the same format (tests/data/make_wifi_like.py): the real-trace tests run
#: their reading, resampling and fitting path on it everywhere, CI included.
WIFI_LIKE = ROOT / "tests" / "data" / "wifi_like_rtt_sequence.csv"
#: the sequences a real-trace test runs on: the stand-in always, the real trace where present
WIFI_SEQUENCES = [
    pytest.param(WIFI_LIKE, id="wifi-like"),
    pytest.param(SHARED_WIFI, id="real", marks=pytest.mark.skipif(
        not SHARED_WIFI.exists(), reason=f"shared real WiFi trace {SHARED_WIFI} is absent: not run")),
]

# eq. (35), printed to 4 decimals
PAPER_AD = np.array([[1.0003, 0.0050, 0.0091, 0.0009],
                     [0.1238, 1.0003, 3.5527, 0.3547],
                     [0.0, 0.0, 0.9957, 0.0046],
                     [0.0, 0.0, -1.6559, 0.8347]])
PAPER_BD = np.array([[-0.0091], [-3.5527], [0.0043], [1.6559]])
# Section V-B, printed gains
PAPER_F0 = np.array([[1.9624, 0.3927, 2.4459, 0.7679]])
PAPER_F1 = np.array([[-53.643, -10.832, -92.426, -22.881]])
PAPER_G = np.array([[-0.002]])
PAPER_H0 = np.array([[-1.4459]])
PAPER_K = np.array([[-0.3316, 0.7418], [-18.6057, 40.4547], [0.1814, -0.3322],
                    [8.7146, -18.7541]])


@pytest.fixture(scope="session")
def default_spec_file() -> Path:
    return SPECS / "pendulum_manipulator.yaml"


@pytest.fixture(scope="session")
def paper_spec(default_spec_file):
    from wncs_design.spec.loader import load_spec

    return load_spec(default_spec_file)


@pytest.fixture(scope="session")
def paper_plant(paper_spec):
    return paper_spec.plant.build()


@pytest.fixture(scope="session")
def paper_gains_file(tmp_path_factory) -> Path:
    """The paper's printed gains imported into a gain file."""
    from wncs_design.design.importer import import_gains
    from wncs_design.formats.gainfile import write_gains

    out = tmp_path_factory.mktemp("paper") / "paper.h5"
    write_gains(out, import_gains(SPECS / "paper_gains.yaml"))
    return out


def run_wncs(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the real console entry point in a subprocess (exit codes and stderr as a user sees)."""
    return subprocess.run([sys.executable, "-m", "wncs_cli.main", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout)


@pytest.fixture()
def wncs():
    return run_wncs


# ----------------------------------------------------------------------------- fuzzing
# hypothesis profiles of tests/test_fuzz.py, chosen by WNCS_FUZZ_PROFILE: "ci" (.ci/run sets
# it) runs 10,000 cases per test (2,000 for the gain-file, RUN.h5, predictor and sweep readers:
# test_fuzz's HEAVY_CASES), "full" 10,000 for every test, "dev" (the default, a local run)
# 300; all derandomized (fixed seed), no example database, no deadline (the readers' size
# limits, not a clock, exclude hangs). Derandomized is not the same cases whatever ran before:
# hypothesis also draws constants found in the local modules already imported
# (hypothesis.internal.conjecture.providers._get_local_constants), so test_fuzz.py alone draws
# other cases than after the earlier tests of the full suite. To rerun CI's cases, run the
# README's test command (a spec-loader bug found in CI on 2026-12-17 did not show with
# test_fuzz.py alone).
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    pass
else:
    import os as _os

    _common = dict(deadline=None, derandomize=True, database=None, print_blob=False,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                          HealthCheck.data_too_large])
    settings.register_profile("ci", max_examples=10_000, **_common)
    settings.register_profile("full", max_examples=10_000, **_common)
    settings.register_profile("dev", max_examples=300, **_common)
    settings.load_profile(_os.environ.get("WNCS_FUZZ_PROFILE", "dev"))


def pytest_terminal_summary(terminalreporter):
    mod = sys.modules.get("test_fuzz")
    cases = getattr(mod, "CASES", None)
    if cases:
        terminalreporter.write_sep("-", "fuzz cases run")
        out = getattr(mod, "OUTCOMES", {})
        for name, n in sorted(cases.items()):
            split = {o: out.get((name, o), 0) for o in ("valid", "DataError")}
            more = f" ({split['valid']} valid, {split['DataError']} DataError)" if any(
                split.values()) else ""
            terminalreporter.write_line(f"{name}: {n}{more}")

"""Tests of wncs_design._util.executor.map_tasks: serial, local process pool, real Dask LocalCluster."""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from wncs_design._util.executor import blas_threads, map_tasks, single_threaded_blas
from wncs_design.errors import InputError


def _square(x: int) -> int:
    return x * x


def _pid_and_blas(_: int) -> tuple[int, int | None]:
    return os.getpid(), blas_threads()


def _fail_on(x: int, bad: int) -> int:
    if x == bad:
        raise ValueError(f"task {x} failed")
    return x


def _eig_radius(seed: int) -> float:
    M = np.random.default_rng(seed).standard_normal((30, 30))
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_serial_and_empty():
    assert map_tasks(_square, []) == []
    assert map_tasks(_square, range(7), workers=1) == [x * x for x in range(7)]


def test_local_pool_keeps_order_and_uses_processes():
    items = list(range(40))
    assert map_tasks(_square, items, workers=2) == [x * x for x in items]
    out = map_tasks(_pid_and_blas, range(8), workers=2)
    assert all(pid != os.getpid() for pid, _ in out)
    if blas_threads() is not None:  # OpenBLAS present: workers run it single-threaded
        assert all(b == 1 for _, b in out)


def test_local_pool_matches_serial_numerics():
    seeds = list(range(12))
    assert map_tasks(_eig_radius, seeds, workers=2) == [_eig_radius(s) for s in seeds]


def test_local_pool_raises_task_error():
    with pytest.raises(ValueError, match="task 3 failed"):
        map_tasks(functools.partial(_fail_on, bad=3), range(10), workers=2)


def test_bad_workers():
    with pytest.raises(InputError, match="workers"):
        map_tasks(_square, [1, 2], workers=0)


def test_progress_bar_goes_to_stderr(capsys):
    assert map_tasks(_square, range(5), workers=1, desc="squares", progress=True) == [
        0, 1, 4, 9, 16]
    cap = capsys.readouterr()
    assert cap.out == "" and "squares" in cap.err


def test_single_threaded_blas_restores():
    before = blas_threads()
    if before is None:
        pytest.skip("no OpenBLAS loaded")
    with single_threaded_blas():
        assert blas_threads() == 1
    assert blas_threads() == before


def test_bad_scheduler_address():
    with pytest.raises(InputError, match="cannot connect to the Dask scheduler"):
        map_tasks(_square, [1, 2], scheduler="nonsense://nowhere")


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
        silence_logs=40,
    )
    try:
        yield cluster
    finally:
        cluster.close()


def test_dask_local_cluster(dask_cluster):
    """A real two-process LocalCluster: results in order, computed in other processes."""
    items = list(range(25))
    assert map_tasks(_square, items, scheduler=dask_cluster.scheduler_address) == [
        x * x for x in items]
    out = map_tasks(_pid_and_blas, range(6), scheduler=dask_cluster.scheduler_address)
    assert all(pid != os.getpid() for pid, _ in out)
    seeds = list(range(6))
    assert map_tasks(_eig_radius, seeds, scheduler=dask_cluster.scheduler_address) == [
        _eig_radius(s) for s in seeds]


def test_dask_raises_task_error(dask_cluster):
    with pytest.raises(ValueError, match="task 2 failed"):
        map_tasks(functools.partial(_fail_on, bad=2), range(5),
                  scheduler=dask_cluster.scheduler_address)

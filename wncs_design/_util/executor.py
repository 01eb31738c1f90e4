"""One place that runs independent tasks in parallel: a local process pool by default, a Dask
cluster when a scheduler address is given. Nothing else in wncs knows which one runs.

``map_tasks(fn, items)`` returns ``[fn(x) for x in items]`` in order. ``fn`` must be picklable
(a module-level function, or ``functools.partial`` of one). Progress goes to stderr.

Parallel workers run their BLAS single-threaded (``blas_threads(1)``): each task is a small
dense problem, and N processes x N OpenBLAS threads on N cores oversubscribe the machine (a
405-square eigvals measured 20x slower that way on the shared 2-core machine).

Dask transport: a ``tls://`` scheduler address connects with TLS and requires encryption; the
CA, certificate and key files are named by the environment variables WNCS_DASK_TLS_CA,
WNCS_DASK_TLS_CERT and WNCS_DASK_TLS_KEY (else by dask's own ``distributed.comm.tls`` config).
Any other address beyond loopback gets a warning: tasks and results are pickles, sent
unencrypted and unauthenticated, and unpickling runs code, so a plain ``tcp://`` scheduler
must be on a trusted network.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from ..errors import DependencyError, InputError

T = TypeVar("T")
R = TypeVar("R")

_BLAS_SYMBOLS = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
    ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)


def _openblas_handles() -> list[tuple[Any, Any]]:
    """(set, get) pairs for every OpenBLAS loaded in this process (numpy's and scipy's)."""
    paths: set[str] = set()
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                p = line.split()[-1]
                if "openblas" in p.lower() and ".so" in p:
                    paths.add(p)
    except OSError:  # pragma: no cover - non-Linux
        return []
    out = []
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:  # pragma: no cover
            continue
        for s, g in _BLAS_SYMBOLS:
            if hasattr(lib, s) and hasattr(lib, g):
                out.append((getattr(lib, s), getattr(lib, g)))
                break
    return out


def blas_threads(n: int | None = None) -> int | None:
    """Set the OpenBLAS thread count of this process to ``n`` (None: only query).

    Returns the previous count (of the first OpenBLAS found), or None when no OpenBLAS is loaded
    (other BLAS libraries are left alone). Imports numpy and scipy.linalg first so both are seen.
    """
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    prev = None
    for set_, get in _openblas_handles():
        cur = int(get())
        prev = cur if prev is None else prev
        if n is not None:
            set_(int(n))
    return prev


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with one BLAS thread, restoring the previous count afterwards."""
    prev = blas_threads(1)
    try:
        yield
    finally:
        if prev is not None:
            blas_threads(prev)


class _OneBlasThread:
    """Picklable wrapper: set BLAS to one thread in the worker (once), then call ``fn``."""

    _done = False

    def __init__(self, fn: Callable) -> None:
        self.fn = fn

    def __call__(self, x: Any) -> Any:
        if not _OneBlasThread._done:
            blas_threads(1)
            _OneBlasThread._done = True
        return self.fn(x)


def default_workers() -> int:
    """Number of local worker processes: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _progress(total: int, desc: str | None, enabled: bool | None):
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty() and desc is not None
    return tqdm(total=total, desc=desc, disable=not enabled, file=sys.stderr, leave=False)


def map_tasks(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    desc: str | None = None,
    progress: bool | None = None,
) -> list[R]:
    """Apply ``fn`` to every item, in parallel, and return the results in the items' order.

    scheduler : Dask scheduler address ("tcp://host:8786"); None runs on a local process pool.
    workers : local pool size (default: available CPUs); 1 runs serially in this process.
    desc : progress-bar label. progress : force the bar on/off (default: on when stderr is a
    terminal and desc is given).
    The first task that raises stops the map: the others are cancelled and its error is raised.
    """
    items = list(items)
    if not items:
        return []
    if workers is not None and workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    results: list[Any] = [None] * len(items)
    bar = _progress(len(items), desc, progress)
    try:
        if scheduler is not None:
            return _map_dask(fn, items, scheduler, bar)
        n = workers or default_workers()
        if n <= 1 or len(items) == 1:
            for i, x in enumerate(items):
                results[i] = fn(x)
                bar.update(1)
            return results
        pool = ProcessPoolExecutor(max_workers=min(n, len(items)))
        try:
            wrapped = _OneBlasThread(fn)
            futs = {pool.submit(wrapped, x): i for i, x in enumerate(items)}
            pending = set(futs)
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for f in done:
                    results[futs[f]] = f.result()  # raises the task's error
                    bar.update(1)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return results
    finally:
        bar.close()


TLS_ENV = ("WNCS_DASK_TLS_CA", "WNCS_DASK_TLS_CERT", "WNCS_DASK_TLS_KEY")


def dask_connection_args(scheduler: str) -> dict:
    """Keyword arguments of ``dask.distributed.Client`` for ``scheduler``: a TLS ``Security``
    for ``tls://`` (files from TLS_ENV or dask's config, InputError when there are none); for
    another address beyond loopback, a UserWarning (pickles in clear text) and no arguments."""
    import ipaddress
    import socket
    import warnings
    from urllib.parse import urlsplit

    if scheduler.startswith("tls://"):
        import dask
        from distributed.security import Security

        ca, cert, key = (os.environ.get(k) for k in TLS_ENV)
        ca = ca or dask.config.get("distributed.comm.tls.ca-file", None)
        cert = cert or dask.config.get("distributed.comm.tls.client.cert", None)
        key = key or dask.config.get("distributed.comm.tls.client.key", None)
        if not ca:
            raise InputError(f"{scheduler}: TLS needs a CA file: set {', '.join(TLS_ENV)} (or "
                             "dask's distributed.comm.tls config)")
        for name, f in zip(TLS_ENV, (ca, cert, key), strict=True):
            if f and not os.path.isfile(f):
                raise InputError(f"{name}: no such file {f!r}")
        return {"security": Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key,
                                     require_encryption=True)}
    host = urlsplit(scheduler if "://" in scheduler else f"tcp://{scheduler}").hostname or ""
    try:
        local = ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        local = False
    if not local:
        warnings.warn(f"Dask scheduler {scheduler}: tasks and results travel as pickles, "
                      "unencrypted and unauthenticated; use a tls:// address (see "
                      "wncs_design._util.executor) unless the network is trusted", UserWarning,
                      stacklevel=3)
    return {}


def _map_dask(fn: Callable, items: Sequence, scheduler: str, bar) -> list:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise DependencyError(
            "a Dask scheduler was given but dask.distributed is not installed; "
            "install it with: pip install 'wncs[dask]'"
        ) from e
    kw = dask_connection_args(scheduler)
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False, **kw)
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"cannot connect to the Dask scheduler at {scheduler!r}: {e}") from e
    try:
        name = getattr(fn, "__name__", None) or getattr(getattr(fn, "func", None), "__name__", "task")
        tag = uuid.uuid4().hex[:12]
        keys = [f"wncs-{name}-{tag}-{i}" for i in range(len(items))]
        futs = client.map(_OneBlasThread(fn), items, key=keys, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        results: list[Any] = [None] * len(items)
        try:
            # loop=: with set_as_default=False there is no default client for as_completed
            for f in dask_completed(futs, loop=client.loop):
                results[index[f.key]] = f.result()
                bar.update(1)
        except BaseException:
            client.cancel(futs)
            raise
        return results
    finally:
        client.close()

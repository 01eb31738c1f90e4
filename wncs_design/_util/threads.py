"""BLAS threads for many small dense problems.

The report recomputes spectra of matrices up to ~150 square (rho(Phi(d)) (15) for d = 0 .. 120,
the certificate's blocks): on such sizes OpenBLAS's thread pool costs more than it gains, and on
a shared machine (more busy threads than cores) far more. Measured on the default spec's gains
(2 cores, load ~7): the rho(Phi(d)) curve takes 8.2 s with the default pool, 1.5 s with one
thread. Results are the same either way (LAPACK's algorithms do not depend on the thread count
for these routines beyond rounding order).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Limit the BLAS pool to one thread inside the block (threadpoolctl), restored after."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield

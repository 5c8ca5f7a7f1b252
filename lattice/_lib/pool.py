"""Worker processes for lattice runs: spawned, each pinned to a number of BLAS threads.

A spawn context starts every worker from a clean interpreter, so no BLAS or OpenMP pool of the
parent is inherited half-initialised; the parent's malloc policy is not inherited either, so a
worker applies it itself (:func:`lattice._lib.memory.keep_freed_memory`).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os

from .memory import keep_freed_memory

__all__ = ["BLAS_VARIABLES", "pin_threads", "init_worker", "process_pool"]

#: environment variables that size the BLAS / OpenMP thread pools
BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                  "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def pin_threads(threads: int) -> None:
    """Limit BLAS/OpenMP to ``threads`` in this process (loaded libraries and later ones)."""
    for var in BLAS_VARIABLES:
        os.environ[var] = str(threads)
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=threads)


def init_worker(threads: int, keep_freed: bool) -> None:
    """A pool worker's initializer: pin its threads and, when ``keep_freed``, keep freed memory."""
    pin_threads(threads)
    if keep_freed:
        keep_freed_memory()


def process_pool(workers: int, threads: int, keep_freed: bool = False) -> cf.ProcessPoolExecutor:
    """A spawn pool of ``workers`` processes, each pinned to ``threads`` BLAS threads (and keeping
    freed memory when ``keep_freed``: the setting of the parent is not inherited by spawn)."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=init_worker, initargs=(threads, keep_freed))

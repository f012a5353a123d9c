"""Forked worker pools whose BLAS runs one thread per worker."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


def forkable() -> bool:
    """Whether this process can fork a pool: the platform has fork, and this is not itself a
    daemonic pool worker (which may not have children)."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


@contextmanager
def forked_pool(n_jobs: int) -> Iterator[Any]:
    """A ``multiprocessing`` pool of ``n_jobs`` forked processes whose BLAS runs one thread each.

    NumPy's OpenBLAS starts a thread per core in every process: two forked workers then run four
    BLAS threads on two cores, and each worker's small matrix products slow down 1.5-2x
    (measured: the mustard bottle's 7 animation plans took 0.61 s in 2 workers against 0.57 s in
    one process, and 0.32 s with one BLAS thread per worker).  The limit is set in this process
    before forking (the workers inherit it) and lifted when the pool is closed.
    """
    import multiprocessing as mp

    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"), mp.get_context("fork").Pool(n_jobs) as pool:
        yield pool


def resolve_jobs(jobs: int | None) -> int:
    """Worker processes for ``jobs`` (None or 0: every core this process may run on)."""
    import os

    from graspmatch.errors import OptionError

    if jobs is None or jobs == 0:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # not on Linux
            return max(1, os.cpu_count() or 1)
    if jobs < 0:
        raise OptionError(f"--jobs must be 0 (all cores) or a positive number, got {jobs}")
    return int(jobs)

"""Forked worker pools whose BLAS runs one thread per worker."""

from __future__ import annotations

import contextlib
import weakref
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


def in_order(fn: Any, n: int) -> list[Any]:
    """``[fn(0), ..., fn(n - 1)]`` in this process, in order (what :meth:`IdleCores.map` gives)."""
    return [fn(k) for k in range(n)]


def _fork_with_pipe(work: Any, at_exit: Any = None) -> tuple[int, int] | None:
    """Fork a child that runs ``work()``, pickles its value into a pipe, runs ``at_exit()`` (if
    given, whatever happened) and ends: (its pid, the pipe's read end) here, or None when no
    child or pipe could be had (the child never returns from this call)."""
    import os
    import pickle

    r = w = -1
    try:
        r, w = os.pipe()
        pid = os.fork()
    except OSError:
        for fd in (r, w):
            if fd >= 0:
                os.close(fd)
        return None
    if pid == 0:
        code = 1
        try:
            os.close(r)
            value = work()
            with os.fdopen(w, "wb") as f:
                pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
            code = 0
        finally:
            if at_exit is not None:
                at_exit()
            os._exit(code)
    os.close(w)
    return pid, r


def _collect(pid: int, r: int) -> tuple[bool, Any, int]:
    """A :func:`_fork_with_pipe` child's (whether its value came, the value, its exit status),
    waiting for it; the read end is closed."""
    import os
    import pickle

    try:
        with os.fdopen(r, "rb") as f:
            value, ok = pickle.load(f), True
    except Exception:  # the child failed before its value was whole
        value, ok = None, False
    _, status = os.waitpid(pid, 0)
    return ok and status == 0, value, status


class IdleCores:
    """The busy processes of a forked pool, counted in shared memory, so that a worker with a
    long task that splits into independent chunks can give some of them to a helper process it
    forks while one of the pool's cores is idle (:meth:`map`).

    Made in the pool's parent before the pool forks (the workers inherit it); each pool task
    runs inside :meth:`working`.  A synthesis whose first poses include one long alignment (a
    ball's own pose on a ball: one pruning round of 15k candidates, 3 s) otherwise keeps one
    core busy while the other waits for it.
    """

    def __init__(self, n_cores: int) -> None:
        import multiprocessing as mp

        self.n_cores = int(n_cores)
        self._busy = mp.get_context("fork").Value("i", 0)

    @property
    def busy(self) -> int:
        """Processes counted as working now (pool tasks and helpers)."""
        return int(self._busy.value)

    def _add(self, k: int) -> None:
        with self._busy.get_lock():
            self._busy.value += k

    @contextmanager
    def working(self) -> Iterator[None]:
        """Count this process as busy while the block runs (a pool task)."""
        self._add(1)
        try:
            yield
        finally:
            self._add(-1)

    def _claim(self) -> bool:
        """Count one more busy process if a core is idle; whether it was."""
        with self._busy.get_lock():
            if self._busy.value >= self.n_cores:
                return False
            self._busy.value += 1
            return True

    def map(self, fn: Any, n: int) -> list[Any]:
        """``[fn(0), ..., fn(n - 1)]``: this process takes the chunks in turn, and before each
        one, while a core is idle and at least two chunks are left, forks a helper that takes
        chunks from the same counter and sends its results back when the counter runs out.

        ``fn(k)`` must depend on ``k`` alone (not on what ran before it in this process), so
        the list is the same whoever computed each chunk; a chunk whose helper failed is computed
        here.  Helpers are forked only from a single-threaded process (a pool worker).
        """
        import multiprocessing as mp
        import os
        import threading

        nxt = mp.get_context("fork").Value("i", 0)

        def take() -> int:
            with nxt.get_lock():
                k = int(nxt.value)
                nxt.value = k + 1
            return k

        def helper() -> dict[int, Any]:  # chunks until none are left
            mine = {}
            while (k := take()) < n:
                mine[k] = fn(k)
            return mine

        results: dict[int, Any] = {}
        helpers: list[tuple[int, int]] = []  # (pid, read end of its pipe)
        helpers_possible = True
        try:
            while True:
                if helpers_possible and n - int(nxt.value) >= 2 and threading.active_count() == 1 and self._claim():
                    child = _fork_with_pipe(helper, at_exit=lambda: self._add(-1))
                    if child is None:  # no process or pipe to be had: this process does it all
                        self._add(-1)
                        helpers_possible = False
                        continue
                    helpers.append(child)
                k = take()
                if k >= n:
                    break
                results[k] = fn(k)
        finally:
            for pid, r in helpers:
                ok, mine, status = _collect(pid, r)
                if ok:
                    results.update(mine)
                if os.WIFSIGNALED(status):  # killed before it could uncount itself
                    self._add(-1)
        return [results[k] if k in results else fn(k) for k in range(n)]


class Forked:
    """``fn()`` computed in a forked child process while this one goes on; :meth:`result` waits
    for it and returns it.

    Where no child can be forked (no fork on the platform, no process to be had) or the child
    fails, :meth:`result` computes ``fn()`` here instead, so the value is the same either way.
    ``fn`` must return something picklable, and should not write to the terminal: the child
    may be forked while another thread of this process (a progress bar's) holds the stream.
    """

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self._child: tuple[int, int] | None = None
        if not forkable():
            return

        def quiet() -> Any:
            import warnings

            warnings.simplefilter("ignore")
            return fn()

        self._child = _fork_with_pipe(quiet)
        if self._child is not None:
            # a child never asked for (an error on the way) is reaped when this object goes
            self._reaper = weakref.finalize(self, _reap, *self._child)

    @property
    def pid(self) -> int | None:
        """The child's process id while it is pending, else None."""
        return None if self._child is None else self._child[0]

    def result(self) -> Any:
        """The child's value (waiting for it), or ``fn()`` computed here."""
        if self._child is None:
            return self.fn()
        child, self._child = self._child, None
        self._reaper.detach()
        ok, value, _ = _collect(*child)
        return value if ok else self.fn()

    def discard(self) -> None:
        """Stop waiting for the child (its value is not needed): it ends at its next write."""
        if self._child is not None:
            self._child = None
            self._reaper()


def _reap(pid: int, r: int) -> None:
    """Close the read end of a :class:`Forked` child's pipe and wait for the child."""
    import os

    with contextlib.suppress(OSError):
        os.close(r)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)

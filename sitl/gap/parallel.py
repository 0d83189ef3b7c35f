"""The one place ``crp gap`` maps work over processes: swap this for the common study runner
(local processes or a Dask scheduler) and every caller follows."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor


class ParallelMap:
    """``pm(fn, items)`` → fn(item) for each item, in order, on ``jobs`` worker processes
    (in this process when jobs is 1). The pool is started on first use and kept until
    ``close``: the continuous fits map a handful of re-simulations at a time, and a pool per
    call would pay the workers' start-up every time."""

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs or os.cpu_count() or 1
        self._pool: ProcessPoolExecutor | None = None

    def __call__(self, fn: Callable, items: Iterable) -> Iterator:
        items = list(items)
        if self.jobs == 1 or (len(items) <= 1 and self._pool is None):
            return map(fn, items)
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs)
        chunk = max(1, min(8, len(items) // (4 * self.jobs)))
        return self._pool.map(fn, items, chunksize=chunk)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> ParallelMap:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

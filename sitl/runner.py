"""The one runner of every study: independent trials on local worker processes or a Dask cluster.

A study is a list of picklable tasks and a module-level function of one task. Each task carries
its own seed, so a study gives the same results in the same order whether it runs in this
process (``jobs=1``), on local workers, or on a cluster (``scheduler="tcp://HOST:8786"`` or a
``distributed.Client``): results always come back in task order, while the progress bar counts
them as they finish.

Dask is the usual way to spread Python work over machines (``pip install 'crp[cluster]'``); a
scheduler is started with ``dask scheduler`` and workers with ``dask worker tcp://HOST:8786``,
each worker needing crp installed with the ``sim`` extra. How long to wait for an unreachable
scheduler is Dask's ``distributed.comm.timeouts.connect``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

from sitl.progress import progress_bar

T = TypeVar("T")
R = TypeVar("R")


def max_local_jobs() -> int:
    """The most local processes a study may start: 4 × the cores (the command line allows the
    cores; a caller oversubscribing on purpose gets a little more, never thousands)."""
    return 4 * (os.cpu_count() or 1)


@dataclass(frozen=True)
class Workers:
    """Where a study's trials run: ``jobs`` local processes (None: every core; 1: in this
    process), or the Dask cluster at ``scheduler`` (a URL or a ``distributed.Client``)."""

    jobs: int | None = None
    scheduler: Any = None

    def __post_init__(self) -> None:
        cap = max_local_jobs()
        if self.jobs is not None and not 1 <= self.jobs <= cap:
            raise ValueError(f"jobs must be in [1, {cap}] (4 × the cores), got {self.jobs}")


def _ignore_interrupt() -> None:
    """A worker leaves Ctrl-C to the parent, which stops the pool and says so once (a worker
    that took it too would print its own traceback, one per process)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_worker(prepare: Callable[[], Any] | None) -> None:
    """A spawned worker's start: Ctrl-C left to the parent, then ``prepare`` if given."""
    _ignore_interrupt()
    if prepare is not None:
        prepare()


class Runner:
    """Runs maps of tasks; keeps its worker pool (or cluster connection) between maps, so a
    study that maps many times (the gap diagnosis) starts its workers once. Use as a context
    manager, or call :meth:`close`."""

    def __init__(self, workers: Workers | None = None, progress: bool = True,
                 prepare: Callable[[], Any] | None = None):  # fmt: skip
        """``prepare``, if given, readies a process for the tasks (loads the compiled kernel,
        reads parameter files into its caches): it runs once here before the local workers
        start, so that workers forked from this process inherit what it loaded and a campaign
        pays its start-up once, not once per worker (where workers are spawned instead, each
        runs it as it starts)."""
        self.workers = workers or Workers()
        self.progress = progress
        self.prepare = prepare
        self._pool: Executor | None = None
        self._client = None
        self._own_client = False

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._client is not None and self._own_client:
            self._client.close()
        self._client = None

    @property
    def jobs(self) -> int:
        """Local worker processes (1 when a cluster runs the tasks)."""
        if self.workers.scheduler is not None:
            return 1
        return self.workers.jobs or os.cpu_count() or 1

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], desc: str, unit: str = "trial",
            leave: bool = True) -> list[R]:  # fmt: skip
        """``[fn(t) for t in tasks]``, in order, with a progress bar ``desc``."""
        tasks = list(tasks)
        if not tasks:
            return []
        bar = progress_bar(len(tasks), self.progress, desc, unit=unit, leave=leave)
        try:
            if self.workers.scheduler is not None:
                return self._map_dask(fn, tasks, bar.update)
            if self.jobs == 1 or len(tasks) == 1:
                out = []
                for t in tasks:
                    out.append(fn(t))
                    bar.update(1)
                return out
            if self._pool is None:
                self._pool = self._start_pool(min(self.jobs, len(tasks)))
            # chunks amortise the pickling; small enough that every worker stays busy
            chunk = max(1, min(8, len(tasks) // (4 * self.jobs)))
            out = []
            for r in self._pool.map(fn, tasks, chunksize=chunk):
                out.append(r)
                bar.update(1)
            return out
        finally:
            bar.close()

    def _start_pool(self, workers: int) -> ProcessPoolExecutor:
        if self.prepare is not None and multiprocessing.get_start_method() == "fork":
            self.prepare()  # the workers fork from this process with what it loaded
            return ProcessPoolExecutor(max_workers=workers, initializer=_ignore_interrupt)
        return ProcessPoolExecutor(max_workers=workers, initializer=_start_worker,
                                   initargs=(self.prepare,))  # fmt: skip

    def _map_dask(self, fn: Callable[[T], R], tasks: list[T], tick: Callable[[int], Any]):
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise ValueError(
                "--scheduler needs Dask, which is not installed: pip install 'crp[cluster]'"
            ) from None
        if self._client is None:
            scheduler = self.workers.scheduler
            if isinstance(scheduler, Client):
                self._client = scheduler
            else:
                try:
                    # the connect time-out is Dask's own setting (distributed.comm.timeouts
                    # .connect, 30 s unless configured; DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT)
                    self._client = Client(scheduler)
                except (OSError, TimeoutError, ValueError) as exc:
                    raise ValueError(
                        f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})"
                    ) from None
                self._own_client = True
        futures = self._client.map(fn, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(tasks)
        for fut in as_completed(futures):
            out[index[fut.key]] = fut.result()
            tick(1)
        return out


def run_map(fn: Callable[[T], R], tasks: Sequence[T], desc: str,
            workers: Workers | None = None, progress: bool = True,
            unit: str = "trial", prepare: Callable[[], Any] | None = None) -> list[R]:  # fmt: skip
    """One map on a fresh :class:`Runner` (see there)."""
    with Runner(workers, progress, prepare) as runner:
        return runner.map(fn, tasks, desc, unit=unit)

"""The study runner's ``prepare``: a campaign readies its workers once, and keeps one pool for
every map run on it."""

from __future__ import annotations

import os

from sitl.runner import Runner, Workers

_PREPARED: list[int] = []  # pids of the processes that ran _prepare


def _prepare() -> None:
    _PREPARED.append(os.getpid())


def _task(x: int) -> tuple[int, int, list[int]]:
    """(x², this worker's pid, the pids its copy of _PREPARED holds)."""
    return x * x, os.getpid(), list(_PREPARED)


def test_prepare_runs_once_before_the_workers_and_they_inherit_it():
    _PREPARED.clear()
    with Runner(Workers(jobs=2), progress=False, prepare=_prepare) as runner:
        first = runner.map(_task, list(range(12)), "first")
        second = runner.map(_task, list(range(12, 20)), "second")
    assert [r[0] for r in first + second] == [x * x for x in range(20)]
    workers = {r[1] for r in first + second}
    assert os.getpid() not in workers, "the tasks ran on worker processes"
    # forked workers start with the parent's prepared state; a spawned one prepares itself
    for _, pid, prepared in first + second:
        assert prepared in ([os.getpid()], [pid])
    assert _PREPARED in ([os.getpid()], []), "prepared here at most once, for both maps"
    pools = {r[1] for r in first} | {r[1] for r in second}
    assert len(pools) <= 2, "the second map ran on the first map's pool"

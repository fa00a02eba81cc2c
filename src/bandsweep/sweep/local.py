"""The local backends: the genuine serial path, and joblib's loky worker processes that
survive a worker's death by bisecting the unfinished tasks."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from bandsweep.sweep.task import TaskFunction, _follow_parent, failed_record

#: One run's arguments to the task: ``(run_id, params, snapshot_steps)``.
Task = tuple[str, dict[str, Any], tuple[int, ...]]


def serial(tasks: Sequence[Task], task: TaskFunction) -> Iterator[dict]:
    """The genuine serial path: no joblib, no pickling, tasks run in this process."""
    import numba

    threads = numba.get_num_threads()
    try:
        for args in tasks:
            yield task(*args)
    finally:
        numba.set_num_threads(threads)  # the caller's Numba threads, as they were


def on_loky(tasks: Sequence[Task], n_jobs: int, task: TaskFunction) -> Iterator[dict]:
    """Tasks on ``n_jobs`` local worker processes (joblib's loky), in completion order.

    Each worker starts by watching its parent (:func:`_follow_parent`), so that no worker
    outlives a sweep killed with kill -9.
    """
    from joblib import Parallel, delayed, parallel_config

    # explicit backend: a caller's parallel_config must not reroute the sweep
    with parallel_config(backend="loky", initializer=_follow_parent, initargs=(os.getpid(),)):
        parallel = Parallel(
            n_jobs=n_jobs,
            return_as="generator_unordered",
            batch_size=1,  # a result is saved as soon as its run completes
            pre_dispatch="2*n_jobs",
        )
    yield from parallel(delayed(task)(*args) for args in tasks)


def _worker_death_errors() -> tuple[type[BaseException], ...]:
    from concurrent.futures.process import BrokenProcessPool

    from joblib.externals.loky.process_executor import TerminatedWorkerError

    return TerminatedWorkerError, BrokenProcessPool


def surviving_worker_deaths(
    tasks: Sequence[Task], submit: Callable[[Sequence[Task]], Iterator[dict]]
) -> Iterator[dict]:
    """Run ``tasks`` through ``submit``; when a worker dies, bisect the unfinished tasks.

    A worker death aborts the whole batch, but every result already streamed back is kept. The
    unfinished tasks are split in two halves, each run as its own batch, so innocent runs
    complete and the run that kills its worker is isolated in O(log n) restarts and recorded as
    failed.
    """
    deaths = _worker_death_errors()
    pending = [list(tasks)]
    while pending:
        batch = pending.pop()
        finished: set[str] = set()
        try:
            for record in submit(batch):
                finished.add(record["run_id"])
                yield record
        except deaths as exc:
            left = [args for args in batch if args[0] not in finished]
            if len(left) == 1:
                yield failed_record(left[0][0], _death_message(exc))
            elif left:
                half = len(left) // 2
                pending += [left[half:], left[:half]]  # pop() takes the first half next


def _death_message(exc: BaseException) -> str:
    """One line for a worker death: the error's first sentence and the exit codes if given."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    codes = [line for line in lines[1:] if "exit code" in line.lower()]
    first = lines[0].split(". ")[0] if lines else ""
    return " ".join([f"worker process died: {type(exc).__name__}: {first}", *codes])

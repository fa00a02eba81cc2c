"""Fault injection for the sweep tests, from outside the production code.

A run's faults: the runner takes its task as an argument (``run_sweep(..., task=...)``), and
:class:`FaultyTask` is the real task with a fault table as data, a module-level class so that
loky and Dask can pickle it to their worker processes. A writer's faults: ``chunks.write_chunk``
and ``write.checkpoint`` (a no-op reached at each of ``write.CHUNK_POINTS``) are replaced by the
functions below for the test's process.
"""

from __future__ import annotations

import errno
import os
import signal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from bandsweep.sweep.task import describe_error, failed_record, run_task

RAISE = "raise"
EXIT = "exit"
STOP = "stop"


@dataclass(frozen=True)
class FaultyTask:
    """:func:`run_task`, except for the runs in ``faults`` (``{run_id: "raise" | "exit" |
    "stop"}``): "raise" fails the run with an exception, recorded as run_task records one;
    "exit" ends the worker process that runs it, "stop" SIGSTOPs it (a hung worker; never the
    sweep's own process: there either fails the run)."""

    faults: Mapping[str, str]
    parent_pid: int = field(default_factory=os.getpid)

    def __call__(
        self, run_id: str, params: dict[str, Any], snapshot_steps: Sequence[int] = ()
    ) -> dict[str, Any]:
        fault = self.faults.get(run_id)
        if fault == EXIT and os.getpid() != self.parent_pid:
            os._exit(70)
        if fault == STOP and os.getpid() != self.parent_pid:
            os.kill(os.getpid(), signal.SIGSTOP)
        if fault is not None:
            what = "injected test fault" if fault == RAISE else f"injected {fault}, in-process"
            try:
                raise RuntimeError(what)
            except RuntimeError as exc:
                return failed_record(run_id, describe_error(exc), 0.0)
        return run_task(run_id, params, snapshot_steps)


@dataclass(frozen=True)
class NewerTask:
    """:func:`run_task` as code newer than the sweep's own process would run it: its results
    carry a metric the tables do not declare (a worker that imported an edited bandsweep)."""

    def __call__(
        self, run_id: str, params: dict[str, Any], snapshot_steps: Sequence[int] = ()
    ) -> dict[str, Any]:
        record = run_task(run_id, params, snapshot_steps)
        record["metrics"] = {**record["metrics"], "a_metric_from_the_future": 1.0}
        return record


def kill_at(point: str) -> Callable[[str], None]:
    """A ``write.checkpoint`` that SIGKILLs this process when a chunk write reaches ``point``."""

    def checkpoint(reached: str) -> None:
        if reached == point:
            os.kill(os.getpid(), signal.SIGKILL)

    return checkpoint


def chunk_writes(write_chunk: Callable[..., Any], *, nospace: int = 0, term_after: int = 0):
    """``write_chunk`` whose ``nospace``-th call (1-based) fails as a full disk does, before
    writing anything, and after whose ``term_after``-th call this process gets SIGTERM."""
    calls = [0]

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        if calls[0] == nospace:
            raise OSError(errno.ENOSPC, "No space left on device (injected test fault)")
        name = write_chunk(*args, **kwargs)
        if calls[0] == term_after:
            os.kill(os.getpid(), signal.SIGTERM)
        return name

    return counted

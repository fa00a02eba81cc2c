"""The Dask backend: connecting to a scheduler, and the jobs (one run, or a batch of runs) as
futures, a bounded window of them in flight, each run of a job a scheduler gives up on
recorded as failed."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

from bandsweep.sweep.local import death_message
from bandsweep.sweep.task import Job, Jobs, TaskFunction, describe_error, failed_record

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Seconds to wait for a Dask scheduler to answer and for its first worker.
WAIT_FOR_WORKERS = 30.0
#: Without workers, a Dask sweep says so this often (seconds).
NO_WORKERS_NOTE_SECONDS = 30.0


class SchedulerError(OSError):
    """The Dask scheduler cannot be reached, or has no workers."""


def connect(scheduler: str, wait: float = WAIT_FOR_WORKERS):
    """A ``distributed.Client`` of a scheduler with at least one worker.

    Raises
    ------
    SchedulerError
        No scheduler at ``scheduler``, or no worker connected to it within ``wait`` seconds.
    """
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError(
            "a Dask scheduler needs dask and distributed: pip install 'bandsweep[cluster]'"
        ) from None
    try:
        client = Client(scheduler, timeout=f"{wait}s")
    except Exception as exc:  # OSError, or ValueError/KeyError of an address Dask cannot use
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {why}") from None
    try:
        client.wait_for_workers(1, timeout=wait)
    except (OSError, TimeoutError):
        client.close()
        raise SchedulerError(
            f"no Dask worker is connected to {scheduler} (waited {wait:g} s): start some with "
            f"'dask worker {scheduler} --nthreads 1'"
        ) from None
    return client


def on_dask(
    jobs: Sequence[Job],
    client: Any,
    task: TaskFunction,
    *,
    worker_timeout: float | None = None,
    stream: Any = None,
) -> Iterator[dict]:
    """The jobs as Dask futures, a bounded window of them in flight, their records in
    completion order.

    joblib's Dask backend would run the same tasks, but it never reports a task the scheduler
    gives up on (a ``KilledWorker`` after repeated worker deaths): joblib 1.6 waits for it
    forever. Futures report it: a batch the scheduler gives up on is submitted again run by
    run, so that only the run that kills its workers is recorded as failed. When no worker is
    left, a note says so every ``NO_WORKERS_NOTE_SECONDS``, and after ``worker_timeout``
    seconds without workers a :class:`SchedulerError` ends the sweep (completed runs are
    saved by the caller).
    """
    import uuid

    from distributed import wait

    pending = iter(jobs)
    retry: list[Job] = []  # the runs of a batch given up on, each a job of its own
    in_flight: dict[str, tuple[Any, Job]] = {}  # future key -> (future, job)
    stream = sys.stderr if stream is None else stream
    alone_since: float | None = None
    last_note = -math.inf

    def top_up() -> None:
        """Keep two jobs per worker thread in flight, as workers come and go."""
        window = 2 * max(1, sum(client.nthreads().values()))
        while len(in_flight) < window and (job := _next_job(retry, pending)) is not None:
            key = f"bandsweep-{job[0][0]}-{uuid.uuid4().hex[:8]}"
            future = client.submit(Jobs(task), job, key=key, pure=False)
            in_flight[future.key] = (future, job)

    top_up()
    while in_flight:
        try:
            done, _ = wait(
                [f for f, _ in in_flight.values()], timeout=1.0, return_when="FIRST_COMPLETED"
            )
        except TimeoutError:
            done = set()
        if not done:
            now = time.monotonic()
            if client.nthreads():
                alone_since = None
                continue
            alone_since = now if alone_since is None else alone_since
            waited = now - alone_since
            if worker_timeout is not None and waited >= worker_timeout:
                raise SchedulerError(
                    f"no Dask worker has been connected to {client.scheduler.address} for "
                    f"{waited:.0f} s (--worker-timeout {worker_timeout:g}): the completed runs "
                    "are saved; start workers and run the same command again to resume"
                )
            if now - last_note >= NO_WORKERS_NOTE_SECONDS:
                last_note = now
                limit = "" if worker_timeout is None else f", giving up after {worker_timeout:g} s"
                print(
                    f"bandsweep: no Dask worker is connected to {client.scheduler.address}: "
                    f"{len(in_flight)} runs waiting for one (for {waited:.0f} s{limit}; start "
                    "workers, or Ctrl-C: the completed runs are saved)",
                    file=stream,
                    flush=True,
                )
            continue
        for future in done:
            _, job = in_flight.pop(future.key)
            if future.status != "finished" and len(job) > 1:
                retry += [(args,) for args in reversed(job)]  # popped from the end: in order
            else:
                yield from _future_records(future, job)
            future.release()
        top_up()


def _next_job(retry: list[Job], pending: Iterator[Job]) -> Job | None:
    return retry.pop() if retry else next(pending, None)


def _future_records(future, job: Job) -> list[dict]:
    if future.status == "finished":
        return future.result()
    try:  # the task never raises: an error here is the scheduler giving up on the task
        error = future.exception()
    except BaseException as exc:  # a cancelled future raises instead of returning
        error = exc
    if type(error).__name__ == "KilledWorker":
        message = death_message(error)
    else:
        message = f"Dask did not run the task: {describe_error(error)}"
    return [failed_record(run_id, message) for run_id, _, _ in job]

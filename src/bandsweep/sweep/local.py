"""The local backends: the genuine serial path, and joblib's loky worker processes that
survive a worker's death by bisecting the unfinished tasks."""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from bandsweep.engine import limits
from bandsweep.engine.params import Params
from bandsweep.sweep.task import (
    Announced,
    Job,
    TaskFunction,
    failed_record,
    run_job,
    start_worker,
)

#: While runs are in flight and none completes, a note this often (seconds).
WAIT_NOTE_SECONDS = 30.0
#: How often the parent looks at the runs in flight for one over its time limit (seconds).
TIMEOUT_POLL_SECONDS = 1.0
#: A run that a worker never said it started is timed out this much later than one that it
#: did (a worker that hung while it started, or while it said so).
WORKER_START_SECONDS = 300.0


def serial(jobs: Sequence[Job], task: TaskFunction) -> Iterator[dict]:
    """The genuine serial path: no joblib, no pickling, jobs run in this process."""
    import numba

    threads = numba.get_num_threads()
    try:
        for job in jobs:
            yield from run_job(job, task)
    finally:
        numba.set_num_threads(threads)  # the caller's Numba threads, as they were


@dataclass(frozen=True)
class RunTimeout:
    """The time limit of a run on a local worker: ``factor`` times its expected time
    (:func:`bandsweep.engine.limits.run_seconds`, from its cells and steps), at least ``floor``
    seconds, counted from when a worker starts the run (after its start-up)."""

    factor: float = limits.DEFAULT_RUN_TIMEOUT_FACTOR
    floor: float = limits.DEFAULT_RUN_TIMEOUT

    def seconds(self, params: Params) -> float:
        return max(self.floor, self.factor * limits.run_seconds(params))

    def job_seconds(self, params: Sequence[Params]) -> float:
        """The limit of a job: ``factor`` times its runs' expected time, at least ``floor``
        (a batch of 16 runs of a second waits as long as one run would, not 16 floors)."""
        return max(self.floor, self.factor * sum(limits.run_seconds(p) for p in params))

    def reason(self, params: Params, waited: float) -> str:
        """The error recorded for a run that timed out (one line)."""
        return (
            f"timed out: no result after {waited:.0f} s, above its limit of "
            f"{self.seconds(params):.0f} s ({self.factor:g} x its expected "
            f"{limits.run_seconds(params):.3g} s, at least {self.floor:g} s; --run-timeout, "
            "--run-timeout-factor): its worker hung or was stopped, and was ended"
        )


class RunTimedOut(Exception):
    """A job on a local worker went past its time limit (``run_id``, its first run's); the
    workers have been stopped."""

    def __init__(self, run_id: str, error: str, waited: float) -> None:
        super().__init__(error)
        self.run_id, self.error, self.waited = run_id, error, waited


class InFlight:
    """The runs handed to loky and not back yet, oldest first, and when each started.

    A run's clock starts when its worker says it starts it (:class:`~.task.Announced`, after
    the worker's start-up). loky's workers take the runs from one queue in order, so a run not
    said to have started is timed out only :data:`WORKER_START_SECONDS` after it became one of
    the ``n_jobs`` oldest not back.
    """

    def __init__(
        self, n_jobs: int, limits: Mapping[str, float], sizes: Mapping[str, int] | None = None
    ) -> None:
        self.n_jobs, self.limits = n_jobs, limits
        self.sizes = {} if sizes is None else sizes  # runs of each job that is a batch
        self.queued: dict[str, float | None] = {}  # run_id -> when among the oldest, or None
        self.started: dict[str, float] = {}  # run_id -> when its worker said it started
        self.lock = threading.Lock()

    def dispatched(self, run_id: str) -> None:
        with self.lock:
            self.queued[run_id] = None
            self._mark_oldest()

    def announced(self, run_id: str) -> None:
        with self.lock:
            if run_id in self.queued:  # not back already
                self.started[run_id] = time.monotonic()

    def finished(self, run_id: str) -> None:
        with self.lock:
            self.queued.pop(run_id, None)
            self.started.pop(run_id, None)
            self._mark_oldest()

    def _mark_oldest(self) -> None:
        now = time.monotonic()
        for run_id in list(self.queued)[: self.n_jobs]:
            if self.queued[run_id] is None:
                self.queued[run_id] = now

    def running(self) -> list[tuple[str, float]]:
        """``(run_id, seconds since it started)`` of the runs running, oldest first."""
        now = time.monotonic()
        with self.lock:
            return sorted(((r, now - t0) for r, t0 in self.started.items()), key=lambda x: -x[1])

    def overdue(self) -> tuple[str, float] | None:
        """A run past its limit, with its time so far, or None."""
        now = time.monotonic()
        with self.lock:
            for run_id, t0 in self.started.items():
                if now - t0 > self.limits.get(run_id, math.inf):
                    return run_id, now - t0
            for run_id, t1 in self.queued.items():
                if t1 is None or run_id in self.started:
                    continue
                if now - t1 > self.limits.get(run_id, math.inf) + WORKER_START_SECONDS:
                    return run_id, now - t1
        return None


def on_loky(
    jobs: Sequence[Job],
    n_jobs: int,
    task: TaskFunction,
    timeout: RunTimeout | None = None,
    on_wait: Callable[[str], None] | None = None,
    params: Mapping[str, Params] | None = None,
) -> Iterator[dict]:
    """Jobs on ``n_jobs`` local worker processes (joblib's loky), their records in completion
    order. A job is known by its first run (its clock; its time limit, its runs' together:
    :meth:`RunTimeout.job_seconds`).

    Each worker starts by watching its parent (:func:`_follow_parent`), so that no worker
    outlives a sweep killed with kill -9. joblib's loop runs in a thread of its own, so that
    this one can watch the runs in flight: while none completes, ``on_wait`` gets a note every
    :data:`WAIT_NOTE_SECONDS`; a run past its ``timeout`` stops the workers (the hung one
    cannot be told from the others) and raises :class:`RunTimedOut`. ``params``: each run's
    Params by run_id, when the caller has them already.
    """
    from joblib import Parallel, delayed, parallel_config

    started = _announcements()  # the workers say on it which run starts
    # explicit backend: a caller's parallel_config must not reroute the sweep
    initargs = (os.getpid(), started)
    with parallel_config(backend="loky", initializer=start_worker, initargs=initargs):
        parallel = Parallel(
            n_jobs=n_jobs,
            return_as="generator_unordered",
            batch_size=1,  # a result is saved as soon as its run completes
            pre_dispatch="2*n_jobs",
        )
    limit: dict[str, float] = {}
    if timeout is not None:
        if params is None:
            params = {run_id: Params(**fields) for job in jobs for run_id, fields, _ in job}
        limit = {job[0][0]: timeout.job_seconds([params[a[0]] for a in job]) for job in jobs}
    flight = InFlight(n_jobs, limit, {job[0][0]: len(job) for job in jobs if len(job) > 1})

    def dispatched() -> Iterator[Any]:  # joblib takes the jobs from here as it queues them
        for job in jobs:
            flight.dispatched(job[0][0])
            yield delayed(Announced(task))(job)

    results: queue.Queue[tuple[dict | None, BaseException | None]] = queue.Queue()

    def collect() -> None:
        try:
            for records in parallel(dispatched()):
                for record in records:
                    results.put((record, None))
        except BaseException as exc:  # handed to the sweep's thread, which raises it
            results.put((None, exc))
        else:
            results.put((None, None))

    thread = threading.Thread(target=collect, name="bandsweep-loky", daemon=True)
    thread.start()
    last = time.monotonic()
    ended = False
    try:
        while True:
            while not started.empty():
                flight.announced(started.get())
            try:
                record, error = results.get(timeout=TIMEOUT_POLL_SECONDS)
            except queue.Empty:
                late = flight.overdue()
                if late is not None:
                    run_id, waited = late
                    _stop_workers(parallel, thread)
                    assert timeout is not None and params is not None  # a limit: a timeout
                    reason = timeout.reason(params[run_id], waited)
                    raise RunTimedOut(run_id, reason, waited) from None
                if on_wait is not None and time.monotonic() - last >= WAIT_NOTE_SECONDS:
                    on_wait(_waiting_note(flight, limit))
                    last = time.monotonic()
                continue
            if error is not None:
                raise error
            if record is None:
                ended = True
                return
            flight.finished(record["run_id"])
            last = time.monotonic()
            yield record
    finally:
        if thread.is_alive():  # closed early (a failed write, Ctrl-C): stop the workers
            _stop_workers(parallel, thread)
        if not ended:  # a worker may have died holding the queue's lock: the next one is new
            _drop_announcements()


_queues: list[Any] = []  # this process's queue of announced runs, while its workers live


def _announcements() -> Any:
    """The queue on which the workers say which run starts: one per process, kept with its
    workers (they are the initializer's arguments: a new queue starts new workers)."""
    if not _queues:
        from joblib.externals.loky.backend import get_context

        _queues.append(get_context("loky").SimpleQueue())
    while not _queues[0].empty():  # a previous call's runs
        _queues[0].get()
    return _queues[0]


def _drop_announcements() -> None:
    if _queues:
        _queues.pop().close()


def _waiting_note(flight: InFlight, limit: Mapping[str, float]) -> str:
    running = flight.running()
    if not running:
        return "no run has started yet (the workers are starting)"
    run_id, waited = running[0]
    until = f", timed out at {limit[run_id]:.0f} s" if run_id in limit else ""
    runs = sum(flight.sizes.get(job, 1) for job, _ in running)  # a job: a run, or a batch
    return f"{runs} runs running, the oldest ({run_id}) for {waited:.0f} s{until}"


def _stop_workers(parallel: Any, thread: threading.Thread) -> None:
    """End the loky workers of ``parallel`` (SIGKILL: a stopped process too) and let its
    loop end."""
    backend = getattr(parallel, "_backend", None)
    if backend is not None:
        backend.abort_everything(ensure_ready=False)
    thread.join(30)


def _worker_death_errors() -> tuple[type[BaseException], ...]:
    from concurrent.futures.process import BrokenProcessPool

    from joblib.externals.loky.process_executor import TerminatedWorkerError

    return TerminatedWorkerError, BrokenProcessPool


def surviving_worker_deaths(
    jobs: Sequence[Job], submit: Callable[[Sequence[Job]], Iterator[dict]]
) -> Iterator[dict]:
    """Run ``jobs`` through ``submit``; when a worker dies, bisect the unfinished jobs.

    A worker death aborts the whole submission, but every result already streamed back is
    kept. The unfinished jobs are split in two halves, each submitted on its own, so innocent
    runs complete; a job of several runs left alone is split into its runs, so the run that
    kills its worker is isolated in O(log n) restarts and recorded as failed. A run past its
    time limit is recorded as failed and the others go on; a batch past its limit is run
    again run by run, each with its own limit, so only the run that hangs fails.
    """
    deaths = _worker_death_errors()
    pending = [list(jobs)]
    while pending:
        batch = pending.pop()
        finished: set[str] = set()
        try:
            for record in submit(batch):
                finished.add(record["run_id"])
                yield record
        except RunTimedOut as exc:  # a run: recorded as failed, not retried; the rest go on
            left = _unfinished(batch, finished)
            late = next((job for job in left if job[0][0] == exc.run_id), ())
            left = [job for job in left if job[0][0] != exc.run_id]
            if len(late) > 1:  # a batch: its runs alone, so that only a hung one fails
                left += [(args,) for args in late]
            elif late:
                yield failed_record(late[0][0], exc.error, exc.waited)
            if left:
                pending.append(left)
        except deaths as exc:
            left = _unfinished(batch, finished)
            if len(left) == 1 and len(left[0]) == 1:
                yield failed_record(left[0][0][0], death_message(exc))
            elif len(left) == 1:  # one batch: its runs, each a job of its own
                pending.append([(args,) for args in left[0]])
            elif left:
                half = len(left) // 2
                pending += [left[half:], left[:half]]  # pop() takes the first half next


def _unfinished(jobs: Sequence[Job], finished: set[str]) -> list[Job]:
    """The jobs with runs not yet finished, each with just those runs."""
    left = [tuple(args for args in job if args[0] not in finished) for job in jobs]
    return [job for job in left if job]


def death_message(exc: BaseException) -> str:
    """One line for a worker death: the error's first sentence and the exit codes if given."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    codes = [line for line in lines[1:] if "exit code" in line.lower()]
    first = lines[0].split(". ")[0] if lines else ""
    return " ".join([f"worker process died: {type(exc).__name__}: {first}", *codes])

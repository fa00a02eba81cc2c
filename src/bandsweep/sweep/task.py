"""The task every backend runs: one run simulated in a worker (or in this process), returned
as a plain record; a bad run is recorded, never raised. A backend hands a worker a *job*: one
run, or several the sweep batched (runs that differ only in seed, ``engine.lines``), which
:func:`run_job` simulates together, each still one record."""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bandsweep.engine.lines import batch_key, unbatchable
from bandsweep.engine.params import Params
from bandsweep.simulation.batch import simulate_batch
from bandsweep.simulation.geometry import RECORD_PARTS
from bandsweep.simulation.run import simulate, warm_up
from bandsweep.sweep.schema import PROFILE_COLUMNS, STATUS_FAILED

if TYPE_CHECKING:
    from bandsweep.sweep.spec import Run

#: A local worker process checks this often (seconds) that the sweep's process still lives.
PARENT_POLL_SECONDS = 0.5

#: What a backend calls for each run: ``task(run_id, params, snapshot_steps) -> record``.
#: The sweep's is :func:`run_task`; tests pass a wrapper of it that injects faults (a wrapper
#: run on worker processes must be picklable: a module-level function or class).
TaskFunction = Callable[[str, dict[str, Any], Sequence[int]], dict[str, Any]]
#: One run's arguments to the task: ``(run_id, params, snapshot_steps)``.
Task = tuple[str, dict[str, Any], tuple[int, ...]]
#: What a backend hands a worker: one task, or several a batch runs together (:func:`run_job`).
Job = tuple[Task, ...]

worker_ready: set[str] = set()  # per process: lattices whose kernels are loaded


def _prepare_worker(lattice: str = "square") -> None:
    """Once per process and lattice: one Numba thread (workers share the cores) and the
    lattice's kernels loaded."""
    import numba

    numba.set_num_threads(1)
    if lattice not in worker_ready:
        warm_up(lattice=lattice)
        worker_ready.add(lattice)


def _follow_parent(parent_pid: int) -> None:
    """In a local worker process (a child of the sweep's process), exit as soon as the parent
    is gone (kill -9, SIGTERM): an orphaned worker would hold ~250 MB and the parent's pipes
    for minutes, and keep loky's resource tracker (which cleans up ``/dev/shm``) waiting.

    Only loky's workers run this (as their initializer), and loky starts them as children of
    the sweep's process: a worker whose parent is another process already (re-parented to
    init or a subreaper) was orphaned while it started, and exits at once instead of
    watching nobody."""
    if os.getpid() == parent_pid or _worker_ready_parent:
        return
    if os.getppid() != parent_pid:  # the parent died before this worker was initialised
        os._exit(0)
    _worker_ready_parent.append(parent_pid)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(0)

    threading.Thread(target=watch, name="bandsweep-parent-watch", daemon=True).start()


_worker_ready_parent: list[int] = []  # per process: the parent being watched, once
_started: list[Any] = []  # per worker process: the queue on which it says a run starts


def start_worker(parent_pid: int, started: Any = None) -> None:
    """A local worker's initializer: watch the parent (:func:`_follow_parent`), and keep the
    queue on which :class:`Announced` says which run starts."""
    _follow_parent(parent_pid)
    _started[:] = [] if started is None else [started]


@dataclass(frozen=True)
class Announced:
    """``task`` run on a local worker, once the worker is ready (its kernels loaded) and has
    said so on its queue: the parent's clock of the run's time limit starts there, not while
    the worker starts or the run waits behind others."""

    task: TaskFunction

    def __call__(self, job: Job) -> list[dict[str, Any]]:
        _prepare_worker(job[0][1].get("lattice", "square"))
        if _started:
            _started[0].put(job[0][0])  # a job is known by its first run
        return run_job(job, self.task)


def run_task(
    run_id: str, params: dict[str, Any], snapshot_steps: Sequence[int] = ()
) -> dict[str, Any]:
    """Simulate one run and return its outcome as a plain record; never raises for a bad run.

    Parameters
    ----------
    run_id
        The run's content address (carried through for the parent to match results).
    params
        The resolved Params fields, seed included.
    snapshot_steps
        Steps at which to record the fields (the sweep file's ``snapshots``).

    Returns
    -------
    dict
        ``run_id``, ``status`` (ok, diverged or failed), ``error`` (None when ok), ``runtime``,
        ``steps_done``, ``metrics`` (dict), ``profiles`` (dict of arrays, None if failed) and
        ``snapshots`` (``{step: {"vx", "vy", "psi"}}``, None without snapshot steps).
    """
    _prepare_worker(params.get("lattice", "square"))
    t0 = time.perf_counter()
    try:
        # the sweep checked every run's memory against its own --max-memory before it began
        result = simulate(Params(**params), snapshot_steps=snapshot_steps, max_memory=None)
    except Exception as exc:  # one bad run must not stop the sweep: record it
        return failed_record(run_id, describe_error(exc), time.perf_counter() - t0)
    return outcome_record(run_id, result, time.perf_counter() - t0)


def outcome_record(run_id: str, result, runtime: float) -> dict[str, Any]:
    """The record of a run that completed (ok or diverged), from its ``Result``: with the
    parts its geometry fills (``Geometry.record_parts``: the fields and zones tables' rows)."""
    profiles = {"y": result.y}
    for name in PROFILE_COLUMNS[1:]:
        profiles[name] = getattr(result, f"{name}_profile")
    return {
        "run_id": run_id,
        "status": result.status,
        "error": result.message or None,
        "runtime": runtime,
        "steps_done": int(result.steps_done),
        "metrics": dict(result.metrics),
        "profiles": profiles,
        "snapshots": result.extra.get("snapshots"),
        **result.geometry.record_parts(result),
    }


def failed_record(run_id: str, error: str, runtime: float | None = None) -> dict[str, Any]:
    """The record of a run that did not complete: no metrics, no profiles."""
    return {
        "run_id": run_id,
        "status": STATUS_FAILED,
        "error": error,
        "runtime": runtime,
        "steps_done": None,
        "metrics": {},
        "profiles": None,
        "snapshots": None,
        **dict.fromkeys(RECORD_PARTS),
    }


def describe_error(exc: BaseException) -> str:
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{at}"


# -- jobs: one run, or a batch ---------------------------------------------------------------
@dataclass(frozen=True)
class Jobs:
    """``task`` as a backend runs it on a job (picklable for the workers): :func:`run_job`."""

    task: TaskFunction

    def __call__(self, job: Job) -> list[dict[str, Any]]:
        return run_job(job, self.task)


def run_job(job: Job, task: TaskFunction = run_task) -> list[dict[str, Any]]:
    """The records of a job, in its order: each run through ``task``, or, for several runs
    and the sweep's own task, the runs simulated as one batch (``simulation.batch``: each
    record that of the run alone, bit for bit, but its ``runtime``, the batch's shared). A
    batch that raises is run again run by run, so that a bad run is recorded as it would be
    alone and the others complete."""
    if len(job) == 1 or task is not run_task:
        return [task(*args) for args in job]
    _prepare_worker("square")
    t0 = time.perf_counter()
    try:
        # the sweep checked every run's memory against its own --max-memory before it began
        results = simulate_batch([Params(**params) for _, params, _ in job], max_memory=None)
    except Exception:  # one bad run must not take its batch with it: each alone
        return [task(*args) for args in job]
    runtime = (time.perf_counter() - t0) / len(job)
    return [
        outcome_record(run_id, result, runtime)
        for (run_id, _, _), result in zip(job, results, strict=True)
    ]


#: Runs per batch at most (``--batch``): 16 runs of 32 x 32 run at 1.1x the per-cell rate
#: of one 256 x 256 run (docs/performance.md, "Batches").
DEFAULT_BATCH = 16
#: Runs on lattices wider than this run alone: batches of 16 gained 1.39x per cell over one
#: run at nx = 32 and 1.16x at 64 (docs/performance.md, "Batches"), and rows of 256 cells
#: run at a batch's rate already.
BATCH_MAX_NX = 64


def tasks_of(runs: Sequence[Run], snapshot_steps: Sequence[int] = ()) -> list[Task]:
    """The sweep's runs as the backends' tasks, ``(run_id, params, snapshot_steps)``."""
    steps = tuple(snapshot_steps)
    return [(run.run_id, run.params.to_dict(), steps) for run in runs]


def runs_as_jobs(
    runs: Sequence[Run], snapshot_steps: Sequence[int] = (), batch: int = DEFAULT_BATCH,
    workers: int = 1,
) -> list[Job]:  # fmt: skip
    """:func:`jobs_of` the sweep's ``runs``: the jobs a session hands its workers."""
    params = {run.run_id: run.params for run in runs}
    return jobs_of(tasks_of(runs, snapshot_steps), batch, workers, params)


def batchable(task: Task, params: Params | None = None) -> bool:
    """Whether a task can join a batch: no snapshots, a lattice at most :data:`BATCH_MAX_NX`
    wide, and a run ``engine.lines`` batches. ``params``: the task's, when the caller has
    them already."""
    _, fields, snapshot_steps = task
    params = Params(**fields) if params is None else params
    return not snapshot_steps and params.nx <= BATCH_MAX_NX and unbatchable(params) is None


def jobs_of(
    tasks: Sequence[Task],
    batch: int = DEFAULT_BATCH,
    workers: int = 1,
    params: Mapping[str, Params] | None = None,
) -> list[Job]:
    """The tasks as jobs: runs that can batch (:func:`batchable`) and differ only in seed
    together, at most ``batch`` a job and in at least ``workers`` jobs where they are that
    many (so that every worker has a share), the others one a job; in the order of their
    first tasks. ``batch`` = 1: every run alone. ``params``: each run's Params by run_id,
    when the caller has them already."""
    groups: dict[Any, list[Task]] = {}
    for args in tasks:
        p = Params(**args[1]) if params is None else params[args[0]]
        key: Any = batch_key(p) if batch > 1 and batchable(args, p) else ("alone", args[0])
        groups.setdefault(key, []).append(args)
    jobs: list[Job] = []
    for group in groups.values():
        size = max(1, min(batch, -(-len(group) // max(1, workers))))
        jobs += [tuple(group[k : k + size]) for k in range(0, len(group), size)]
    return jobs

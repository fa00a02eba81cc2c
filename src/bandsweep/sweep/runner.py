"""Execute a sweep's run table: serially, on local worker processes (joblib/loky) or on a Dask
cluster (distributed futures). Every backend runs the same task, :func:`run_task`.

Results are streamed back as they complete and written in chunks (``store.write_chunk``), so an
interruption at any moment loses at most the runs of the chunk being collected, which the next
invocation recomputes bit for bit (seeds come from run_ids, not from the order).
"""

from __future__ import annotations

import math
import os
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bandsweep._progress import Progress
from bandsweep.params import Params
from bandsweep.sweep import store
from bandsweep.sweep.spec import Run, Sweep, expand

DEFAULT_JOBS = 2
#: Flush a chunk after this many completions at most ...
MAX_CHUNK_RUNS = 64
#: ... or when the oldest unwritten result is this old (seconds), whichever comes first.
FLUSH_SECONDS = 30.0
#: Aim for about this many chunks in a sweep: few files, but frequent saves in small sweeps.
TARGET_CHUNKS = 20
#: Test-only fault injection: "raise=<run_id>,exit=<run_id>" makes that run's task raise, or
#: its worker process die. Read in the parent and passed explicitly to the one task concerned.
TEST_FAULTS_ENV = "BANDSWEEP_TEST_FAULTS"
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Seconds to wait for a Dask scheduler to answer and for its first worker.
WAIT_FOR_WORKERS = 30.0

_worker_ready: set[str] = set()  # per process: lattices whose kernels are loaded


# -- the task -------------------------------------------------------------------------------------
def _prepare_worker(lattice: str = "square") -> None:
    """Once per process and lattice: one Numba thread (workers share the cores) and the
    lattice's kernels loaded."""
    import numba

    numba.set_num_threads(1)
    if lattice not in _worker_ready:
        from bandsweep.run import warm_up

        warm_up(lattice=lattice)
        _worker_ready.add(lattice)


def _inject_fault(fault: str | None, parent_pid: int) -> None:
    if fault == "raise":
        raise RuntimeError("injected test fault (BANDSWEEP_TEST_FAULTS)")
    if fault == "exit":
        if os.getpid() == parent_pid:  # never kill the parent (serial path, threaded Dask)
            raise RuntimeError("injected worker death (BANDSWEEP_TEST_FAULTS), in-process")
        os._exit(70)


def run_task(
    run_id: str,
    params: dict[str, Any],
    fault: str | None = None,
    parent_pid: int = -1,
    snapshot_steps: Sequence[int] = (),
) -> dict[str, Any]:
    """Simulate one run and return its outcome as a plain record; never raises for a bad run.

    Parameters
    ----------
    run_id
        The run's content address (carried through for the parent to match results).
    params
        The resolved Params fields, seed included.
    fault, parent_pid
        Test-only fault injection (see ``TEST_FAULTS_ENV``); None in normal use.
    snapshot_steps
        Steps at which to record the fields (the sweep file's ``snapshots``).

    Returns
    -------
    dict
        ``run_id``, ``status`` (ok, diverged or failed), ``error`` (None when ok), ``runtime``,
        ``steps_done``, ``metrics`` (dict), ``profiles`` (dict of arrays, None if failed) and
        ``snapshots`` (``{step: {"vx", "vy", "psi"}}``, None without snapshot steps).
    """
    from bandsweep.run import simulate

    _prepare_worker(params.get("lattice", "square"))
    t0 = time.perf_counter()
    try:
        _inject_fault(fault, parent_pid)
        result = simulate(Params(**params), snapshot_steps=snapshot_steps)
    except Exception as exc:  # one bad run must not stop the sweep: record it
        return failed_record(run_id, _describe(exc), time.perf_counter() - t0)
    return outcome_record(run_id, result, time.perf_counter() - t0)


def outcome_record(run_id: str, result, runtime: float) -> dict[str, Any]:
    """The record of a run that completed (ok or diverged), from its ``Result``."""
    profiles = {"y": result.y}
    for name in store.PROFILE_COLUMNS[1:]:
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
    }


def failed_record(run_id: str, error: str, runtime: float | None = None) -> dict[str, Any]:
    """The record of a run that did not complete: no metrics, no profiles."""
    return {
        "run_id": run_id,
        "status": store.STATUS_FAILED,
        "error": error,
        "runtime": runtime,
        "steps_done": None,
        "metrics": {},
        "profiles": None,
        "snapshots": None,
    }


def _describe(exc: BaseException) -> str:
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{at}"


def _injected_faults() -> dict[str, str]:
    """``{run_id: "raise" | "exit"}`` from ``BANDSWEEP_TEST_FAULTS`` (test-only)."""
    faults = {}
    for item in filter(None, os.environ.get(TEST_FAULTS_ENV, "").split(",")):
        kind, _, rid = item.strip().partition("=")
        faults[rid] = kind
    return faults


# -- backends -------------------------------------------------------------------------------------
Task = tuple[str, dict[str, Any], str | None, int, tuple[int, ...]]


def _tasks(runs: Sequence[Run], snapshot_steps: Sequence[int] = ()) -> list[Task]:
    faults = _injected_faults()
    pid = os.getpid()
    steps = tuple(snapshot_steps)
    return [(run.run_id, run.params.to_dict(), faults.get(run.run_id), pid, steps) for run in runs]


def _serial(tasks: Sequence[Task]) -> Iterator[dict]:
    """The genuine serial path: no joblib, no pickling, tasks run in this process."""
    import numba

    threads = numba.get_num_threads()
    try:
        for task in tasks:
            yield run_task(*task)
    finally:
        numba.set_num_threads(threads)  # the caller's Numba threads, as they were


def _on_loky(tasks: Sequence[Task], n_jobs: int) -> Iterator[dict]:
    """Tasks on ``n_jobs`` local worker processes (joblib's loky), in completion order."""
    from joblib import Parallel, delayed

    parallel = Parallel(
        n_jobs=n_jobs,
        backend="loky",  # explicit: a caller's parallel_config must not reroute the sweep
        return_as="generator_unordered",
        batch_size=1,  # a result is saved as soon as its run completes
        pre_dispatch="2*n_jobs",
    )
    yield from parallel(delayed(run_task)(*task) for task in tasks)


def _worker_death_errors() -> tuple[type[BaseException], ...]:
    from concurrent.futures.process import BrokenProcessPool

    from joblib.externals.loky.process_executor import TerminatedWorkerError

    return TerminatedWorkerError, BrokenProcessPool


def _surviving_worker_deaths(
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
            left = [task for task in batch if task[0] not in finished]
            if len(left) == 1:
                yield failed_record(left[0][0], _death_message(exc))
            elif left:
                half = len(left) // 2
                pending += [left[half:], left[:half]]  # pop() takes the first half next


class SchedulerError(OSError):
    """The Dask scheduler cannot be reached, or has no workers."""


def connect(scheduler: str, wait: float = WAIT_FOR_WORKERS):
    """A ``distributed.Client`` of a scheduler with at least one worker.

    Raises
    ------
    SchedulerError
        No scheduler at ``scheduler``, or no worker connected to it within ``wait`` seconds.
    """
    from distributed import Client

    try:
        client = Client(scheduler, timeout=f"{wait}s")
    except OSError as exc:
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        client.wait_for_workers(1, timeout=wait)
    except (OSError, TimeoutError):
        client.close()
        raise SchedulerError(
            f"no Dask worker is connected to {scheduler} (waited {wait:g} s): start some with "
            f"'dask worker {scheduler} --nthreads 1'"
        ) from None
    return client


def _death_message(exc: BaseException) -> str:
    """One line for a worker death: the error's first sentence and the exit codes if given."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    codes = [line for line in lines[1:] if "exit code" in line.lower()]
    first = lines[0].split(". ")[0] if lines else ""
    return " ".join([f"worker process died: {type(exc).__name__}: {first}", *codes])


def execute(
    runs: Sequence[Run], *, jobs: int = DEFAULT_JOBS, client=None, snapshot_steps=()
) -> Iterator[dict]:
    """Records of ``runs`` in completion order, on the chosen backend.

    With a Dask ``client`` the runs go to its cluster's workers; otherwise ``jobs`` local
    processes (loky), and ``jobs=1`` runs in this process without joblib. Every run records
    its fields at ``snapshot_steps``.
    """
    tasks = _tasks(runs, snapshot_steps)
    if client is not None:
        yield from _on_dask(tasks, client)
    elif jobs == 1:
        yield from _serial(tasks)
    else:
        yield from _surviving_worker_deaths(tasks, lambda batch: _on_loky(batch, jobs))


def _on_dask(tasks: Sequence[Task], client) -> Iterator[dict]:
    """The tasks as Dask futures, a bounded window of them in flight, in completion order.

    joblib's Dask backend would run the same tasks, but it never reports a task the scheduler
    gives up on (a ``KilledWorker`` after repeated worker deaths): joblib 1.6 waits for it
    forever. Futures report it, so that run alone is recorded as failed.
    """
    import uuid

    from distributed import as_completed

    pending = iter(tasks)
    run_ids: dict[str, str] = {}  # future key -> run_id of the runs in flight
    completed = as_completed()

    def top_up() -> None:
        """Keep two runs per worker thread in flight, as workers come and go."""
        window = 2 * max(1, sum(client.nthreads().values()))
        while len(run_ids) < window and (task := next(pending, None)) is not None:
            key = f"bandsweep-{task[0]}-{uuid.uuid4().hex[:8]}"
            future = client.submit(run_task, *task, key=key, pure=False)
            run_ids[future.key] = task[0]
            completed.add(future)

    top_up()
    for future in completed:
        yield _future_record(future, run_ids.pop(future.key))
        future.release()
        top_up()


def _future_record(future, run_id: str) -> dict:
    if future.status == "finished":
        return future.result()
    try:  # run_task never raises: an error here is the scheduler giving up on the task
        error = future.exception()
    except BaseException as exc:  # a cancelled future raises instead of returning
        error = exc
    if type(error).__name__ == "KilledWorker":
        return failed_record(run_id, _death_message(error))
    return failed_record(run_id, f"Dask did not run the task: {_describe(error)}")


# -- a session ------------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    """What one invocation of a sweep did."""

    out: Path
    total: int  # runs in the table
    skipped: int  # already done before this session
    counts: Counter = field(default_factory=Counter)  # ok / diverged / failed of this session
    wall_time: float = 0.0
    errors: dict[str, str] = field(default_factory=dict)  # run_id -> error of failed runs
    interrupted: bool = False

    @property
    def exit_code(self) -> int:
        """1 when some run of this session failed, else 0."""
        return 1 if self.counts[store.STATUS_FAILED] else 0

    def summary(self) -> str:
        """The end-of-sweep line: counts, runs already done, wall time, directory."""
        ran = sum(self.counts.values())
        parts = [f"{self.counts[s]} {s}" for s in store.STATUSES]
        return (
            f"bandsweep: {ran} runs ({', '.join(parts)}), {self.skipped} already done, "
            f"wall time {self.wall_time:.1f} s -> {self.out}"
        )


@dataclass
class ChunkWriter:
    """Collects completed records and writes them as parts: every ``every`` records or when
    the oldest unwritten one is ``seconds`` old, and on :meth:`flush`."""

    out: Path
    table_rows: dict[str, dict]  # run_id -> its row of the run table
    metric_types: dict
    extra_columns: Sequence[str]
    provenance: dict
    every: int
    seconds: float
    buffer: list[dict] = field(default_factory=list)
    oldest: float = 0.0  # monotonic time of the oldest unwritten record
    parts: list[str] = field(default_factory=list)

    def add(self, record: dict) -> None:
        """Buffer one completed run (joined with its run-table row); flush when due."""
        row = {**self.table_rows[record["run_id"]], **record, "completed_at": store.utc_now()}
        if not self.buffer:
            self.oldest = time.monotonic()
        self.buffer.append(row)
        if len(self.buffer) >= self.every or time.monotonic() - self.oldest >= self.seconds:
            self.flush()

    def flush(self) -> None:
        """Write the buffered runs as one chunk."""
        if self.buffer:  # cleared only once written: a failed write can be tried again
            self.parts.append(
                store.write_chunk(
                    self.out, self.buffer, self.metric_types, self.extra_columns, self.provenance
                )
            )
            self.buffer = []


def chunk_size(n_runs: int) -> int:
    """Runs per chunk: about ``TARGET_CHUNKS`` chunks, between 1 and ``MAX_CHUNK_RUNS`` runs."""
    return min(MAX_CHUNK_RUNS, max(1, math.ceil(n_runs / TARGET_CHUNKS)))


def pending_runs(runs: Sequence[Run], out: Path, exclude_parts: Iterable[str]) -> list[Run]:
    """The runs not done yet; refuses a directory whose runs were made with other seeds."""
    done = store.done_runs(out, exclude_parts)
    for run in runs:
        if run.run_id in done and done[run.run_id] != run.seed:
            raise store.StoreError(
                f"{out} holds run {run.run_id} with seed {done[run.run_id]}, but this sweep gives "
                f"it seed {run.seed} (another root seed?): use --force to recompute, or --out"
            )
    return [run for run in runs if run.run_id not in done]


@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep (see :func:`run_sweep` for each option)."""

    jobs: int = DEFAULT_JOBS
    scheduler: str | None = None
    force: bool = False
    quiet: bool = False
    command: tuple[str, ...] | None = None
    flush_every: int | None = None
    flush_seconds: float = FLUSH_SECONDS
    stream: Any = None

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs={self.jobs!r} must be an integer >= 1")


def run_sweep(sweep: Sweep, out: str | Path, **options: Any) -> SweepOutcome:
    """Run every run of ``sweep`` not yet done in ``out``, writing results as they complete.

    Parameters
    ----------
    sweep
        A checked sweep (:func:`bandsweep.sweep.spec.load_sweep`).
    out
        The sweep directory; created only once every run has been validated.
    jobs : int, default 2
        Local worker processes; 1 runs serially in this process, without joblib.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): run on its workers instead.
    force : bool, default False
        Recompute runs already done. The old parts are deleted once every run has been
        recomputed; until then (an interrupted ``--force``) the next invocation carries on.
    quiet : bool, default False
        No progress bar or progress lines.
    command : sequence of str, optional
        The command line to record in the manifest (default ``sys.argv``).
    flush_every, flush_seconds : int, float, optional
        Chunking: write a part every ``flush_every`` completions (default from
        :func:`chunk_size`) or ``flush_seconds`` after the oldest unwritten one.
    stream : file, optional
        Where progress goes (default ``sys.stderr``).

    Returns
    -------
    SweepOutcome
        Counts, wall time and errors; ``exit_code`` is 1 when some run failed.

    Raises
    ------
    SweepError, StoreError, SchedulerError
        Before anything is written: an invalid run, a directory in use or made with other
        seeds, a scheduler that cannot be reached or has no workers.
    KeyboardInterrupt
        After saving every completed run.
    """
    opts = SweepOptions(**options)
    t0 = time.perf_counter()
    out = Path(out)
    runs = expand(sweep)  # validates every run before the directory exists
    client = connect(opts.scheduler) if opts.scheduler else None
    try:
        with store.locked(out):
            return _session(sweep, out, runs, opts, client, t0)
    finally:
        if client is not None:
            client.close()


def _session(sweep: Sweep, out: Path, runs: list[Run], opts: SweepOptions, client, t0: float):
    from bandsweep.run import warm_up

    store.remove_temporaries(out)
    manifest = store.read_manifest(out)
    if opts.force:  # every current part is replaced once the recomputation completes
        current = {p.name for p in store.part_files(out / store.RUNS)}
        manifest["superseded_parts"] = sorted(set(manifest["superseded_parts"]) | current)
    superseded = list(manifest["superseded_parts"])
    todo = pending_runs(runs, out, superseded)
    outcome = SweepOutcome(out=out, total=len(runs), skipped=len(runs) - len(todo))
    _warn_if_other_version(manifest, out, opts.stream)
    session = _start_session(manifest, sweep, opts, outcome)
    store.write_manifest(out, manifest)
    metric_types = {}
    if todo:
        # compile or load kernels here, before workers race to load the cache; the tiny run
        # also gives the metric columns, so that every part has them, even one holding only
        # failed runs (which carry no metrics)
        metric_types = store.metric_types(warm_up().metrics)
        _worker_ready.add("square")  # this process is ready too (serial, in-process Dask)
        for lattice in sorted({run.params.lattice for run in todo} - {"square"}):
            warm_up(lattice=lattice)
            _worker_ready.add(lattice)
    writer = ChunkWriter(
        out=out,
        table_rows={run.run_id: {**run.record(), **run.ratios} for run in todo},
        metric_types=metric_types,
        extra_columns=sweep.ratio_keys,
        provenance=_provenance(session),
        every=opts.flush_every or chunk_size(len(todo)),
        seconds=opts.flush_seconds,
    )
    progress = Progress(len(todo), quiet=opts.quiet, stream=opts.stream)
    try:
        records = execute(todo, jobs=opts.jobs, client=client, snapshot_steps=sweep.snapshot_steps)
        for record in records:
            writer.add(record)
            _count(outcome, record)
            progress.update(record["status"])
    except KeyboardInterrupt:
        outcome.interrupted = True
        raise
    finally:
        progress.close()
        writer.flush()
        outcome.wall_time = time.perf_counter() - t0
        _end_session(out, manifest, session, outcome, superseded)
    return outcome


def _count(outcome: SweepOutcome, record: dict) -> None:
    outcome.counts[record["status"]] += 1
    if record["status"] == store.STATUS_FAILED:
        outcome.errors[record["run_id"]] = record["error"]


def _warn_if_other_version(manifest: dict, out: Path, stream) -> None:
    """Resuming with other code mixes results of two versions: say so (--force redoes all)."""
    if not manifest["sessions"]:
        return
    keys = ("bandsweep", "git_commit")
    before = {k: manifest["sessions"][-1].get("versions", {}).get(k) for k in keys}
    now = {k: store.versions()[k] for k in keys}
    if before != now:
        print(
            f"bandsweep: warning: {out} was last run with bandsweep {before['bandsweep']} "
            f"(commit {before['git_commit']}), this is {now['bandsweep']} (commit "
            f"{now['git_commit']}): the runs of the two versions may differ; --force recomputes",
            file=sys.stderr if stream is None else stream,
        )


def _start_session(manifest: dict, sweep: Sweep, opts: SweepOptions, outcome) -> dict:
    session = {
        "started_at": store.isoformat(store.utc_now()),
        "ended_at": None,
        "status": "running",
        "command": list(sys.argv if opts.command is None else opts.command),
        "cwd": os.getcwd(),
        "sweep_file": str(sweep.path),
        "sweep_name": sweep.name,
        "sweep_sha256": sweep.sha256,
        "sweep_text": sweep.text,
        "root_seed": sweep.root_seed,
        "jobs": opts.jobs,
        "scheduler": opts.scheduler,
        "force": opts.force,
        "runs_total": outcome.total,
        "runs_skipped": outcome.skipped,
        "versions": store.versions(),
    }
    manifest.setdefault("format", store.MANIFEST_FORMAT)
    manifest["sessions"].append(session)
    return session


def _provenance(session: dict) -> dict:
    keys = ("started_at", "command", "sweep_file", "sweep_name", "sweep_sha256", "sweep_text",
            "root_seed", "versions")  # fmt: skip
    return {key: session[key] for key in keys}


def _end_session(out, manifest, session, outcome, superseded) -> None:
    """Record the session's end; a finished session deletes the parts a --force superseded."""
    ran = sum(outcome.counts.values())
    finished = not outcome.interrupted and ran == outcome.total - outcome.skipped
    if finished and superseded:
        store.remove_parts(out, superseded)
        manifest["superseded_parts"] = []
    session.update(
        ended_at=store.isoformat(store.utc_now()),
        status="completed" if finished else "interrupted",
        wall_time=round(outcome.wall_time, 3),
        counts={s: outcome.counts[s] for s in store.STATUSES},
    )
    store.write_manifest(out, manifest)

"""Execute a sweep's run table: serially, on local worker processes (joblib/loky) or on a Dask
cluster (distributed futures). Every backend runs the same task, :func:`run_task`.

Results are streamed back as they complete and written in chunks (``store.write_chunk``), so an
interruption at any moment loses at most the runs of the chunk being collected, which the next
invocation recomputes bit for bit (seeds come from run_ids, not from the order).
"""

from __future__ import annotations

import datetime as dt
import math
import os
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bandsweep import limits
from bandsweep._progress import Progress
from bandsweep.params import Params
from bandsweep.sweep import store
from bandsweep.sweep.spec import Run, Sweep, SweepError, expand, n_runs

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
#: Without workers, a Dask sweep says so this often (seconds).
NO_WORKERS_NOTE_SECONDS = 30.0
#: A local worker process checks this often (seconds) that the sweep's process still lives.
PARENT_POLL_SECONDS = 0.5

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


def _follow_parent(parent_pid: int) -> None:
    """In a local worker process (a child of the sweep's process), exit as soon as the parent
    is gone (kill -9, SIGTERM): an orphaned worker would hold ~250 MB and the parent's pipes
    for minutes. Dask workers are not the sweep's children and are left alone."""
    if os.getpid() == parent_pid or os.getppid() != parent_pid or _worker_ready_parent:
        return
    _worker_ready_parent.append(parent_pid)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(0)

    threading.Thread(target=watch, name="bandsweep-parent-watch", daemon=True).start()


_worker_ready_parent: list[int] = []  # per process: the parent being watched, once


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

    _follow_parent(parent_pid)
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
        if kind in ("raise", "exit"):  # the others are the parent's (store.KILL_POINTS)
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


def _death_message(exc: BaseException) -> str:
    """One line for a worker death: the error's first sentence and the exit codes if given."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    codes = [line for line in lines[1:] if "exit code" in line.lower()]
    first = lines[0].split(". ")[0] if lines else ""
    return " ".join([f"worker process died: {type(exc).__name__}: {first}", *codes])


def execute(
    runs: Sequence[Run],
    *,
    jobs: int = DEFAULT_JOBS,
    client=None,
    snapshot_steps=(),
    worker_timeout: float | None = None,
    stream=None,
) -> Iterator[dict]:
    """Records of ``runs`` in completion order, on the chosen backend.

    With a Dask ``client`` the runs go to its cluster's workers (``worker_timeout``: give up
    after that many seconds without any worker; progress notes go to ``stream``); otherwise
    ``jobs`` local processes (loky), and ``jobs=1`` runs in this process without joblib. Every
    run records its fields at ``snapshot_steps``.
    """
    tasks = _tasks(runs, snapshot_steps)
    if client is not None:
        yield from _on_dask(tasks, client, worker_timeout=worker_timeout, stream=stream)
    elif jobs == 1:
        yield from _serial(tasks)
    else:
        yield from _surviving_worker_deaths(tasks, lambda batch: _on_loky(batch, jobs))


def _on_dask(
    tasks: Sequence[Task], client, *, worker_timeout: float | None = None, stream=None
) -> Iterator[dict]:
    """The tasks as Dask futures, a bounded window of them in flight, in completion order.

    joblib's Dask backend would run the same tasks, but it never reports a task the scheduler
    gives up on (a ``KilledWorker`` after repeated worker deaths): joblib 1.6 waits for it
    forever. Futures report it, so that run alone is recorded as failed. When no worker is
    left, a note says so every ``NO_WORKERS_NOTE_SECONDS``, and after ``worker_timeout``
    seconds without workers a :class:`SchedulerError` ends the sweep (completed runs are
    saved by the caller).
    """
    import uuid

    from distributed import wait

    pending = iter(tasks)
    in_flight: dict[str, tuple[Any, str]] = {}  # future key -> (future, run_id)
    stream = sys.stderr if stream is None else stream
    alone_since: float | None = None
    last_note = -math.inf

    def top_up() -> None:
        """Keep two runs per worker thread in flight, as workers come and go."""
        window = 2 * max(1, sum(client.nthreads().values()))
        while len(in_flight) < window and (task := next(pending, None)) is not None:
            key = f"bandsweep-{task[0]}-{uuid.uuid4().hex[:8]}"
            future = client.submit(run_task, *task, key=key, pure=False)
            in_flight[future.key] = (future, task[0])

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
            _, run_id = in_flight.pop(future.key)
            yield _future_record(future, run_id)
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
    the oldest unwritten one is ``seconds`` old (checked by a timer thread too, so a done run
    never waits for the next one to arrive), and on :meth:`flush`."""

    out: Path
    table_rows: dict[str, dict]  # run_id -> its row of the run table
    metric_types: dict
    extra_columns: Sequence[str]
    provenance: dict
    every: int
    seconds: float
    index: store.Index | None = None
    buffer: list[dict] = field(default_factory=list)
    oldest: float = 0.0  # monotonic time of the oldest unwritten record
    parts: list[str] = field(default_factory=list)
    error: OSError | None = None  # a failed write (the timer's too); the sweep then stops
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _timer: threading.Thread | None = None

    def add(self, record: dict) -> None:
        """Buffer one completed run (joined with its run-table row); flush when due."""
        row = {**self.table_rows[record["run_id"]], **record, "completed_at": store.utc_now()}
        with self._lock:
            if not self.buffer:
                self.oldest = time.monotonic()
            self.buffer.append(row)  # first: a failed write still counts it as not saved
            self._raise_error()
            if len(self.buffer) >= self.every or self._due():
                self._write()

    def flush(self) -> None:
        """Write the buffered runs as one chunk."""
        with self._lock:
            self._raise_error()
            self._write()

    def start_timer(self) -> None:
        """Flush a buffer that waits ``seconds`` even when no other result arrives."""
        self._timer = threading.Thread(target=self._tick, name="bandsweep-flush", daemon=True)
        self._timer.start()

    def stop_timer(self) -> None:
        self._stop.set()
        if self._timer is not None:
            self._timer.join()

    def _tick(self) -> None:
        while not self._stop.wait(min(1.0, self.seconds / 4)):
            with self._lock:
                if self.error is None and self.buffer and self._due():
                    try:
                        self._write()
                    except OSError as exc:  # reported by the sweep's own thread
                        self.error = exc

    def _due(self) -> bool:
        return time.monotonic() - self.oldest >= self.seconds

    def _raise_error(self) -> None:
        if self.error is not None:
            raise self.error

    def _write(self) -> None:
        if self.buffer:  # cleared only once written: a failed write can be tried again
            name = store.write_chunk(
                self.out, self.buffer, self.metric_types, self.extra_columns, self.provenance,
                index=self.index,
            )  # fmt: skip
            if name is not None:
                self.parts.append(name)
            self.buffer = []


class WriteError(store.StoreError):
    """Results could not be written during a sweep (a full disk, a read-only directory)."""


def chunk_size(n_runs: int) -> int:
    """Runs per chunk: about ``TARGET_CHUNKS`` chunks, between 1 and ``MAX_CHUNK_RUNS`` runs."""
    return min(MAX_CHUNK_RUNS, max(1, math.ceil(n_runs / TARGET_CHUNKS)))


def pending_runs(runs: Sequence[Run], out: Path, done: dict[str, int]) -> list[Run]:
    """The runs not in ``done`` (``{run_id: seed}``); refuses a directory whose runs were made
    with other seeds."""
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
    worker_timeout: float | None = None
    max_memory: float = limits.DEFAULT_MAX_MEMORY
    max_runs: int = limits.DEFAULT_MAX_RUNS

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs={self.jobs!r} must be an integer >= 1")
        if self.worker_timeout is not None and not self.worker_timeout > 0:
            raise ValueError(f"worker_timeout={self.worker_timeout!r} must be > 0 seconds")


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
        Recompute runs already done. Each old row stays until its replacement is a done
        result on disk (a failed rerun never replaces it); an interrupted ``--force`` is
        carried on by the next invocation, with or without the manifest.
    quiet : bool, default False
        No progress bar or progress lines.
    command : sequence of str, optional
        The command line to record in the manifest (default ``sys.argv``).
    flush_every, flush_seconds : int, float, optional
        Chunking: write a part every ``flush_every`` completions (default from
        :func:`chunk_size`) or ``flush_seconds`` after the oldest unwritten one.
    stream : file, optional
        Where progress goes (default ``sys.stderr``).
    worker_timeout : float, optional
        Dask: give up after this many seconds without any worker (default: wait, saying so).
    max_memory, max_runs : float, int, optional
        Limits checked before anything runs: the estimated memory of one run times the runs
        in flight at once (bytes, default 4 GB), and the runs of the sweep (default 100000).

    Returns
    -------
    SweepOutcome
        Counts, wall time and errors; ``exit_code`` is 1 when some run failed.

    Raises
    ------
    SweepError, StoreError, SchedulerError
        Before anything is written: an invalid run, a directory in use, not writable or made
        with other seeds, a damaged manifest, a scheduler that cannot be reached or has no
        workers. During the sweep, after saving every completed run: ``WriteError`` (results
        cannot be written), ``SchedulerError`` (no Dask worker for ``worker_timeout``).
    KeyboardInterrupt
        After saving every completed run.
    """
    opts = SweepOptions(**options)
    t0 = time.perf_counter()
    out = Path(out)
    runs = _expand_within_limits(sweep, opts)  # every run validated before the directory exists
    store.check_writable(out)
    client = connect(opts.scheduler) if opts.scheduler else None
    try:
        with store.locked(out):
            return _session(sweep, out, runs, opts, client, t0)
    finally:
        if client is not None:
            client.close()


def _expand_within_limits(sweep: Sweep, opts: SweepOptions) -> list[Run]:
    """The sweep's runs, refused (``SweepError``) above the size and memory limits; a large
    file shows progress while it is expanded."""
    total = n_runs(sweep)
    try:
        limits.check_sweep_size(total, opts.max_runs)
    except limits.LimitError as exc:
        raise SweepError(f"{sweep.path}: {exc}") from None
    quiet = opts.quiet or total <= limits.EXPAND_PROGRESS_RUNS
    progress = Progress(total, unit="expanded run", quiet=quiet, stream=opts.stream)
    try:
        runs = expand(sweep, progress=None if quiet else progress.advance_to)
    finally:
        progress.close()
    at_once = 1 if opts.scheduler else min(opts.jobs, max(1, len(runs)))
    snapshots = len(sweep.snapshot_steps)
    if runs:
        largest = max(runs, key=lambda run: limits.run_memory(run.params, snapshots))
        try:  # on a cluster, each worker's memory is its own: one run at a time
            limits.check_run_memory(largest.params, opts.max_memory / at_once, snapshots)
        except limits.LimitError as exc:
            per = f" ({at_once} runs at once with --jobs {opts.jobs})" if at_once > 1 else ""
            raise SweepError(f"{sweep.path}: {exc}{per}") from None
    return runs


def _session(sweep: Sweep, out: Path, runs: list[Run], opts: SweepOptions, client, t0: float):
    manifest = store.read_manifest(out)  # a damaged one stops here, before anything changes
    stream = sys.stderr if opts.stream is None else opts.stream
    try:
        index = store.reconcile(out, stream)
        (out / store.RUNS).mkdir(exist_ok=True)
        force_since = _force_since(manifest, index, opts.force)
        todo = pending_runs(runs, out, index.done(force_since))
        outcome = SweepOutcome(out=out, total=len(runs), skipped=len(runs) - len(todo))
        _warn_if_other_version(manifest, out, opts.stream)
        session = _start_session(manifest, sweep, opts, outcome)
        manifest["force_since"] = _iso_us(force_since)
        manifest["superseded_parts"] = []  # an older version's --force, now in force_since
        store.write_manifest(out, manifest)
    except OSError as exc:  # a full disk or a read-only file system, before any run
        where = f" ({exc.filename})" if exc.filename else ""
        raise WriteError(
            f"cannot prepare {out}: {exc.strerror or exc}{where}; nothing was run, and the "
            "results already there are intact"
        ) from None
    provenance = _provenance(session)
    if force_since is not None:  # the parts alone tell a resume which rows are to be redone
        provenance["force_since"] = _iso_us(force_since)
    writer = ChunkWriter(
        out=out,
        table_rows={run.run_id: {**run.record(), **run.ratios} for run in todo},
        metric_types=_prepare_parent(todo),
        extra_columns=sweep.ratio_keys,
        provenance=provenance,
        every=opts.flush_every or chunk_size(len(todo)),
        seconds=opts.flush_seconds,
        index=index,
    )
    progress = Progress(len(todo), quiet=opts.quiet, stream=opts.stream)
    writer.start_timer()
    records = execute(
        todo, jobs=opts.jobs, client=client, snapshot_steps=sweep.snapshot_steps,
        worker_timeout=opts.worker_timeout, stream=stream,
    )  # fmt: skip
    try:
        for record in records:
            try:
                writer.add(record)
            except OSError as exc:  # a write failed (a full disk, a read-only runs/)
                writer.error = exc
                break
            _count(outcome, record)
            progress.update(record["status"])
    except KeyboardInterrupt:
        outcome.interrupted = True
        raise
    finally:
        records.close()  # stops the workers' remaining runs (after a failed write)
        progress.close()
        writer.stop_timer()
        if writer.error is None:
            try:
                writer.flush()
            except OSError as exc:  # reported below as the session's error
                writer.error = exc
        outcome.wall_time = time.perf_counter() - t0
        manifest_error = _end_session(out, manifest, session, outcome, writer, force_since, runs)
    if writer.error is not None:
        raise _write_error(out, writer, manifest_error) from None
    return outcome


def _prepare_parent(todo: Sequence[Run]) -> dict:
    """Compile or load kernels here, before workers race to load the cache; the tiny run also
    gives the metric columns, so that every part has them, even one holding only failed runs
    (which carry no metrics)."""
    from bandsweep.run import warm_up

    if not todo:
        return {}
    metric_types = store.metric_types(warm_up().metrics)
    _worker_ready.add("square")  # this process is ready too (serial, in-process Dask)
    for lattice in sorted({run.params.lattice for run in todo} - {"square"}):
        warm_up(lattice=lattice)
        _worker_ready.add(lattice)
    return metric_types


def _force_since(manifest: dict, index: store.Index, force: bool) -> dt.datetime | None:
    """Rows recorded before this moment are to be recomputed (a --force under way), or None.

    A new ``--force`` starts now. Otherwise an unfinished one is carried on: from the
    manifest, or from the parts' provenance when the manifest is lost, or from an older
    version's ``superseded_parts`` list (its rows are the ones to redo).
    """
    if force:
        return store.utc_now()
    candidates = [index.force_since]
    if manifest.get("force_since"):
        candidates.append(dt.datetime.fromisoformat(manifest["force_since"]))
    superseded = set(manifest.get("superseded_parts") or ())
    stale = [e.completed_at for e in index.values() if e.part in superseded and e.completed_at]
    if stale:
        candidates.append(max(stale) + dt.timedelta(microseconds=1))
    candidates = [c for c in candidates if c is not None]
    return max(candidates) if candidates else None


def _iso_us(moment: dt.datetime | None) -> str | None:
    return None if moment is None else moment.isoformat(timespec="microseconds")


def _write_error(out: Path, writer: ChunkWriter, manifest_error: OSError | None) -> WriteError:
    exc = writer.error
    where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
    lost = len(writer.buffer)
    note = "; the manifest could not be updated either" if manifest_error else ""
    return WriteError(
        f"cannot write the results in {out}: {exc.strerror or exc}{where}; {lost} completed "
        f"runs were not saved{note}; the sweep can be resumed: fix the cause (free space, "
        "permissions) and run the same command again"
    )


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


def _end_session(out, manifest, session, outcome, writer, force_since, runs) -> OSError | None:
    """Record the session's end (also after a failed write: never left ``running``); a
    ``--force`` whose every run has its new row drops the rows it replaced. Returns the error
    of a manifest that could not be written."""
    ran = sum(outcome.counts.values())
    failed_write = writer.error is not None
    all_ran = ran == outcome.total - outcome.skipped
    finished = not outcome.interrupted and not failed_write and all_ran
    if force_since is not None and not failed_write and writer.index is not None:
        stale = {
            rid for rid, e in writer.index.items()
            if e.completed_at is None or e.completed_at < force_since
        }  # fmt: skip
        if not stale & {run.run_id for run in runs}:  # the --force is complete
            try:
                _drop_stale(out, writer.index, stale)
                manifest["force_since"] = None
            except OSError as exc:
                writer.error = exc
    status = "completed" if finished else "interrupted"
    session.update(
        ended_at=store.isoformat(store.utc_now()),
        status="failed" if writer.error is not None else status,
        wall_time=round(outcome.wall_time, 3),
        counts={s: outcome.counts[s] for s in store.STATUSES},
    )
    if writer.error is not None:
        session["error"] = f"{type(writer.error).__name__}: {writer.error}"
    try:
        store.write_manifest(out, manifest)
    except OSError as exc:
        return exc
    return None


def _drop_stale(out: Path, index: store.Index, stale: set[str]) -> None:
    """Rows a completed --force did not recompute (runs no longer in the sweep file)."""
    by_part: dict[str, set[str]] = {}
    for rid in stale:
        by_part.setdefault(index[rid].part, set()).add(rid)
    for part, run_ids in sorted(by_part.items()):
        store.drop_rows(out, part, run_ids)
        for rid in run_ids:
            del index[rid]

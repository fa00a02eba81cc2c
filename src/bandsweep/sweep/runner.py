"""A sweep session: the runs not yet done executed on the chosen backend, their results saved
as they complete, and the session recorded in the manifest.

Every backend (the serial path and loky in :mod:`.local`, Dask in :mod:`.cluster`) runs the same
task, :func:`~.task.run_task`. Results are streamed back as they complete and written in chunks
(:mod:`.chunks`), so an interruption at any moment loses at most the runs of the chunk being
collected, which the next invocation recomputes bit for bit (seeds come from run_ids, not from
the order).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bandsweep.engine import limits
from bandsweep.simulation.run import warm_up
from bandsweep.sweep import store
from bandsweep.sweep.adaptive import run_adaptive
from bandsweep.sweep.chunks import (
    FLUSH_SECONDS,
    MAX_CHUNK_RUNS,
    TARGET_CHUNKS,
    ChunkWriter,
    WriteError,
    chunk_size,
)
from bandsweep.sweep.cluster import (
    NO_WORKERS_NOTE_SECONDS,
    SCHEDULER_ENV,
    WAIT_FOR_WORKERS,
    SchedulerError,
    connect,
    on_dask,
)
from bandsweep.sweep.local import (
    RunTimeout,
    on_loky,
    serial,
    surviving_worker_deaths,
)
from bandsweep.sweep.manifest import MANIFEST_FORMAT, isoformat, utc_now, versions, write_manifest
from bandsweep.sweep.parts import check_writable, locked
from bandsweep.sweep.progress import Progress
from bandsweep.sweep.resume import reconcile
from bandsweep.sweep.schema import PAIRED, STATUS_FAILED, STATUSES
from bandsweep.sweep.spec import Run, Sweep, SweepError, expand, n_runs
from bandsweep.sweep.task import (
    DEFAULT_BATCH,
    Job,
    TaskFunction,
    failed_record,
    outcome_record,
    run_task,
    runs_as_jobs,
    worker_ready,
)
from bandsweep.sweep.write import Index, drop_rows

__all__ = [
    "DEFAULT_BATCH",
    "DEFAULT_JOBS",
    "FLUSH_SECONDS",
    "MAX_CHUNK_RUNS",
    "NO_WORKERS_NOTE_SECONDS",
    "SCHEDULER_ENV",
    "TARGET_CHUNKS",
    "WAIT_FOR_WORKERS",
    "ChunkWriter",
    "Progress",
    "RunTimeout",
    "SchedulerError",
    "SweepOptions",
    "SweepOutcome",
    "WriteError",
    "chunk_size",
    "connect",
    "execute",
    "failed_record",
    "outcome_record",
    "pending_runs",
    "run_sweep",
    "run_task",
]

DEFAULT_JOBS = 2


def execute(
    runs: Sequence[Run],
    *,
    jobs: int = DEFAULT_JOBS,
    client: Any = None,
    snapshot_steps: Sequence[int] = (),
    worker_timeout: float | None = None,
    stream: Any = None,
    task: TaskFunction = run_task,
    run_timeout: RunTimeout | None = None,
    on_wait: Any = None,
    batch: int = DEFAULT_BATCH,
) -> Generator[dict, None, None]:
    """Records of ``runs`` in completion order, on the chosen backend.

    With a Dask ``client`` the runs go to its cluster's workers (``worker_timeout``: give up
    after that many seconds without any worker; progress notes go to ``stream``); otherwise
    ``jobs`` local processes (loky), and ``jobs=1`` runs in this process without joblib. Every
    run records its fields at ``snapshot_steps``. Each run is ``task(run_id, params,
    snapshot_steps)``, :func:`run_task` unless a test injects another (picklable for workers).
    On loky, a run past its ``run_timeout`` is recorded as failed and the others go on, and
    ``on_wait(note)`` hears every 30 s that no run completed. Runs that differ only in seed go
    to a worker together, up to ``batch`` of them, and advance as one batch
    (:func:`~.task.jobs_of`; each still its own record, bit for bit that of the run alone).
    """
    if client is not None:
        workers = max(1, sum(client.nthreads().values()))
        work = runs_as_jobs(runs, snapshot_steps, batch, workers)
        yield from on_dask(work, client, task, worker_timeout=worker_timeout, stream=stream)
    elif jobs == 1:
        yield from serial(runs_as_jobs(runs, snapshot_steps, batch), task)
    else:
        params = {run.run_id: run.params for run in runs}

        def submit(part: Sequence[Job]):
            return on_loky(part, jobs, task, run_timeout, on_wait, params)

        work = runs_as_jobs(runs, snapshot_steps, batch, jobs)
        yield from surviving_worker_deaths(work, submit)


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
        return 1 if self.counts[STATUS_FAILED] else 0

    def summary(self) -> str:
        """The end-of-sweep line: counts, runs already done, wall time, directory."""
        ran = sum(self.counts.values())
        parts = [f"{self.counts[s]} {s}" for s in STATUSES]
        return (
            f"bandsweep: {ran} runs ({', '.join(parts)}), {self.skipped} already done, "
            f"wall time {self.wall_time:.1f} s -> {self.out}"
        )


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
    run_timeout: float | None = limits.DEFAULT_RUN_TIMEOUT
    run_timeout_factor: float = limits.DEFAULT_RUN_TIMEOUT_FACTOR
    task: TaskFunction = run_task
    #: The runs of the session instead of the sweep's expansion (an adaptive round).
    runs: tuple[Run, ...] | None = None
    batch: int = DEFAULT_BATCH

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs={self.jobs!r} must be an integer >= 1")
        if isinstance(self.batch, bool) or not isinstance(self.batch, int) or self.batch < 1:
            raise ValueError(f"batch={self.batch!r} must be an integer >= 1 (1: every run alone)")
        if self.worker_timeout is not None and not self.worker_timeout > 0:
            raise ValueError(f"worker_timeout={self.worker_timeout!r} must be > 0 seconds")
        if self.run_timeout is not None and not _positive_number(self.run_timeout):
            raise ValueError(
                f"run_timeout={self.run_timeout!r} must be a number of seconds > 0 (or None: "
                "no time limit)"
            )
        if not _positive_number(self.run_timeout_factor):
            raise ValueError(
                f"run_timeout_factor={self.run_timeout_factor!r} must be a number > 0"
            )

    @property
    def timeout(self) -> RunTimeout | None:
        """The runs' time limit on local workers (None: none)."""
        if self.run_timeout is None:
            return None
        return RunTimeout(factor=self.run_timeout_factor, floor=self.run_timeout)


def _positive_number(value: object) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return math.isfinite(value) and value > 0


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
    run_timeout, run_timeout_factor : float, optional
        Local workers (``jobs`` > 1): a run without a result after ``run_timeout_factor``
        (default 20) times its expected time (from its cells and steps), and at least
        ``run_timeout`` seconds (default 600), is recorded as failed, with the reason, and
        recomputed by the next session; the workers are restarted and the sweep goes on.
        ``run_timeout=None``: no limit.
    task : callable, optional
        What runs each run, ``task(run_id, params, snapshot_steps) -> record``: the real
        :func:`~.task.run_task` by default; the fault tests pass a wrapper (picklable, for
        worker processes) that raises or kills its worker for chosen runs (a wrapper is
        called run by run, in the same jobs as the real task's batches:
        :func:`~.task.run_job`).
    batch : int, default 16
        Runs that differ only in seed, on lattices at most 64 cells wide, go to a worker up
        to this many together and advance as one batch (``simulate_batch``: each result bit
        for bit the run's alone; a batch's time limit is the sum of its runs'); 1: every run
        alone.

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
    if sweep.adaptive is not None and opts.runs is None:  # rounds of this function's sessions
        return run_adaptive(sweep, out, opts, SweepOutcome(out=out, total=0, skipped=0), run_sweep)
    # every run validated before the directory exists
    runs = _expand_within_limits(sweep, opts) if opts.runs is None else list(opts.runs)
    _check_memory(sweep, runs, opts)
    check_writable(out)
    client = connect(opts.scheduler) if opts.scheduler else None
    made = _missing_directories(out)  # this session makes them: a failure must not leave them
    try:
        with locked(out):
            return _session(sweep, out, runs, opts, client, t0)
    except BaseException:
        _remove_if_empty(out, made)
        raise
    finally:
        if client is not None:
            client.close()


def _missing_directories(out: Path) -> list[Path]:
    """``out`` and its ancestors that do not exist yet, innermost first."""
    missing = []
    for directory in (out, *out.parents):
        if directory.exists() or directory.is_symlink():
            break
        missing.append(directory)
    return missing


def _remove_if_empty(out: Path, made: list[Path]) -> None:
    """Remove the directories a failed session made, if they are still empty (``rmdir``
    never removes a file: a session that saved a run keeps its directory)."""
    if not made:
        return
    for directory in [*(out / sub for sub in (*PAIRED, store.FAILURES)), *made]:
        with contextlib.suppress(OSError):
            directory.rmdir()


def _expand_within_limits(sweep: Sweep, opts: SweepOptions) -> list[Run]:
    """The sweep's runs, refused (``SweepError``) above the size limit; a large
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
    return runs


def _check_memory(sweep: Sweep, runs: list[Run], opts: SweepOptions) -> None:
    """Refuse (``SweepError``) runs whose memory, times the runs at once, is above the limit."""
    at_once = 1 if opts.scheduler else min(opts.jobs, max(1, len(runs)))
    snapshots = len(sweep.snapshot_steps)
    if not runs:
        return
    by_id = {run.run_id: run.params for run in runs}
    # the jobs a session makes of them (a worker holds a batch's runs at once); on a cluster
    # the fewest workers, so the largest batches
    workers = 1 if opts.scheduler else opts.jobs
    jobs = runs_as_jobs(runs, sweep.snapshot_steps, opts.batch, workers)

    def need(job: Job) -> int:
        p = by_id[job[0][0]]
        if len(job) > 1:  # no snapshots in a batch
            return limits.batch_memory(p, len(job))
        return limits.run_memory(p, snapshots)

    largest = max(jobs, key=need)
    try:  # on a cluster, each worker's memory is its own: one run (or batch) at a time
        limits.check_run_memory(by_id[largest[0][0]], opts.max_memory / at_once, snapshots,
                                runs=len(largest))  # fmt: skip
    except limits.LimitError as exc:
        what = "batches" if len(largest) > 1 else "runs"
        per = f" ({at_once} {what} at once with --jobs {opts.jobs})" if at_once > 1 else ""
        raise SweepError(f"{sweep.path}: {exc}{per}") from None


def _session(sweep: Sweep, out: Path, runs: list[Run], opts: SweepOptions, client, t0: float):
    manifest = store.read_manifest(out)  # a damaged one stops here, before anything changes
    stream = sys.stderr if opts.stream is None else opts.stream
    try:
        index = reconcile(out, stream)
        (out / store.RUNS).mkdir(exist_ok=True)
        pending, owners = _force_since(manifest, index, opts.force, stream)
        ours = pending is not None and (not owners or sweep.sha256 in owners)
        if pending is not None and not ours:  # another file's: left pending, nothing dropped
            _note_other_force(out, manifest, pending, owners, stream)
        force_since = pending if ours else None
        todo = pending_runs(runs, out, index.done(force_since))
        outcome = SweepOutcome(out=out, total=len(runs), skipped=len(runs) - len(todo))
        _warn_if_other_version(manifest, out, opts.stream)
        session = _start_session(manifest, sweep, opts, outcome)
        manifest["force_since"] = _iso_us(pending)
        manifest["force_sweep"] = sweep.sha256 if ours else min(owners, default=None)
        manifest["superseded_parts"] = []  # an older version's --force, now in force_since
        write_manifest(out, manifest)
    except OSError as exc:  # a full disk or a read-only file system, before any run
        where = f" ({exc.filename})" if exc.filename else ""
        raise WriteError(
            f"cannot prepare {out}: {exc.strerror or exc}{where}; nothing was run, and the "
            "results already there are intact"
        ) from None
    provenance = _provenance(session)
    if force_since is not None:  # the parts alone tell a resume which rows are to be redone
        provenance["force_since"] = _iso_us(force_since)
    _prepare_parent(todo)
    writer = ChunkWriter(
        out=out,
        table_rows={run.run_id: {**run.record(), **run.ratios} for run in todo},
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
        worker_timeout=opts.worker_timeout, stream=stream, task=opts.task,
        run_timeout=opts.timeout, on_wait=progress.waiting, batch=opts.batch,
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
        for status, rid, error in writer.undeclared:  # counted as they arrived, saved as failed
            outcome.counts[status] -= 1
            _count(outcome, {"status": STATUS_FAILED, "run_id": rid, "error": error})
        outcome.wall_time = time.perf_counter() - t0
        manifest_error = _end_session(out, manifest, session, outcome, writer, force_since, runs)
    if writer.error is not None:
        raise _write_error(out, writer, manifest_error) from None
    return outcome


def _prepare_parent(todo: Sequence[Run]) -> None:
    """Compile or load the kernels of the sweep's lattices here, before workers race to load
    the cache (this process is then ready too: serial, in-process Dask)."""
    for lattice in sorted({run.params.lattice for run in todo}):
        warm_up(lattice=lattice)
        worker_ready.add(lattice)


def _force_since(
    manifest: dict, index: Index, force: bool, stream=None
) -> tuple[dt.datetime | None, set[str]]:
    """(the moment before which rows are to be recomputed, the sha256 of the sweep files
    it belongs to) of a --force under way, or (None, empty): an empty set of owners is a
    force of an older version that did not say whose it was (taken as this file's).

    A new ``--force`` starts now. Otherwise an unfinished one is carried on: from the
    manifest, or from the parts' provenance when the manifest is lost, or from an older
    version's ``superseded_parts`` list (its rows are the ones to redo); the caller carries it
    on only for the sweep file that started it. A moment in the future (an edited or damaged
    manifest or part, a clock that was ahead) is set aside: no row written now would count as
    done, and the force would never finish. The latest other moment is carried on, or, with
    none, a force starts now (recorded in the manifest and the new parts, so an interrupted
    session is carried on from there).
    """
    now = utc_now()
    if force:
        return now, set()
    found = _force_moments(manifest, index)
    future = [moment for moment in found if moment > now]
    past = [moment for moment in found if moment <= now]
    if future:
        print(
            f"bandsweep: warning: a --force under way says it started at "
            f"{_iso_us(max(future))}, in the future (an edited or damaged manifest or part, "
            "or a clock that was ahead): "
            + (
                f"carried on from {_iso_us(max(past))} instead"
                if past
                else "taken as now, so this session recomputes every run recorded before now"
            ),
            file=sys.stderr if stream is None else stream,
            flush=True,
        )
    if past:
        return max(past), found[max(past)]
    if future:
        return now, set().union(*(found[moment] for moment in future))
    return None, set()


def _force_moments(manifest: dict, index: Index) -> dict[dt.datetime, set[str]]:
    """Where a --force under way may have left its start, with the sweep files it belongs to:
    the parts (the sweep file of each session that wrote one under it), the manifest
    (``force_sweep``, or, from an older version, the file of its last ``--force`` session),
    an older version's superseded parts."""
    found: dict[dt.datetime, set[str]] = {
        moment: set(index.force_owners.get(moment, ())) for moment in index.force_moments
    }
    forced = [s.get("sweep_sha256") for s in manifest["sessions"] if s.get("force")]
    owner = manifest.get("force_sweep") or (forced[-1] if forced else None)
    owners = {owner} if isinstance(owner, str) else set()
    if manifest.get("force_since"):
        moment = dt.datetime.fromisoformat(manifest["force_since"])
        found.setdefault(moment, set()).update(owners)
    superseded = set(manifest.get("superseded_parts") or ())
    stale = [e.completed_at for e in index.values() if e.part in superseded and e.completed_at]
    if stale:
        found.setdefault(max(stale) + dt.timedelta(microseconds=1), set()).update(owners)
    return found


def _note_other_force(
    out: Path, manifest: dict, since: dt.datetime, owners: set[str], stream
) -> None:
    """Say that a --force of another sweep file is under way, and left to that file."""
    files = {s.get("sweep_sha256"): s.get("sweep_file") for s in manifest["sessions"]}
    named = sorted(str(files.get(sha) or f"sha256 {sha[:12]}") for sha in owners)
    print(
        f"bandsweep: note: a --force of {' or '.join(named)} started at {_iso_us(since)} is "
        f"not finished in {out}: this session of another sweep file leaves it to that file "
        "(run it again to finish it) and counts every done row as done, deleting none",
        file=sys.stderr if stream is None else stream,
        flush=True,
    )


def _iso_us(moment: dt.datetime | None) -> str | None:
    return None if moment is None else moment.isoformat(timespec="microseconds")


def _write_error(out: Path, writer: ChunkWriter, manifest_error: OSError | None) -> WriteError:
    exc = writer.error
    assert exc is not None  # called only after a failed write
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
    if record["status"] == STATUS_FAILED:
        outcome.errors[record["run_id"]] = record["error"]


def _warn_if_other_version(manifest: dict, out: Path, stream) -> None:
    """Resuming with other code mixes results of two versions: say so (--force redoes all)."""
    if not manifest["sessions"]:
        return
    keys = ("bandsweep", "git_commit")
    before = {k: manifest["sessions"][-1].get("versions", {}).get(k) for k in keys}
    now = {k: versions()[k] for k in keys}
    if before != now:
        print(
            f"bandsweep: warning: {out} was last run with bandsweep {before['bandsweep']} "
            f"(commit {before['git_commit']}), this is {now['bandsweep']} (commit "
            f"{now['git_commit']}): the runs of the two versions may differ; --force recomputes",
            file=sys.stderr if stream is None else stream,
        )


def _start_session(manifest: dict, sweep: Sweep, opts: SweepOptions, outcome) -> dict:
    session = {
        "started_at": isoformat(utc_now()),
        "ended_at": None,
        "status": "running",
        "command": list(sys.argv if opts.command is None else opts.command),
        "cwd": os.getcwd(),
        "sweep_file": str(sweep.path),
        "sweep_name": sweep.name,
        "sweep_sha256": sweep.sha256,  # its text is in the manifest's sweep_files, once
        "snapshot_steps": list(sweep.snapshot_steps),
        "root_seed": sweep.root_seed,
        "jobs": opts.jobs,
        "scheduler": opts.scheduler,
        "force": opts.force,
        "runs_total": outcome.total,
        "runs_skipped": outcome.skipped,
        "versions": versions(),
    }
    manifest.setdefault("format", MANIFEST_FORMAT)
    texts = manifest.setdefault("sweep_files", {})
    texts[sweep.sha256] = sweep.text
    for earlier in manifest["sessions"]:  # an older version's copy in each session: kept once
        sha = earlier.get("sweep_sha256")
        if isinstance(sha, str) and isinstance(earlier.get("sweep_text"), str):
            texts.setdefault(sha, earlier.pop("sweep_text"))
    manifest["sessions"].append(session)
    return session


def _provenance(session: dict) -> dict:
    keys = ("started_at", "command", "sweep_file", "sweep_name", "sweep_sha256",
            "snapshot_steps", "root_seed", "versions")  # fmt: skip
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
                manifest["force_since"] = manifest["force_sweep"] = None
            except OSError as exc:
                writer.error = exc
    status = "completed" if finished else "interrupted"
    session.update(
        ended_at=isoformat(utc_now()),
        status="failed" if writer.error is not None else status,
        wall_time=round(outcome.wall_time, 3),
        counts={s: outcome.counts[s] for s in STATUSES},
    )
    if writer.error is not None:
        session["error"] = f"{type(writer.error).__name__}: {writer.error}"
    try:
        write_manifest(out, manifest)
    except OSError as exc:
        return exc
    return None


def _drop_stale(out: Path, index: Index, stale: set[str]) -> None:
    """Rows a completed --force did not recompute (runs no longer in the sweep file)."""
    by_part: dict[str, set[str]] = {}
    for rid in stale:
        by_part.setdefault(index[rid].part, set()).add(rid)
    for part, run_ids in sorted(by_part.items()):
        drop_rows(out, part, run_ids)
        for rid in run_ids:
            del index[rid]

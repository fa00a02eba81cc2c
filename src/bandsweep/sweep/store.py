"""The on-disk results of a sweep: a directory of Parquet parts, a manifest, and their loaders.

Layout of a sweep directory ``DIR``::

    DIR/manifest.json                        provenance, one entry per session (atomic rewrite)
    DIR/runs/part-<run_id>-<uuid>.parquet     one row per run: its latest ok or diverged result
    DIR/profiles/part-<run_id>-<uuid>.parquet the same runs' profiles, long format
    DIR/snapshots/part-<run_id>-<uuid>.parquet their recorded fields (only when the sweep
                                             file asks for ``snapshots``), long format
    DIR/failures/part-<run_id>-<uuid>.parquet every failed attempt (runs schema), a log
    DIR/quarantine/<table>/<part>            parts that failed their checksums, set aside

A chunk of completed runs is written as parts of the same name in ``runs/``, ``profiles/``
(and ``snapshots/``), each to a hidden ``.tmp-*`` name first, then renamed into place, profiles
first: a run counts as done once its runs row exists. A run is in exactly one runs part: when a
run is recorded again (``--force``, or a second writer), the older part's rewrite without it is
staged with the new part and renamed right after it, and a session starts by :func:`reconcile`,
which finishes
whatever a crash left half-done (a duplicate row, profiles without their runs part) and sets
damaged parts aside. Parquet pages carry CRC checksums, verified on every read.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import json
import math
import os
import shutil
import subprocess
import sys
import uuid
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from bandsweep import params as params_module

RUNS = "runs"
PROFILES = "profiles"
SNAPSHOTS = "snapshots"
FAILURES = "failures"
QUARANTINE = "quarantine"
#: Tables whose parts pair by file name: a runs part and the profiles (snapshots) of its runs.
PAIRED = (RUNS, PROFILES, SNAPSHOTS)
MANIFEST = "manifest.json"
TMP_PREFIX = ".tmp-"
#: Schema metadata key holding the provenance JSON in every part file; a Parquet file without
#: it is not one of bandsweep's parts.
METADATA_KEY = b"bandsweep"
#: Every part is written with CRC checksums on its pages, and every read verifies them: a bit
#: flip or a truncation is an error, never a silently different value.
WRITE_OPTIONS = {"write_page_checksum": True}
READ_OPTIONS = {"page_checksum_verification": True}
#: What pyarrow raises for a damaged file (bad magic, truncated, CRC mismatch, bad thrift).
DAMAGE_ERRORS = (pa.ArrowException, OSError, ValueError, EOFError)
MANIFEST_FORMAT = "bandsweep-sweep/1"

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_FAILED = "failed"
STATUSES = (STATUS_OK, STATUS_DIVERGED, STATUS_FAILED)
#: A run with one of these statuses is not run again (failed runs are retried).
DONE_STATUSES = (STATUS_OK, STATUS_DIVERGED)
PROFILE_COLUMNS = ("y", "velocity", "speed", "density", "flux", "force")
CATEGORIES = {
    "model": params_module.MODELS,
    "penalty": params_module.PENALTIES,
    "transport": params_module.TRANSPORTS,
    "status": STATUSES,
}
#: Columns that differ between otherwise identical runs (leave them out of equality checks).
TIMING_COLUMNS = ("runtime", "completed_at")

_ARROW_KIND = {"int": pa.int64(), "float": pa.float64(), "str": pa.string()}
_PART = "_part"  # transient column naming the part a row was read from


# -- schemas --------------------------------------------------------------------------------------
def params_schema() -> list[pa.Field]:
    """Arrow fields of the Params columns (``seed`` excepted: it has its own uint64 column)."""
    from bandsweep.sweep.spec import _kind

    return [
        pa.field(f.name, _ARROW_KIND[_kind(f)]) for f in params_module.fields() if f.name != "seed"
    ]


def runs_schema(
    metric_types: Mapping[str, pa.DataType], extra_columns: Sequence[str] = ()
) -> pa.Schema:
    """Schema of the runs table.

    Columns, in order: ``run_id``, ``replicate``, ``seed`` (uint64), the Params fields, the
    ``extra_columns`` (float64, e.g. a sweep's ratio keys), ``status``, ``error``, ``runtime``
    (seconds), ``steps_done``, ``completed_at`` (UTC), then the metrics.
    """
    return pa.schema(
        [
            pa.field("run_id", pa.string()),
            pa.field("replicate", pa.int64()),
            pa.field("seed", pa.uint64()),
            *params_schema(),
            *(pa.field(name, pa.float64()) for name in extra_columns),
            pa.field("status", pa.string()),
            pa.field("error", pa.string()),
            pa.field("runtime", pa.float64()),
            pa.field("steps_done", pa.int64()),
            pa.field("completed_at", pa.timestamp("us", tz="UTC")),
            *(pa.field(name, kind) for name, kind in metric_types.items()),
        ]
    )


PROFILES_SCHEMA = pa.schema(
    [pa.field("run_id", pa.string()), pa.field("row", pa.int64())]
    + [pa.field(name, pa.float64()) for name in PROFILE_COLUMNS]
)


SNAPSHOT_FIELDS = ("vx", "vy", "psi")
#: Long format, one row per cell and recorded step: i is the lattice row (0 at the top wall),
#: j the column, y = 1 - i/(ny-1) the position across the gap.
SNAPSHOTS_SCHEMA = pa.schema(
    [
        pa.field("run_id", pa.string()),
        pa.field("step", pa.int64()),
        pa.field("i", pa.int64()),
        pa.field("j", pa.int64()),
        pa.field("y", pa.float64()),
    ]
    + [pa.field(name, pa.float64()) for name in SNAPSHOT_FIELDS]
)


def metric_types(metrics: Mapping[str, Any]) -> dict[str, pa.DataType]:
    """Arrow type of each metric from example values: bool, int64, float64 or string."""
    return {key: _value_type(value) for key, value in metrics.items()}


def _value_type(value: Any) -> pa.DataType:
    if isinstance(value, bool | np.bool_):
        return pa.bool_()
    if isinstance(value, int | np.integer):
        return pa.int64()
    if isinstance(value, float | np.floating):
        return pa.float64()
    return pa.string()


# -- provenance -----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """``git rev-parse HEAD`` of the package's source tree, or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() or None


def versions() -> dict[str, str | None]:
    """Versions of bandsweep and the libraries that decide its numbers."""
    import numba

    import bandsweep

    return {
        "bandsweep": bandsweep.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "pyarrow": pa.__version__,
        "python": sys.version.split()[0],
        "git_commit": git_commit(),
    }


def utc_now() -> dt.datetime:
    """The current time, timezone-aware UTC."""
    return dt.datetime.now(dt.UTC)


def isoformat(moment: dt.datetime | None) -> str | None:
    """ISO 8601 text to the second (None stays None), for the manifest."""
    return None if moment is None else moment.isoformat(timespec="seconds")


# -- building tables ------------------------------------------------------------------------------
def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def runs_table(
    rows: Sequence[Mapping[str, Any]],
    metric_types: Mapping[str, pa.DataType],
    extra_columns: Sequence[str] = (),
    provenance: Mapping[str, Any] | None = None,
) -> pa.Table:
    """A runs table from flat rows (missing keys become nulls); metrics unknown to
    ``metric_types`` get a type from their values, so no key is ever dropped."""
    types = dict(metric_types)
    for row in rows:
        for key, value in row.get("metrics", {}).items():
            if key not in types and value is not None:
                types[key] = _value_type(value)
    schema = runs_schema(types, extra_columns)
    metric_names = set(types)
    columns = {}
    for f in schema:
        if f.name in metric_names:
            values = [_scalar(row.get("metrics", {}).get(f.name)) for row in rows]
        else:
            values = [_scalar(row.get(f.name)) for row in rows]
        columns[f.name] = _column(values, f.type)
    schema = pa.schema([pa.field(name, array.type) for name, array in columns.items()])
    return pa.table(columns, schema=_with_provenance(schema, provenance))


def _column(values: list, kind: pa.DataType) -> pa.Array:
    """An Arrow column of ``kind``; a NaN where a bool or int belongs (a metric a diverged run
    could not compute) becomes null, and values that still do not fit keep their own type
    rather than lose the run (the loader unifies types across parts)."""
    if not pa.types.is_floating(kind):
        values = [None if isinstance(v, float) and math.isnan(v) else v for v in values]
    try:
        return pa.array(values, type=kind)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array(values, from_pandas=True)


def profiles_table(
    rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None
) -> pa.Table:
    """Long-format profiles of the rows that carry ``profiles`` (a dict of aligned arrays)."""
    parts = [row for row in rows if row.get("profiles") is not None]
    columns: dict[str, list] = {name: [] for name in PROFILES_SCHEMA.names}
    for row in parts:
        profile = row["profiles"]
        n = len(profile["y"])
        columns["run_id"].append(np.full(n, row["run_id"], dtype=object))
        columns["row"].append(np.arange(n, dtype=np.int64))
        for name in PROFILE_COLUMNS:
            columns[name].append(np.asarray(profile[name], dtype=np.float64))
    arrays = {
        name: pa.array(np.concatenate(chunks) if chunks else [], type=f.type)
        for (name, chunks), f in zip(columns.items(), PROFILES_SCHEMA, strict=True)
    }
    return pa.table(arrays, schema=_with_provenance(PROFILES_SCHEMA, provenance))


def snapshots_table(
    rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None
) -> pa.Table:
    """Long-format snapshots of the rows carrying ``snapshots``: ``{step: {field: (ny, nx)}}``."""
    columns: dict[str, list] = {name: [] for name in SNAPSHOTS_SCHEMA.names}
    for row in rows:
        for step, fields in sorted((row.get("snapshots") or {}).items()):
            ny, nx = np.shape(fields["psi"])
            i, j = np.divmod(np.arange(ny * nx), nx)
            columns["run_id"].append(np.full(ny * nx, row["run_id"], dtype=object))
            columns["step"].append(np.full(ny * nx, step, dtype=np.int64))
            columns["i"].append(i)
            columns["j"].append(j)
            columns["y"].append(1.0 - i / (ny - 1))
            for name in SNAPSHOT_FIELDS:
                columns[name].append(np.asarray(fields[name], dtype=np.float64).ravel())
    arrays = {
        name: pa.array(np.concatenate(chunks) if chunks else [], type=f.type)
        for (name, chunks), f in zip(columns.items(), SNAPSHOTS_SCHEMA, strict=True)
    }
    return pa.table(arrays, schema=_with_provenance(SNAPSHOTS_SCHEMA, provenance))


def _with_provenance(schema: pa.Schema, provenance: Mapping[str, Any] | None) -> pa.Schema:
    """The schema with the provenance JSON under :data:`METADATA_KEY`, which also marks every
    part as bandsweep's (:func:`is_part`)."""
    provenance = {} if provenance is None else provenance
    return schema.with_metadata({METADATA_KEY: json.dumps(provenance, sort_keys=True).encode()})


# -- writing --------------------------------------------------------------------------------------
class StoreError(RuntimeError):
    """A sweep directory that cannot be used as asked (in use, made with another seed,
    not writable, a damaged manifest), or a file that is not one of bandsweep's."""


class StoreWarning(UserWarning):
    """Something in a sweep directory was skipped or set aside (a damaged or foreign part)."""


def check_target(path: Path) -> None:
    """Refuse to replace anything but a regular file (a device, a directory, a FIFO)."""
    if path.exists() and not path.is_file():
        raise StoreError(f"{path} exists and is not a regular file: refusing to replace it")


def write_table_atomic(table: pa.Table, path: Path) -> Path:
    """Write a Parquet file (with page checksums) to a hidden temporary name beside ``path``,
    flush it to disk, then rename it into place; never writes into a non-regular file."""
    check_target(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh, **WRITE_OPTIONS)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must not outlive the data on a power cut
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def write_json_atomic(data: Any, path: Path) -> Path:
    """Write JSON to a hidden temporary name beside ``path``, then rename it."""
    check_target(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def part_name(run_ids: Iterable[str]) -> str:
    """``part-<first run_id>-<uuid>.parquet``; the uuid keeps names unique across sessions."""
    return f"part-{min(run_ids)}-{uuid.uuid4().hex[:12]}.parquet"


#: Test-only: ``BANDSWEEP_TEST_FAULTS="kill-at=<point>"`` kills this process (SIGKILL) when a
#: chunk write reaches that point, ``nospace=<n>`` fails the n-th chunk write (1-based) as a
#: full disk would, ``term-at=<n>`` sends this process SIGTERM once the n-th chunk is written.
#: See :data:`KILL_POINTS`.
TEST_FAULTS_ENV = "BANDSWEEP_TEST_FAULTS"
KILL_POINTS = (
    "staged",  # every file of the chunk written to its hidden name, none renamed
    "profiles-renamed",  # profiles (and snapshots) in place, runs part not yet
    "runs-renamed",  # runs part in place, older parts not yet rewritten
    "superseding",  # one older runs part rewritten, its profiles not yet
)
_chunk_writes = 0


def _parent_faults() -> dict[str, str]:
    faults = {}
    for item in filter(None, os.environ.get(TEST_FAULTS_ENV, "").split(",")):
        kind, _, value = item.strip().partition("=")
        faults[kind] = value
    return faults


def _fault_point(point: str) -> None:
    if _parent_faults().get("kill-at") == point:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def _staged(table: pa.Table, path: Path) -> Path:
    """``table`` written, with page checksums and fsync, to a hidden name beside ``path``."""
    check_target(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh, **WRITE_OPTIONS)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return tmp


@dataclass
class Entry:
    """Where a run's row is: its runs part, and when it was recorded."""

    part: str
    completed_at: dt.datetime | None
    seed: int | None


class Index(dict):
    """``{run_id: Entry}`` of the runs table, kept by the session that holds the lock."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.known_parts: set[str] = set()
        #: The latest ``force_since`` found in the parts' provenance: an interrupted
        #: ``--force`` is recoverable from the parts alone, without the manifest.
        self.force_since: dt.datetime | None = None

    def note_force(self, table: pa.Table) -> None:
        raw = json.loads((table.schema.metadata or {}).get(METADATA_KEY, b"{}"))
        since = raw.get("force_since") if isinstance(raw, dict) else None
        if since:
            since = dt.datetime.fromisoformat(since)
            self.force_since = since if self.force_since is None else max(self.force_since, since)

    def done(self, since: dt.datetime | None) -> dict[str, int]:
        """``{run_id: seed}`` of the runs recorded at or after ``since`` (all if None)."""
        return {
            rid: e.seed
            for rid, e in self.items()
            if since is None or (e.completed_at is not None and e.completed_at >= since)
        }

    def add_part(self, name: str, table: pa.Table) -> None:
        self.known_parts.add(name)
        columns = [table[c].to_pylist() for c in ("run_id", "completed_at", "seed")]
        for rid, at, seed in zip(*columns, strict=True):
            self[rid] = Entry(name, at, seed)


def write_chunk(
    out: Path,
    rows: Sequence[Mapping[str, Any]],
    metric_types: Mapping[str, pa.DataType],
    extra_columns: Sequence[str] = (),
    provenance: Mapping[str, Any] | None = None,
    index: Index | None = None,
) -> str | None:
    """Write one chunk of completed runs; returns the runs parts' file name (None when the
    chunk held only failures).

    Done runs (ok, diverged) go to ``runs/`` with their profiles (and snapshots), profiles
    first; failed runs go to ``failures/`` and never touch a done row. Each run's older row
    (``--force``, a second writer) is then removed from its part, so that the runs table holds
    one row per run. ``index`` (from :func:`reconcile`) says where the older rows are.
    """
    global _chunk_writes
    _chunk_writes += 1
    if str(_chunk_writes) == _parent_faults().get("nospace"):
        import errno

        raise OSError(errno.ENOSPC, "No space left on device (injected test fault)")
    ordered = sorted(rows, key=lambda row: row["run_id"])
    done = [row for row in ordered if row.get("status") != STATUS_FAILED]
    failed = [row for row in ordered if row.get("status") == STATUS_FAILED]
    name = _write_done(out, done, metric_types, extra_columns, provenance, index)
    if failed:  # after the done runs: rewriting a chunk again never repeats a failure
        (out / FAILURES).mkdir(parents=True, exist_ok=True)
        table = runs_table(failed, metric_types, extra_columns, provenance)
        write_table_atomic(table, out / FAILURES / part_name(r["run_id"] for r in failed))
    if str(_chunk_writes) == _parent_faults().get("term-at"):
        import signal

        os.kill(os.getpid(), signal.SIGTERM)
    return name


def _write_done(out, done, metric_types, extra_columns, provenance, index) -> str | None:
    """The chunk's done runs as new parts; their older rows, when ``index`` knows of some, are
    removed by rewrites staged beside the older parts before any rename, so that the older
    runs parts are swapped right after the new one is in place (microseconds apart)."""
    if not done:
        return None
    name = part_name(row["run_id"] for row in done)
    tables = {
        PROFILES: profiles_table(done, provenance),
        RUNS: runs_table(done, metric_types, extra_columns, provenance),
    }
    if any(row.get("snapshots") for row in done):
        tables[SNAPSHOTS] = snapshots_table(done, provenance)
    staged: dict[str, Path] = {}
    rewrites: list[tuple[str, Path, Path | None]] = []  # (table, older part, its rewrite)
    try:
        for sub, table in tables.items():
            (out / sub).mkdir(parents=True, exist_ok=True)
            staged[sub] = _staged(table, out / sub / name)
        if index is not None:
            rewrites = _staged_rewrites(out, index, name, tables[RUNS])
        _fault_point("staged")
        for sub in (PROFILES, SNAPSHOTS, RUNS):  # the runs part last: it makes the runs done
            if sub in staged:
                if sub == RUNS:
                    _fault_point("profiles-renamed")
                os.replace(staged.pop(sub), out / sub / name)
    except BaseException:
        for tmp in [*staged.values(), *(tmp for _, _, tmp in rewrites if tmp is not None)]:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        if RUNS in staged:  # the runs part never arrived: no profiles without their runs
            remove_parts(out, [name])
        raise
    _fault_point("runs-renamed")
    try:
        for sub, path, tmp in rewrites:  # older runs parts first, then their partners
            if tmp is None:
                path.unlink(missing_ok=True)  # every run of it was recorded again
            else:
                os.replace(tmp, path)
            if sub == RUNS:
                _fault_point("superseding")
    finally:  # a failure here leaves a duplicate that the next session's reconcile removes
        for _, _, tmp in rewrites:
            if tmp is not None:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
    if index is not None:
        index.add_part(name, tables[RUNS])
    return name


def _staged_rewrites(out: Path, index: Index, name: str, table: pa.Table):
    """The older parts holding runs of ``table``, each staged without those rows (None: the
    part is left empty), runs parts first."""
    _learn_new_parts(out, index, exclude=name)
    older: dict[str, set[str]] = {}
    for rid in table["run_id"].to_pylist():
        entry = index.get(rid)
        if entry is not None and entry.part != name:
            older.setdefault(entry.part, set()).add(rid)
    rewrites = []
    for sub in PAIRED:
        for part, run_ids in sorted(older.items()):
            path = out / sub / part
            if not path.exists():
                continue
            whole = read_part(path)
            drop = pa.array(sorted(run_ids), pa.string())
            kept = whole.filter(pc.invert(pc.is_in(whole["run_id"], value_set=drop)))
            if kept.num_rows < whole.num_rows:
                rewrites.append((sub, path, _staged(kept, path) if kept.num_rows else None))
    return rewrites


def _learn_new_parts(out: Path, index: Index, exclude: str) -> None:
    """Parts another writer put in ``runs/`` since the index was made (a lock that was
    defeated): learn their runs, so that a duplicate write still leaves one row per run."""
    for path in part_files(out / RUNS):
        if path.name not in index.known_parts and path.name != exclude:
            with contextlib.suppress(*DAMAGE_ERRORS):
                index.add_part(path.name, read_part(path, ["run_id", "completed_at", "seed"]))


def drop_rows(out: Path, name: str, run_ids: Iterable[str]) -> None:
    """Rewrite the parts ``name`` without the rows of ``run_ids``: the runs part first (so a
    run is never left pointing at missing profiles), an emptied part is deleted."""
    drop = pa.array(sorted(set(run_ids)), pa.string())
    for sub in PAIRED:
        path = out / sub / name
        if not path.exists():
            continue
        table = read_part(path)
        keep = pc.invert(pc.is_in(table["run_id"], value_set=drop))
        kept = table.filter(keep)
        if kept.num_rows == table.num_rows:
            continue
        if kept.num_rows == 0:
            path.unlink()
        else:
            write_table_atomic(kept, path)


def write_single_run(
    path: Path, row: Mapping[str, Any], provenance: Mapping[str, Any] | None = None
) -> tuple[Path, Path]:
    """Write one run as ``path`` (runs table) and :func:`single_profiles_path` (profiles)."""
    types = metric_types(row.get("metrics", {}))
    profiles = write_table_atomic(
        profiles_table([row], provenance or {}), single_profiles_path(path)
    )
    return write_table_atomic(runs_table([row], types, (), provenance or {}), path), profiles


def remove_parts(out: Path, names: Iterable[str]) -> None:
    """Delete parts (runs part first, so no run ever points at missing profiles)."""
    for name in names:
        for sub in PAIRED:
            with contextlib.suppress(FileNotFoundError):
                (out / sub / name).unlink()


def remove_temporaries(out: Path) -> None:
    """Delete ``.tmp-*`` files a killed session left behind (only ever hidden partial files)."""
    for sub in (*PAIRED, FAILURES, "."):
        directory = out / sub
        if directory.is_dir():
            for entry in directory.iterdir():
                if entry.name.startswith(TMP_PREFIX):
                    with contextlib.suppress(FileNotFoundError):
                        entry.unlink()


@contextlib.contextmanager
def locked(out: Path):
    """Hold an exclusive lock on a sweep directory for the session's lifetime.

    The lock is ``flock`` on the directory itself, not on a file inside it: no stale or
    deleted file can fake it, and the operating system releases it even on kill -9.
    """
    try:
        import fcntl
    except ImportError:  # no flock (Windows): run unlocked
        out.mkdir(parents=True, exist_ok=True)
        yield
        return
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"{out} is in use by another bandsweep process") from None
        yield
    finally:
        os.close(fd)  # releases the lock


def check_writable(directory: Path, what: str = "output directory") -> None:
    """Refuse a directory that cannot be written (or created) before any work is done.

    A probe file is created and removed: permission bits alone say nothing for root, nor for
    an immutable or read-only file system.
    """
    directory = Path(directory)
    if str(directory) == "":
        raise StoreError(f"the {what} is empty: give a directory")
    existing = directory
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise StoreError(f"{what} {directory}: {existing} is not a directory")
    try:
        with open(existing / f"{TMP_PREFIX}probe-{uuid.uuid4().hex[:8]}", "xb") as fh:
            probe = Path(fh.name)
        probe.unlink()
    except OSError as exc:
        raise StoreError(
            f"{what} {directory}: cannot write in {existing} ({exc.strerror or exc})"
        ) from None


# -- manifest -------------------------------------------------------------------------------------
def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of a sweep directory (an empty one if there is none yet).

    Raises
    ------
    StoreError
        The manifest is not a readable JSON object (it is never overwritten then: move it
        aside and run again, bandsweep rebuilds what it needs from the parts).
    """
    path = Path(out) / MANIFEST
    if not path.exists():
        return {"format": MANIFEST_FORMAT, "sessions": [], "superseded_parts": []}
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict):
            raise ValueError(f"a JSON {type(manifest).__name__}, not an object")
        if not isinstance(manifest.setdefault("sessions", []), list):
            raise ValueError("'sessions' is not a list")
        if not isinstance(manifest.setdefault("superseded_parts", []), list):
            raise ValueError("'superseded_parts' is not a list")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise StoreError(
            f"{path} is damaged ({reason}): move it aside and run again (the results are "
            "in the parts; a new manifest is started)"
        ) from None
    return manifest


def write_manifest(out: Path, manifest: Mapping[str, Any]) -> None:
    """Replace the manifest of a sweep directory atomically."""
    write_json_atomic(dict(manifest), Path(out) / MANIFEST)


# -- reading --------------------------------------------------------------------------------------
def part_files(directory: Path) -> list[Path]:
    """Visible ``*.parquet`` files of a part directory, sorted (hidden and ``_`` files skipped,
    as pyarrow's dataset discovery does)."""
    if not directory.is_dir():
        return []
    return sorted(
        p
        for p in directory.iterdir()
        if p.suffix == ".parquet" and not p.name.startswith((".", "_"))
    )


def read_part(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """One part, its page checksums verified (raises one of :data:`DAMAGE_ERRORS`)."""
    return pq.read_table(path, columns=columns, **READ_OPTIONS)


def is_part(path: Path) -> bool:
    """Whether a Parquet file is one of bandsweep's (its schema metadata says so)."""
    return METADATA_KEY in (pq.read_schema(path).metadata or {})


class DamagedPart(Exception):
    """A part that cannot be read, or whose checksums do not match."""


def _checked_tables(
    directory: Path, columns: Sequence[str] | None = None, names: Iterable[str] | None = None
):
    """(path, table) of every readable bandsweep part of ``directory`` (or of those of its
    parts named in ``names``); damaged and foreign files are skipped with a one-line
    :class:`StoreWarning` (a session sets damaged parts aside and recomputes their runs)."""
    paths = part_files(directory)
    if names is not None:
        paths = [directory / name for name in sorted(names) if (directory / name).exists()]
    for path in paths:
        try:
            if not is_part(path):
                warnings.warn(
                    f"{path} is not a bandsweep part (no '{METADATA_KEY.decode()}' schema "
                    "metadata): ignored",
                    StoreWarning,
                    stacklevel=3,
                )
                continue
            table = read_part(path, columns)
        except DAMAGE_ERRORS as exc:
            warnings.warn(
                f"{path} is damaged ({_first_line(exc)}), skipped; it held {held_runs(path)}; "
                "run the sweep again to set it aside and recompute them",
                StoreWarning,
                stacklevel=3,
            )
            continue
        yield path, table


def read_parts(directory: Path, columns: Sequence[str] | None = None) -> pa.Table | None:
    """All readable parts of a directory as one table with a ``_part`` column; None when there
    are none.

    Parts written by other sessions may have more or fewer metric columns: missing ones become
    nulls and types are unified (int64 + float64 gives float64).
    """
    tables = [
        table.append_column(_PART, pa.array([path.name] * len(table), pa.string()))
        for path, table in _checked_tables(directory, columns)
    ]
    if not tables:
        return None
    return pa.concat_tables(tables, promote_options="permissive")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def held_runs(path: Path) -> str:
    """The runs a (possibly damaged) part held, read from it or from its partner parts."""
    out = path.parent.parent
    for candidate in [path] + [out / sub / path.name for sub in PAIRED if sub != path.parent.name]:
        try:
            run_ids = sorted(set(read_part(candidate, ["run_id"])["run_id"].to_pylist()))
        except (*DAMAGE_ERRORS, KeyError):
            continue
        return f"{len(run_ids)} runs: {', '.join(run_ids)}"
    first = path.name.split("-")[1] if path.name.count("-") >= 2 else "?"
    return f"runs from {first} on (their ids are unreadable)"


# -- reconciling a directory (a session, under the lock) -----------------------------------------
def reconcile(out: Path, stream=None) -> Index:
    """Bring a sweep directory back to one row per run, whatever happened before; returns the
    index of the runs table.

    Finishes or undoes what a crash left: hidden temporaries deleted; damaged parts (failed
    checksums, truncated) moved to ``quarantine/`` with their partners, named in a one-line
    warning with the runs they held (they are then not done, and are recomputed); where a run
    has several rows (an interrupted ``--force``, a second writer), the latest is kept; failed
    rows of older versions move to ``failures/``; profiles and snapshots parts keep only the
    runs of their runs part (orphans are deleted).
    """
    stream = sys.stderr if stream is None else stream
    remove_temporaries(out)
    _quarantine_damaged(out, stream)
    index = Index()
    rows: dict[str, list[tuple]] = {}
    tables: dict[str, pa.Table] = {}
    for path, table in _checked_tables(out / RUNS):
        tables[path.name] = table
        index.known_parts.add(path.name)
        index.note_force(table)
        columns = [table[c].to_pylist() for c in ("run_id", "status", "completed_at", "seed")]
        for rid, status, at, seed in zip(*columns, strict=True):
            rows.setdefault(rid, []).append(
                (status in DONE_STATUSES, at or _EPOCH, path.name, seed)
            )
    drops: dict[str, set[str]] = {}
    for rid, candidates in rows.items():
        best = max(candidates)
        for done, _, part, _ in candidates:
            if part != best[2] or not done:
                drops.setdefault(part, set()).add(rid)
        if best[0]:
            index[rid] = Entry(best[2], best[1], best[3])
    for part, run_ids in sorted(drops.items()):
        _move_failed_rows(out, tables[part], run_ids)
        drop_rows(out, part, run_ids)
    _trim_partners(out, index)
    return index


_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


def _move_failed_rows(out: Path, table: pa.Table, run_ids: set[str]) -> None:
    """Failed rows found in a runs part (written by an older version) go to ``failures/``."""
    mask = pc.and_(
        pc.is_in(table["run_id"], value_set=pa.array(sorted(run_ids), pa.string())),
        pc.equal(table["status"], STATUS_FAILED),
    )
    failed = table.filter(mask)
    if failed.num_rows:
        (out / FAILURES).mkdir(exist_ok=True)
        names = failed["run_id"].to_pylist()
        write_table_atomic(failed, out / FAILURES / part_name(names))


def _trim_partners(out: Path, index: Index) -> None:
    """Profiles and snapshots parts keep only the runs their runs part holds."""
    kept: dict[str, set[str]] = {}
    for rid, entry in index.items():
        kept.setdefault(entry.part, set()).add(rid)
    for sub in (PROFILES, SNAPSHOTS):
        for path, table in _checked_tables(out / sub, ["run_id"]):
            extra = set(table["run_id"].to_pylist()) - kept.get(path.name, set())
            if not extra:
                continue
            if not kept.get(path.name):
                path.unlink()  # an orphan: its runs part never arrived
                continue
            whole = read_part(path)
            mask = pc.is_in(
                whole["run_id"], value_set=pa.array(sorted(kept[path.name]), pa.string())
            )
            write_table_atomic(whole.filter(mask), path)


def _quarantine_damaged(out: Path, stream) -> None:
    """Move every part that fails its full, checksummed read to ``quarantine/`` (a paired part
    takes its partners along: its runs must be recomputed together)."""
    damaged: dict[str, tuple[Path, str]] = {}
    for sub in (*PAIRED, FAILURES):
        for path in part_files(out / sub):
            try:
                if is_part(path):
                    read_part(path)
            except DAMAGE_ERRORS as exc:
                damaged[f"{sub}/{path.name}"] = (path, _first_line(exc))
    for path, reason in damaged.values():
        held = held_runs(path)
        partners = [out / sub / path.name for sub in PAIRED] if path.parent.name in PAIRED else []
        for victim in dict.fromkeys([path, *partners]):
            if victim.exists():
                target = out / QUARANTINE / victim.parent.name / victim.name
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(victim, target)
        recompute = "recomputed by this session" if path.parent.name in PAIRED else "kept aside"
        print(
            f"bandsweep: warning: {path.relative_to(out)} is damaged ({reason}): moved to "
            f"{QUARANTINE}/; it held {held}, {recompute}",
            file=stream,
            flush=True,
        )


def done_runs(out: Path, exclude_parts: Iterable[str] = ()) -> dict[str, int]:
    """``{run_id: seed}`` of the runs already done (ok or diverged), outside ``exclude_parts``."""
    table = read_parts(Path(out) / RUNS, columns=["run_id", "seed", "status"])
    if table is None:
        return {}
    excluded = set(exclude_parts)
    done = {}
    columns = (table[c].to_pylist() for c in ("run_id", "seed", "status", _PART))
    for rid, seed, status, part in zip(*columns, strict=True):
        if status in DONE_STATUSES and part not in excluded:
            done[rid] = seed
    return done


def _runs_path(path: Path) -> tuple[Path, bool]:
    """(where the runs parts are, whether ``path`` is a single file from ``simulate --out``)."""
    path = Path(path)
    if path.is_file():
        return path, True
    if not (path / RUNS).is_dir():
        raise FileNotFoundError(f"{path} is not a sweep directory (no {RUNS}/ inside)")
    return path / RUNS, False


def single_profiles_path(runs_file: Path) -> Path:
    """Where ``simulate --out run.parquet`` puts the profiles: ``run.profiles.parquet``."""
    return runs_file.with_name(f"{runs_file.stem}.profiles{runs_file.suffix}")


def _latest_rows(table: pa.Table, failed: bool = False):
    """One row per run_id: the latest done row; with ``failed``, the latest failed row of the
    runs that have no done row is added."""
    import pandas as pd

    frame = _to_pandas(table)
    done = frame["status"].isin(DONE_STATUSES).astype(int)
    keys = {"run_id": frame["run_id"], "done": done, "at": frame["completed_at"]}
    order = pd.DataFrame({**keys, "part": frame[_PART]})
    order = order.sort_values(["run_id", "done", "at", "part"], kind="stable", na_position="first")
    keep = order.drop_duplicates("run_id", keep="last")
    if not failed:
        keep = keep[keep["done"] == 1]
    return frame.loc[keep.index].sort_values("run_id", kind="stable").reset_index(drop=True)


def _to_pandas(table: pa.Table):
    """pandas frame with numpy dtypes where there are no nulls, nullable ones where there are."""
    import pandas as pd

    columns = {}
    for name in table.column_names:
        column = table[name]
        if column.null_count and pa.types.is_boolean(column.type):
            columns[name] = pd.array(column.to_pylist(), dtype="boolean")
        elif column.null_count and pa.types.is_integer(column.type):
            columns[name] = pd.array(column.to_pylist(), dtype="Int64")
        else:
            columns[name] = column.to_pandas()
    frame = pd.DataFrame(columns)
    for name, categories in CATEGORIES.items():
        if name in frame:
            frame[name] = pd.Categorical(frame[name], categories=categories)
    return frame


def _single_file(source: Path) -> pa.Table:
    """A runs file of ``simulate --out``, refused when it is not bandsweep's."""
    try:
        if not is_part(source):
            raise StoreError(
                f"{source} is not a bandsweep table (no '{METADATA_KEY.decode()}' schema metadata)"
            )
        table = read_part(source)
    except DAMAGE_ERRORS as exc:
        raise StoreError(f"{source} is damaged or not Parquet ({_first_line(exc)})") from None
    return table.append_column(_PART, pa.array([source.name] * len(table), pa.string()))


def _runs_and_failures(path: Path, failures: bool) -> pa.Table | None:
    source, single = _runs_path(Path(path))
    if single:
        return _single_file(source)
    tables = [read_parts(source)]
    if failures:
        tables.append(read_parts(Path(path) / FAILURES))
    tables = [t for t in tables if t is not None]
    return pa.concat_tables(tables, promote_options="permissive") if tables else None


def load(path: str | Path, *, failed: bool = False):
    """The runs table of a sweep directory as a DataFrame, one row per run, sorted by run_id.

    Parameters
    ----------
    path
        A sweep directory, or a runs file written by ``bandsweep simulate --out``.
    failed
        Also return the runs that have no ok or diverged result, as their latest failed
        attempt (from ``failures/``); by default the table is exactly what
        ``pd.read_parquet(DIR / "runs")`` gives.

    Returns
    -------
    pandas.DataFrame
        Columns as in :func:`runs_schema`: parameters and metrics side by side, ready for
        ``groupby``. ``model``, ``penalty``, ``transport`` and ``status`` are categorical.
        Damaged parts are skipped with a one-line :class:`StoreWarning` naming their runs;
        Parquet files without bandsweep's schema metadata are ignored.
    """
    table = _runs_and_failures(Path(path), failed)
    if table is None:
        return _to_pandas(runs_schema({}).empty_table())
    return _latest_rows(table, failed).drop(columns=_PART)


def load_failures(path: str | Path):
    """Every failed attempt of a sweep directory (``failures/``), sorted by run_id and time:
    the runs schema, status ``failed``, the exception or worker death in ``error``. A run
    retried with success keeps its failed attempts here; :func:`load` has its result."""
    tables = [read_parts(Path(path) / FAILURES)]
    legacy = read_parts(Path(path) / RUNS)  # directories of older versions kept them in runs/
    if legacy is not None:
        tables.append(legacy.filter(pc.equal(legacy["status"], STATUS_FAILED)))
    tables = [t for t in tables if t is not None and t.num_rows]
    if not tables:
        return _to_pandas(runs_schema({}).empty_table())
    frame = _to_pandas(pa.concat_tables(tables, promote_options="permissive"))
    frame = frame.sort_values(["run_id", "completed_at"], kind="stable")
    return frame.drop(columns=_PART).reset_index(drop=True)


def load_profiles(path: str | Path):
    """The profiles table of a sweep directory (long format), sorted by run_id and row.

    Columns: ``run_id``, ``row`` (0 at the bottom wall, ascending ``y``), ``y``, ``velocity``,
    ``speed``, ``density``, ``flux``. Only the profiles of the runs :func:`load` returns are
    included (failed runs have none).
    """
    import pandas as pd

    source, single = _runs_path(Path(path))
    if single:
        _single_file(source)
        frame = _single_file(single_profiles_path(source)).drop_columns(_PART).to_pandas()
        return frame.sort_values(["run_id", "row"], kind="stable").reset_index(drop=True)
    runs = read_parts(source, columns=["run_id", "status", "completed_at"])
    if runs is None:
        return PROFILES_SCHEMA.empty_table().to_pandas()
    chosen = _latest_rows(runs)
    frames = []
    tables = dict(_paired_tables(Path(path) / PROFILES, set(chosen[_PART])))
    for part, group in chosen.groupby(_PART, sort=True):
        if part in tables:
            frame = tables[part].to_pandas()
            frames.append(frame[frame["run_id"].isin(set(group["run_id"]))])
    if not frames:
        return PROFILES_SCHEMA.empty_table().to_pandas()
    frame = pd.concat(frames, ignore_index=True)
    return frame.sort_values(["run_id", "row"], kind="stable").reset_index(drop=True)


def load_snapshots(path: str | Path):
    """The snapshots table of a sweep directory (long format), sorted by run_id, step, i, j.

    Columns: ``run_id``, ``step``, ``i`` (lattice row, 0 at the top wall), ``j``, ``y``
    (``1 - i/(ny-1)``), ``vx``, ``vy``, ``psi``. Only runs :func:`load` returns are included;
    a sweep without ``snapshots`` gives an empty table.
    """
    import pandas as pd

    source, single = _runs_path(Path(path))
    empty = SNAPSHOTS_SCHEMA.empty_table().to_pandas()
    runs = None if single else read_parts(source, columns=["run_id", "status", "completed_at"])
    if runs is None:
        return empty
    frames = []
    chosen = _latest_rows(runs)
    tables = dict(_paired_tables(Path(path) / SNAPSHOTS, set(chosen[_PART])))
    for part, group in chosen.groupby(_PART, sort=True):
        if part in tables:
            frame = tables[part].to_pandas()
            frames.append(frame[frame["run_id"].isin(set(group["run_id"]))])
    if not frames:
        return empty
    frame = pd.concat(frames, ignore_index=True)
    keys = ["run_id", "step", "i", "j"]
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def _paired_tables(directory: Path, names: set[str]):
    """(name, table) of the parts of ``directory`` named in ``names``, checked."""
    for path, table in _checked_tables(directory, names=names):
        yield path.name, table


def provenance_of(path: str | Path) -> dict[str, Any]:
    """The provenance stored in a Parquet part's schema metadata."""
    metadata = pq.read_schema(path).metadata or {}
    return json.loads(metadata.get(METADATA_KEY, b"{}"))

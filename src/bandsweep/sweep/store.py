"""The on-disk results of a sweep: a directory of Parquet parts, a manifest, and their loaders.

Layout of a sweep directory ``DIR``::

    DIR/manifest.json                        provenance, one entry per session (atomic rewrite)
    DIR/runs/part-<run_id>-<uuid>.parquet     one row per run (metrics, parameters, outcome)
    DIR/profiles/part-<run_id>-<uuid>.parquet the same runs' profiles, long format
    DIR/snapshots/part-<run_id>-<uuid>.parquet their recorded fields (only when the sweep
                                             file asks for ``snapshots``), long format

A part holds one chunk of completed runs and is written to a hidden ``.tmp-*`` name, then
renamed into place, so a reader never sees a partial file. A chunk's profiles (and snapshots)
parts are written before its runs part: a run counts as done only once its runs row exists,
and its profiles are then on disk already. Profiles left without a runs part by a crash are
ignored by :func:`load_profiles` (they pair with their runs part through the shared file
name), and so are such snapshots by :func:`load_snapshots`.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import json
import math
import os
import subprocess
import sys
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bandsweep import params as params_module

RUNS = "runs"
PROFILES = "profiles"
SNAPSHOTS = "snapshots"
MANIFEST = "manifest.json"
LOCK = ".lock"
TMP_PREFIX = ".tmp-"
#: Schema metadata key holding the provenance JSON in every part file.
METADATA_KEY = b"bandsweep"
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
    if provenance is None:
        return schema
    return schema.with_metadata({METADATA_KEY: json.dumps(provenance, sort_keys=True).encode()})


# -- writing --------------------------------------------------------------------------------------
def write_table_atomic(table: pa.Table, path: Path) -> Path:
    """Write a Parquet file to a hidden temporary name beside ``path``, then rename it."""
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must not outlive the data on a power cut
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def write_json_atomic(data: Any, path: Path) -> Path:
    """Write JSON to a hidden temporary name beside ``path``, then rename it."""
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


def write_chunk(
    out: Path,
    rows: Sequence[Mapping[str, Any]],
    metric_types: Mapping[str, pa.DataType],
    extra_columns: Sequence[str] = (),
    provenance: Mapping[str, Any] | None = None,
) -> str:
    """Write one chunk of completed runs, profiles (and snapshots) parts first; returns the
    parts' file name. A chunk without snapshots writes no snapshots part."""
    name = part_name(row["run_id"] for row in rows)
    ordered = sorted(rows, key=lambda row: row["run_id"])
    for sub in (RUNS, PROFILES):
        (out / sub).mkdir(parents=True, exist_ok=True)
    write_table_atomic(profiles_table(ordered, provenance), out / PROFILES / name)
    if any(row.get("snapshots") for row in ordered):
        (out / SNAPSHOTS).mkdir(exist_ok=True)
        write_table_atomic(snapshots_table(ordered, provenance), out / SNAPSHOTS / name)
    write_table_atomic(
        runs_table(ordered, metric_types, extra_columns, provenance), out / RUNS / name
    )
    return name


def write_single_run(
    path: Path, row: Mapping[str, Any], provenance: Mapping[str, Any] | None = None
) -> tuple[Path, Path]:
    """Write one run as ``path`` (runs table) and :func:`single_profiles_path` (profiles)."""
    types = metric_types(row.get("metrics", {}))
    profiles = write_table_atomic(profiles_table([row], provenance), single_profiles_path(path))
    return write_table_atomic(runs_table([row], types, (), provenance), path), profiles


def remove_parts(out: Path, names: Iterable[str]) -> None:
    """Delete parts (runs part first, so no run ever points at missing profiles)."""
    for name in names:
        for sub in (RUNS, PROFILES, SNAPSHOTS):
            with contextlib.suppress(FileNotFoundError):
                (out / sub / name).unlink()


def remove_temporaries(out: Path) -> None:
    """Delete ``.tmp-*`` files a killed session left behind (only ever hidden partial files)."""
    for sub in (RUNS, PROFILES, SNAPSHOTS, "."):
        directory = out / sub
        if directory.is_dir():
            for entry in directory.iterdir():
                if entry.name.startswith(TMP_PREFIX):
                    with contextlib.suppress(FileNotFoundError):
                        entry.unlink()


@contextlib.contextmanager
def locked(out: Path):
    """Hold an exclusive lock on a sweep directory (released by the OS even on kill -9)."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): run unlocked
        yield
        return
    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"{out} is in use by another bandsweep process") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


class StoreError(RuntimeError):
    """A sweep directory that cannot be used as asked (in use, or made with another seed)."""


# -- manifest -------------------------------------------------------------------------------------
def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of a sweep directory (an empty one if there is none yet)."""
    path = Path(out) / MANIFEST
    if not path.exists():
        return {"format": MANIFEST_FORMAT, "sessions": [], "superseded_parts": []}
    manifest = json.loads(path.read_text(encoding="utf-8"))
    manifest.setdefault("sessions", [])
    manifest.setdefault("superseded_parts", [])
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


def read_parts(directory: Path, columns: Sequence[str] | None = None) -> pa.Table | None:
    """All parts of a directory as one table with a ``_part`` column; None when there are none.

    Parts written by other sessions may have more or fewer metric columns: missing ones become
    nulls and types are unified (int64 + float64 gives float64).
    """
    tables = []
    for path in part_files(directory):
        table = pq.read_table(path, columns=columns)
        tables.append(table.append_column(_PART, pa.array([path.name] * len(table), pa.string())))
    if not tables:
        return None
    return pa.concat_tables(tables, promote_options="permissive")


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


def _latest_rows(table: pa.Table):
    """One row per run_id: the latest done row, else the latest failed row."""
    import pandas as pd

    frame = _to_pandas(table)
    done = frame["status"].isin(DONE_STATUSES).astype(int)
    order = pd.DataFrame({"run_id": frame["run_id"], "done": done, "at": frame["completed_at"]})
    order = order.sort_values(["run_id", "done", "at"], kind="stable", na_position="first")
    keep = order.drop_duplicates("run_id", keep="last").index
    return frame.loc[keep].sort_values("run_id", kind="stable").reset_index(drop=True)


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


def load(path: str | Path):
    """The runs table of a sweep directory as a DataFrame, one row per run, sorted by run_id.

    Parameters
    ----------
    path
        A sweep directory, or a runs file written by ``bandsweep simulate --out``.

    Returns
    -------
    pandas.DataFrame
        Columns as in :func:`runs_schema`: parameters and metrics side by side, ready for
        ``groupby``. ``model``, ``penalty``, ``transport`` and ``status`` are categorical.
        When a run was recorded more than once (a retried failure, an interrupted ``--force``),
        the latest ok/diverged row is kept, else the latest failed row.
    """
    source, single = _runs_path(Path(path))
    table = pq.read_table(source) if single else read_parts(source)
    if table is None:
        return _to_pandas(runs_schema({}).empty_table())
    if single:
        table = table.append_column(_PART, pa.array([source.name] * len(table), pa.string()))
    return _latest_rows(table).drop(columns=_PART)


def load_profiles(path: str | Path):
    """The profiles table of a sweep directory (long format), sorted by run_id and row.

    Columns: ``run_id``, ``row`` (0 at the bottom wall, ascending ``y``), ``y``, ``velocity``,
    ``speed``, ``density``, ``flux``. Only the profiles of the runs :func:`load` returns are
    included (failed runs have none).
    """
    import pandas as pd

    source, single = _runs_path(Path(path))
    if single:
        frame = pq.read_table(single_profiles_path(source)).to_pandas()
        return frame.sort_values(["run_id", "row"], kind="stable").reset_index(drop=True)
    runs = read_parts(source, columns=["run_id", "status", "completed_at"])
    if runs is None:
        return PROFILES_SCHEMA.empty_table().to_pandas()
    chosen = _latest_rows(runs)
    frames = []
    for part, group in chosen.groupby(_PART, sort=True):
        profile_path = Path(path) / PROFILES / part
        if profile_path.exists():
            frame = pq.read_table(profile_path).to_pandas()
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
    for part, group in _latest_rows(runs).groupby(_PART, sort=True):
        snapshot_path = Path(path) / SNAPSHOTS / part
        if snapshot_path.exists():
            frame = pq.read_table(snapshot_path).to_pandas()
            frames.append(frame[frame["run_id"].isin(set(group["run_id"]))])
    if not frames:
        return empty
    frame = pd.concat(frames, ignore_index=True)
    keys = ["run_id", "step", "i", "j"]
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def provenance_of(path: str | Path) -> dict[str, Any]:
    """The provenance stored in a Parquet part's schema metadata."""
    metadata = pq.read_schema(path).metadata or {}
    return json.loads(metadata.get(METADATA_KEY, b"{}"))

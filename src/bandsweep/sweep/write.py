"""Writing completed runs: the tables of a chunk in the declared schemas, their parts renamed
into place in a safe order, and the older rows of the same runs removed (one row per run)."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    METADATA_KEY,
    part_files,
    part_name,
    read_part,
    remove_parts,
    single_profiles_path,
    stage_part,
    write_part,
    write_table_atomic,
)
from bandsweep.sweep.schema import (
    FAILURES,
    FIELD_COLUMNS,
    FIELDS,
    FIELDS_SCHEMA,
    METRIC_COLUMNS,
    PAIRED,
    PARTNERS,
    PROFILE_COLUMNS,
    PROFILES,
    PROFILES_SCHEMA,
    RUNS,
    SAMPLED_PROFILE_COLUMNS,
    SNAPSHOT_FIELDS,
    SNAPSHOTS,
    SNAPSHOTS_SCHEMA,
    STATUS_FAILED,
    ZONE_COLUMNS,
    ZONE_FLAGS,
    ZONES,
    ZONES_SCHEMA,
    runs_schema,
)


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


class SchemaError(ValueError):
    """A record that does not fit the declared schema (a metric :data:`METRIC_COLUMNS` does
    not declare): declare it in :mod:`bandsweep.sweep.schema` rather than lose it."""


def runs_table(
    rows: Sequence[Mapping[str, Any]],
    extra_columns: Sequence[str] = (),
    provenance: Mapping[str, Any] | None = None,
) -> pa.Table:
    """A runs (or failures) table in the declared schema, :func:`~.schema.runs_schema`, from
    flat rows whose metrics are under ``"metrics"``; a missing key is a null.

    Raises
    ------
    SchemaError
        A row has a metric that the schema does not declare.
    """
    keys = {key for row in rows for key in row.get("metrics", {})}
    undeclared = sorted(keys - set(METRIC_COLUMNS))
    if undeclared:
        raise SchemaError(
            f"metrics not declared in bandsweep.sweep.schema.METRIC_COLUMNS: {undeclared}"
        )
    schema = runs_schema(extra_columns)
    columns = {}
    for f in schema:
        if f.name in METRIC_COLUMNS:
            values = [_scalar(row.get("metrics", {}).get(f.name)) for row in rows]
        else:
            values = [_scalar(row.get(f.name)) for row in rows]
        columns[f.name] = _column(values, f.type)
    return pa.table(columns, schema=_with_provenance(schema, provenance))


def _column(values: list, kind: pa.DataType) -> pa.Array:
    """An Arrow column of ``kind``; a NaN where a bool or int belongs (a metric a diverged run
    could not compute) becomes null."""
    if not pa.types.is_floating(kind):
        values = [None if isinstance(v, float) and math.isnan(v) else v for v in values]
    return pa.array(values, type=kind)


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
            values = profile.get(name) if name in SAMPLED_PROFILE_COLUMNS else profile[name]
            missing = values is None
            columns[name].append(np.full(n, np.nan) if missing else np.asarray(values, np.float64))
    arrays = {
        name: pa.array(np.concatenate(chunks) if chunks else [], type=f.type)
        for (name, chunks), f in zip(columns.items(), PROFILES_SCHEMA, strict=True)
    }
    return pa.table(arrays, schema=_with_provenance(PROFILES_SCHEMA, provenance))


def _table(columns: dict[str, list], schema: pa.Schema, provenance) -> pa.Table:
    """An Arrow table of ``schema`` from lists of NumPy chunks per column."""
    arrays = {
        name: pa.array(np.concatenate(chunks) if chunks else [], type=f.type)
        for (name, chunks), f in zip(columns.items(), schema, strict=True)
    }
    return pa.table(arrays, schema=_with_provenance(schema, provenance))


def fields_table(
    rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None
) -> pa.Table:
    """Long-format velocity fields of the split-bottom runs: ``row["fields"]`` holds (ny, nz)
    arrays by ascending height."""
    columns: dict[str, list] = {name: [] for name in FIELDS_SCHEMA.names}
    for row in rows:
        fields = row.get("fields")
        if not fields:
            continue
        ny, nz = np.shape(fields["velocity"])
        height, z = np.divmod(np.arange(ny * nz), nz)
        columns["run_id"].append(np.full(ny * nz, row["run_id"], dtype=object))
        columns["height"].append(height)
        columns["z"].append(z)
        for name in FIELD_COLUMNS:
            columns[name].append(np.asarray(fields[name], dtype=np.float64).ravel())
    return _table(columns, FIELDS_SCHEMA, provenance)


def zones_table(
    rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None
) -> pa.Table:
    """The shear-zone fits of the split-bottom runs, one row per height (``row["zones"]``: a
    dict of aligned arrays, ``height``, ``ZONE_COLUMNS`` and ``ZONE_FLAGS``)."""
    columns: dict[str, list] = {name: [] for name in ZONES_SCHEMA.names}
    for row in rows:
        zones = row.get("zones")
        if not zones:
            continue
        n = len(zones["height"])
        columns["run_id"].append(np.full(n, row["run_id"], dtype=object))
        columns["height"].append(np.asarray(zones["height"], dtype=np.int64))
        for name in ZONE_COLUMNS:
            columns[name].append(np.asarray(zones[name], dtype=np.float64))
        for name in ZONE_FLAGS:
            columns[name].append(np.asarray(zones[name], dtype=bool))
    return _table(columns, ZONES_SCHEMA, provenance)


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
        #: Every ``force_since`` found in the parts (a damaged one may be in the future).
        self.force_moments: set[dt.datetime] = set()
        #: ``{force_since: sweep_sha256s}``: the sweep files whose sessions wrote parts under
        #: each force (a pending force belongs to the file that started it).
        self.force_owners: dict[dt.datetime, set[str]] = {}
        #: Done runs whose profiles or snapshots are missing: not done, recomputed.
        self.incomplete: set[str] = set()

    def note_force(self, table: pa.Table) -> None:
        raw = json.loads((table.schema.metadata or {}).get(METADATA_KEY, b"{}"))
        since = raw.get("force_since") if isinstance(raw, dict) else None
        if since:
            since = dt.datetime.fromisoformat(since)
            self.force_moments.add(since)
            owner = raw.get("sweep_sha256")
            if isinstance(owner, str):
                self.force_owners.setdefault(since, set()).add(owner)
            self.force_since = since if self.force_since is None else max(self.force_since, since)

    def done(self, since: dt.datetime | None) -> dict[str, int]:
        """``{run_id: seed}`` of the runs recorded at or after ``since`` (all if None)."""
        return {
            rid: e.seed
            for rid, e in self.items()
            if rid not in self.incomplete
            if since is None or (e.completed_at is not None and e.completed_at >= since)
        }

    def add_part(self, name: str, table: pa.Table) -> None:
        self.known_parts.add(name)
        columns = [table[c].to_pylist() for c in ("run_id", "completed_at", "seed")]
        for rid, at, seed in zip(*columns, strict=True):
            self[rid] = Entry(name, at, seed)
            self.incomplete.discard(rid)


#: The named points of a chunk write where :func:`checkpoint` is called (tests crash there).
CHUNK_POINTS = (
    "staged",  # every file of the chunk written to its hidden name, none renamed
    "profiles-renamed",  # profiles (and snapshots) in place, runs part not yet
    "runs-renamed",  # runs part in place, older parts not yet rewritten
    "superseding",  # one older runs part rewritten, its profiles not yet
)


def checkpoint(point: str) -> None:
    """Reached at each of :data:`CHUNK_POINTS`; does nothing. The fault tests replace it to
    kill the process there, and check that the next session repairs what it left."""


def write_chunk(
    out: Path,
    rows: Sequence[Mapping[str, Any]],
    extra_columns: Sequence[str] = (),
    provenance: Mapping[str, Any] | None = None,
    index: Index | None = None,
) -> str | None:
    """Write one chunk of completed runs; returns the runs parts' file name (None when the
    chunk held only failures).

    Done runs (ok, diverged) go to ``runs/`` with their profiles (and snapshots), profiles
    first; failed runs go to ``failures/`` and never touch a done row. Each run's older row
    (``--force``, a second writer) is then removed from its part, so that the runs table holds
    one row per run. ``index`` (from :func:`~.resume.reconcile`) says where the older rows are.
    """
    ordered = sorted(rows, key=lambda row: row["run_id"])
    done = [row for row in ordered if row.get("status") != STATUS_FAILED]
    failed = [row for row in ordered if row.get("status") == STATUS_FAILED]
    name = _write_done(out, done, extra_columns, provenance, index)
    if failed:  # after the done runs: rewriting a chunk again never repeats a failure
        (out / FAILURES).mkdir(parents=True, exist_ok=True)
        table = runs_table(failed, extra_columns, provenance)
        write_part(table, out / FAILURES / part_name(r["run_id"] for r in failed))
    return name


def _write_done(
    out: Path,
    done: list[Mapping[str, Any]],
    extra_columns: Sequence[str],
    provenance: Mapping[str, Any] | None,
    index: Index | None,
) -> str | None:
    """The chunk's done runs as new parts; their older rows, when ``index`` knows of some, are
    removed by rewrites staged beside the older parts before any rename, so that the older
    runs parts are swapped right after the new one is in place (microseconds apart)."""
    if not done:
        return None
    name = part_name(row["run_id"] for row in done)
    tables = {
        PROFILES: profiles_table(done, provenance),
        RUNS: runs_table(done, extra_columns, provenance),
    }
    if any(row.get("snapshots") for row in done):
        tables[SNAPSHOTS] = snapshots_table(done, provenance)
    if any(row.get("fields") for row in done):
        tables[FIELDS] = fields_table(done, provenance)
        tables[ZONES] = zones_table(done, provenance)
    staged: dict[str, Path] = {}
    rewrites: list[tuple[str, Path, Path | None]] = []  # (table, older part, its rewrite)
    try:
        for sub, table in tables.items():
            (out / sub).mkdir(parents=True, exist_ok=True)
            staged[sub] = stage_part(table, out / sub / name)
        if index is not None:
            rewrites = _staged_rewrites(out, index, name, tables[RUNS])
        checkpoint("staged")
        for sub in (*PARTNERS, RUNS):  # the runs part last: it makes the runs done
            if sub in staged:
                if sub == RUNS:
                    checkpoint("profiles-renamed")
                os.replace(staged.pop(sub), out / sub / name)
    except BaseException:
        for leftover in [*staged.values(), *(t for _, _, t in rewrites if t is not None)]:
            with contextlib.suppress(FileNotFoundError):
                leftover.unlink()
        if RUNS in staged:  # the runs part never arrived: no profiles without their runs
            remove_parts(out, [name])
        raise
    checkpoint("runs-renamed")
    try:
        for sub, path, tmp in rewrites:  # older runs parts first, then their partners
            if tmp is None:
                path.unlink(missing_ok=True)  # every run of it was recorded again
            else:
                os.replace(tmp, path)
            if sub == RUNS:
                checkpoint("superseding")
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
                rewrites.append((sub, path, stage_part(kept, path) if kept.num_rows else None))
    return rewrites


def _learn_new_parts(out: Path, index: Index, exclude: str) -> None:
    """Parts another writer put in ``runs/`` since the index was made (a lock that was
    defeated): learn their runs, so that a duplicate write still leaves one row per run."""
    for path in part_files(out / RUNS):
        if path.name not in index.known_parts and path.name != exclude:
            with contextlib.suppress(*DAMAGE_ERRORS):
                index.add_part(path.name, read_part(path, ["run_id", "completed_at", "seed"]))


def drop_rows(
    out: Path, name: str, run_ids: Iterable[str], tables: Sequence[str] = PAIRED
) -> None:
    """Rewrite the parts ``name`` of ``tables`` without the rows of ``run_ids``: the runs part
    first (so a run is never left pointing at missing profiles), an emptied part is deleted."""
    drop = pa.array(sorted(set(run_ids)), pa.string())
    for sub in tables:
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
            write_part(kept, path)


def write_single_run(
    path: Path, row: Mapping[str, Any], provenance: Mapping[str, Any] | None = None
) -> tuple[Path, Path]:
    """Write one run as ``path`` (runs table) and :func:`single_profiles_path` (profiles)."""
    profiles = write_table_atomic(
        profiles_table([row], provenance or {}), single_profiles_path(path)
    )
    return write_table_atomic(runs_table([row], (), provenance or {}), path), profiles

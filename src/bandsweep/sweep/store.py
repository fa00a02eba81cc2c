"""The on-disk results of a sweep in one namespace: the layout of a sweep directory, its declared
schemas (:mod:`.schema`), part files (:mod:`.parts`), provenance and manifest (:mod:`.manifest`),
writing (:mod:`.write`), resuming (:mod:`.resume`) and loading (:mod:`.load`).

Layout of a sweep directory ``DIR``::

    DIR/manifest.json                        provenance, one entry per session (atomic rewrite)
    DIR/runs/part-<run_id>-<uuid>.parquet     one row per run: its latest ok or diverged result
    DIR/profiles/part-<run_id>-<uuid>.parquet the same runs' profiles, long format
    DIR/snapshots/part-<run_id>-<uuid>.parquet their recorded fields (only when the sweep
                                             file asks for ``snapshots``), long format
    DIR/failures/part-<run_id>-<uuid>.parquet every failed attempt (runs schema), a log
    DIR/quarantine/<table>/<part>            parts that failed their checksums, set aside
    DIR/parts.sha256                         the sha256 of every part as written (:mod:`.ledger`)

A chunk of completed runs is written as parts of the same name in ``runs/``, ``profiles/``
(and ``snapshots/``), each to a hidden ``.tmp-*`` name first, then renamed into place, profiles
first: a run counts as done once its runs row exists. A run is in exactly one runs part: when a
run is recorded again (``--force``, or a second writer), the older part's rewrite without it is
staged with the new part and renamed right after it, and a session starts by :func:`reconcile`,
which finishes whatever a crash left half-done (a duplicate row, profiles without their runs
part) and sets damaged parts aside. Parquet pages carry CRC checksums, verified on every read.
"""

import pyarrow.parquet as pq

from bandsweep.sweep.load import (
    load,
    load_failures,
    load_fields,
    load_profiles,
    load_snapshots,
    load_zones,
)
from bandsweep.sweep.manifest import (
    MANIFEST,
    MANIFEST_FORMAT,
    git_commit,
    isoformat,
    read_manifest,
    utc_now,
    versions,
    write_manifest,
)
from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    METADATA_KEY,
    QUARANTINE,
    READ_OPTIONS,
    TMP_PREFIX,
    WRITE_OPTIONS,
    StoreError,
    StoreWarning,
    check_file,
    check_layout,
    check_target,
    check_writable,
    held_runs,
    is_part,
    locked,
    part_files,
    part_name,
    provenance_of,
    read_declared,
    read_part,
    read_parts,
    remove_parts,
    remove_temporaries,
    single_profiles_path,
    write_json_atomic,
    write_part,
    write_table_atomic,
)
from bandsweep.sweep.resume import done_runs, reconcile
from bandsweep.sweep.schema import (
    CATEGORIES,
    DONE_STATUSES,
    FAILURES,
    FAILURES_SCHEMA,
    METRIC_COLUMNS,
    PAIRED,
    PROFILE_COLUMNS,
    PROFILES,
    PROFILES_SCHEMA,
    RUNS,
    RUNS_SCHEMA,
    SCHEMAS,
    SNAPSHOT_FIELDS,
    SNAPSHOTS,
    SNAPSHOTS_SCHEMA,
    STATUS_DIVERGED,
    STATUS_FAILED,
    STATUS_OK,
    STATUSES,
    TIMING_COLUMNS,
    runs_schema,
)
from bandsweep.sweep.write import (
    CHUNK_POINTS,
    Entry,
    Index,
    SchemaError,
    drop_rows,
    profiles_table,
    runs_table,
    snapshots_table,
    write_chunk,
    write_single_run,
)

__all__ = [
    "CATEGORIES",
    "CHUNK_POINTS",
    "DAMAGE_ERRORS",
    "DONE_STATUSES",
    "FAILURES",
    "FAILURES_SCHEMA",
    "MANIFEST",
    "MANIFEST_FORMAT",
    "METADATA_KEY",
    "METRIC_COLUMNS",
    "PAIRED",
    "PROFILES",
    "PROFILES_SCHEMA",
    "PROFILE_COLUMNS",
    "QUARANTINE",
    "READ_OPTIONS",
    "RUNS",
    "RUNS_SCHEMA",
    "SCHEMAS",
    "SNAPSHOTS",
    "SNAPSHOTS_SCHEMA",
    "SNAPSHOT_FIELDS",
    "STATUSES",
    "STATUS_DIVERGED",
    "STATUS_FAILED",
    "STATUS_OK",
    "TIMING_COLUMNS",
    "TMP_PREFIX",
    "WRITE_OPTIONS",
    "Entry",
    "Index",
    "SchemaError",
    "StoreError",
    "StoreWarning",
    "check_file",
    "check_layout",
    "check_target",
    "check_writable",
    "done_runs",
    "drop_rows",
    "git_commit",
    "held_runs",
    "is_part",
    "isoformat",
    "load",
    "load_failures",
    "load_fields",
    "load_profiles",
    "load_snapshots",
    "load_zones",
    "locked",
    "part_files",
    "part_name",
    "pq",
    "profiles_table",
    "provenance_of",
    "read_declared",
    "read_manifest",
    "read_part",
    "read_parts",
    "reconcile",
    "remove_parts",
    "remove_temporaries",
    "runs_schema",
    "runs_table",
    "single_profiles_path",
    "snapshots_table",
    "utc_now",
    "versions",
    "write_chunk",
    "write_json_atomic",
    "write_manifest",
    "write_part",
    "write_single_run",
    "write_table_atomic",
]

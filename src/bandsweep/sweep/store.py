"""The on-disk results of a sweep, for the people who read them: the loaders (:mod:`.load`),
the manifest (:func:`read_manifest`), the tables' names (:mod:`.schema`), the part files of a
table (:func:`part_files`) and the store's errors. Nothing else is re-exported: writing
(:mod:`.write`), resuming (:mod:`.resume`), checksums (:mod:`.ledger`) and the parts'
reading and writing (:mod:`.parts`) are imported from their own modules.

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
staged with the new part and renamed right after it, and a session starts by
:func:`~bandsweep.sweep.resume.reconcile`,
which finishes whatever a crash left half-done (a duplicate row, profiles without their runs
part) and sets damaged parts aside. Parquet pages carry CRC checksums, verified on every read.
"""

from bandsweep.sweep.load import (
    load,
    load_failures,
    load_fields,
    load_profiles,
    load_snapshots,
    load_zones,
)
from bandsweep.sweep.manifest import read_manifest
from bandsweep.sweep.parts import StoreError, StoreWarning, part_files
from bandsweep.sweep.schema import FAILURES, FIELDS, PROFILES, RUNS, SNAPSHOTS, ZONES

__all__ = [
    "FAILURES",
    "FIELDS",
    "PROFILES",
    "RUNS",
    "SNAPSHOTS",
    "ZONES",
    "StoreError",
    "StoreWarning",
    "load",
    "load_failures",
    "load_fields",
    "load_profiles",
    "load_snapshots",
    "load_zones",
    "part_files",
    "read_manifest",
]

"""The declared schemas of a sweep directory's tables: runs, failures, profiles and snapshots.

Every part is written with these schemas and read back through them
(``pyarrow.dataset.dataset(path, schema=...)``), so a table's columns and their types never
depend on what a session happened to compute: a column that a part lacks (a part written by an
older version, before the column existed) reads as null. The Params columns come from
:data:`bandsweep.engine.params.FIELD_KINDS`; the metric columns from :data:`METRIC_COLUMNS`, read
off the metrics' one declaration (:mod:`bandsweep.measures.metric_specs`), which a test holds equal
to what ``bandsweep.simulate`` returns.
"""

from __future__ import annotations

from collections.abc import Sequence

import pyarrow as pa

from bandsweep.engine import params as params_module
from bandsweep.measures.metric_specs import METRICS
from bandsweep.sweep.definition import RATIO_SEPARATOR

#: The tables of a sweep directory, each a subdirectory of parts.
RUNS = "runs"
PROFILES = "profiles"
SNAPSHOTS = "snapshots"
FIELDS = "fields"
ZONES = "zones"
FAILURES = "failures"
#: Tables whose parts pair by file name: a runs part and the profiles (snapshots, and the
#: split-bottom cell's velocity fields and shear-zone fits) of its runs.
PAIRED = (RUNS, PROFILES, SNAPSHOTS, FIELDS, ZONES)
#: The partner tables, written before the runs part that makes their runs done.
PARTNERS = PAIRED[1:]

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_FAILED = "failed"
STATUSES = (STATUS_OK, STATUS_DIVERGED, STATUS_FAILED)
#: A run with one of these statuses is not run again (failed runs are retried).
DONE_STATUSES = (STATUS_OK, STATUS_DIVERGED)
#: Columns that differ between otherwise identical runs (leave them out of equality checks).
TIMING_COLUMNS = ("runtime", "completed_at")
#: Columns the loaders turn into pandas categoricals, with their categories.
CATEGORIES = {
    "model": params_module.MODELS,
    "penalty": params_module.PENALTIES,
    "transport": params_module.TRANSPORTS,
    "status": STATUSES,
}

#: The metric columns of the runs table, in order, with their kind: the keys of a run's
#: ``Result.metrics``, as :data:`bandsweep.measures.metric_specs.METRICS` declares them (tables
#: written before the window's errors have ``n_boot_converged``, a bootstrap's count, which reads
#: no more). Every metric column is nullable: a failed run has none, and a diverged run has no
#: integer or boolean metric (its NaN is stored as null).
METRIC_COLUMNS: dict[str, str] = {spec.name: spec.kind for spec in METRICS}

#: Columns of the profiles table after ``run_id`` and ``row``, one value per lattice row:
#: ``rate`` is the requested transport rate (``Result.rate_profile``), not the profile of
#: record, the mass-flux velocity ``flux / density``. ``out_limited`` and ``in_limited`` are
#: the shares of the row's cells whose limiters bound (``bandsweep.measures.limiters``; NaN at
#: the glued rows, and null in parts written before them).
PROFILE_COLUMNS = ("y", "rate", "speed", "density", "flux", "force", "out_limited", "in_limited")
#: The profiles a run's record may lack (a record made without the time loop's flow sampler,
#: or before the shares existed): written as NaN.
SAMPLED_PROFILE_COLUMNS = ("out_limited", "in_limited")
#: Fields of the snapshots table, one value per cell and recorded step.
SNAPSHOT_FIELDS = ("vx", "vy", "psi")
#: Columns of the split-bottom cell's fields table after ``run_id``, ``height`` and ``z``.
FIELD_COLUMNS = ("velocity", "density", "flux")
#: Columns of the split-bottom cell's zones table after ``run_id`` and ``height`` (floats),
#: then the flags ``ok`` and ``above_merge`` (:data:`ZONE_FLAGS`): the shear zone's fit across
#: the splits at each height (``bandsweep.measures.split_bottom.zone_fits``).
ZONE_COLUMNS = ("centre", "centre_err", "width", "width_err", "amplitude", "r2")
#: The zones table's flags: ``ok`` (a zone was measured at that height) and ``above_merge``
#: (the height is at or above the run's ``merge_height``: no zone; null in parts written
#: before the column, which ``load_zones`` judges from the stored fields).
ZONE_FLAGS = ("ok", "above_merge")

ARROW_KINDS = {"int": pa.int64(), "float": pa.float64(), "str": pa.string(), "bool": pa.bool_()}


def params_fields() -> list[pa.Field]:
    """Arrow fields of the Params columns (``seed`` excepted: it has its own uint64 column).

    Nullable: a part written before a field existed (``static_friction``, the cubic lattice's
    ``lattice``, ``nz``, ``components``) reads as null there.
    """
    kinds = params_module.FIELD_KINDS
    return [pa.field(name, ARROW_KINDS[kind]) for name, kind in kinds.items() if name != "seed"]


def metric_fields() -> list[pa.Field]:
    """Arrow fields of :data:`METRIC_COLUMNS` (all nullable)."""
    return [pa.field(name, ARROW_KINDS[kind]) for name, kind in METRIC_COLUMNS.items()]


def runs_schema(extra_columns: Sequence[str] = ()) -> pa.Schema:
    """Schema of the runs table (and of the failures table, the same columns).

    Columns, in order: ``run_id``, ``replicate``, ``seed`` (uint64), the Params fields, the
    ``extra_columns`` (float64, e.g. a sweep's ratio keys), ``status``, ``error``, ``runtime``
    (seconds), ``steps_done``, ``completed_at`` (UTC), then the metrics. ``run_id``,
    ``replicate``, ``seed`` and ``status`` are never null.
    """
    return pa.schema(
        [
            pa.field("run_id", pa.string(), nullable=False),
            pa.field("replicate", pa.int64(), nullable=False),
            pa.field("seed", pa.uint64(), nullable=False),
            *params_fields(),
            *(pa.field(name, pa.float64()) for name in extra_columns),
            pa.field("status", pa.string(), nullable=False),
            pa.field("error", pa.string()),  # None when ok
            pa.field("runtime", pa.float64()),  # None for a worker death
            pa.field("steps_done", pa.int64()),  # None when failed
            pa.field("completed_at", pa.timestamp("us", tz="UTC")),
            *metric_fields(),
        ]
    )


RUNS_SCHEMA = runs_schema()
FAILURES_SCHEMA = RUNS_SCHEMA

#: Long format, one row per run and lattice row: ``row`` is 0 at the bottom wall (ascending y).
PROFILES_SCHEMA = pa.schema(
    [pa.field("run_id", pa.string(), nullable=False), pa.field("row", pa.int64(), nullable=False)]
    + [pa.field(name, pa.float64()) for name in PROFILE_COLUMNS]
)

#: Long format, one row per cell and recorded step: i is the lattice row (0 at the top wall),
#: j the column, y = 1 - i/(ny-1) the position across the gap.
SNAPSHOTS_SCHEMA = pa.schema(
    [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("step", pa.int64(), nullable=False),
        pa.field("i", pa.int64(), nullable=False),
        pa.field("j", pa.int64(), nullable=False),
        pa.field("y", pa.float64()),
    ]
    + [pa.field(name, pa.float64()) for name in SNAPSHOT_FIELDS]
)


#: Split-bottom cell, long format, one row per run, height and line k across the split: the
#: time-averaged mass-flux velocity vx(h, z), density and x flux of the line (averaged along
#: x). ``height`` is 0 at the glued bottom row, ny - 1 at the empty row above the surface.
FIELDS_SCHEMA = pa.schema(
    [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("height", pa.int64(), nullable=False),
        pa.field("z", pa.int64(), nullable=False),
    ]
    + [pa.field(name, pa.float64()) for name in FIELD_COLUMNS]
)

#: Split-bottom cell, one row per run and height of the filling (1 .. ny - 2): the fit of
#: the velocity across the splits (centre offset and width in cells, with bootstrap errors).
ZONES_SCHEMA = pa.schema(
    [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("height", pa.int64(), nullable=False),
    ]
    + [pa.field(name, pa.float64()) for name in ZONE_COLUMNS]
    + [pa.field(name, pa.bool_()) for name in ZONE_FLAGS]
)


#: Columns renamed since parts were first written, ``{table: {name: former name}}``: a part
#: that has the former name and not the new one reads its column under the new name
#: (:func:`former_names`). The profiles' ``rate`` was ``velocity`` (issue 20), which the
#: fields table's ``velocity`` (the mass-flux velocity) still is.
FORMER_NAMES: dict[str, dict[str, str]] = {PROFILES: {"rate": "velocity"}}


def former_names(declared: pa.Schema, found: pa.Schema) -> dict[str, str]:
    """``{name: former name}`` of the ``declared`` schema's columns that the part's schema
    ``found`` holds under their former name (a part written before the rename, or one that
    merged rows of parts written before and after it: then both, each null in the other's
    rows)."""
    renames: dict[str, str] = {}
    for table, names in FORMER_NAMES.items():
        if SCHEMAS[table].equals(declared):
            renames |= {new: old for new, old in names.items() if old in found.names}
    return renames


def reading_schema(declared: pa.Schema, found: pa.Schema) -> pa.Schema:
    """The schema to read a part with: the declared one, plus the columns of the part's own
    schema ``found`` that are not declared (a sweep's ratio keys, float64, placed after the
    Params columns as they were written; a column of an older version, at the end)."""
    names = set(declared.names)
    extra = [f.remove_metadata() for f in found if f.name not in names]
    if not extra:
        return declared
    ratios = [f for f in extra if RATIO_SEPARATOR in f.name]
    others = [f for f in extra if RATIO_SEPARATOR not in f.name]
    fields = list(declared)
    if ratios and "status" in names:
        at = declared.get_field_index("status")
        fields[at:at] = ratios
    else:
        others = ratios + others
    return pa.schema(fields + others)


#: The declared schema of each table.
SCHEMAS = {
    RUNS: RUNS_SCHEMA,
    FAILURES: FAILURES_SCHEMA,
    PROFILES: PROFILES_SCHEMA,
    SNAPSHOTS: SNAPSHOTS_SCHEMA,
    FIELDS: FIELDS_SCHEMA,
    ZONES: ZONES_SCHEMA,
}

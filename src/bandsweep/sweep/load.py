"""Reading a sweep directory into pandas: the runs, failures, profiles and snapshots tables,
one row per run, in the declared schemas."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from bandsweep.measures.split_bottom import SplitField, judge_stored_zones
from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    METADATA_KEY,
    PART_COLUMN,
    StoreError,
    concat_parts,
    first_line,
    is_part,
    read_declared,
    read_snapshot,
    single_profiles_path,
)
from bandsweep.sweep.schema import (
    CATEGORIES,
    DONE_STATUSES,
    FAILURES,
    FIELDS,
    FIELDS_SCHEMA,
    PROFILES,
    PROFILES_SCHEMA,
    RUNS,
    RUNS_SCHEMA,
    SCHEMAS,
    SNAPSHOTS,
    SNAPSHOTS_SCHEMA,
    STATUS_FAILED,
    ZONES,
    ZONES_SCHEMA,
)


def _runs_path(path: Path) -> tuple[Path, bool]:
    """(where the runs parts are, whether ``path`` is a single file from ``simulate --out``)."""
    path = Path(path)
    if path.is_file():
        return path, True
    if not (path / RUNS).is_dir():
        raise FileNotFoundError(f"{path} is not a sweep directory (no {RUNS}/ inside)")
    return path / RUNS, False


def _latest_rows(table: pa.Table, failed: bool = False):
    """One row per run_id: the latest done row; with ``failed``, the latest failed row of the
    runs that have no done row is added."""
    import pandas as pd

    frame = _to_pandas(table)
    done = frame["status"].isin(DONE_STATUSES).astype(int)
    keys = {"run_id": frame["run_id"], "done": done, "at": frame["completed_at"]}
    order = pd.DataFrame({**keys, "part": frame[PART_COLUMN]})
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


def _single_file(source: Path, schema: pa.Schema = RUNS_SCHEMA) -> pa.Table:
    """A runs (profiles) file of ``simulate --out``, refused when it is not bandsweep's."""
    try:
        if not is_part(source):
            raise StoreError(
                f"{source} is not a bandsweep table (no '{METADATA_KEY.decode()}' schema metadata)"
            )
        table = read_declared(source, schema)
    except DAMAGE_ERRORS as exc:
        raise StoreError(f"{source} is damaged or not Parquet ({first_line(exc)})") from None
    return table.append_column(PART_COLUMN, pa.array([source.name] * len(table), pa.string()))


def _runs_and_failures(path: Path, failures: bool) -> pa.Table | None:
    source, single = _runs_path(Path(path))
    if single:
        return _single_file(source)
    directories = [source, Path(path) / FAILURES] if failures else [source]
    parts = read_snapshot(directories)  # at once: a row moved between them is not missed
    tables = [concat_parts(parts[directory]) for directory in directories]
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
        return _to_pandas(RUNS_SCHEMA.empty_table())
    return _latest_rows(table, failed).drop(columns=PART_COLUMN)


def load_failures(path: str | Path):
    """Every failed attempt of a sweep directory (``failures/``), sorted by run_id and time:
    the runs schema, status ``failed``, the exception or worker death in ``error``. A run
    retried with success keeps its failed attempts here; :func:`load` has its result."""
    parts = read_snapshot([Path(path) / FAILURES, Path(path) / RUNS])
    tables = [concat_parts(parts[Path(path) / FAILURES])]
    legacy = concat_parts(parts[Path(path) / RUNS])  # older versions kept them in runs/
    if legacy is not None:
        tables.append(legacy.filter(pc.equal(legacy["status"], STATUS_FAILED)))
    tables = [t for t in tables if t is not None and t.num_rows]
    if not tables:
        return _to_pandas(RUNS_SCHEMA.empty_table())
    frame = _to_pandas(pa.concat_tables(tables, promote_options="permissive"))
    # one attempt read twice (moved from runs/ to failures/ while it was read) is one
    frame = frame.drop_duplicates(["run_id", "completed_at", "error"], keep="last")
    frame = frame.sort_values(["run_id", "completed_at"], kind="stable")
    return frame.drop(columns=PART_COLUMN).reset_index(drop=True)


def load_profiles(path: str | Path):
    """The profiles table of a sweep directory (long format), sorted by run_id and row.

    Columns: ``run_id``, ``row`` (0 at the bottom wall, ascending ``y``), ``y``, ``rate``
    (the requested transport rate; the profile of record, the mass-flux velocity, is
    ``flux / density``), ``speed``, ``density``, ``flux``, ``force``. Only the profiles of the
    runs :func:`load` returns are included (failed runs have none). A part written before
    ``rate`` was named so has it as ``velocity``: it is read as ``rate``.
    """
    source, single = _runs_path(Path(path))
    if single:
        _single_file(source)
        profiles = _single_file(single_profiles_path(source), PROFILES_SCHEMA)
        frame = profiles.drop_columns(PART_COLUMN).to_pandas()
        return frame.sort_values(["run_id", "row"], kind="stable").reset_index(drop=True)
    return _partner_rows(Path(path), PROFILES, ["run_id", "row"])


def load_snapshots(path: str | Path):
    """The snapshots table of a sweep directory (long format), sorted by run_id, step, i, j.

    Columns: ``run_id``, ``step``, ``i`` (lattice row, 0 at the top wall), ``j``, ``y``
    (``1 - i/(ny-1)``), ``vx``, ``vy``, ``psi``. Only runs :func:`load` returns are included;
    a sweep without ``snapshots`` gives an empty table.
    """
    _, single = _runs_path(Path(path))
    if single:
        return SNAPSHOTS_SCHEMA.empty_table().to_pandas()
    return _partner_rows(Path(path), SNAPSHOTS, ["run_id", "step", "i", "j"])


def load_fields(path: str | Path):
    """The split-bottom cell's velocity fields of a sweep directory (long format), sorted by
    run_id, height and z.

    Columns: ``run_id``, ``height`` (0 at the glued bottom row), ``z`` (the line k across the
    split), ``velocity`` (the time-averaged mass-flux velocity <flux>/<psi> of the line),
    ``density``, ``flux``. Couette runs have none.
    """
    _, single = _runs_path(Path(path))
    if single:
        return FIELDS_SCHEMA.empty_table().to_pandas()
    return _partner_rows(Path(path), FIELDS, ["run_id", "height", "z"])


def load_zones(path: str | Path):
    """The split-bottom cell's shear-zone fits of a sweep directory, one row per run and
    height (``bandsweep.measures.split_bottom.zone_fits``), sorted by run_id and height.

    These are the zones the report reads (``bandsweep claims``). A part written before the
    ``above_merge`` column is judged as :func:`~bandsweep.measures.split_bottom.zone_fits` judges
    today (:func:`~bandsweep.measures.split_bottom.judge_stored_zones`, on the run's stored
    velocity field): no zone at or above the run's merge height, nor on today's fit bounds.
    """
    _, single = _runs_path(Path(path))
    if single:
        return ZONES_SCHEMA.empty_table().to_pandas()
    zones = _partner_rows(Path(path), ZONES, ["run_id", "height"])
    legacy = zones["above_merge"].isna().to_numpy()
    if legacy.any():
        zones = _judged_legacy_zones(Path(path), zones, legacy)
    zones["above_merge"] = zones["above_merge"].astype(bool)
    return zones


def _judged_legacy_zones(out: Path, zones, legacy):
    """``zones`` with the runs that have rows without ``above_merge`` (written before it)
    judged by :func:`bandsweep.measures.split_bottom.judge_stored_zones` on their stored fields."""
    import pandas as pd

    old = set(zones.loc[legacy, "run_id"])
    runs = load(out)
    runs = runs[runs["run_id"].isin(old)].set_index("run_id", drop=False)
    fields = load_fields(out)
    fields = dict(tuple(fields[fields["run_id"].isin(old)].groupby("run_id", sort=False)))
    parts = []
    for run_id, group in zones.groupby("run_id", sort=False):
        field = None
        if run_id in old and run_id in runs.index:
            field = SplitField.stored(runs.loc[run_id], fields.get(run_id))
        if field is None:  # not judged: no stored field to judge by (kept as written)
            parts.append(group.assign(above_merge=group["above_merge"].fillna(False)))
        else:
            parts.append(judge_stored_zones(group, field))
    return pd.concat(parts).sort_values(["run_id", "height"], kind="stable").reset_index(drop=True)


def _partner_rows(out: Path, table: str, keys: list[str]):
    """The rows of the paired ``table`` (profiles, snapshots) that belong to the runs
    :func:`load` returns, each from the part paired with that run's runs part, sorted by
    ``keys``; an empty frame of the declared schema when there are none."""
    import pandas as pd

    keys_of_runs = {out / RUNS: ["run_id", "status", "completed_at"]}
    parts = read_snapshot([out / RUNS, out / table], keys_of_runs)  # at once: none missed
    runs = concat_parts(parts[out / RUNS])
    empty = SCHEMAS[table].empty_table().to_pandas()
    if runs is None:
        return empty
    chosen = _latest_rows(runs)
    frames = []
    tables = _by_name(parts[out / table], keys)
    unpaired: set[str] = set()
    for part, group in chosen.groupby(PART_COLUMN, sort=True):
        wanted = set(group["run_id"])
        if part in tables:
            frame = tables[part]
            frame = frame[frame["run_id"].isin(wanted)]
            frames.append(frame)
            wanted -= set(frame["run_id"])
        unpaired |= wanted
    for name in sorted(tables):  # a part renamed by hand: paired by run_id (a session moves it)
        if not unpaired:
            break
        frame = tables[name][tables[name]["run_id"].isin(unpaired)]
        frames.append(frame)
        unpaired -= set(frame["run_id"])
    if not frames:
        return empty
    frame = pd.concat(frames, ignore_index=True)
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def _by_name(parts: list[tuple[Path, pa.Table]], keys: list[str]) -> dict:
    """``{part name: frame}``; the versions of one part that a :func:`~.parts.snapshot` read
    (a part rewritten while it was read) as one frame, one row per key."""
    import pandas as pd

    frames: dict[str, list] = {}
    for path, table in parts:
        frames.setdefault(path.name, []).append(table.to_pandas())
    return {
        name: versions[0]
        if len(versions) == 1
        else pd.concat(versions, ignore_index=True).drop_duplicates(keys, keep="last")
        for name, versions in frames.items()
    }

"""The Parquet store: schemas, atomic parts, loaders, deduplication (synthetic runs, no model)."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bandsweep.engine.params import Params, field_names
from bandsweep.sweep import store
from bandsweep.sweep.manifest import write_manifest
from bandsweep.sweep.parts import (
    METADATA_KEY,
    locked,
    part_name,
    provenance_of,
    write_part,
    write_table_atomic,
)
from bandsweep.sweep.resume import done_runs, reconcile
from bandsweep.sweep.schema import METRIC_COLUMNS, SCHEMAS, STATUS_FAILED
from bandsweep.sweep.spec import Run, run_id
from bandsweep.sweep.write import SchemaError, profiles_table, runs_table, write_chunk

NY = 8
#: Declared metrics of three kinds (the others of a row are null).
METRIC_TYPES = {
    "band_center": pa.float64(),
    "fit_converged": pa.bool_(),
    "zero_crossings": pa.int64(),
}
T0 = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)


def row(replicate: int, status: str = "ok", minutes: int = 0, center: float = 0.5) -> dict:
    """A completed run as the runner hands it to the store."""
    params = Params(nx=8, ny=NY, steps=20, warmup=10, seed=replicate)
    rid = run_id(params, replicate)
    y = np.linspace(0, 1, NY)
    failed = status == STATUS_FAILED
    return {
        **Run(rid, replicate, params.seed, params).record(),
        "status": status,
        "error": "boom" if failed else None,
        "runtime": 0.1,
        "steps_done": None if failed else 20,
        "completed_at": T0 + dt.timedelta(minutes=minutes),
        "metrics": {}
        if failed
        else {"band_center": center, "fit_converged": True, "zero_crossings": 200},
        "profiles": None
        if failed
        else {
            "y": y,
            "rate": y - 0.5,
            "speed": abs(y - 0.5),
            "density": y * 0,
            "flux": y,
            "force": y,
        },
    }


def write(out, rows, index=None) -> str:
    return write_chunk(out, rows, provenance={"sweep_name": "t"}, index=index)


def test_runs_table_schema_and_plain_readers(tmp_path):
    write(tmp_path, [row(0), row(1)])
    write(tmp_path, [row(2, status="failed")])
    table = pq.read_table(tmp_path / "runs")  # pyarrow's own dataset discovery
    fields = [n for n in field_names() if n != "seed"]
    assert table.column_names[: 3 + len(fields)] == ["run_id", "replicate", "seed", *fields]
    assert table.schema.field("seed").type == pa.uint64()
    assert table.schema.field("completed_at").type == pa.timestamp("us", tz="UTC")
    assert table.schema.metadata.keys() == {METADATA_KEY}  # no pandas metadata
    plain = pd.read_parquet(tmp_path / "runs")
    assert len(plain) == 2 and set(METRIC_TYPES) <= set(plain.columns)
    assert len(pd.read_parquet(tmp_path / "profiles")) == 2 * NY
    failures = pd.read_parquet(tmp_path / "failures")  # failed attempts: a table of their own
    assert list(failures["status"]) == ["failed"] and list(failures.columns) == list(plain.columns)


def test_failed_only_part_keeps_every_metric_column(tmp_path):
    write(tmp_path, [row(0, status="failed")])
    assert store.part_files(tmp_path / "runs") == []
    (part,) = store.part_files(tmp_path / "failures")
    assert set(METRIC_TYPES) <= set(pq.read_schema(part).names)


def test_nan_in_a_bool_metric_becomes_null(tmp_path):
    diverged = row(0, status="diverged")
    diverged["metrics"] = {"band_center": float("nan"), "fit_converged": float("nan")}
    write(tmp_path, [diverged])
    frame = store.load(tmp_path)
    assert frame["fit_converged"].isna().all() and frame["band_center"].isna().all()


def test_load_dtypes_and_order(tmp_path):
    write(tmp_path, [row(2), row(0)])
    write(tmp_path, [row(1, status="failed")])
    assert len(store.load(tmp_path)) == 2  # the runs table: done runs only
    frame = store.load(tmp_path, failed=True)
    assert list(frame["run_id"]) == sorted(frame["run_id"])
    for name in ("model", "penalty", "transport", "status"):
        assert isinstance(frame[name].dtype, pd.CategoricalDtype)
    assert frame["seed"].dtype == np.uint64
    assert frame["steps_done"].dtype == "Int64"  # the failed run has none
    assert frame["fit_converged"].dtype == "boolean"
    assert frame.groupby("status", observed=True).size().to_dict() == {"ok": 2, "failed": 1}


def test_latest_done_row_wins_and_failures_do_not_shadow_results(tmp_path):
    write(tmp_path, [row(0, "failed", minutes=0), row(1, "ok", minutes=0, center=0.1)])
    write(tmp_path, [row(0, "ok", minutes=1, center=0.2), row(1, "failed", minutes=1)])
    write(tmp_path, [row(0, "ok", minutes=2, center=0.3)])
    frame = store.load(tmp_path).set_index("replicate")
    assert frame.loc[0, "band_center"] == 0.3
    assert frame.loc[1, "band_center"] == 0.1 and frame.loc[1, "status"] == "ok"
    assert done_runs(tmp_path).keys() == set(frame["run_id"])
    profiles = store.load_profiles(tmp_path)
    assert len(profiles) == 2 * NY and not profiles.duplicated(["run_id", "row"]).any()


def test_hidden_files_and_orphan_profiles_are_ignored(tmp_path):
    write(tmp_path, [row(0)])
    (tmp_path / "runs" / ".tmp-part-x.parquet").write_bytes(b"partial garbage")
    (tmp_path / "runs" / "_SUCCESS").write_bytes(b"")
    # a crash between the profiles part and its runs part leaves an orphan profiles part
    orphan = part_name(["ffff"])
    write_part(profiles_table([row(5)]), tmp_path / "profiles" / orphan)
    assert len(pd.read_parquet(tmp_path / "runs")) == 1
    assert len(store.load(tmp_path)) == 1
    assert set(store.load_profiles(tmp_path)["run_id"]) == set(store.load(tmp_path)["run_id"])


def test_every_part_has_the_declared_schema(tmp_path):
    write(tmp_path, [row(0)])
    write(tmp_path, [row(1, status="failed")])
    for table in ("runs", "failures", "profiles"):
        (part,) = store.part_files(tmp_path / table)
        assert pq.read_schema(part).remove_metadata() == SCHEMAS[table]
    frame = store.load(tmp_path)  # every declared metric is a column, null when not measured
    assert set(METRIC_COLUMNS) <= set(frame.columns) and frame["vz_mean"].isna().all()


def test_an_undeclared_metric_is_refused_not_dropped(tmp_path):
    newer = row(1)
    newer["metrics"]["new_metric"] = 1.5
    with pytest.raises(SchemaError, match="new_metric"):
        write(tmp_path, [newer])
    assert store.part_files(tmp_path / "runs") == []


def test_atomic_write_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "x.parquet"
    write_table_atomic(pa.table({"a": [1]}), target)
    assert [p.name for p in tmp_path.iterdir()] == ["x.parquet"]

    def half_write(table, fh, **options):
        fh.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", half_write)
    with pytest.raises(OSError, match="disk full"):
        write_table_atomic(pa.table({"a": [2]}), tmp_path / "y.parquet")
    assert [p.name for p in tmp_path.iterdir()] == ["x.parquet"]


def test_provenance_in_metadata_and_manifest_round_trip(tmp_path):
    write(tmp_path, [row(0)])
    (part,) = store.part_files(tmp_path / "runs")
    assert provenance_of(part) == {"sweep_name": "t"}
    manifest = store.read_manifest(tmp_path)
    manifest["sessions"].append({"n": 1})
    write_manifest(tmp_path, manifest)
    assert json.loads((tmp_path / "manifest.json").read_text())["sessions"] == [{"n": 1}]


def test_lock_refuses_a_second_session(tmp_path):
    second = locked(tmp_path)
    with locked(tmp_path), pytest.raises(store.StoreError, match="in use"):
        second.__enter__()


def test_load_of_a_directory_without_runs(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a sweep directory"):
        store.load(tmp_path)


def test_a_second_writer_leaves_one_row_per_run(tmp_path):
    # two sessions that both wrote run 0 (a lock defeated): each knows only its own index
    first, second = reconcile(tmp_path), reconcile(tmp_path)
    write(tmp_path, [row(0, minutes=0), row(1)], index=first)
    write(tmp_path, [row(0, minutes=1)], index=second)
    assert sorted(pd.read_parquet(tmp_path / "runs")["replicate"]) == [0, 1]
    assert sorted(store.load(tmp_path)["replicate"]) == [0, 1]
    profiles = pd.read_parquet(tmp_path / "profiles")
    assert len(profiles) == 2 * NY and not profiles.duplicated(["run_id", "row"]).any()


def test_reconcile_repairs_duplicates_and_orphans_left_by_a_crash(tmp_path):
    write(tmp_path, [row(0, minutes=0), row(1, minutes=0)])  # no index: as if killed before
    write(tmp_path, [row(0, minutes=1, center=0.9)])  # ... the older row was removed
    orphan = part_name(["ffff"])
    write_part(profiles_table([row(5)], {}), tmp_path / "profiles" / orphan)
    assert len(pd.read_parquet(tmp_path / "runs")) == 3
    index = reconcile(tmp_path)
    runs = pd.read_parquet(tmp_path / "runs").set_index("replicate")
    assert len(runs) == 2 and runs.loc[0, "band_center"] == 0.9
    assert index.keys() == set(runs["run_id"])
    profiles = pd.read_parquet(tmp_path / "profiles")
    assert len(profiles) == 2 * NY and set(profiles["run_id"]) == set(runs["run_id"])


def test_reconcile_moves_the_failed_rows_of_older_versions_to_failures(tmp_path):
    # before failures/ existed, a failed attempt sat in runs/ beside the retry's ok row
    legacy = runs_table([row(0, "failed", minutes=0), row(1)], (), {})
    (tmp_path / "runs").mkdir()
    write_table_atomic(legacy, tmp_path / "runs" / part_name(["0"]))
    write(tmp_path, [row(0, "ok", minutes=1)])
    assert len(store.load(tmp_path)) == 2  # load keeps one row per run even before a repair
    reconcile(tmp_path)
    runs = pd.read_parquet(tmp_path / "runs")
    assert sorted(runs["replicate"]) == [0, 1] and set(runs["status"]) == {"ok"}
    failures = store.load_failures(tmp_path)
    assert list(failures["replicate"]) == [0] and list(failures["status"]) == ["failed"]

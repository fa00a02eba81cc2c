"""The declared schemas: the metric columns are what a run returns, and directories written by
earlier versions (columns inferred from values, newer columns missing) still load."""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bandsweep.engine.params import FIELD_KINDS, Params
from bandsweep.measures import agglomeration, metric_specs, metrics
from bandsweep.measures import display as _display
from bandsweep.simulation.run import simulate, warm_up
from bandsweep.sweep import dataset, schema, store
from bandsweep.sweep.parts import METADATA_KEY, part_name, read_declared
from bandsweep.sweep.resume import reconcile
from bandsweep.sweep.spec import Run, run_id
from bandsweep.sweep.write import write_chunk


def kinds(values: dict) -> dict[str, str]:
    by_type = {float: "float", int: "int", bool: "bool", str: "str"}
    return {key: by_type[type(value)] for key, value in values.items()}


@pytest.mark.parametrize("lattice", ["square", "cubic"])
def test_metric_columns_are_what_a_run_returns(lattice):
    result = warm_up(lattice=lattice)
    assert list(result.metrics) == list(schema.METRIC_COLUMNS)  # the same names, in order
    assert kinds(result.metrics) == schema.METRIC_COLUMNS


def test_a_diverged_run_has_the_same_metric_columns():
    result = simulate(Params(nx=4, ny=8, steps=200, warmup=100, model="complete-literal", c1=2.0))
    assert result.status == "diverged"
    assert set(result.metrics) == set(schema.METRIC_COLUMNS)  # in another order
    for name, value in result.metrics.items():  # a NaN where an int belongs is stored as null
        nan = isinstance(value, float) and math.isnan(value)
        assert nan or kinds({name: value})[name] == schema.METRIC_COLUMNS[name], name
    undefined = {**metrics.undefined_band_metrics(), **agglomeration.undefined_episode_metrics()}
    assert set(undefined) < set(schema.METRIC_COLUMNS)


def test_params_columns_are_the_params_fields():
    names = [f.name for f in schema.params_fields()]
    assert names == [n for n in FIELD_KINDS if n != "seed"]
    runs = schema.RUNS_SCHEMA
    assert [runs.field(n).nullable for n in ("run_id", "replicate", "seed", "status")] == [
        False
    ] * 4
    assert all(runs.field(n).nullable for n in schema.METRIC_COLUMNS)


# -- a directory of an earlier version -----------------------------------------------------------
T0 = dt.datetime(2025, 6, 1, tzinfo=dt.UTC)
NY = 8


def legacy_row(replicate: int, status: str = "ok") -> dict:
    """A runs row as versions before the declared schema wrote it: no static_friction column
    (it came later), no vz_mean metric, an integer metric that a diverged run had as NaN, and a
    metric since retired."""
    params = Params(nx=4, ny=NY, steps=20, warmup=10, seed=replicate)
    values = Run(run_id(params, replicate), replicate, 1000 + replicate, params).record()
    del values["static_friction"]
    diverged = status == "diverged"
    return {
        **values,
        "F2_over_F1": 0.5,
        "status": status,
        "error": "exceeded" if diverged else None,
        "runtime": 0.2,
        "steps_done": 20,
        "completed_at": T0 + dt.timedelta(minutes=replicate),
        "band_center": math.nan if diverged else 0.4 + replicate / 100,
        "fit_converged": None if diverged else True,
        "zero_crossings": None if diverged else 1,
        "retired_metric": 7.0,
    }


def write_legacy(out, rows: list[dict]) -> None:
    """Parts as the earlier writer made them: types inferred from the values of the chunk, the
    profiles' requested rate under its former name, ``velocity``."""
    name = part_name(row["run_id"] for row in rows)
    meta = {METADATA_KEY: b'{"sweep_name": "legacy"}'}
    runs = pa.Table.from_pylist(rows)
    runs = runs.set_column(2, "seed", runs["seed"].cast(pa.uint64()))
    profiles = pa.table(
        {
            "run_id": [row["run_id"] for row in rows for _ in range(NY)],
            "row": [i for _ in rows for i in range(NY)],
            **{c: np.linspace(0, 1, NY * len(rows)) for c in ("y", "velocity", "speed")},
            **{c: np.ones(NY * len(rows)) for c in ("density", "flux", "force")},
        }
    )
    for sub, table in (("runs", runs), ("profiles", profiles)):
        (out / sub).mkdir(parents=True, exist_ok=True)
        pq.write_table(table.replace_schema_metadata(meta), out / sub / name)


@pytest.fixture
def legacy_dir(tmp_path):
    write_legacy(tmp_path, [legacy_row(0), legacy_row(1)])
    write_legacy(tmp_path, [legacy_row(2, "diverged")])  # its int and bool metrics: all null
    return tmp_path


def test_a_directory_of_an_earlier_version_loads_with_the_declared_columns(legacy_dir):
    frame = store.load(legacy_dir).set_index("replicate")
    assert len(frame) == 3 and set(schema.METRIC_COLUMNS) <= set(frame.columns)
    assert frame["vz_mean"].isna().all()  # a newer metric: null
    assert frame["static_friction"].isna().all()  # a newer Params field: null
    assert frame.loc[1, "band_center"] == pytest.approx(0.41)
    assert frame.loc[0, "zero_crossings"] == 1 and pd.isna(frame.loc[2, "zero_crossings"])
    assert frame.loc[0, "fit_converged"] and pd.isna(frame.loc[2, "fit_converged"])
    assert frame.loc[0, "retired_metric"] == 7.0  # a column no longer declared is kept
    columns = list(frame.columns)
    assert columns.index("F2_over_F1") < columns.index("status")  # the ratio key, in place
    assert len(store.load_profiles(legacy_dir)) == 3 * NY


def test_profiles_written_with_the_former_velocity_column_load_it_as_rate(legacy_dir):
    # the earlier writer named the requested rate "velocity" (issue 20): read as "rate"
    profiles = store.load_profiles(legacy_dir)
    assert "velocity" not in profiles.columns
    assert list(profiles.columns) == ["run_id", "row", *schema.PROFILE_COLUMNS]
    written = pq.read_table(next((legacy_dir / "profiles").glob("*.parquet")))
    assert "velocity" in written.column_names and "rate" not in written.column_names
    assert profiles["rate"].notna().all()
    assert set(profiles["rate"]) == set(profiles["y"])  # the legacy parts wrote y's values
    assert read_declared(
        next((legacy_dir / "profiles").glob("*.parquet")), schema.PROFILES_SCHEMA, ["rate"]
    ).column_names == ["rate"]


def test_a_part_merging_rows_of_both_names_reads_each_under_rate(tmp_path):
    # rows copied into one part from a part of each version: each name null in the other's rows
    old = pa.table({"run_id": ["a", "a"], "row": [0, 1], "velocity": [1.0, 2.0]})
    new = pa.table({"run_id": ["b", "b"], "row": [0, 1], "rate": [3.0, 4.0]})
    merged = pa.concat_tables([old, new], promote_options="permissive")
    meta = {METADATA_KEY: b'{"sweep_name": "merged"}'}
    pq.write_table(merged.replace_schema_metadata(meta), tmp_path / "part.parquet")
    table = read_declared(tmp_path / "part.parquet", schema.PROFILES_SCHEMA)
    assert table.column_names == ["run_id", "row", *schema.PROFILE_COLUMNS]
    assert table["rate"].to_pylist() == [1.0, 2.0, 3.0, 4.0]


def test_a_session_resumes_a_directory_of_an_earlier_version(legacy_dir):
    assert reconcile(legacy_dir).keys() == set(store.load(legacy_dir)["run_id"])
    params = Params(nx=4, ny=NY, steps=20, warmup=10, seed=9)
    rid = run_id(params, 9)
    new = {
        **Run(rid, 9, 9, params).record(),
        "F2_over_F1": 0.5,
        "status": "ok",
        "runtime": 0.1,
        "steps_done": 20,
        "completed_at": T0 + dt.timedelta(days=1),
        "metrics": {"band_center": 0.5, "vz_mean": 0.0, "zero_crossings": 2},
        "profiles": {c: np.linspace(0, 1, NY) for c in schema.PROFILE_COLUMNS},
    }
    write_chunk(legacy_dir, [new], extra_columns=["F2_over_F1"], provenance={})
    frame = store.load(legacy_dir).set_index("run_id")
    assert len(frame) == 4 and frame.loc[rid, "vz_mean"] == 0.0
    assert frame.loc[rid, "static_friction"] == "hold" and frame.loc[rid, "zero_crossings"] == 2
    assert pd.isna(frame.loc[rid, "retired_metric"])
    profiles = store.load_profiles(legacy_dir)  # old parts' "velocity" and the new "rate"
    assert len(profiles) == 4 * NY and profiles["rate"].notna().all()


# -- the metrics' one declaration -----------------------------------------------------------------
DOCS = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"
TABLE_BEGIN = "<!-- metric table: generated from bandsweep.measures.metric_specs -->\n"
TABLE_END = "\n<!-- metric table: end -->"


def test_the_docs_metric_table_is_the_declaration():
    text = DOCS.read_text(encoding="utf-8")
    documented = text[text.index(TABLE_BEGIN) + len(TABLE_BEGIN) : text.index(TABLE_END)]
    assert documented == metric_specs.docs_table(), (
        "docs/sweeps.md's metric table differs from bandsweep.measures.metric_specs.METRICS: "
        "paste the output of `python -m bandsweep.measures.metric_specs` between its markers"
    )


def test_every_metric_is_declared_once_and_read_from_the_declaration():
    names = [spec.name for spec in metric_specs.METRICS]
    assert len(names) == len(set(names)) == len(schema.METRIC_COLUMNS)
    assert all(spec.kind in metric_specs.KINDS for spec in metric_specs.METRICS)
    assert _display.decimals("density_spread") == 4 and _display.decimals("band_center") == 3
    assert dataset._attrs("width_10_90_cells")["units"] == "cells"
    assert "units" not in dataset._attrs("band_at_wall")  # a word has no units

"""The split-bottom cell end to end: sweep -> fields and zones tables -> report and figures."""

import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bandsweep import load, load_fields, load_zones, simulate
from bandsweep.cli import main
from bandsweep.engine.params import Params
from bandsweep.measures import split_bottom
from bandsweep.paper import report, split_cell
from bandsweep.paper.measures import mean_sem
from bandsweep.paper.tables import load_tables
from bandsweep.sweep import ledger, spec
from bandsweep.sweep.runner import run_sweep

SPLIT = """
seed = 11
replicates = 2
[base]
lattice = "cubic"
geometry = "split-bottom"
nx = 4
nz = 12
strip_width = 6
steps = 500
warmup = 250
[[zip]]
ny = [8, 10, 12]
"""
PLANAR = """
seed = 12
replicates = 1
[base]
nx = 8
ny = 10
steps = 300
warmup = 150
F2 = 0.0
"""


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    root = tmp_path_factory.mktemp("split")
    outs = []
    for name, text in (("split-tiny", SPLIT), ("planar-tiny", PLANAR)):
        path = root / f"{name}.toml"
        path.write_text(text)
        run_sweep(spec.load_sweep(path), root / name, jobs=1, quiet=True)
        outs.append(root / name)
    return outs


def test_fields_and_zones_are_stored_per_run_height_and_line(sweeps):
    split, planar = sweeps
    fields, zones = load_fields(split), load_zones(split)
    assert sorted(fields.groupby("run_id").size()) == sorted([8 * 12, 10 * 12, 12 * 12] * 2)
    assert sorted(zones.groupby("run_id").size()) == sorted([6, 8, 10] * 2)
    assert load_fields(planar).empty and load_zones(planar).empty
    # the stored field is the run's own: recompute one run and compare
    params = Params(lattice="cubic", geometry="split-bottom", nx=4, nz=12, strip_width=6,
                    ny=8, steps=500, warmup=250)  # fmt: skip
    runs = load_tables([split]).split.runs
    row = runs[(runs["ny"] == 8) & (runs["replicate"] == 0)].iloc[0]
    result = simulate(params, seed=int(row["seed"]))
    stored = fields[fields["run_id"] == row["run_id"]].sort_values(["height", "z"])
    np.testing.assert_array_equal(stored["velocity"].to_numpy().reshape(8, 12),
                                  result.velocity_field)  # fmt: skip
    fits = split_bottom.zone_fits(result, seed=int(row["seed"]) % 2**32)
    stored_zones = zones[zones["run_id"] == row["run_id"]].sort_values("height")
    np.testing.assert_array_equal(stored_zones["amplitude"].to_numpy(), fits["amplitude"])


def test_split_runs_are_kept_apart_from_the_claims(sweeps):
    tables = load_tables(sweeps)
    assert set(tables.runs["geometry"]) == {"couette"}
    assert len(tables.split.runs) == 6 and set(tables.split.runs["geometry"]) == {"split-bottom"}
    assert set(tables.profiles["run_id"]) == set(tables.runs["run_id"])


def test_the_report_has_a_row_per_filling_and_says_what_the_model_does(sweeps):
    tables = load_tables(sweeps)
    summary = split_cell.filling_summary(tables)
    assert summary["filling"].tolist() == [6, 8, 10]
    assert (summary["replicates"] == 2).all()
    lines = split_cell.split_markdown(tables)
    table = [line for line in lines if line.startswith("| split-tiny")]
    assert len(table) == 3
    text = "\n".join(lines)
    for part in (
        "W(H) at the surface",
        "collapse",
        "dome",
        "part at rest",
        "**complete** (`split-tiny`)",
    ):
        assert part in text
    assert "### The split-bottom cell" in report.report_markdown(tables)


def test_width_law_is_a_reason_not_an_error_when_no_filling_is_resolved(sweeps):
    summary = split_cell.filling_summary(load_tables(sweeps))
    summary["surface_width"] = np.nan
    law = split_cell.width_law(summary, "complete")
    assert isinstance(law, str) and "0 of 3 fillings" in law
    summary["surface_width"] = 0.8 * summary["filling"] ** 0.5
    summary["surface_width_err"] = 0.01
    fitted = split_cell.width_law(summary, "complete")
    assert abs(fitted.exponent - 0.5) < 1e-6


def test_reading_names_make_file_names():
    assert split_cell.slug("complete, faces=line") == "complete-faces-line"
    assert split_cell.slug("epsilon=0.01") == "epsilon-0.01"


def test_figures_are_drawn(sweeps, tmp_path):
    paths = split_cell.draw_split(load_tables(sweeps), tmp_path)
    names = sorted(p.name for p in paths)
    assert names == ["split-tiny-cross-section-complete.png", "split-tiny-zones-complete.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_cli_figures_and_claims_take_split_sweeps(sweeps, tmp_path, capsys):
    assert main(["figures", str(sweeps[0]), "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "split-tiny-zones-complete.png").exists()
    assert main(["claims", *map(str, sweeps)]) == 0
    assert "The split-bottom cell" in capsys.readouterr().out


def test_simulate_cli_reports_the_surface_zone(capsys):
    args = "--lattice cubic --geometry split-bottom --nx 4 --nz 12 --ny 8 --steps 300"
    code = main(["simulate", *args.split(), "--warmup", "150", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0 and "surface zone" in out and "plug" in out and "band centre" not in out


# -- one definition: the zones analysts load are the zones the report reads ----------------------
def test_the_report_reads_the_zones_that_load_zones_returns(sweeps):
    split, _ = sweeps
    tables = load_tables(sweeps)
    loaded = load_zones(split)
    reported = tables.split.zones.drop(columns=["sweep", "sweep_file"])
    pd.testing.assert_frame_equal(reported.reset_index(drop=True), loaded)
    # no zone at or above a run's merge height: the flag, ok False and no values, at the source
    runs = tables.split.runs.set_index("run_id")
    merge = runs.loc[loaded["run_id"], "merge_height"].to_numpy()
    above = loaded["above_merge"].to_numpy()
    np.testing.assert_array_equal(above, np.isfinite(merge) & (loaded["height"] >= merge))
    assert above.any() and (~above).any()  # both kinds of height in these runs
    assert not loaded.loc[above, "ok"].any()
    assert loaded.loc[above, list(split_bottom.ZONE_VALUES)].isna().all().all()


def test_the_reported_surface_zone_is_the_runs_column_and_the_zones_top_row(sweeps):
    tables = load_tables(sweeps)
    runs, zones = split_cell.split_runs(tables), tables.split.zones
    for _, run in runs.iterrows():
        top = zones[(zones["run_id"] == run["run_id"]) & (zones["height"] == run["filling"])]
        for name in ("width", "centre", "amplitude", "r2"):
            np.testing.assert_array_equal(top[name].to_numpy(), [run[f"surface_{name}"]])
    summary = split_cell.filling_summary(tables)
    for _, row in summary.iterrows():
        group = runs[runs["filling"] == row["filling"]]
        for name in ("surface_width", "surface_centre", "surface_amplitude", "dome_height",
                     "merge_height"):  # fmt: skip
            np.testing.assert_array_equal(row[name], mean_sem(group[name])[0])
        rest = "surface_rest_speed"
        np.testing.assert_array_equal(row["rest_speed"], mean_sem(group[rest])[0])


def test_the_split_metrics_refreshed_from_stored_tables_are_the_runs_own(sweeps):
    split, _ = sweeps
    written = load(split).set_index("run_id")
    refreshed = load_tables(sweeps).split.runs.set_index("run_id").loc[written.index]
    for name in split_bottom.SPLIT_METRICS:
        np.testing.assert_array_equal(refreshed[name], written[name], err_msg=name)


def _rewrite_parts(directory, edit) -> None:
    """Every part of ``directory`` rewritten as ``edit(table)`` returns it, the provenance kept
    and its hash in the sweep's ledger (a part as an earlier version wrote it)."""
    for part in sorted(directory.glob("*.parquet")):
        table = pq.read_table(part)
        pq.write_table(edit(table).replace_schema_metadata(table.schema.metadata), part)
        ledger.record(directory.parent, directory.name, part.name, ledger.file_digest(part))


def test_zones_and_metrics_written_before_above_merge_are_judged_as_today(sweeps, tmp_path):
    split, planar = sweeps
    old = tmp_path / "split-tiny"
    shutil.copytree(split, old)

    def unjudged(table):  # the fits above the merge height kept, as earlier versions did
        frame = table.to_pandas()
        above = frame["above_merge"].to_numpy()
        frame.loc[above, ["centre", "width", "amplitude", "r2", "ok"]] = [1.0, 3.0, 0.6, 0.9, True]
        schema = table.schema.remove(table.schema.get_field_index("above_merge"))
        frame = frame.drop(columns="above_merge")
        return pa.Table.from_pandas(frame, schema, preserve_index=False)

    def stale(table):  # the surface metrics of those fits
        at = table.schema.get_field_index("surface_width")
        return table.set_column(at, "surface_width", pa.array([3.0] * len(table)))

    _rewrite_parts(old / "zones", unjudged)
    _rewrite_parts(old / "runs", stale)
    assert "above_merge" not in pq.read_schema(next((old / "zones").glob("*.parquet"))).names
    pd.testing.assert_frame_equal(load_zones(old), load_zones(split))
    today = load_tables([split, planar]).split.runs.set_index("run_id")
    judged = load_tables([old, planar]).split.runs.set_index("run_id").loc[today.index]
    for name in split_bottom.SPLIT_METRICS:
        np.testing.assert_array_equal(judged[name], today[name], err_msg=name)

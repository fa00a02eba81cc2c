"""The xarray view of a sweep: bandsweep.load_dataset against the long tables it is built from."""

import sys

import numpy as np
import pandas as pd
import pytest

import bandsweep
from bandsweep.sweep import expand, load_sweep, runner
from bandsweep.sweep.dataset import _profiles, _snapshots, as_grid, to_frame
from bandsweep.sweep.schema import PROFILE_COLUMNS

from faulty import FaultyTask

xr = pytest.importorskip("xarray")

SWEEP = """
seed = 11
replicates = 2
snapshots = [0, 20]

[base]
nx = 8
ny = 8
steps = 40
warmup = 20
F1 = 1.0

[grid]
F2_over_F1 = [0.0, 0.5]
c1 = [0.02, 0.05]
"""
N_RUNS = 8


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """The sweep run serially, one run failing (so one run has no profiles)."""
    root = tmp_path_factory.mktemp("dataset")
    path = root / "grid.toml"
    path.write_text(SWEEP)
    sweep = load_sweep(path)
    failing = expand(sweep)[3].run_id
    faulty = FaultyTask({failing: "raise"})
    outcome = runner.run_sweep(sweep, root / "out", jobs=1, quiet=True, task=faulty)
    assert outcome.counts == {"ok": N_RUNS - 1, "failed": 1}
    return root / "out"


@pytest.fixture(scope="module")
def tables(sweep_dir):
    return bandsweep.load(sweep_dir, failed=True), bandsweep.load_profiles(sweep_dir)


@pytest.fixture(scope="module")
def ds(sweep_dir):
    return bandsweep.load_dataset(sweep_dir)


def _row(ds, run_id):
    return int(np.flatnonzero(ds.run_id.values == run_id)[0])


def test_dimensions_coordinates_and_run_variables(ds, tables):
    runs, _ = tables
    assert dict(ds.sizes) == {"run": N_RUNS, "y": 8}
    assert {"F2_over_F1", "c1", "replicate", "run_id"} <= set(ds.xindexes)
    assert all(ds[name].dims == ("run",) for name in ("F2_over_F1", "c1", "replicate"))
    assert sorted(ds.run_id.values) == sorted(runs["run_id"])
    np.testing.assert_array_equal(ds.y, np.linspace(0.0, 1.0, 8))
    assert ds.nx.item() == 8 and ds.model.item() == "complete"  # fixed: scalar coordinates
    assert ds.F2.dims == ("run",)  # set by the swept ratio: a coordinate of run
    by_id = runs.set_index("run_id")
    for name in ("band_center", "band_width", "runtime"):
        expected = by_id.loc[ds.run_id.values, name].to_numpy(float)
        np.testing.assert_array_equal(ds[name].values, expected)
    assert list(ds.status.values).count("failed") == 1
    assert ds.completed_at.dtype.kind == "M"


def test_profiles_round_trip(ds, tables):
    runs, profiles = tables
    failed = runs.loc[runs["status"] == "failed", "run_id"].item()
    assert np.isnan(ds.rate.values[_row(ds, failed)]).all()
    for run_id, rows in profiles.groupby("run_id"):
        for name in ("rate", "speed", "density", "flux", "force"):
            np.testing.assert_array_equal(ds[name].values[_row(ds, run_id)], rows[name])
    # and back to the long table
    back = to_frame(ds[["rate"]])
    assert {"run_id", "F2_over_F1", "c1", "replicate", "y", "rate"} <= set(back.columns)
    back = back.dropna(subset=["rate"]).sort_values(["run_id", "y"])
    np.testing.assert_array_equal(back["rate"], profiles["rate"])


def test_sel_on_a_swept_parameter(ds, tables):
    runs, _ = tables
    half = ds.sel(F2_over_F1=0.5)
    expected = runs.loc[runs["F2_over_F1"] == 0.5, "run_id"]
    assert sorted(half.run_id.values) == sorted(expected)
    assert half.rate.dims == ("run", "y")  # still along run, whatever is left
    assert (half.F2_over_F1 == 0.5).all()
    np.testing.assert_array_equal(half.rate.mean("run"), ds.rate[
        np.flatnonzero(ds.F2_over_F1.values == 0.5)].mean("run"))  # fmt: skip
    one = ds.sel(F2_over_F1=0.5).sel(c1=0.05).sel(replicate=1)
    rows = runs[(runs.F2_over_F1 == 0.5) & (runs.c1 == 0.05) & (runs.replicate == 1)]
    assert one.run_id.item() == rows["run_id"].item()
    assert ds.sel(run_id=rows["run_id"].item()).band_center.item() == pytest.approx(
        rows["band_center"].item(), nan_ok=True
    )


def test_the_grid(ds, tables):
    runs, _ = tables
    grid = as_grid(ds)
    assert dict(grid.band_center.sizes) == {"F2_over_F1": 2, "c1": 2, "replicate": 2}
    assert dict(grid.rate.sizes) == {"F2_over_F1": 2, "c1": 2, "replicate": 2, "y": 8}
    row = runs.iloc[0]
    cell = grid.sel(F2_over_F1=row.F2_over_F1, c1=row.c1, replicate=row.replicate)
    assert cell.run_id.item() == row.run_id


def test_groupby_a_swept_parameter(ds, tables):
    runs, profiles = tables
    means = ds.groupby("c1").mean()
    assert list(means.c1.values) == [0.02, 0.05]
    long = profiles.merge(runs[["run_id", "c1"]], on="run_id")
    expected = long.groupby(["c1", "y"])["rate"].mean().unstack("y")
    np.testing.assert_allclose(means.rate.values, expected.to_numpy(), rtol=1e-12)
    ok = runs[runs["status"] == "ok"]
    np.testing.assert_allclose(
        means.band_center.values, ok.groupby("c1")["band_center"].mean(), rtol=1e-12
    )


def test_units_and_descriptions(ds):
    assert ds.rate.attrs["units"] == "capacity / step"
    assert "F2" in ds.y.attrs["description"]
    assert ds.F2_over_F1.attrs["long_name"] == "F2 / F1"
    assert ds.c1.attrs["units"] == "force" and "friction" in ds.c1.attrs["description"]
    assert ds.band_center.attrs["units"] == "1"
    assert "units" not in ds.completed_at.attrs  # a time's units are xarray's encoding
    assert ds.attrs["swept_parameters"] == "F2_over_F1, c1"


def test_snapshots_round_trip(sweep_dir):
    snap = bandsweep.load_dataset(sweep_dir, "snapshots")
    long = bandsweep.load_snapshots(sweep_dir)
    assert dict(snap.sizes) == {"run": N_RUNS, "step": 2, "i": 8, "j": 8}
    assert list(snap.step.values) == [0, 20]
    np.testing.assert_allclose(snap.y.values, 1.0 - np.arange(8) / 7.0)
    for run_id, rows in long.groupby("run_id"):
        r = _row(snap, run_id)
        for name in ("vx", "vy", "psi"):
            values = snap[name].values[r, np.searchsorted([0, 20], rows.step), rows.i, rows.j]
            np.testing.assert_array_equal(values, rows[name])
    assert snap.psi.sel(F2_over_F1=0.0).sizes["run"] == 4
    assert snap.psi.attrs["units"] == "capacity"


def test_lattices_of_different_sizes_are_joined_on_y():
    frame = pd.DataFrame(
        {
            "run_id": ["a"] * 3 + ["b"] * 5,
            "y": [0.0, 0.5, 1.0, 0.0, 0.25, 0.5, 0.75, 1.0],
        }
    )
    for name in PROFILE_COLUMNS[1:]:
        frame[name] = np.arange(8.0)
    arrays, coords = _profiles(frame, pd.Series(["a", "b"]))
    np.testing.assert_array_equal(coords["y"], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(arrays["rate"][1][0], [0, np.nan, 1, np.nan, 2])
    np.testing.assert_array_equal(arrays["rate"][1][1], [3, 4, 5, 6, 7])
    runs = pd.DataFrame({"run_id": ["a", "b"], "ny": [3, 5]})
    cells = [("a", i, j) for i in range(3) for j in range(2)] + [
        ("b", i, j) for i in range(5) for j in range(2)
    ]
    snaps = pd.DataFrame(cells, columns=["run_id", "i", "j"]).assign(step=0, vx=1.0, vy=2.0)
    snaps["psi"] = 3.0
    arrays, coords = _snapshots(snaps, runs)
    assert coords["y"][0] == ("run", "i")
    np.testing.assert_array_equal(coords["y"][1][0], [1.0, 0.5, 0.0, np.nan, np.nan])
    assert np.isnan(arrays["psi"][1][0, 0, 3:]).all() and (arrays["psi"][1][1] == 3.0).all()


def test_without_xarray_the_error_names_the_extra(sweep_dir, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(ImportError, match=r"bandsweep\[xarray\]"):
        bandsweep.load_dataset(sweep_dir)


def test_unknown_table(sweep_dir):
    with pytest.raises(ValueError, match="profiles"):
        bandsweep.load_dataset(sweep_dir, "fields")


def test_a_single_run_file(tmp_path):
    from bandsweep import cli

    out = tmp_path / "run.parquet"
    args = ["simulate", "--nx", "8", "--ny", "8", "--steps", "40", "--warmup", "20"]
    assert cli.main([*args, "--quiet", "--out", str(out)]) == 0
    ds = bandsweep.load_dataset(out)
    assert dict(ds.sizes) == {"run": 1, "y": 8}
    assert ds.sel(replicate=0).rate.shape == (8,)  # a unique label: like isel(run=0)
    assert dict(as_grid(ds).rate.sizes) == {"replicate": 1, "y": 8}
    assert dict(bandsweep.load_dataset(out, "snapshots").sizes) == {
        "run": 1, "step": 0, "i": 0, "j": 0
    }  # fmt: skip

"""Smoke tests of the figures on a small fake result (duck-typed like ``simulate.Result``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy.special import erf

from bandsweep.plots import plot_profiles, plot_run, plot_slices, plot_snapshot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_result(nx=24, ny=16, center=0.5, width=0.1, f2=1.0, seed=0, metrics=None):
    """A sheared lattice with an erf band: rows in lattice order, row 0 the top wall."""
    rng = np.random.default_rng(seed)
    y = np.linspace(0.0, 1.0, ny)
    velocity = erf((y - center) / width)
    vx = velocity[::-1, None] + 0.05 * rng.standard_normal((ny, nx))
    vy = 0.05 * rng.standard_normal((ny, nx))
    vx[[0, -1]], vy[[0, -1]] = velocity[[-1, 0], None], 0.0  # glued wall rows
    psi = 0.5 + 0.01 * rng.standard_normal((ny, nx))
    params = SimpleNamespace(F1=1.0, F2=f2, model="complete", nx=nx, ny=ny, seed=seed)
    if metrics is None:
        metrics = {"band_center": center, "band_width": width}
    return SimpleNamespace(
        y=y,
        velocity_profile=velocity,
        speed_profile=np.abs(vx[::-1]).mean(axis=1),
        density_profile=psi[::-1].mean(axis=1),
        fields={"psi": psi, "vx": vx, "vy": vy},
        params=params,
        metrics=metrics,
        status="ok",
    )


def save_png(ax, path):
    ax.figure.savefig(path, format="png")
    return path


def assert_png(path):
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC)


def test_snapshot_writes_a_png(tmp_path):
    ax = plot_snapshot(fake_result())
    assert ax.get_title().startswith("complete model")
    assert_png(save_png(ax, tmp_path / "snapshot.png"))


def test_snapshot_subsamples_big_lattices_and_keeps_the_wall_rows(tmp_path):
    ax = plot_snapshot(fake_result(nx=200, ny=130), color_by_speed=True)
    interior, walls = ax.collections[:2]
    assert len(walls.get_offsets()) == 2 * len(range(0, 200, 5))  # every 5th column, both walls
    assert len(interior.get_offsets()) <= 48 * 48
    assert_png(save_png(ax, tmp_path / "big.png"))


def test_snapshot_draws_into_given_axes():
    ax = Figure().add_subplot()
    assert plot_snapshot(fake_result(), ax=ax) is ax


def test_profiles_of_one_result(tmp_path):
    ax_v, ax_d = plot_profiles(fake_result())
    assert ax_v.figure is ax_d.figure
    assert_png(save_png(ax_v, tmp_path / "profiles.png"))


@pytest.mark.parametrize("velocity", ["both", "signed", "speed"])
def test_profiles_of_several_results_overlay_with_a_legend(tmp_path, velocity):
    runs = [fake_result(center=c, f2=f2) for c, f2 in ((0.5, 1.0), (0.7, 0.5), (0.1, 0.0))]
    ax_v, ax_d = plot_profiles(runs, velocity=velocity)
    legend = [t.get_text() for t in ax_v.get_legend().get_texts()]
    assert legend == [
        "complete, F1 = 1, F2 = 1",
        "complete, F1 = 1, F2 = 0.5",
        "complete, F1 = 1, F2 = 0",
    ]
    assert len(ax_d.get_lines()) >= 3
    assert_png(save_png(ax_v, tmp_path / f"overlay_{velocity}.png"))


def test_profiles_tell_replicates_apart_by_seed_and_take_labels():
    runs = [fake_result(seed=1), fake_result(seed=2)]
    ax_v, _ = plot_profiles(runs)
    assert [t.get_text() for t in ax_v.get_legend().get_texts()][1].endswith("seed 2")
    ax_v, _ = plot_profiles(runs, labels=["a", "b"])
    assert [t.get_text() for t in ax_v.get_legend().get_texts()] == ["a", "b"]
    with pytest.raises(ValueError, match="labels"):
        plot_profiles(runs, labels=["a"])
    with pytest.raises(ValueError, match="velocity"):
        plot_profiles(runs, velocity="sideways")


def test_nan_or_missing_metrics_do_not_crash(tmp_path):
    runs = [
        fake_result(metrics={"band_center": math.nan, "band_width": math.nan}),
        fake_result(metrics={"band_center": 0.5, "band_width": math.nan}),
        fake_result(metrics={}),
    ]
    ax_v, _ = plot_profiles(runs)
    assert_png(save_png(ax_v, tmp_path / "nan.png"))
    assert_png(plot_run(runs[0], tmp_path / "nan_run.png"))


def test_plot_run_writes_a_png_and_leaves_no_open_figure(tmp_path):
    open_before = plt.get_fignums()
    path = plot_run(fake_result(nx=64, ny=32), tmp_path / "run.png")
    assert path == tmp_path / "run.png"
    assert_png(path)
    assert plt.get_fignums() == open_before


def test_a_diverged_run_with_nan_fields_still_plots(tmp_path):
    run = fake_result(metrics={"band_center": math.nan, "band_width": math.nan})
    run.fields["vx"][3:5] = np.nan
    run.velocity_profile = np.full_like(run.y, np.nan)
    run.status = "diverged"
    assert_png(plot_run(run, tmp_path / "diverged.png"))


def fake_cubic_result(nz=5, **kw):
    """The fake square result stacked into nz planes, the plane index added to vx."""
    run = fake_result(**kw)
    run.fields = {
        name: np.stack([field + 0.01 * k for k in range(nz)], axis=1)
        for name, field in run.fields.items()
    }
    run.params = SimpleNamespace(**vars(run.params), lattice="cubic", nz=nz)
    return run


def test_snapshot_of_a_cubic_run_shows_one_plane():
    run = fake_cubic_result()
    ax = plot_snapshot(run)
    assert "5 cubic" in ax.get_title() and ax.get_title().endswith("plane k = 2")
    ax = plot_snapshot(run, plane=4)
    np.testing.assert_allclose(
        ax.collections[1].U, run.fields["vx"][[0, -1], 4].ravel(), rtol=1e-12
    )
    with pytest.raises(ValueError, match="plane=5"):
        plot_snapshot(run, plane=5)


def test_slices_of_a_cubic_run(tmp_path):
    run = fake_cubic_result(nz=6)
    fig = plot_slices(run)
    ax_v = fig.axes[1]
    # the y-z slice is vx[:, :, j] with the planes along the horizontal axis
    np.testing.assert_array_equal(ax_v.images[0].get_array(), run.fields["vx"][:, :, 12])
    assert ax_v.images[0].get_extent()[:2] == [-0.5, 5.5]
    assert_png(plot_slices(run, tmp_path / "slices.png", column=3))
    with pytest.raises(ValueError, match="column=24"):
        plot_slices(run, column=24)
    with pytest.raises(ValueError, match="cubic-lattice run"):
        plot_slices(fake_result())
    assert_png(plot_run(run, tmp_path / "cubic_run.png"))

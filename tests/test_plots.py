"""The figures of a small fake result (duck-typed like ``simulate.Result``): what their axes
hold (the arrows' positions and components, the profiles' data, the band marks, the titles),
read back from the matplotlib objects, and PNGs of the figure's size that are not blank."""

from __future__ import annotations

import math
import typing
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.image import imread
from scipy.special import erf

from bandsweep import plots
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
        rate_profile=velocity,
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


def assert_png(path, size=None):
    """A PNG of ``size`` (width, height) pixels, when given, with something drawn on it."""
    assert path.read_bytes().startswith(PNG_MAGIC)
    pixels = imread(path)
    if size is not None:
        assert pixels.shape[1::-1] == size
    assert pixels[..., :3].std() > 0.05  # not a blank page


def line_data(ax):
    """(x, y) of every line of ``ax`` that is not a horizontal or vertical mark."""
    return [
        (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
        for line in ax.get_lines()
        if np.size(line.get_xdata()) > 2
    ]


def horizontal_marks(ax):
    """The y of the axhlines of ``ax`` (lines from axes fraction 0 to 1 at one y)."""
    return sorted(
        float(line.get_ydata()[0])
        for line in ax.get_lines()
        if list(line.get_xdata()) == [0, 1] and line.get_ydata()[0] == line.get_ydata()[1]
    )


class RecordingFigure(Figure):
    """A Figure that keeps, when it is saved, what its axes hold (``plot_run`` clears it)."""

    saved: typing.ClassVar[list[dict]] = []

    def savefig(self, *args, **kwargs):
        RecordingFigure.saved.append({
            "suptitle": self.get_suptitle(),
            "titles": [ax.get_title() for ax in self.axes],
            "lines": [line_data(ax) for ax in self.axes],
            "arrows": [[(q.U.copy(), q.Umask.copy()) for q in ax.collections] for ax in self.axes],
        })  # fmt: skip
        return super().savefig(*args, **kwargs)


@pytest.fixture
def recorded(monkeypatch):
    RecordingFigure.saved = []
    monkeypatch.setattr(plots, "_figure", lambda **options: RecordingFigure(**options))
    return RecordingFigure.saved


def test_snapshot_draws_every_cell_s_velocity_at_its_place(tmp_path):
    run = fake_result()
    ax = plot_snapshot(run)
    assert ax.get_title() == "complete model: F1 = 1, F2 = 1, 24 x 16 cells, seed 0"
    interior, walls = ax.collections[:2]
    vx, vy = run.fields["vx"], run.fields["vy"]
    # interior rows 1 .. ny-2 at y = 1 - i/(ny-1), one arrow per column, in lattice order
    np.testing.assert_array_equal(interior.U, vx[1:-1].ravel())
    np.testing.assert_array_equal(interior.V, vy[1:-1].ravel())
    x, y = interior.get_offsets().T
    np.testing.assert_array_equal(x, np.tile(np.arange(24), 14))
    np.testing.assert_allclose(y, np.repeat(run.y[::-1][1:-1], 24))
    np.testing.assert_array_equal(walls.U, vx[[0, -1]].ravel())  # the glued rows, in red
    assert tuple(walls.get_facecolor()[0]) == to_rgba(plots.WALL_COLOR)
    assert tuple(interior.get_facecolor()[0]) == to_rgba(plots.ARROW_COLOR)
    assert ax.get_xlim() == (-1, 24)
    low, high = ax.get_ylim()  # room for the wall lines, which sit just outside the wall rows
    top, bottom = horizontal_marks(ax)[::-1]
    assert low < bottom < 0.0 and 1.0 < top < high
    assert_png(save_png(ax, tmp_path / "snapshot.png"), size=(800, 500))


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
    run = fake_result(center=0.4, width=0.1)
    ax_v, ax_d = plot_profiles(run)
    assert ax_v.figure is ax_d.figure
    (v_x, v_y), (s_x, s_y) = line_data(ax_v)  # the signed velocity (solid), the speed (dashed)
    np.testing.assert_array_equal(v_x, run.rate_profile)
    np.testing.assert_array_equal(s_x, run.speed_profile)
    np.testing.assert_array_equal(v_y, run.y)
    np.testing.assert_array_equal(s_y, run.y)
    ((d_x, d_y),) = line_data(ax_d)
    np.testing.assert_array_equal(d_x, run.density_profile)
    np.testing.assert_array_equal(d_y, run.y)
    # the walls (y = 0, 1) and the band centre, the band's span centre +- width shaded
    assert horizontal_marks(ax_v) == horizontal_marks(ax_d) == [0.0, 0.4, 1.0]
    (span,) = ax_v.patches
    low, high = span.get_y(), span.get_y() + span.get_height()
    np.testing.assert_allclose([low, high], [0.3, 0.5])
    assert ax_v.get_xlabel() == "velocity: v (solid), speed |v| (dashed)"
    assert ax_d.get_xlabel() == "density \u03c8"
    assert_png(save_png(ax_v, tmp_path / "profiles.png"), size=(900, 500))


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
    drawn = {"both": 6, "signed": 3, "speed": 3}[velocity]  # solid and dashed, or one of them
    assert len(line_data(ax_v)) == drawn and len(line_data(ax_d)) == 3
    colors = [line.get_color() for line in ax_d.get_lines() if np.size(line.get_xdata()) > 2]
    assert colors == ["C0", "C1", "C2"]
    assert horizontal_marks(ax_d) == [0.0, 0.1, 0.5, 0.7, 1.0]  # walls and the three centres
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
    assert horizontal_marks(ax_v) == [0.0, 0.5, 1.0]  # only the finite centre, and no span
    assert len(ax_v.patches) == 0
    assert_png(save_png(ax_v, tmp_path / "nan.png"))
    assert_png(plot_run(runs[0], tmp_path / "nan_run.png"))


def test_plot_run_writes_a_png_and_leaves_no_open_figure(tmp_path, recorded):
    open_before = plt.get_fignums()
    run = fake_result(nx=64, ny=32, center=0.45)
    path = plot_run(run, tmp_path / "run.png")
    assert path == tmp_path / "run.png"
    assert_png(path, size=(1650, 605))  # 15 x 5.5 inches at 110 dpi
    assert plt.get_fignums() == open_before
    (page,) = recorded
    assert page["suptitle"] == "status: ok; band centre 0.450, width 0.100"
    assert page["titles"] == [plots._run_title(run.params), "velocity profile", "density profile"]
    arrows, (velocity, speed), (density,) = page["lines"]
    assert arrows == [] and np.array_equal(velocity[0], run.rate_profile)
    assert np.array_equal(speed[0], run.speed_profile)
    assert np.array_equal(density[0], run.density_profile)
    (interior, walls), _, _ = page["arrows"]
    # 64 columns over at most 48 arrows: every second one; all 32 rows
    np.testing.assert_array_equal(interior[0], run.fields["vx"][1:-1, ::2].ravel())
    np.testing.assert_array_equal(walls[0], run.fields["vx"][[0, -1], ::2].ravel())


def test_a_diverged_run_with_nan_fields_still_plots(tmp_path, recorded):
    run = fake_result(metrics={"band_center": math.nan, "band_width": math.nan})
    run.fields["vx"][3:5] = np.nan
    run.rate_profile = np.full_like(run.y, np.nan)
    run.status = "diverged"
    assert_png(plot_run(run, tmp_path / "diverged.png"))
    assert recorded[0]["suptitle"] == "status: diverged; no band fitted"
    (interior, _), _, _ = recorded[0]["arrows"]
    blank = np.zeros((14, 24), bool)
    blank[2:4] = True  # lattice rows 3 and 4 are interior rows 2 and 3: no arrows there
    np.testing.assert_array_equal(np.broadcast_to(interior[1], blank.size), blank.ravel())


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

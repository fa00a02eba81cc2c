"""Figures of a run: the velocity field (the paper's Figure 1) and its profiles (Figures 5-7).

The functions take a duck-typed result:

* ``y``, ``rate_profile`` (the signed transport rate v), ``speed_profile``,
  ``density_profile``: one value per row, ``y`` ascending from the bottom wall (0) to the top
  wall (1);
* ``fields``: ``psi``, ``vx``, ``vy`` of shape (ny, nx) in lattice order, row 0 the top wall
  row and ``vy > 0`` pointing towards the top wall; (ny, nz, nx) on the cubic lattice, whose
  snapshot shows one plane k and whose slices (:func:`plot_slices`) show the others;
* ``params`` (``F1``, ``F2``, ``model``, ``nx``, ``ny``, ``seed``), ``metrics``
  (``band_center``, ``band_width``, either may be NaN or missing) and ``status``.

Figures are built with :class:`matplotlib.figure.Figure`, not pyplot, so they work under any
backend (Agg included), are never registered in pyplot's global list, and need no closing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

MAX_ARROWS = 48  # arrows per axis in a snapshot; more would merge into a solid texture
WALL_COLOR = "red"  # the glued wall rows, as in the paper's Figure 1
ARROW_COLOR = "tab:blue"
BAND_ALPHA = 0.12
VELOCITY_CHOICES = ("both", "signed", "speed")


# -- shared helpers ---------------------------------------------------------------------------
def _figure(**options: Any) -> Figure:
    """A matplotlib Figure, matplotlib imported here: importing this package (the CLI does)
    must not cost matplotlib's second of start-up to commands that draw nothing."""
    from matplotlib.figure import Figure

    return Figure(**options)


def _new_axes(ncols: int = 1, figsize: tuple[float, float] = (8.0, 5.0)) -> np.ndarray:
    fig = _figure(figsize=figsize, layout="constrained")
    return np.atleast_1d(fig.subplots(1, ncols, sharey=True))


def _run_title(params) -> str:
    return (
        f"{params.model} model: F1 = {params.F1:g}, F2 = {params.F2:g}, "
        f"{_size(params)} cells, seed {params.seed}"
    )


def _size(params) -> str:
    if getattr(params, "lattice", "square") == "cubic":
        return f"{params.nx} x {params.ny} x {params.nz} cubic"
    return f"{params.nx} x {params.ny}"


def _plane_index(field: np.ndarray, plane: int | None) -> int:
    nz = field.shape[1]
    k = nz // 2 if plane is None else plane
    if not 0 <= k < nz:
        raise ValueError(f"plane={plane} is outside the lattice's 0 .. {nz - 1}")
    return k


def _band(result) -> tuple[float, float]:
    """Band centre and width from the run's metrics, NaN when missing."""
    metrics = result.metrics or {}
    center = float(metrics.get("band_center", math.nan))
    width = float(metrics.get("band_width", math.nan))
    return center, width


# -- snapshot ---------------------------------------------------------------------------------
def _row_positions(result, ny: int) -> np.ndarray:
    """``y`` of each lattice row, row 0 (the top wall) first."""
    y = np.asarray(result.y, dtype=float)
    return y[::-1] if y.size == ny else np.linspace(1.0, 0.0, ny)


def _every_nth(n: int, max_arrows: int, keep_ends: bool = False) -> np.ndarray:
    index = np.arange(0, n, max(1, math.ceil(n / max_arrows)))
    # The wall rows are the driving boundary: always show them, even when subsampling.
    return np.union1d(index, [0, n - 1]) if keep_ends else index


def _arrow_scale(u: np.ndarray, v: np.ndarray, n_cols: int) -> float:
    """Quiver scale (``scale_units="width"``): the fastest arrow spans ~0.8 column spacings."""
    fastest = float(np.nanmax(np.hypot(u, v), initial=0.0))  # NaN cells of a diverged run
    return fastest * n_cols * 1.25 if fastest > 0 else 1.0


def _draw_walls(ax: Axes, params, y_top: float, y_bottom: float) -> None:
    for y_wall, text, align in (
        (y_top, f"top wall, F1 = {params.F1:g}  \u2192 +x", "bottom"),
        (y_bottom, f"bottom wall, F2 = {params.F2:g}  \u2190 -x", "top"),
    ):
        ax.axhline(y_wall, color="k", lw=2)
        ax.annotate(
            text,
            (0.01, y_wall),
            xycoords=("axes fraction", "data"),
            xytext=(0, 3 if align == "bottom" else -3),
            textcoords="offset points",
            va=align,
            color=WALL_COLOR,
            fontsize="small",
        )


def plot_snapshot(
    result,
    ax: Axes | None = None,
    *,
    color_by_speed: bool = False,
    max_arrows: int = MAX_ARROWS,
    plane: int | None = None,
) -> Axes:
    """The velocity field as arrows, like the paper's Figure 1.

    Parameters
    ----------
    result : Result-like
        Needs ``fields["vx"]``, ``fields["vy"]`` (lattice order), ``y`` and ``params``.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.
    color_by_speed : bool
        Colour the interior arrows by the cell speed ``sqrt(vx^2 + vy^2)`` (with a colour
        bar) instead of a single colour.
    max_arrows : int
        At most this many arrows along each axis; larger lattices show every n-th row and
        column (the two wall rows always).
    plane : int, optional
        Cubic lattice: the plane k to show (default the middle one, nz // 2).

    Returns
    -------
    matplotlib.axes.Axes
        Arrows at the cell centres, x = column j along the walls and y = position across the
        gap; interior arrows in blue (or by speed), the glued wall rows in red; the walls are
        drawn as black lines labelled with their forces.
    """
    ax = _new_axes()[0] if ax is None else ax
    vx = np.asarray(result.fields["vx"], dtype=float)
    vy = np.asarray(result.fields["vy"], dtype=float)
    title = _run_title(result.params)
    if vx.ndim == 3:
        k = _plane_index(vx, plane)
        vx, vy = vx[:, k], vy[:, k]
        title += f", plane k = {k}"
    ny, nx = vx.shape
    y_rows = _row_positions(result, ny)
    rows, cols = _every_nth(ny, max_arrows, keep_ends=True), _every_nth(nx, max_arrows)
    x, y = np.meshgrid(cols, y_rows[rows])
    u, v = vx[np.ix_(rows, cols)], vy[np.ix_(rows, cols)]
    style: dict[str, Any] = {
        "scale_units": "width", "scale": _arrow_scale(u, v, cols.size), "pivot": "middle",
    }  # fmt: skip
    wall = np.isin(rows, [0, ny - 1])
    inner = (x[~wall], y[~wall], u[~wall], v[~wall])
    if color_by_speed:
        arrows = ax.quiver(*inner, np.hypot(u[~wall], v[~wall]), cmap="viridis", **style)
        ax.figure.colorbar(arrows, ax=ax, label="cell speed |v|", shrink=0.8)
    else:
        ax.quiver(*inner, color=ARROW_COLOR, **style)
    ax.quiver(x[wall], y[wall], u[wall], v[wall], color=WALL_COLOR, **style)
    span = y_rows[0] - y_rows[-1]
    # the wall lines sit just outside the glued rows, clear of their arrows on fine lattices
    gap = max(0.5 * abs(y_rows[0] - y_rows[1]), 0.02 * span)
    _draw_walls(ax, result.params, y_rows[0] + gap, y_rows[-1] - gap)
    margin = 0.08 * span
    ax.set_xlim(-1, nx)
    ax.set_ylim(y_rows[-1] - margin, y_rows[0] + margin)
    ax.set_xlabel("column j (along the walls)")
    ax.set_ylabel("y (across the gap)")
    ax.set_title(title, fontsize="medium")
    return ax


def plot_slices(result, path=None, *, column: int | None = None, plane: int | None = None):
    """Three orthogonal views of a cubic run's final state.

    Left: the velocity arrows of plane k (the x-y view of :func:`plot_snapshot`). Middle and
    right: ``vx`` and ``psi`` across the gap against z, in the y-z slice through column j. A
    band that is the same in every plane is a horizontal stripe in the middle panel.

    Parameters
    ----------
    result : Result-like
        A cubic run: ``fields`` of shape (ny, nz, nx).
    path : str or path-like, optional
        Write the figure there as a PNG (and return the path); otherwise return the Figure.
    column, plane : int, optional
        The column j of the y-z slices and the plane k of the arrows (default: the middle).

    Raises
    ------
    ValueError
        If the run is not on the cubic lattice or ``column`` / ``plane`` is outside it.
    """
    vx = np.asarray(result.fields["vx"], dtype=float)
    psi = np.asarray(result.fields["psi"], dtype=float)
    if vx.ndim != 3:
        raise ValueError("plot_slices needs a cubic-lattice run (fields of shape (ny, nz, nx))")
    ny, nz, nx = vx.shape
    j = nx // 2 if column is None else column
    if not 0 <= j < nx:
        raise ValueError(f"column={column} is outside the lattice's 0 .. {nx - 1}")
    fig = _figure(figsize=(15.0, 5.0), layout="constrained")
    ax_s, ax_v, ax_p = fig.subplots(1, 3, width_ratios=[2.0, 1.0, 1.0])
    plot_snapshot(result, ax=ax_s, plane=plane)
    y_rows = _row_positions(result, ny)
    half = 0.5 * abs(y_rows[0] - y_rows[1])
    extent = (-0.5, nz - 0.5, y_rows[-1] - half, y_rows[0] + half)
    limit = float(np.nanmax(np.abs(vx), initial=0.0)) or 1.0
    for ax, data, cmap, label, (low, high) in (
        (ax_v, vx[:, :, j], "coolwarm", "vx", (-limit, limit)),
        (ax_p, psi[:, :, j], "viridis", "density \u03c8", (0.0, 1.0)),
    ):
        image = ax.imshow(
            data, cmap=cmap, vmin=low, vmax=high, extent=extent, aspect="auto",
            interpolation="nearest", origin="upper",
        )  # fmt: skip
        fig.colorbar(image, ax=ax, label=label, shrink=0.8)
        ax.set_xlabel("plane k (second wall direction z)")
        ax.set_title(f"{label} in the y-z slice at column j = {j}", fontsize="medium")
        center, _ = _band(result)
        if math.isfinite(center):
            ax.axhline(center, color="k", lw=1, ls=":")
    ax_v.set_ylabel("y (across the gap)")
    if path is None:
        return fig
    path = Path(path)
    try:
        fig.savefig(path, format="png", dpi=110)
    finally:
        fig.clear()
    return path


# -- profiles ---------------------------------------------------------------------------------
def _default_labels(results: Sequence) -> list[str]:
    labels = [f"{r.params.model}, F1 = {r.params.F1:g}, F2 = {r.params.F2:g}" for r in results]
    if len(set(labels)) < len(labels):  # replicates differ only by their seed
        labels = [
            f"{label}, seed {r.params.seed}" for label, r in zip(labels, results, strict=True)
        ]
    return labels


def _mark_band(axes: Sequence[Axes], result, color) -> None:
    center, width = _band(result)
    if not math.isfinite(center):
        return
    for ax in axes:
        ax.axhline(center, color=color, lw=1, ls=":")
        if math.isfinite(width):
            ax.axhspan(center - width, center + width, color=color, alpha=BAND_ALPHA, lw=0)


def _velocity_label(velocity: str) -> str:
    return {
        "both": "velocity: v (solid), speed |v| (dashed)",
        "signed": "signed velocity v",
        "speed": "speed |v|",
    }[velocity]


def _plot_one_profile(ax_v: Axes, ax_d: Axes, result, label: str, color, velocity: str) -> None:
    y = np.asarray(result.y, dtype=float)
    if velocity in ("both", "signed"):
        ax_v.plot(result.rate_profile, y, color=color, label=label)
    if velocity in ("both", "speed"):
        speed_label = label if velocity == "speed" else None
        ax_v.plot(result.speed_profile, y, color=color, ls="--", label=speed_label)
    ax_d.plot(result.density_profile, y, color=color, label=label)
    _mark_band((ax_v, ax_d), result, color)


def plot_profiles(
    result_or_results,
    axes: Sequence[Axes] | None = None,
    labels: Sequence[str] | None = None,
    *,
    velocity: str = "both",
) -> tuple[Axes, Axes]:
    """Velocity and density against position across the gap, like the paper's Figures 5-7.

    Parameters
    ----------
    result_or_results : Result-like or sequence of them
        Runs to overlay; each needs ``y``, ``rate_profile``, ``speed_profile``,
        ``density_profile``, ``params`` and ``metrics``.
    axes : pair of matplotlib.axes.Axes, optional
        The velocity and density panels; a new figure is made when omitted.
    labels : sequence of str, optional
        One legend entry per run; default model and wall forces (and the seed when that is
        all that tells runs apart).
    velocity : {"both", "signed", "speed"}
        Draw the signed velocity ``v`` (solid), the speed ``|v|`` (dashed), or both.

    Returns
    -------
    (Axes, Axes)
        The velocity and density panels, with ``y`` vertical (bottom wall at the bottom). The
        band centre from ``metrics`` is a dotted line and centre +- width a shaded span, in
        each run's colour, whenever they are finite.

    Raises
    ------
    ValueError
        If ``velocity`` is not one of the choices, or ``labels`` does not match the runs.
    """
    results = _as_list(result_or_results)
    if velocity not in VELOCITY_CHOICES:
        raise ValueError(f"velocity={velocity!r}: choose one of {', '.join(VELOCITY_CHOICES)}")
    labels = _default_labels(results) if labels is None else list(labels)
    if len(labels) != len(results):
        raise ValueError(f"labels has {len(labels)} entries for {len(results)} results")
    ax_v, ax_d = _new_axes(2, figsize=(9.0, 5.0)) if axes is None else axes
    for k, (result, label) in enumerate(zip(results, labels, strict=True)):
        _plot_one_profile(ax_v, ax_d, result, label, f"C{k % 10}", velocity)
    _finish_profile_axes(ax_v, ax_d, results, velocity)
    return ax_v, ax_d


def _as_list(result_or_results) -> list:
    if isinstance(result_or_results, (list, tuple)):
        if not result_or_results:
            raise ValueError("result_or_results is empty: give at least one result")
        return list(result_or_results)
    return [result_or_results]


def _finish_profile_axes(ax_v: Axes, ax_d: Axes, results: list, velocity: str) -> None:
    y_all = np.concatenate([np.asarray(r.y, dtype=float) for r in results])
    low, high = float(y_all.min()), float(y_all.max())
    for ax in (ax_v, ax_d):
        for y_wall in (low, high):
            ax.axhline(y_wall, color="0.5", lw=0.8)
        ax.grid(alpha=0.3)
    ax_v.axvline(0.0, color="0.5", lw=0.8)
    ax_v.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
    ax_v.set_ylabel("y (0: bottom wall, 1: top wall)")
    ax_v.set_xlabel(_velocity_label(velocity))
    ax_d.set_xlabel("density \u03c8")
    ax_v.set_title("velocity profile", fontsize="medium")
    ax_d.set_title("density profile", fontsize="medium")
    ax_v.legend(fontsize="small", loc="best")


# -- one run on one page ----------------------------------------------------------------------
def _format_band(result) -> str:
    center, width = _band(result)
    if not math.isfinite(center):
        return "no band fitted"
    text = f"band centre {center:.3f}"
    return text + (f", width {width:.3f}" if math.isfinite(width) else "")


def plot_run(result, path) -> Path:
    """Save the snapshot and both profiles of one run side by side as a PNG.

    Parameters
    ----------
    result : Result-like
        See :func:`plot_snapshot` and :func:`plot_profiles`.
    path : str or path-like
        Where to write the PNG; its directory must exist.

    Returns
    -------
    pathlib.Path
        ``path``. The figure is released once written.
    """
    path = Path(path)
    fig = _figure(figsize=(15.0, 5.5), layout="constrained")
    ax_s, ax_v, ax_d = fig.subplots(1, 3, sharey=True, width_ratios=[2.0, 1.0, 1.0])
    plot_profiles(result, axes=(ax_v, ax_d))
    plot_snapshot(result, ax=ax_s)  # last, so its limits (with room for the walls) apply to all
    ax_v.set_ylabel("")
    fig.suptitle(f"status: {result.status}; {_format_band(result)}", fontsize="medium")
    try:
        fig.savefig(path, format="png", dpi=110)
    finally:
        fig.clear()  # drop the artists now rather than at garbage collection
    return path

"""Figure 1 redrawn from the snapshot tables: the velocity field as the rows organise."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bandsweep.paper import claims, measures
from bandsweep.paper.tables import Tables, reading_of
from bandsweep.plots import canvas

ZOOM_ROWS = 4  # rows each side of the band centre in the zoom panel


# -- Figure 1 -------------------------------------------------------------------------------------
def _field(snap, step: int, name: str, ny: int, nx: int) -> np.ndarray:
    return snap.loc[snap["step"] == step, name].to_numpy().reshape(ny, nx)


#: What tells the Figure 1 sequences of one sweep apart, and the values that go unnamed.
SNAPSHOT_GROUP = ("model", "penalty", "transport", "lattice")
SNAPSHOT_DEFAULTS = {"penalty": "gradient", "transport": "log1p", "lattice": "square"}


def snapshot_figure(tables: Tables, sweep: str, model: str, path: Path) -> Path:
    """Figure 1: the velocity field of one run at the start (step 1), while the rows organise,
    at the end, a zoom on the band at the end, and the organisation of the rows over time.

    The organising panel is the first snapshot whose row order (share of cells moving with
    their row) is past half way from its first to its last value.
    """
    runs = tables.runs[(tables.runs["sweep"] == sweep) & (tables.runs["model"] == model)]
    snaps = tables.snapshots[tables.snapshots["sweep"] == sweep]
    shot = runs["run_id"].isin(set(snaps["run_id"])) & (runs["status"] == "ok")
    if not shot.any():
        raise ValueError(f"{sweep}: no ok run of the {model} model has snapshots")
    run = runs[shot].sort_values("replicate").iloc[0]
    snap = tables.snapshots[
        (tables.snapshots["sweep"] == sweep) & (tables.snapshots["run_id"] == run["run_id"])
    ]
    org = measures.organisation(snap, runs)
    org = org[(org["step"] > 0) & org["row_order"].notna()].sort_values("step")
    if org.empty:
        raise ValueError(f"{sweep}: run {run['run_id']} has no snapshot with moving cells")
    order = org["row_order"].to_numpy()
    halfway = (order[0] + order[-1]) / 2
    organising = int(org["step"].to_numpy()[np.argmax(order >= halfway)])
    chosen = [
        ("a  start", int(org["step"].iloc[0])),
        ("b  rows organising", organising),
        ("c  steady state", int(org["step"].iloc[-1])),
    ]
    fig = canvas.figure(14.0, 7.6)
    grid = fig.add_gridspec(2, 3, height_ratios=[1.0, 0.85])
    for k, (name, step) in enumerate(chosen):
        ax = fig.add_subplot(grid[0, k])
        _field_panel(ax, run, snap, step, range(1, int(run["ny"]) - 1))
        ax.set_title(f"{name}: step {step}", fontsize="medium")
    _zoom_panel(fig.add_subplot(grid[1, 0]), run, snap, chosen[-1][1])
    _organisation_panels(fig.add_subplot(grid[1, 1]), fig.add_subplot(grid[1, 2]), tables, sweep)
    size = f"{int(run['nx'])} x {int(run['ny'])}"
    if run["lattice"] == "cubic":
        size += f" x {int(run['nz'])} cubic (plane k = {int(run['nz']) // 2})"
    fig.suptitle(
        f"{reading_of(run)}, F1 = {run['F1']:g}, F2 = {run['F2']:g}, {size} cells, from "
        "rest. Arrows: cell velocity (vx, vy), scaled to the fastest interior cell of each "
        "panel; red: the glued wall rows (not to scale)",
        fontsize="medium",
    )
    return canvas.save(fig, path)


def _field_panel(ax, run, snap, step: int, rows, *, color_by_speed: bool = False) -> None:
    """Arrows of the cells of lattice ``rows`` at ``step``, and the wall rows in red."""
    ny, nx = int(run["ny"]), int(run["nx"])
    vx, vy = _field(snap, step, "vx", ny, nx), _field(snap, step, "vy", ny, nx)
    rows = np.asarray(rows)
    x, y = np.meshgrid(np.arange(nx), 1.0 - rows / (ny - 1))
    u, v = vx[rows], vy[rows]
    speed = np.hypot(u, v)
    fastest = float(speed.max())
    style = {"pivot": "middle", "scale_units": "width", "scale": (fastest or 1.0) * nx * 1.1}
    if color_by_speed:
        arrows = ax.quiver(x, y, u, v, speed, cmap="viridis", **style)
        ax.figure.colorbar(arrows, ax=ax, label="|v| (capacity / step)", shrink=0.9)
    else:
        ax.quiver(x, y, u, v, color="tab:blue", **style)
        for i, sign in ((0, 1.0), (ny - 1, -1.0)):
            wall = np.sign(vx[i]) if np.any(vx[i]) else np.zeros(nx)
            ax.quiver(
                np.arange(nx),
                np.full(nx, 1.0 - i / (ny - 1)),
                wall,
                0 * wall,
                color="red",
                pivot="middle",
                scale_units="width",
                scale=nx * 1.1,
            )
            ax.axhline(1.0 - i / (ny - 1) + sign * 0.6 / (ny - 1), color="k", lw=1.5)
        ax.set_ylim(-1.5 / (ny - 1), 1 + 1.5 / (ny - 1))
    ax.text(
        0.99,
        0.01,
        f"fastest interior |v| = {fastest:.2g}",
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize="x-small",
        bbox={"fc": "white", "ec": "none", "alpha": 0.8},
    )
    ax.set_xlim(-1, nx)
    ax.set_xlabel("column j (along the walls)")
    ax.set_ylabel("y (0: F2 wall, 1: F1 wall)")


def _zoom_panel(ax, run, snap, step: int) -> None:
    ny = int(run["ny"])
    center = run["band_center"] if math.isfinite(run["band_center"]) else 0.5
    i0 = round((1.0 - center) * (ny - 1))
    rows = np.arange(max(1, i0 - ZOOM_ROWS), min(ny - 1, i0 + ZOOM_ROWS + 1))
    _field_panel(ax, run, snap, step, rows, color_by_speed=True)
    ax.axhline(center, color="k", ls=":", lw=1)
    ax.set_title(
        f"d  zoom on the band (erf centre y = {center:.2f}), step {step}", fontsize="medium"
    )


def _organisation_panels(ax_share, ax_order, tables: Tables, sweep: str) -> None:
    snaps = tables.snapshots[tables.snapshots["sweep"] == sweep]
    org = measures.organisation(snaps, tables.runs[tables.runs["sweep"] == sweep])
    org = org[org["step"] > 0]
    for k, (model, rows) in enumerate(org.groupby("model", sort=True)):
        stats = rows.groupby("step")[["plus_share", "row_order"]].agg(["mean", "min", "max"])
        steps = stats.index.to_numpy()
        for ax, column in ((ax_share, "plus_share"), (ax_order, "row_order")):
            ax.plot(steps, stats[column]["mean"], marker="o", ms=3, color=f"C{k}", label=model)
            ax.fill_between(
                steps, stats[column]["min"], stats[column]["max"], color=f"C{k}", alpha=0.2, lw=0
            )
    ax_share.axhline(0.5, color="0.4", ls="--", lw=1)
    ax_order.axhline(claims.ORGANISED, color="0.4", ls="--", lw=1)
    ax_share.set_ylabel("share of interior rows moving +x")
    ax_order.set_ylabel("share of cells moving with their row")
    ax_share.set_title("e  rows moving each way", fontsize="medium")
    ax_order.set_title("f  row organisation", fontsize="medium")
    for ax in (ax_share, ax_order):
        ax.set_xscale("log")
        ax.set_xlabel("step")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", title="replicates: line mean, shade range")

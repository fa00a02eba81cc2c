"""Adaptive sweeps drawn from their tables: a 2-D map as the triangulated field of the target
with the sampled points marked (and, for an indicator, its 0.5 contour: the boundary), a 1-D
one as the curve of the target through its points. ``bandsweep summarize`` and
``bandsweep figures`` draw them instead of the grid plots."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bandsweep.plots import canvas
from bandsweep.sweep import store
from bandsweep.sweep.adaptive import INDICATORS, AdaptiveSpec, point_value, run_values
from bandsweep.sweep.definition import RATIO_SEPARATOR, swept_parameters

if TYPE_CHECKING:
    import pandas as pd

#: At most this many maps (grid points) are drawn, one panel each.
MAX_PANELS = 6


def point_table(runs: pd.DataFrame, spec: AdaptiveSpec) -> pd.DataFrame:
    """One row per sampled point: the map's grid values, the dimensions, ``value`` (what the
    learner was told: the replicates' mean target, or ``missing``) and ``n_runs``."""
    import pandas as pd

    values = run_values(spec, runs)
    keys = [*map_keys(runs, spec), *spec.keys]
    rows = []
    for point, group in runs.groupby(keys, sort=True) if len(runs) else []:
        point = point if isinstance(point, tuple) else (point,)
        told = point_value(spec, [values.get(rid, math.nan) for rid in group["run_id"]])
        rows.append({**dict(zip(keys, point, strict=True)), "value": told, "n_runs": len(group)})
    return pd.DataFrame(rows, columns=[*keys, "value", "n_runs"])


def map_keys(runs: pd.DataFrame, spec: AdaptiveSpec) -> list[str]:
    """The swept parameters that tell the maps apart (``[grid]`` and ``[[zip]]``)."""
    taken = {*spec.keys, *(k.partition(RATIO_SEPARATOR)[0] for k in spec.keys)}
    return [k for k in swept_parameters(runs) if k not in taken]


def map_figure(runs: pd.DataFrame, spec: AdaptiveSpec, path: Path, title: str) -> Path:
    """The target over the adaptive dimensions, one panel per map (see the module)."""
    table = point_table(runs, spec)
    keys = map_keys(runs, spec)
    maps = list(table.groupby(keys, sort=True)) if keys else [((), table)]
    maps = maps[:MAX_PANELS]
    fig = canvas.figure(5.2 * len(maps) + 0.6, 4.4)
    axes = np.atleast_1d(fig.subplots(1, len(maps)))
    for ax, (fixed, rows) in zip(axes, maps, strict=True):
        fixed = fixed if isinstance(fixed, tuple) else (fixed,)
        (_draw_2d if len(spec.dimensions) >= 2 else _draw_1d)(fig, ax, rows, spec)
        label = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, fixed, strict=True))
        ax.set_title(f"{label} ({len(rows)} points)" if label else f"{len(rows)} points",
                     fontsize="medium")  # fmt: skip
    extra = " (the first two dimensions)" if len(spec.dimensions) == 3 else ""
    fig.suptitle(f"{title}: {spec.target}, adaptive{extra}", fontsize="medium")
    return canvas.save(fig, path)


def _coordinate(rows: pd.DataFrame, spec: AdaptiveSpec, k: int) -> Any:
    d = spec.dimensions[k]
    return np.array([d.to_learner(v) for v in rows[d.key]], dtype=float)


def _axis_label(spec: AdaptiveSpec, k: int) -> str:
    d = spec.dimensions[k]
    name = d.key.replace(RATIO_SEPARATOR, " / ")
    return f"log10 {name}" if d.log else name


def _draw_2d(fig, ax, rows: pd.DataFrame, spec: AdaptiveSpec) -> None:
    """Triangulated in the learner's coordinates (log10 on a log scale), as it learned."""
    from matplotlib.tri import Triangulation

    x, y = _coordinate(rows, spec, 0), _coordinate(rows, spec, 1)
    z = rows["value"].to_numpy(dtype=float)
    indicator = spec.target in INDICATORS
    limits = (0.0, 1.0) if indicator else (None, None)
    try:
        tri = Triangulation(x, y)
        field = ax.tripcolor(tri, z, shading="gouraud", cmap="RdYlGn" if indicator else "viridis",
                             vmin=limits[0], vmax=limits[1])  # fmt: skip
        fig.colorbar(field, ax=ax, label=spec.target, shrink=0.9)
        if indicator and z.min() < 0.5 < z.max():
            ax.tricontour(tri, z, levels=[0.5], colors="k", linewidths=1.2)
    except (ValueError, RuntimeError):  # fewer than 3 points, or all on a line
        ax.scatter(x, y, c=z, cmap="viridis")
    ax.plot(x, y, "o", markersize=4, markerfacecolor="k", markeredgecolor="w",
            markeredgewidth=0.5, label="sampled points")  # fmt: skip
    for k, set_lim in ((0, ax.set_xlim), (1, ax.set_ylim)):  # the corners are sampled
        low, high = spec.dimensions[k].learner_bounds
        pad = 0.04 * (high - low)
        set_lim(low - pad, high + pad)
    ax.set_xlabel(_axis_label(spec, 0))
    ax.set_ylabel(_axis_label(spec, 1))
    ax.legend(fontsize="x-small", loc="upper right")


def _draw_1d(fig, ax, rows: pd.DataFrame, spec: AdaptiveSpec) -> None:
    d = spec.dimensions[0]
    rows = rows.sort_values(d.key)
    ax.plot(rows[d.key], rows["value"], "-", color="C0", lw=1.2)
    ax.plot(rows[d.key], rows["value"], "o", color="C0", markersize=4, label="sampled points")
    if d.log:
        ax.set_xscale("log")
    ax.set_xlabel(d.key.replace(RATIO_SEPARATOR, " / "))
    ax.set_ylabel(f"{spec.target} (mean over replicates)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="x-small")


def write_maps(directory: str | Path, spec: AdaptiveSpec, out: Path) -> list[Path]:
    """``adaptive_<target>.png`` of a sweep directory in ``out`` (made if needed); none
    without runs. What ``bandsweep summarize`` draws for an adaptive sweep."""
    runs = store.load(directory)
    if not len(runs):
        return []
    out.mkdir(parents=True, exist_ok=True)
    title = Path(directory).resolve().name
    return [map_figure(runs, spec, out / f"adaptive_{spec.target}.png", title)]

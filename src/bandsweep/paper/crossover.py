"""The width crossover (issue 18, item 1): what sets the band's width in wide gaps.

Rows exchange force only through the bounded c1 drag, so the model has a length of its own,
set by c1 (docs/results.md, "Width laws": at F1 = 1 the share of the gap the band takes
changes near ny c1 of 2; varying F1 instead does not move it as F1 / c1 would). Sweeps that
cross the gap height ny at a fixed c1 and with ``ny c1 / F1`` held fixed
(``sweeps/width-crossover*.toml``, ``sweeps/width-limiters.toml``) show it: this module
tables, per sweep and gap, the band's widths on both profiles, the force profile's departure
from a line, where the band sits, the wall decay length at F2 = 0, and where the mass limits
bind (``bandsweep.measures.limiters``), and draws the last row by row.

Runs are selected by what they are: the complete reading at the paper's values but for ny,
c1 and the run length, in a sweep that holds at least :data:`MIN_GAPS` gap heights.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bandsweep.measures.bands import shear_rate_moments, wall_decay_length
from bandsweep.paper.measures import fmt, mean_sem
from bandsweep.paper.tables import Tables, at_paper_values, reading_mask
from bandsweep.plots.canvas import figure, save

if TYPE_CHECKING:
    import pandas as pd

#: A sweep enters the crossover tables when it holds at least this many gap heights.
MIN_GAPS = 3
#: Parameters a crossover sweep varies besides the gap (the drag c1, to hold ny c1 / F1) and
#: the run's length, which grows as ny^2 with the force profile's relaxation.
FREE = ("ny", "c1", "steps", "warmup", "max_steps", "err_target")
#: The rows of a gap counted as "at the centre" and "at the walls" for the limiter shares: the
#: middle fifth of the interior, and a tenth of it next to each wall.
CENTRE_SHARE, WALL_SHARE = 0.2, 0.1


def crossover_runs(tables: Tables) -> pd.DataFrame:
    """The ok runs of the complete reading in sweeps that cross at least :data:`MIN_GAPS`
    gap heights, with ``scale`` = ny c1 / F1 (what the scaled series holds fixed)."""
    runs = tables.runs
    mask = at_paper_values(runs, tables.reference, free=FREE) & reading_mask(runs, "complete")
    rows = runs[mask & (runs["status"] == "ok")].copy()
    gaps = rows.groupby("sweep")["ny"].transform("nunique")
    rows = rows[gaps >= MIN_GAPS]
    rows["scale"] = rows["ny"] * rows["c1"] / rows["F1"]
    return rows


def _groups(rows):
    return rows.groupby(["sweep", "ny", "c1"], sort=True)


def _mean(group, column: str, digits: int = 3) -> str:
    if column not in group:
        return "—"
    mean, sem, _n = mean_sem(group[column])
    if not math.isfinite(mean):
        return "n/a"
    return f"{mean:.{digits}f}" + (f" ± {sem:.{digits}f}" if math.isfinite(sem) else "")


def _with_rate_measure(rows, name: str, values: pd.Series):
    """``rows`` with the per-run ``values`` (by sweep, run_id) as column ``name`` (NaN for a run
    without a stored profile)."""
    keys = zip(rows["sweep"], rows["run_id"], strict=True)
    return rows.assign(**{name: [values.get(k, math.nan) for k in keys]})


def _on_rate_profiles(tables: Tables, rows, measure) -> pd.Series:
    """``measure(key, y, rate)`` of each run of ``rows`` on its stored requested-rate
    profile's interior rows (ascending y), by (sweep, run_id)."""
    import pandas as pd

    prof = tables.profiles.merge(rows[["sweep", "run_id"]], on=["sweep", "run_id"])
    values = {}
    for key, p in prof.groupby(["sweep", "run_id"], sort=False):
        p = p.sort_values("y")
        y, rate = p["y"].to_numpy(float)[1:-1], p["rate"].to_numpy(float)[1:-1]
        values[key] = measure(key, y, rate) if y.size > 1 else math.nan
    return pd.Series(values, dtype=float)


def rate_moment_widths(tables: Tables, rows) -> pd.Series:
    """The shear-rate (moment) width of each run's requested-rate profile, from the stored
    profiles (interior rows), by (sweep, run_id): the runs table holds it for the mass flux
    only (``width_moment``)."""
    return _on_rate_profiles(tables, rows, lambda _key, y, rate: shear_rate_moments(y, rate)[1])


def width_markdown(rows, tables: Tables) -> list[str]:
    """F1 = F2: per sweep and gap, the 10-90 and erf widths (shares of the gap) on the mass
    flux and on the requested rate, the shear-rate widths (on the rate from the stored
    profiles of ``tables``), the force-line residual and where the band sits (mean and the
    replicates' range)."""
    rows = rows[np.isclose(rows["F2"], rows["F1"])]
    if rows.empty:
        return []
    rows = _with_rate_measure(rows, "width_moment_rate", rate_moment_widths(tables, rows))
    lines = [
        "| sweep | ny | c1 | ny c1 / F1 | n | stationary | 10-90 (flux) | 10-90 (rate) | "
        "erf w (flux) | erf w (rate) | moment width (flux) | moment width (rate) | "
        "force-line residual | band centre: mean, range | steps done (median) |",
        "| --- |" + " --- |" * 14,
    ]
    for (sweep, ny, c1), g in _groups(rows):
        centre = g["band_center"].to_numpy(float)
        centre = centre[np.isfinite(centre)]
        spread = f"{centre.min():.3f}-{centre.max():.3f}" if centre.size else "n/a"
        where = f"{centre.mean():.3f}, {spread}" if centre.size else "n/a"
        stationary = f"{int(g['stationary'].fillna(False).sum())}/{len(g)}"
        lines.append(
            f"| `{sweep}` | {ny} | {c1:g} | {g['scale'].iloc[0]:.2f} | {len(g)} | {stationary} "
            f"| {_mean(g, 'width_10_90')} | {_mean(g, 'width_10_90_rate')} "
            f"| {_mean(g, 'band_width')} | {_mean(g, 'band_width_rate')} "
            f"| {_mean(g, 'width_moment')} | {_mean(g, 'width_moment_rate')} "
            f"| {_mean(g, 'force_line_residual')} | {where} | {int(g['steps_done'].median())} |"
        )
    return lines


def rate_decay_lengths(tables: Tables, rows) -> pd.Series:
    """The wall decay length of each run's requested-rate profile (interior rows, from the
    stored profiles), at the wall its rate's band sits at (``band_at_wall_rate``), by
    (sweep, run_id): the runs table holds it for the mass flux only, whose rows next to the
    wall the limiters hold back in wide gaps."""
    walls: dict = {(r.sweep, r.run_id): r.band_at_wall_rate for r in rows.itertuples()}

    def decay(key, _y, rate) -> float:
        wall = walls.get(key) or ""
        return wall_decay_length(rate, wall) if wall else math.nan

    return _on_rate_profiles(tables, rows, decay)


def wall_markdown(rows, tables: Tables) -> list[str]:
    """F2 = 0: the wall decay length per sweep and gap, in rows, as a share of the gap (ny -
    1 rows between the walls) and in units of F1 / c1 (the scale the scaled series tests); on
    the requested rate too (from the stored profiles of ``tables``)."""
    rows = rows[np.isclose(rows["F2"], 0.0)]
    if rows.empty:
        return []
    rows = _with_rate_measure(rows, "wall_decay_length_rate", rate_decay_lengths(tables, rows))
    lines = [
        "| sweep | ny | c1 | ny c1 / F1 | n | decay length (rows) | / gap | / (F1 / c1) | "
        "on the rate: rows | / gap |",
        "| --- |" + " --- |" * 9,
    ]
    for (sweep, ny, c1), g in _groups(rows):
        decay = g["wall_decay_length"].to_numpy(float)
        f1 = float(g["F1"].iloc[0])
        cells = [fmt(*mean_sem(decay * k), digits=d) for k, d in
                 ((1.0, 1), (1.0 / (ny - 1), 3), (c1 / f1, 3))]  # fmt: skip
        rate = g["wall_decay_length_rate"].to_numpy(float)
        cells += [fmt(*mean_sem(rate), digits=1), fmt(*mean_sem(rate / (ny - 1)), digits=3)]
        lines.append(
            f"| `{sweep}` | {ny} | {c1:g} | {g['scale'].iloc[0]:.2f} | {len(g)} | "
            + " | ".join(cells)
            + " |"
        )
    return lines


def limiter_rows(tables: Tables, rows) -> pd.DataFrame:
    """The out- and in-limited profiles of the F1 = F2 runs that have them (tables written
    before the shares hold nulls), interior rows only, with ``y``, ``ny`` and ``c1``."""
    rows = rows[np.isclose(rows["F2"], rows["F1"])]
    prof = tables.profiles
    if "out_limited" not in prof:
        return prof.iloc[:0]
    prof = prof.merge(rows[["sweep", "run_id", "ny", "c1", "scale"]], on=["sweep", "run_id"])
    return prof[prof["out_limited"].notna()]


def _part(prof, lo: float, hi: float) -> tuple[float, float]:
    inside = prof[(prof["y"] >= lo) & (prof["y"] <= hi)]
    return float(inside["out_limited"].mean()), float(inside["in_limited"].mean())


def limiter_markdown(tables: Tables, rows) -> list[str]:
    """Per sweep and gap: the share of cells whose out-limiter and in-limiter bound, over the
    interior, in its middle fifth (the band) and in the tenth next to each wall, beside the
    10-90 widths in cells on the mass flux and on the rate (what the limiters make differ)."""
    prof = limiter_rows(tables, rows)
    if prof.empty:
        return []
    lines = [
        "| sweep | ny | c1 | ny c1 / F1 | n | out-limited: interior, centre, walls | "
        "in-limited: interior, centre, walls | 10-90 cells (flux) | 10-90 cells (rate) |",
        "| --- |" + " --- |" * 8,
    ]
    runs = rows.set_index(["sweep", "run_id"])
    for (sweep, ny, c1), p in prof.groupby(["sweep", "ny", "c1"], sort=True):
        ids = sorted(set(p["run_id"]))
        g = runs.loc[[(sweep, r) for r in ids]]
        interior = float(p["out_limited"].mean()), float(p["in_limited"].mean())
        half = 0.5 * CENTRE_SHARE
        centre = _part(p, 0.5 - half, 0.5 + half)
        walls = [_part(p, 0.0, WALL_SHARE), _part(p, 1.0 - WALL_SHARE, 1.0)]
        wall = tuple(float(np.mean([w[k] for w in walls])) for k in (0, 1))
        shares = [f"{a[k]:.3f}" for k in (0, 1) for a in (interior, centre, wall)]
        lines.append(
            f"| `{sweep}` | {ny} | {c1:g} | {p['scale'].iloc[0]:.2f} | {len(ids)} | "
            f"{', '.join(shares[:3])} | {', '.join(shares[3:])} | "
            f"{_mean(g, 'width_10_90_cells', 1)} | {_mean(g, 'width_10_90_cells_rate', 1)} |"
        )
    return lines


def crossover_markdown(tables: Tables) -> list[str]:
    """The crossover's tables (empty without a sweep that crosses the gap)."""
    rows = crossover_runs(tables)
    if rows.empty:
        return []
    parts: list[str] = []
    widths = width_markdown(rows, tables)
    if widths:
        parts += [
            "Band widths against the gap, F1 = F2 (10-90 and erf widths and the shear-rate "
            "(moment) widths as shares of the gap, on the realised mass flux and on the "
            "requested rate, mean ± the replicates' standard error; the force-line residual "
            "is 0 for a linear force profile):",
            "",
            *widths,
            "",
        ]
    wall = wall_markdown(rows, tables)
    if wall:
        parts += [
            "The wall decay length at F2 = 0 (rows from the resting wall to where the speed has "
            "covered 1 - 1/e of its change, on the realised mass flux and on the requested "
            "rate):",
            "",
            *wall,
            "",
        ]
    limits = limiter_markdown(tables, rows)
    if limits:
        parts += [
            "Where the mass limits bind, F1 = F2 (share of the cells whose limiter bound at the "
            f"sampled steps: over the interior, its middle {CENTRE_SHARE:.0%} and the "
            f"{WALL_SHARE:.0%} next to each wall; row by row in `width-limiters.png`):",
            "",
            *limits,
            "",
        ]
    return parts


def limiter_figure(tables: Tables, path: Path) -> Path | None:
    """The out- and in-limited shares row by row, one line per gap (mean over replicates),
    one column per series (a sweep's fixed c1, or its held ny c1 / F1)."""
    rows = crossover_runs(tables)
    prof = limiter_rows(tables, rows)
    if prof.empty:
        return None
    ref = tables.reference
    c1 = float(ref.c1 or 0.0)  # resolved by Params: None only before its preset fills it in
    scale = round(ref.ny * c1 / ref.F1, 12)
    fixed = prof["c1"].round(12) == round(c1, 12)
    held = prof["scale"].round(12) == scale
    series: list[tuple[str, pd.DataFrame]] = [
        (f"c1 = {c1:g}", prof[fixed]),
        (f"ny c1 / F1 = {scale:g}", prof[held]),
    ]
    fig = figure(10.0, 6.5)
    axes = fig.subplots(2, 2, sharex=True, squeeze=False)
    heights = sorted(set(prof["ny"]))
    colours = {ny: f"C{k}" for k, ny in enumerate(heights)}
    for col, (title, part) in enumerate(series):
        for ny, p in part.groupby("ny", sort=True):
            mean = p.groupby("y", sort=True)[["out_limited", "in_limited"]].mean()
            for row, name in enumerate(("out_limited", "in_limited")):
                axes[row, col].plot(mean.index, mean[name], color=colours[ny], label=f"ny = {ny}")
        axes[0, col].set_title(title, fontsize="medium")
        axes[1, col].set_xlabel("y (0: bottom wall, 1: top wall)")
    for row, what in enumerate(("out-limiter", "in-limiter")):
        axes[row, 0].set_ylabel(f"share of cells, {what} bound")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    fig.suptitle("complete model, F1 = F2: where the mass limits bind", fontsize="medium")
    return save(fig, path)

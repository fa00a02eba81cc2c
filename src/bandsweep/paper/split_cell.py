"""The split-bottom cell against its experiments: summary, W(H) law, collapse, dome, figures.

Reads the split-bottom runs of sweep directories (``Tables.split``: their runs, fields and
zone fits, ``bandsweep.measures.split_bottom``) and writes what docs/results.md's "The split-bottom
cell" says: per reading and filling H, the surface zone's width W (erf width, cells) and
centre, the plug's speed, whether the moving region reaches the surface or closes into a dome;
the exponent of W(H) against Fenistein and van Hecke's H^(2/3); the collapse of the surface
profiles onto an error function; and the figures that show it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bandsweep.engine.params import strip_lines
from bandsweep.measures import split_bottom
from bandsweep.paper.measures import PowerLaw, fit_power_law, fmt, mean_sem
from bandsweep.paper.tables import Tables, reading_of
from bandsweep.plots.canvas import figure, save

#: The readings the section reports, in this order (others are listed after them): the
#: planar readings' names, with "faces=line" where the face averages are not the split-bottom
#: cell's default (docs/model.md, departure 12).
SPLIT_READINGS = (
    "complete", "complete, faces=line", "epsilon=0.01", "static=printed", "simple",
    "simple, faces=line",
)  # fmt: skip
#: The experiments' width law at the surface, W ~ H^(2/3) (Fenistein and van Hecke 2003).
EXPERIMENT_EXPONENT = 2.0 / 3.0


def split_runs(tables: Tables):
    """The split-bottom runs that completed, with their reading, H and strip width."""
    runs = tables.split.runs
    if not len(runs):
        return None
    ok = runs[runs["status"] == "ok"].copy()
    if not len(ok):
        return None
    ok["reading"] = [split_reading(row) for _, row in ok.iterrows()]
    ok["filling"] = ok["ny"].astype(int) - 2
    return ok


def split_reading(run) -> str:
    """The reading of a split-bottom run: the planar name, with the face averages when they
    are not the cell's default ("plane")."""
    name = reading_of(run)
    faces = run.get("face_average", "line")
    return name if faces == "plane" else f"{name}, faces={faces}"


def _strip(run) -> range:
    """The lines k of a runs-table row's moving strip."""
    return strip_lines(int(run["nz"]), int(run["strip_width"]))


def filling_summary(tables: Tables):
    """One row per (sweep, reading, strip width, filling H): replicate means of the runs'
    surface zone (``surface_width``, ``surface_centre``, ``surface_amplitude``: the zone fit
    at h = H), ``surface_rest_speed``, ``dome_height`` and ``merge_height``, and the share of
    the heights with a zone (the zones table, as ``bandsweep.load_zones`` returns it) whose
    zone is a step (W < 0.5 cells)."""
    import pandas as pd

    runs = split_runs(tables)
    if runs is None:
        return None
    zones = tables.split.zones
    rows = []
    keys = ["sweep", "reading", "strip_width", "nz", "filling"]
    for values, group in runs.groupby(keys, sort=True):
        z = zones[zones["run_id"].isin(set(group["run_id"])) & (zones["sweep"] == values[0])]
        fitted = z[z["ok"].astype(bool)]
        # the runs' own measures (refreshed by load_tables where a definition changed)
        width, width_err, n_width = mean_sem(group["surface_width"])
        centre, centre_err, _ = mean_sem(group["surface_centre"])
        amplitude, amplitude_err, _ = mean_sem(group["surface_amplitude"])
        dome, _, n_dome = mean_sem(group["dome_height"])
        rest, rest_err, _ = mean_sem(group["surface_rest_speed"])
        merge, _, n_merge = mean_sem(group["merge_height"])
        rows.append(
            dict(
                zip(keys, values, strict=True),
                replicates=len(group),
                surface_width=width, surface_width_err=width_err, resolved_runs=n_width,
                surface_centre=centre, surface_centre_err=centre_err,
                surface_amplitude=amplitude, surface_amplitude_err=amplitude_err,
                step_share=_step_share(fitted),
                reaches_surface=float(group["reaches_surface"].astype(float).mean()),
                dome_height=dome, dome_runs=n_dome, rest_speed=rest, rest_speed_err=rest_err,
                merge_height=merge, merge_runs=n_merge,
                stationary=float(group["stationary"].astype(float).mean()),
            )
        )  # fmt: skip
    return pd.DataFrame(rows)


def _step_share(fitted) -> float:
    """Share of the fitted heights whose zone is a step: no width (W < 0.5 cells)."""
    if not len(fitted):
        return math.nan
    return float(fitted["width"].isna().mean())


def width_law(summary, reading: str, strip_width: int | None = None) -> PowerLaw | str:
    """The power law W(H) at the surface of one reading, or why there is none."""
    rows = summary[summary["reading"] == reading]
    if strip_width is not None:
        rows = rows[rows["strip_width"] == strip_width]
    try:
        return fit_power_law(
            rows["filling"], rows["surface_width"], rows["surface_width_err"], "H", reading
        )
    except (ValueError, np.linalg.LinAlgError) as exc:
        resolved = int(np.isfinite(rows["surface_width"]).sum())
        return f"no W(H) law ({resolved} of {len(rows)} fillings have a resolved width: {exc})"


def surface_profiles(tables: Tables, runs):
    """The surface profile (v/V against z) of each run with its surface zone (the run's
    ``surface_centre``, ``surface_width``, ``surface_amplitude``), for the collapse."""
    fields = tables.split.fields
    profiles = []
    for _, run in runs.iterrows():
        key = (fields["sweep"] == run["sweep"]) & (fields["run_id"] == run["run_id"])
        top = fields[key & (fields["height"] == run["filling"])].sort_values("z")
        if not len(top) or not run["strip_speed"] > 0:
            continue
        strip = _strip(run)
        profiles.append(
            split_bottom.SurfaceProfile(
                top["z"].to_numpy(dtype=float), top["velocity"].to_numpy() / run["strip_speed"],
                (strip.start - 0.5, strip.stop - 0.5), int(run["nz"]),
                float(run["surface_centre"]), float(run["surface_width"]),
                float(run["surface_amplitude"]), int(run["filling"]),
            )
        )  # fmt: skip
    return profiles


def collapse_of(tables: Tables, reading: str):
    """(folded profiles, rms from the erf, fillings with a resolved zone) of one reading."""
    runs = split_runs(tables)
    if runs is None:
        return None, math.nan, 0
    chosen = runs[runs["reading"] == reading]
    profiles = surface_profiles(tables, chosen)
    folded = split_bottom.collapse(profiles)
    resolved = len({p.label for p in profiles if math.isfinite(p.width)})
    return folded, split_bottom.collapse_rms(folded) if len(folded) else math.nan, resolved


# -- markdown -------------------------------------------------------------------------------------
def width_with_height(tables: Tables, reading: str):
    """(H, {h: mean W over the replicates}) of the deepest filling of one reading, the heights
    with a resolved zone in every replicate's fit."""
    runs = split_runs(tables)
    chosen = runs[runs["reading"] == reading]
    if not len(chosen):
        return None, {}
    deepest = chosen[chosen["filling"] == chosen["filling"].max()]
    zones = tables.split.zones
    rows = zones[(zones["sweep"].isin(set(deepest["sweep"])))
                 & zones["run_id"].isin(set(deepest["run_id"]))]  # fmt: skip
    means = rows.groupby("height")["width"].mean()
    heights, widths = means.index.to_numpy(), means.to_numpy(dtype=float)
    return int(deepest["filling"].iloc[0]), {
        int(h): float(w) for h, w in zip(heights, widths, strict=True)
    }


def split_markdown(tables: Tables) -> list[str]:
    """The generated part of docs/results.md's "The split-bottom cell" (empty: no such runs)."""
    summary = filling_summary(tables)
    if summary is None or not len(summary):
        return []
    runs = split_runs(tables)
    cost = runs["runtime"].sum() / 3600.0
    lines = [
        f"{len(runs)} runs in {summary['sweep'].nunique()} sweeps "
        f"({', '.join(sorted(summary['sweep'].unique()))}), {cost:.2f} core-hours of runs; "
        f"one run of the deepest filling took {runs.loc[runs['filling'].idxmax(), 'runtime']:.0f}"
        " s. W: the erf width of the surface zone (cells; a step narrower than half a cell has "
        "none); c: its centre's offset from the split (cells, > 0 outward); A: the speed over "
        "the strip at the surface; rest: the speed at the surface above the middle of the part "
        "at rest (all speeds in strip speeds); steps: the share of heights whose zone is a "
        "step; dome: the height where the speed over the strip centre falls below 1/2; merge: "
        "the height where the part at rest moves at more than half the speed over the strip "
        "(the zones have met above it). A surface fit that needs an amplitude above 1.5 strip "
        "speeds (a bump on a moving background) is no zone: n/a.",
        "",
        "| sweep | reading | strip / nz | H | W (cells) | c (cells) | A | rest | steps | dome "
        "| merge | stationary |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    order = {r: i for i, r in enumerate(SPLIT_READINGS)}
    summary = summary.sort_values(
        ["sweep", "reading", "strip_width", "filling"],
        key=lambda c: c.map(lambda r: order.get(r, len(order))) if c.name == "reading" else c,
    )
    for _, row in summary.iterrows():
        n = int(row["replicates"])
        resolved = int(row["resolved_runs"])
        width = _surface_text(row, "width", resolved, "< 0.5 (step)")
        centre = _surface_text(row, "centre", n, "at the split")
        lines.append(
            f"| {row['sweep']} | {row['reading']} | {int(row['strip_width'])} / "
            f"{int(row['nz'])} | {int(row['filling'])} | {width} | {centre} | "
            f"{fmt(row['surface_amplitude'], row['surface_amplitude_err'], n, 2)} | "
            f"{fmt(row['rest_speed'], row['rest_speed_err'], n, 2)} | "
            + (f"{row['step_share']:.0%}" if math.isfinite(row["step_share"]) else "n/a")
            + " | "
            + (f"{row['dome_height']:.1f}" if row["dome_runs"] else "none")
            + " | "
            + (f"{row['merge_height']:.1f}" if row["merge_runs"] else "none")
            + f" | {row['stationary']:.0%} |"
        )
    lines.append("")
    lines += _comparison(tables, summary)
    return lines


def _surface_text(row, name: str, count: int, step: str) -> str:
    """A surface zone's value with its error; without a resolved zone, ``step`` where the fit
    found one narrower than half a cell (it has an amplitude), else n/a (no zone)."""
    if row["resolved_runs"]:
        return fmt(row[f"surface_{name}"], row[f"surface_{name}_err"], count, 2)
    return step if math.isfinite(row["surface_amplitude"]) else "n/a"


def _sweep_readings(summary) -> list[tuple[str, str]]:
    """(sweep, reading) pairs in report order: sweeps by name, readings as SPLIT_READINGS."""
    return [
        (sweep, reading)
        for sweep in sorted(set(summary["sweep"]))
        for reading in _readings(summary[summary["sweep"] == sweep])
    ]


def _readings(summary) -> list[str]:
    present = list(dict.fromkeys(summary["reading"]))
    return [r for r in SPLIT_READINGS if r in present] + [
        r for r in present if r not in SPLIT_READINGS
    ]


def _comparison(tables: Tables, summary) -> list[str]:
    """The comparison with the experiments, reading by reading, from the numbers above."""
    lines = [
        "Against the experiments (Fenistein and van Hecke 2003 and their follow-ups): there, "
        "the surface profiles of all fillings collapse onto an error function, W grows as "
        f"H^({EXPERIMENT_EXPONENT:.2f}) (cylindrical cell), shallow layers give narrow zones "
        "and deep ones wide zones of tens of grains, and in deep layers the zone closes "
        "below the surface into a dome. Reading by reading, from the table:",
        "",
    ]
    for sweep, reading in _sweep_readings(summary):
        rows = summary[(summary["reading"] == reading) & (summary["sweep"] == sweep)]
        law = width_law(rows, reading)
        one = for_sweep(tables, sweep)
        _, rms, resolved = collapse_of(one, reading)
        deepest, w_of_h = width_with_height(one, reading)
        shown = [h for h in sorted(w_of_h) if math.isfinite(w_of_h[h])]
        profile = ", ".join(f"{w_of_h[h]:.1f}" for h in shown[:: max(1, len(shown) // 6)])
        grows = len(shown) >= 3 and w_of_h[shown[-1]] > w_of_h[shown[0]]
        steps = float(rows["step_share"].mean())
        domes = rows[rows["dome_runs"] > 0]
        merged = rows[rows["merge_runs"] > 0]
        below = (
            f"in the deepest filling (H = {deepest}) W grows with height, {profile} cells "
            f"from h = {shown[0]} to {shown[-1]}"
            if grows
            else f"{steps:.0%} of the heights have a zone narrower than half a cell "
            "(a step at the split)"
            if steps > 0.5
            else f"in the deepest filling (H = {deepest}) the only zones are W = "
            + ", ".join(f"{w_of_h[h]:.1f} cells at h = {h}" for h in shown)
            + ", below the height where the zones meet"
            if shown
            else f"in the deepest filling (H = {deepest}) no height has a zone that can be "
            "measured"
        )
        parts = [
            f"W(H) at the surface: {law.describe() if isinstance(law, PowerLaw) else law}",
            below,
            (
                f"the resolved surface profiles of {resolved} fillings fold onto "
                f"1/2[1 + erf((z - z_c)/W)] with an rms deviation of {rms:.3f}"
                if resolved >= 2
                else "no collapse: fewer than two fillings have a resolved surface zone"
            ),
            (
                "the speed over the strip centre falls below half the strip's (a dome) at "
                + ", ".join(
                    f"h = {d:.1f} of H = {int(h)} (strip {int(w)})"
                    for d, h, w in zip(
                        domes["dome_height"], domes["filling"], domes["strip_width"], strict=True
                    )
                )
                if len(domes)
                else "no dome: the region over the strip moves at more than half the strip's "
                "speed up to the surface"
            ),
            (
                "the two zones meet above the part at rest (it moves at more than half the "
                "speed over the strip) at "
                + ", ".join(
                    f"h = {m:.1f} of H = {int(h)}"
                    for m, h in zip(merged["merge_height"], merged["filling"], strict=True)
                )
                if len(merged)
                else "the part at rest stays below half the speed over the strip at every height"
            ),
        ]
        lines.append(f"- **{reading}** (`{sweep}`): " + "; ".join(parts) + ".")
    return lines


# -- figures --------------------------------------------------------------------------------------
def _field(tables: Tables, run) -> np.ndarray:
    """v/V of a run as an (ny, nz) array, ascending height (the fields table is grouped by run
    once per set of tables: every measure and figure reads the fields run by run)."""
    by_run = getattr(tables.split, "_by_run", None)
    if by_run is None:
        fields = tables.split.fields
        by_run = (
            dict(tuple(fields.groupby(["sweep", "run_id"], sort=False))) if len(fields) else {}
        )
        object.__setattr__(tables.split, "_by_run", by_run)
    rows = by_run[(run["sweep"], run["run_id"])]
    grid = np.full((int(run["ny"]), int(run["nz"])), np.nan)
    grid[rows["height"].to_numpy(), rows["z"].to_numpy()] = rows["velocity"].to_numpy()
    return grid / run["strip_speed"]


def cross_section_figure(tables: Tables, reading: str, path: Path) -> Path | None:
    """The velocity field v/V in the (z, h) cross-section of the shallowest and the deepest
    filling of one reading, with the contours v/V = 0.1, 0.5, 0.9 and the splits."""
    runs = split_runs(tables)
    chosen = None if runs is None else runs[runs["reading"] == reading]
    if chosen is None or not len(chosen):
        return None
    picks = [chosen[chosen["filling"] == h].iloc[0] for h in sorted({chosen["filling"].min(),
             chosen["filling"].max()})]  # fmt: skip
    fig = figure(5.2 * len(picks), 4.6)
    axes = fig.subplots(1, len(picks), squeeze=False)[0]
    image = None
    for ax, run in zip(axes, picks, strict=True):
        u = _field(tables, run)[: int(run["filling"]) + 1]
        image = ax.imshow(u, origin="lower", cmap="viridis", vmin=0.0, vmax=1.0,
                          aspect="auto", interpolation="nearest")  # fmt: skip
        ax.contour(u, levels=[0.1, 0.5, 0.9], colors=["w", "r", "w"], linewidths=1.0)
        strip = _strip(run)
        for z in (strip.start - 0.5, strip.stop - 0.5):
            ax.axvline(z, color="k", linestyle=":", linewidth=1.0)
        ax.set_title(f"H = {int(run['filling'])} cells, strip {int(run['strip_width'])}")
        ax.set_xlabel("z (cells; dotted: the splits)")
        ax.set_ylabel("height h (cells; 0 = the glued bottom)")
    if image is not None:
        fig.colorbar(image, ax=list(axes), label="v / V (strip speed); red: 1/2")
    fig.suptitle(f"Split-bottom cell, {reading}: the velocity field across the split")
    return save(fig, path)


def zone_figure(tables: Tables, reading: str, path: Path) -> Path | None:
    """(a) the surface profiles v/V against the distance from the split for every filling,
    with the experiments' erf for W = 1 and W = H^(2/3) cells; (b) the plug's speed above the
    strip centre against height (the dome test, 1/2 dashed)."""
    runs = split_runs(tables)
    chosen = None if runs is None else runs[runs["reading"] == reading]
    if chosen is None or not len(chosen):
        return None
    from scipy.special import erf

    fig = figure(15.0, 4.2)
    ax_s, ax_c, ax_f = fig.subplots(1, 3)
    fillings = sorted(chosen["filling"].unique())
    colors = [f"C{i % 10}" for i in range(len(fillings))]
    for h, color in zip(fillings, colors, strict=True):
        run = chosen[chosen["filling"] == h].iloc[0]
        u = _field(tables, run)
        strip = _strip(run)
        d = np.arange(int(run["nz"])) - (strip.start - 0.5)  # from the left split, + over it
        half = slice(0, strip.start + len(strip) // 2)
        ax_s.plot(d[half], u[h, half], "o-", color=color, markersize=3, label=f"H = {h}")
        ax_c.plot(split_bottom.centre_line_velocity(split_bottom.SplitField(u, None, strip, 1.0)),
            np.arange(h + 1), color=color, label=f"H = {h}")  # fmt: skip
    x = np.linspace(-8, 8, 200)
    ax_s.plot(x, 0.5 * (1 + erf(x)), "k--", linewidth=1.0, label="erf, W = 1 cell")
    deep = max(fillings) ** EXPERIMENT_EXPONENT
    ax_s.plot(x, 0.5 * (1 + erf(x / deep)), "k:", linewidth=1.0,
              label=f"erf, W = H^(2/3) = {deep:.1f}")  # fmt: skip
    ax_s.set_xlabel("z - z_split (cells; > 0 over the strip)")
    ax_s.set_ylabel("v / V at the surface")
    ax_s.set_title("(a) surface profiles across the split")
    ax_s.legend(fontsize=7)
    ax_c.axvline(0.5, color="k", linestyle="--", linewidth=1.0)
    ax_c.set_xlabel("v / V above the strip centre")
    ax_c.set_ylabel("height h (cells)")
    ax_c.set_title("(b) the plug over the strip (dome below 1/2)")
    ax_c.set_xlim(0, 1.05)
    folded, rms, resolved = collapse_of(tables, reading)
    if resolved:
        for h, color in zip(fillings, colors, strict=True):
            part = folded[folded["label"] == h]
            ax_f.plot(part["x"], part["u"], "o", color=color, markersize=3, label=f"H = {h}")
        ax_f.plot(x, 0.5 * (1 + erf(x)), "k--", linewidth=1.0, label="1/2 [1 + erf(x)]")
        ax_f.set_title(f"(c) collapse, rms {rms:.3f}")
        ax_f.legend(fontsize=7)
    else:
        ax_f.text(
            0.5,
            0.5,
            "no filling has a measured surface zone\n(a step narrower than a cell,\n"
            "or the two zones have met)\nnothing to collapse",
            ha="center",
            va="center",
            transform=ax_f.transAxes,
        )
        ax_f.set_title("(c) collapse")
    ax_f.set_xlabel("(z - z_c) / W")
    ax_f.set_ylabel("v / (A V)")
    fig.suptitle(f"Split-bottom cell, {reading}")
    return save(fig, path)


def for_sweep(tables: Tables, sweep: str) -> Tables:
    """The tables with the split-bottom runs of one sweep only."""
    sub = Tables(tables.runs, tables.profiles, tables.snapshots, tables.reference)
    split = tables.split
    sub.split = type(split)(
        *(frame[frame["sweep"] == sweep] for frame in (split.runs, split.fields, split.zones))
    )
    return sub


def slug(text: str) -> str:
    """A file-name form of a reading: 'complete, faces=line' -> 'complete-faces-line'."""
    return "-".join(text.replace(",", " ").replace("=", " ").split())


def draw_split(tables: Tables, out: Path, note=lambda _p: None) -> list[Path]:
    """Every split-bottom figure the tables allow: per sweep and reading, the cross-sections
    and the zones, as ``<sweep>-cross-section-<reading>.png`` and ``<sweep>-zones-...``."""
    runs = split_runs(tables)
    if runs is None:
        return []
    paths = []
    for sweep in sorted(set(runs["sweep"])):
        sub = for_sweep(tables, sweep)
        for reading in _readings(runs[runs["sweep"] == sweep]):
            for draw, name in ((cross_section_figure, "cross-section"), (zone_figure, "zones")):
                path = draw(sub, reading, out / f"{sweep}-{name}-{slug(reading)}.png")
                if path is not None:
                    paths.append(path)
                    note(path)
    return paths

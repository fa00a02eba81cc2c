"""The paper's figures, redrawn from the Parquet tables of sweeps (``bandsweep figures``).

* profiles (Figures 5, 6, 7): velocity magnitude and density against the position across the
  gap, one row per wall case (F1 = F2, F1 = 2 F2, F2 = 0). Each line is one configuration of
  the sweep, averaged over its replicates (shaded: +- one standard error); a sweep with more
  than :data:`MAX_CONFIGURATIONS` configurations is drawn as their average (Figure 7), shaded
  by their spread;
* snapshots (Figure 1, drawn by :mod:`bandsweep.paper.snapshots`): the velocity field at the
  start, half way and at the end, a zoom on the band, and how the rows organise over time;
* phase diagrams (claim 7), the band shape against an erf, and the width laws;
* the map of each adaptive sweep (:mod:`bandsweep.sweep.adaptive_plots`).

Only the tables are read: nothing is simulated here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import cast

import numpy as np
from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

from bandsweep.measures import bands
from bandsweep.measures.metrics import mass_velocity
from bandsweep.paper import measures, search
from bandsweep.paper.crossover import limiter_figure
from bandsweep.paper.snapshots import SNAPSHOT_DEFAULTS, SNAPSHOT_GROUP, snapshot_figure
from bandsweep.paper.split_cell import draw_split
from bandsweep.paper.tables import WALL_CASES, Tables, at_paper_values, reading_mask, reading_of
from bandsweep.plots import canvas
from bandsweep.sweep.adaptive_plots import map_figure

#: Beyond this many configurations a profile figure shows their average (like Figure 7).
MAX_CONFIGURATIONS = 6
#: Parameters that tell the configurations of a sweep apart (in this order in the labels).
CONFIG_COLUMNS = (
    "lattice", "nz", "model", "penalty", "transport", "c1", "c2", "k_f", "sigma", "F0", "ny",
)  # fmt: skip


def _config_columns(runs) -> list[str]:
    return [c for c in CONFIG_COLUMNS if runs[c].nunique() > 1]


def _label(values: dict) -> str:
    """``model, penalty, transport`` by their names, numbers as ``name = value``."""
    return ", ".join(
        str(v) if k in ("lattice", "model", "penalty", "transport") else f"{k} = {v:g}"
        for k, v in values.items()
    )


# -- Figures 5, 6, 7 ------------------------------------------------------------------------------
def _replicate_profiles(tables: Tables, rows):
    """(y, |v| per run, density per run) of the runs ``rows`` (ok runs only)."""
    ok = rows[rows["status"] == "ok"]
    prof = tables.profiles.merge(ok[["sweep", "run_id"]], on=["sweep", "run_id"])
    if prof.empty:
        return None
    ny = int(ok["ny"].iloc[0])
    speed = np.abs(mass_velocity(prof["flux"].to_numpy(), prof["density"].to_numpy()))
    speed = speed.reshape(-1, ny)
    density = prof["density"].to_numpy().reshape(-1, ny)
    return prof["y"].to_numpy()[:ny], speed, density


def _band(ax, y, values, color, label, spread=None):
    mean = values.mean(axis=0)
    n = values.shape[0]
    sem = values.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.zeros_like(mean)
    ax.plot(y, mean, color=color, lw=1.6, label=label)
    ax.fill_between(y, mean - sem, mean + sem, color=color, alpha=0.3, lw=0)
    if spread is not None:
        ax.fill_between(y, mean - spread, mean + spread, color=color, alpha=0.12, lw=0)


def profile_figure(tables: Tables, sweep: str, path: Path, title: str | None = None) -> Path:
    """Velocity magnitude and density profiles of one sweep, laid out like Figures 5-7."""
    runs = tables.runs[tables.runs["sweep"] == sweep]
    cases = [(c, r) for c, r in WALL_CASES.items() if np.isclose(runs["wall_ratio"], r).any()]
    configs = _config_columns(runs)
    groups = list(runs.groupby(configs, sort=True)) if configs else [((), runs)]
    average = len(groups) > MAX_CONFIGURATIONS
    fig = canvas.figure(9.0, 2.4 * len(cases) + 0.8)
    axes = np.atleast_2d(fig.subplots(len(cases), 2, sharex=True))
    for row, (case, ratio) in enumerate(cases):
        ax_v, ax_d = axes[row]
        at_case = runs[np.isclose(runs["wall_ratio"], ratio)]
        if average:
            _draw_average(tables, at_case, configs, ax_v, ax_d)
        else:
            _draw_configs(tables, at_case, configs, ax_v, ax_d)
        ax_v.set_ylabel(f"{case}\n|v| (mass-flux velocity, cells / step)")
        ax_d.set_ylabel("density ψ")
        for ax in (ax_v, ax_d):
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("y across the gap (0: F2 wall, 1: F1 wall)")
    axes[0, 0].set_title(
        "velocity magnitude |v| (realised mass flux / density)", fontsize="medium"
    )
    axes[0, 1].set_title("density", fontsize="medium")
    axes[0, 0].legend(fontsize="x-small", loc="best")
    n_rep = int(runs.groupby([*configs, "wall_ratio"]).size().min()) if len(runs) else 0
    what = (
        f"mean of {len(groups)} configurations, {n_rep} replicates each; shaded: ± 1 s.e. "
        "(dark) and ± 1 s.d. (light) over configurations"
        if average
        else f"mean over {n_rep} replicates; shaded ± 1 s.e."
    )
    fig.suptitle(f"{title or sweep}\n({what})", fontsize="medium")
    return canvas.save(fig, path)


def _draw_configs(tables, at_case, configs, ax_v, ax_d) -> None:
    groups = at_case.groupby(configs, sort=True) if configs else [((), at_case)]
    for k, (values, rows) in enumerate(groups):
        values = values if isinstance(values, tuple) else (values,)
        label = _label(dict(zip(configs, values, strict=True))) or f"{rows['model'].iloc[0]} model"
        data = _replicate_profiles(tables, rows)
        if data is None:  # every run diverged: say so in the legend
            ax_v.plot([], [], color=f"C{k}", ls=":", label=f"{label}: diverged")
            continue
        y, speed, density = data
        _band(ax_v, y, speed, f"C{k}", label)
        _band(ax_d, y, density, f"C{k}", label)


def _draw_average(tables, at_case, configs, ax_v, ax_d) -> None:
    """Mean over configurations of each configuration's mean profile; shaded dark: s.e. over
    configurations, light: their spread (± 1 standard deviation)."""
    means_v, means_d = [], []
    for _, rows in at_case.groupby(configs, sort=True):
        data = _replicate_profiles(tables, rows)
        if data is not None:
            y, speed, density = data
            means_v.append(speed.mean(axis=0))
            means_d.append(density.mean(axis=0))
    if not means_v:
        return
    v, d = np.array(means_v), np.array(means_d)
    label = f"average of {len(v)} configurations"
    _band(ax_v, y, v, "C0", label, spread=v.std(axis=0, ddof=1))
    _band(ax_d, y, d, "C0", label, spread=d.std(axis=0, ddof=1))


def _subset(tables: Tables, mask) -> Tables:
    """The tables restricted to the runs of ``mask`` (a boolean Series over ``tables.runs``)."""
    runs = tables.runs[mask]
    keys = set(zip(runs["sweep"], runs["run_id"], strict=True))

    def keep(frame):
        return frame[[k in keys for k in zip(frame["sweep"], frame["run_id"], strict=True)]]

    return Tables(runs, keep(tables.profiles), keep(tables.snapshots), tables.reference)


# -- claim 7 and beyond the paper -----------------------------------------------------------------
def phase_figure(runs, x: str, y: str, path: Path, title: str) -> Path:
    """Share of replicates with a band, band width (rows) and distance of the band from
    mid-gap over an (x, y) grid."""
    grid = measures.phase_grid(runs, x, y)
    xs, ys = np.sort(grid[x].unique()), np.sort(grid[y].unique())
    maps = {
        name: np.full((ys.size, xs.size), np.nan)
        for name in ("band_share", "width_rows", "center_dev")
    }
    diverged = np.zeros((ys.size, xs.size), dtype=bool)
    for _, row in grid.iterrows():
        i, j = np.searchsorted(ys, row[y]), np.searchsorted(xs, row[x])
        diverged[i, j] = row["diverged_share"] >= 0.5
        for name, values in maps.items():
            values[i, j] = row[name]
    panels = (
        (
            "band_share",
            "RdYlGn",
            (0, 1),
            "{:.0%}",
            "share of replicates with a band",
            f"band: erf R² ≥ {bands.BAND_MIN_R2}, 10-90 width ≤ {bands.BAND_MAX_WIDTH} gap",
        ),
        (
            "width_rows",
            "viridis",
            (None, None),
            "{:.1f}",
            "10-90 % width (rows)",
            "band width, where a band forms",
        ),
        ("center_dev", "magma_r", (0, 0.3), "{:.2f}", "|y_c - 0.5|", "band centre off mid-gap"),
    )
    fig = canvas.figure(15.0, 4.6)
    for ax, (name, cmap, (lo, hi), fmt, label, heading) in zip(
        fig.subplots(1, 3), panels, strict=True
    ):
        values = maps[name]
        image = ax.imshow(values, origin="lower", cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
        fig.colorbar(image, ax=ax, label=label, shrink=0.9)
        for i in range(ys.size):
            for j in range(xs.size):
                text = "-" if not np.isfinite(values[i, j]) else fmt.format(values[i, j])
                text = "div." if diverged[i, j] else text
                shade = image.cmap(image.norm(values[i, j])) if np.isfinite(values[i, j]) else "w"
                dark = np.isfinite(values[i, j]) and np.dot(shade[:3], (0.3, 0.6, 0.1)) < 0.45
                ax.text(
                    j,
                    i,
                    text,
                    ha="center",
                    va="center",
                    fontsize="x-small",
                    color="white" if dark else "black",
                )
        ax.set_xticks(range(xs.size), [f"{v:g}" for v in xs])
        ax.set_yticks(range(ys.size), [f"{v:g}" for v in ys])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(heading, fontsize="medium")
    fig.suptitle(title, fontsize="medium")
    return canvas.save(fig, path)


def width_figure(laws: Sequence[measures.PowerLaw], path: Path) -> Path:
    """Band width against k_f, sigma and ny on log-log axes, with the fitted power laws."""
    fig = canvas.figure(4.0 * len(laws), 3.8)
    axes = np.atleast_1d(fig.subplots(1, len(laws)))
    for ax, law in zip(axes, laws, strict=True):
        ax.errorbar(law.xs, law.widths, yerr=law.errors, fmt="o", capsize=3, label="measured")
        if len(law.excluded[0]):
            ax.plot(
                *law.excluded,
                "o",
                mfc="none",
                color="C0",
                label=f"w < {measures.MIN_LAW_WIDTH_ROWS:g} row, not fitted",
            )
        grid = np.geomspace(law.xs.min(), law.xs.max(), 50)
        ax.plot(
            grid,
            law.prefactor * grid**law.exponent,
            "--",
            label=f"∝ {law.parameter}^{law.exponent:.2f}±{law.exponent_err:.1g}",
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ticks = np.concatenate([law.xs, law.excluded[0]])
        ax.set_xticks(ticks, [f"{x:g}" for x in ticks], rotation=45)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0, 7.0)))
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(law.parameter)
        ax.set_ylabel("erf band width w (rows)")
        ax.set_title(f"R² = {law.r2:.3f}, χ²/dof = {law.chi2_dof:.1f}", fontsize="medium")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize="small")
    fig.suptitle(
        "complete model, F1 = F2: band width against one parameter at a time", fontsize="medium"
    )
    return canvas.save(fig, path)


def erf_figure(tables: Tables, path: Path) -> Path:
    """Velocity profiles rescaled by their erf fits, against the erf (and residuals)."""
    from scipy.special import erf

    runs = tables.runs
    mask = at_paper_values(runs, tables.reference) & reading_mask(runs, "complete")
    rows = runs[mask & np.isclose(runs["wall_ratio"], 1.0) & (runs["status"] == "ok")]
    prof = tables.profiles.merge(
        rows[["sweep", "run_id", "band_center", "band_width", "erf_offset", "erf_amplitude"]],
        on=["sweep", "run_id"],
    )
    s = (prof["y"] - prof["band_center"]) / prof["band_width"]
    v = mass_velocity(prof["flux"].to_numpy(), prof["density"].to_numpy())
    u = (v - prof["erf_offset"]) / prof["erf_amplitude"]
    fig = canvas.figure(9.0, 3.8)
    ax, ax_r = fig.subplots(1, 2)
    ax.plot(s, u, ".", ms=3, alpha=0.5, label=f"{len(rows)} runs")
    grid = np.linspace(s.min(), s.max(), 200)
    ax.plot(grid, erf(grid), "k-", lw=1, label="erf")
    ax.set_xlabel("(y - y_c) / w")
    ax.set_ylabel("(v - a) / b")
    ax.set_title("profiles rescaled by their erf fits", fontsize="medium")
    ax.legend(fontsize="small")
    ax_r.plot(s, u - erf(s), ".", ms=3, alpha=0.5)
    ax_r.axhline(0, color="k", lw=1)
    ax_r.set_xlabel("(y - y_c) / w")
    ax_r.set_ylabel("residual")
    ax_r.set_title("residual from the erf", fontsize="medium")
    for a in (ax, ax_r):
        a.grid(alpha=0.3)
    fig.suptitle("complete model, F1 = F2, paper's values", fontsize="medium")
    return canvas.save(fig, path)


# -- square against cubic lattice -----------------------------------------------------------------
def lattice_figure(tables: Tables, sweep: str, path: Path) -> Path:
    """Band centre and width against F2/F1 on both lattices (mean ± s.e. over replicates), and
    the velocity profiles of both at each F2/F1."""
    rows = measures.lattice_comparison(
        Tables(
            tables.runs[tables.runs["sweep"] == sweep],
            tables.profiles,
            tables.snapshots,
            tables.reference,
        )
    )
    runs = tables.runs[(tables.runs["sweep"] == sweep) & (tables.runs["status"] == "ok")]
    ratios = [r["wall_ratio"] for r in rows]
    fig = canvas.figure(12.0, 4.2)
    ax_c, ax_w, ax_v = fig.subplots(1, 3)
    styles = {"square": ("C1", "o", "-"), "cubic": ("C0", "s", "--")}
    for lattice, (color, marker, ls) in styles.items():
        label = f"{lattice} ({rows[0][lattice]['shape']})" if rows else lattice
        for ax, metric in ((ax_c, "band_center"), (ax_w, "band_width")):
            mean = [r[lattice][metric][0] for r in rows]
            sem = [np.nan_to_num(r[lattice][metric][1]) for r in rows]
            ax.errorbar(ratios, mean, yerr=sem, color=color, marker=marker, ls=ls,
                        capsize=3, label=label)  # fmt: skip
        for k, ratio in enumerate(ratios):
            at = runs[(runs["lattice"] == lattice) & np.isclose(runs["wall_ratio"], ratio)]
            data = _replicate_profiles(tables, at)
            if data is not None:
                y, _, _ = data
                prof = tables.profiles.merge(at[["sweep", "run_id"]], on=["sweep", "run_id"])
                v = mass_velocity(prof["flux"].to_numpy(), prof["density"].to_numpy())
                v = v.reshape(-1, y.size).mean(axis=0)
                ax_v.plot(v, y, color=color, ls=ls, alpha=0.4 + 0.6 * (k + 1) / len(ratios),
                          label=label if k == len(ratios) - 1 else None)  # fmt: skip
    line = np.linspace(0, 1, 50)
    ax_c.plot(line, line / (1 + line), color="0.6", lw=0.8, label="y = F2/(F1 + F2)")
    ax_c.set_ylabel("band centre (0: F2 wall, 1: F1 wall)")
    ax_w.set_ylabel("erf band width (fraction of the gap)")
    for ax in (ax_c, ax_w):
        ax.set_xlabel("F2 / F1")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    ax_v.axvline(0, color="0.6", lw=0.8)
    ax_v.set_xlabel("mass-flux velocity vx (cells / step)")
    ax_v.set_ylabel("y across the gap")
    ax_v.set_title(f"profiles at F2/F1 = {', '.join(f'{r:g}' for r in ratios)}", fontsize="small")
    ax_v.legend(fontsize="small")
    ax_v.grid(alpha=0.3)
    fig.suptitle(f"{sweep}: the band on the square and the cubic lattice", fontsize="medium")
    return canvas.save(fig, path)


# -- everything -----------------------------------------------------------------------------------
def draw_all(tables: Tables, out: Path, progress=None) -> list[Path]:
    """Every figure the tables allow, into ``out``; returns the files written."""
    out = Path(out)
    paths = []
    note = progress or (lambda _path: None)
    runs = tables.runs

    searched = (search.SWEEP_NAME, search.SIMPLE_SWEEP_NAME)
    for sweep, rows in runs.groupby("sweep", sort=True):
        sweep = cast(str, sweep)  # the sweep column holds names
        if sweep in searched:  # a design, not configurations to draw: the map below
            continue
        if {"square", "cubic"} <= set(rows["lattice"]):
            paths.append(lattice_figure(tables, sweep, out / f"{sweep}-lattices.png"))
            note(paths[-1])
        cases = sum(np.isclose(rows["wall_ratio"], r).any() for r in WALL_CASES.values())
        configs = _config_columns(rows)
        n_configs = len(rows.groupby(configs)) if configs else 1
        # the paper's layout; or, for one wall case, a comparison of a few configurations
        if cases >= 2 or (cases == 1 and 1 < n_configs <= MAX_CONFIGURATIONS):
            models = ", ".join(sorted(set(rows["model"])))
            nx, ny = (sorted(set(rows[c])) for c in ("nx", "ny"))
            lattice = f"{nx[0]} x {ny[0]}" if len(nx) == len(ny) == 1 else "lattices vary"
            title = f"{sweep} ({models}; {lattice})"
            paths.append(profile_figure(tables, sweep, out / f"{sweep}-profiles.png", title))
            note(paths[-1])
        snaps = tables.snapshots[tables.snapshots["sweep"] == sweep]
        shot = runs["run_id"].isin(set(snaps["run_id"])) & (runs["sweep"] == sweep)
        shot &= runs["status"] == "ok"
        # one Figure 1 per reading and lattice, named by the model (and what else differs)
        groups = runs[shot].groupby(list(SNAPSHOT_GROUP), sort=True)
        for values, rows in groups:
            # the reading and lattice columns hold names
            group = cast(dict[str, str], dict(zip(SNAPSHOT_GROUP, values, strict=True)))
            suffix = "".join(
                f"-{group[c]}"
                for c in SNAPSHOT_GROUP[1:]
                if groups.ngroups > 1
                if rows[c].iloc[0] != SNAPSHOT_DEFAULTS[c]
            )
            sub = _subset(tables, runs["sweep"].eq(sweep) & runs["run_id"].isin(rows["run_id"]))
            name = f"{sweep}-{group['model']}{suffix}.png"
            paths.append(snapshot_figure(sub, sweep, group["model"], out / name))
            note(paths[-1])
    for sweep, x, y, rows in measures.phase_sweeps(tables):
        reading = reading_of(rows.iloc[0])
        title = f"{sweep}: {reading}, F1 = F2 ({rows['replicate'].nunique()} replicates)"
        paths.append(phase_figure(rows, x, y, out / f"{sweep}.png", title))
        note(paths[-1])
    for sweep, spec in sorted(tables.adaptive.items()):
        rows = runs[runs["sweep"] == sweep]
        if len(rows):
            paths.append(map_figure(rows, spec, out / f"{sweep}-adaptive.png", sweep))
            note(paths[-1])
    laws = measures.width_laws(tables)
    if laws:
        paths.append(width_figure(laws, out / "width-laws.png"))
        note(paths[-1])
    if (at_paper_values(runs, tables.reference) & reading_mask(runs, "complete")).any():
        paths.append(erf_figure(tables, out / "erf-shape.png"))
        note(paths[-1])
    limited = limiter_figure(tables, out / "width-limiters.png")
    if limited is not None:
        paths.append(limited)
        note(limited)
    mapped = search.map_figure(tables, out / "claims-map.png")
    if mapped is not None:
        paths.append(mapped)
        note(mapped)

    paths += draw_split(tables, out, note)
    return paths

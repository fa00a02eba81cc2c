"""Summaries of a sweep: metrics averaged over replicates per grid point, and band plots."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bandsweep.measures import display
from bandsweep.sweep.adaptive import spec_of
from bandsweep.sweep.adaptive_plots import write_maps
from bandsweep.sweep.definition import RATIO_SEPARATOR, swept_parameters
from bandsweep.sweep.parts import replacing
from bandsweep.sweep.schema import STATUS_DIVERGED, STATUS_FAILED, STATUS_OK
from bandsweep.sweep.store import load

#: Metrics shown by ``bandsweep summarize``, in this order, when the runs table has them.
SUMMARY_METRICS = (
    "band_center",
    "band_width",
    "width_10_90",
    "zero_crossing",
    "stagnant_fraction",
    "density_spread",
    "agglomerated_fraction",
)
#: Metrics whose replicates' scatter is shown beside their mean stated error (``<m>_err``).
SCATTER_METRICS = ("band_center", "band_width", "width_10_90")
#: The scatter and the stated error disagree when one is more than this times the other.
DISAGREE = 2.0
#: (metric, axis label) of the panels of each plot.
PLOT_PANELS = (("band_center", "band centre $y_c$"), ("band_width", "band width $w$"))
#: Beyond this many lines a plot would be unreadable: the extra groups are left out.
MAX_LINES = 10


def independent_parameters(table, by: Sequence[str]) -> list[str]:
    """``by`` without the parameters tied one-to-one to an earlier one (a ``[[zip]]`` of
    sigma and sigma_psi): a plot against each of them would be the same plot."""
    kept: list[str] = []
    for q in by:
        if not any(_tied(table, p, q) for p in kept):
            kept.append(q)
    return kept


def _tied(table, p: str, q: str) -> bool:
    pairs = table[[p, q]].drop_duplicates()
    return pairs[p].nunique() == len(pairs) == pairs[q].nunique()


def _sem(values) -> float:
    values = values.dropna()
    return float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else math.nan


def summary_table(runs, by: Sequence[str] | None = None):
    """Mean and standard error over replicates of each metric, per grid point.

    Parameters
    ----------
    runs : pandas.DataFrame
        A runs table (:func:`bandsweep.sweep.store.load`).
    by : sequence of str, optional
        Grouping columns (default :func:`swept_parameters`).

    Returns
    -------
    pandas.DataFrame
        One row per group: ``n_runs``, ``n_ok``, ``n_diverged``, ``n_failed`` and, for each
        metric of :data:`SUMMARY_METRICS` present, ``<metric>_mean`` and ``<metric>_sem``
        over the ok runs that measured it (standard error ``std / sqrt(n)``; NaN with one
        value), ``<metric>_n`` the number of those runs and ``<metric>_note`` what the other
        ok runs' values are (``at bottom wall``, ``no band``, ``no fit``; ``""`` if none).
        A band at a wall (the ``band_at_wall`` flag, or in older tables a centre pinned to
        the fit's bound), a fit on the width's upper bound (no band), a width below a row
        and a failed fit are not measurements: they are left out of the means and named in
        the note. For each of :data:`SCATTER_METRICS` with a ``<metric>_err`` column,
        ``<metric>_scatter`` is the replicates' standard deviation (ddof 1; NaN with one)
        and ``<metric>_stated`` the root mean square of their stated errors: what one run
        says its error is, against what the replicates show it to be.
    """
    import pandas as pd

    by = list(swept_parameters(runs) if by is None else by)
    runs = runs.assign(_all="all") if not by else runs
    keys = by or ["_all"]
    status = runs["status"].astype(str)
    counts = runs.assign(
        n_ok=status == STATUS_OK,
        n_diverged=status == STATUS_DIVERGED,
        n_failed=status == STATUS_FAILED,
    ).groupby(keys, observed=True, sort=True)
    table = pd.DataFrame({"n_runs": counts.size()})
    for column in ("n_ok", "n_diverged", "n_failed"):
        table[column] = counts[column].sum().astype(int)
    ok_runs = runs[status == STATUS_OK]
    states = display.run_states(ok_runs)
    for metric in (m for m in SUMMARY_METRICS if m in runs):
        labels = [
            display.reading(metric, value, state)
            for value, state in zip(ok_runs[metric], states, strict=True)
        ]
        measured = ok_runs.assign(
            _value=pd.to_numeric(ok_runs[metric], errors="coerce").where(
                [not label for label in labels]
            ),
            _label=labels,
        ).groupby(keys, observed=True, sort=True)
        table[f"{metric}_mean"] = measured["_value"].mean()
        table[f"{metric}_sem"] = measured["_value"].agg(_sem)
        table[f"{metric}_n"] = measured["_value"].count()
        table[f"{metric}_note"] = measured["_label"].agg(display.note)
        if metric in SCATTER_METRICS and f"{metric}_err" in ok_runs:
            table[f"{metric}_scatter"] = measured["_value"].std(ddof=1)
            err = pd.to_numeric(ok_runs[f"{metric}_err"], errors="coerce")
            stated = ok_runs.assign(
                _err2=err.where(err.notna() & measured.obj["_value"].notna()) ** 2
            )
            table[f"{metric}_stated"] = (
                stated.groupby(keys, observed=True, sort=True)["_err2"].mean() ** 0.5
            )
    for metric in (m for m in SUMMARY_METRICS if f"{m}_n" in table):
        table[f"{metric}_n"] = table[f"{metric}_n"].fillna(0).astype(int)
        table[f"{metric}_note"] = table[f"{metric}_note"].fillna("")
    return table.reset_index(drop=not by).drop(columns="_all", errors="ignore")


def format_table(table, by: Sequence[str]) -> str:
    """The summary as text, one line per grid point: the swept parameters, each to one number
    of decimals per column, and ``mean ± sem`` per metric to the metric's fixed decimals
    (:data:`bandsweep.measures.display.DECIMALS`). A metric no ok run measured shows what its
    values are (``at bottom wall``, ``no band``, ``no fit``, ``—``); ``[k/n]`` marks a mean over k
    of the n ok runs, explained under the table."""
    import pandas as pd

    shown = pd.DataFrame({name: display.parameter_texts(list(table[name])) for name in by})
    shown["runs (ok/all)"] = [f"{ok}/{n}" for ok, n in zip(table.n_ok, table.n_runs, strict=True)]
    partial = False
    for metric in (m for m in SUMMARY_METRICS if f"{m}_mean" in table):
        cells = []
        for row in table.itertuples(index=False):
            cell, some = _cell(row._asdict(), metric)
            cells.append(cell)
            partial |= some
        shown[metric] = cells
    text = shown.to_string(index=False)
    if partial:
        text += (
            "\n[k/n]: mean over the k of the n ok runs that measured it; in the others the band "
            "is at a wall, there is no band, the width is below a row, or the value undefined"
        )
    return text + _scatter_section(table, by)


def _chance_range(n: int) -> tuple[float, float]:
    """The 95 percent range of sd / sigma for ``n`` replicates with errors sigma (the sample
    standard deviation of ``n`` normal values: sqrt(chi2(n - 1) / (n - 1))): with three
    replicates a scatter a fifth of the stated error is chance, one twice it is not."""
    from scipy.stats import chi2

    if n < 2:
        return 0.0, math.inf
    dof = n - 1
    return math.sqrt(chi2.ppf(0.025, dof) / dof), math.sqrt(chi2.ppf(0.975, dof) / dof)


def _scatter_section(table, by: Sequence[str]) -> str:
    """The replicates' scatter beside the runs' mean stated error, per grid point, and the
    points where they disagree by more than :data:`DISAGREE` times and by more than chance
    allows for the number of replicates (:func:`_chance_range`; an error bar is a claim: the
    replicates check it)."""
    import pandas as pd

    metrics = [m for m in SCATTER_METRICS if f"{m}_scatter" in table]
    if not metrics or not table[[f"{m}_scatter" for m in metrics]].notna().any(axis=None):
        return ""
    shown = pd.DataFrame({name: display.parameter_texts(list(table[name])) for name in by})
    flagged = []
    for metric in metrics:
        places = display.decimals(metric) + 1
        cells = []
        for k, (sd, err) in enumerate(
            zip(table[f"{metric}_scatter"], table[f"{metric}_stated"], strict=True)
        ):
            if not math.isfinite(sd):
                cells.append(display.MISSING)
                continue
            if not math.isfinite(err):  # the runs withhold it (the widths): the scatter is all
                cells.append(f"{sd:.{places}f} | {display.MISSING}")
                continue
            ratio = sd / err if err > 0 else math.inf
            low, high = _chance_range(int(table[f"{metric}_n"].iloc[k]))
            far = ratio > DISAGREE or ratio < 1 / DISAGREE
            mark = " !" if far and not low <= ratio <= high else ""
            if mark:
                flagged.append((k, metric, ratio))
            cells.append(f"{sd:.{places}f} | {err:.{places}f}{mark}")
        shown[metric] = cells
    text = "\n\nreplicates' scatter (sd) | runs' stated error (rms), per grid point:\n"
    text += shown.to_string(index=False)
    if flagged:
        text += (
            f"\n!: the scatter and the stated error differ by more than {DISAGREE:g}x, and by "
            f"more than the replicates' number allows by chance (95%), at {len(flagged)} of "
            f"{len(table) * len(metrics)} places: there the stated errors miss a slower "
            "variation, or the runs have not converged; quote the scatter"
        )
    return text


def _cell(row: dict, metric: str) -> tuple[str, bool]:
    """(the text of one metric of one grid point, whether it is a mean over some runs only)."""
    n, n_ok = row[f"{metric}_n"], row["n_ok"]
    if n_ok == 0:
        return display.MISSING, False
    if n == 0:
        return row[f"{metric}_note"] or display.MISSING, False
    text = display.plus_minus(
        row[f"{metric}_mean"], row[f"{metric}_sem"], display.decimals(metric)
    )
    return (f"{text} [{n}/{n_ok}]", True) if n < n_ok else (text, False)


def _lines(table: Any, x: str, by: Sequence[str]) -> list[tuple[str, Any]]:
    """(label, rows) of each line of a plot against ``x``: one per combination of the other
    swept parameters that vary at a fixed ``x`` (those fixed by ``x`` add no line)."""
    others = [q for q in by if q != x and table.groupby(x, observed=True)[q].nunique().max() > 1]
    if not others:
        return [("", table)]
    lines = []
    for values, rows in table.groupby(others, observed=True, sort=True):
        values = values if isinstance(values, tuple) else (values,)
        label = ", ".join(f"{q}={v}" for q, v in zip(others, values, strict=True))
        lines.append((label, rows))
    return lines[:MAX_LINES]


def plot_against(table, x: str, by: Sequence[str], path: Path) -> Path:
    """Band centre and width (error bars: standard error) against one swept parameter."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.6), layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot: no global backend state, safe in any process
    numeric = table[x].dtype.kind in "iuf"
    categories = list(dict.fromkeys(table[x].astype(str)))
    for k, (metric, label) in enumerate(PLOT_PANELS):
        ax = fig.add_subplot(1, len(PLOT_PANELS), k + 1)
        for line_label, rows in _lines(table, x, by):
            rows = rows.sort_values(x)
            xs = rows[x] if numeric else [categories.index(str(v)) for v in rows[x]]
            if f"{metric}_mean" in rows:
                yerr = rows[f"{metric}_sem"].fillna(0.0)
                line = ax.errorbar(xs, rows[f"{metric}_mean"], yerr=yerr, marker="o",
                                   capsize=3, label=line_label or None)  # fmt: skip
                if metric == "band_center":
                    _mark_walls(ax, list(xs), rows, line.lines[0].get_color())
        if not numeric:
            ax.set_xticks(range(len(categories)), categories)
        ax.set_xlabel(_axis_label(x))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0] and k == 0:
            ax.legend(fontsize="small")
    fig.suptitle(f"shear band against {_axis_label(x)}  (mean ± standard error over replicates)")
    with replacing(path) as tmp:  # a full disk leaves no truncated PNG
        fig.savefig(tmp, dpi=120, format="png")
    return path


#: Where a band at a wall is drawn in the centre panel: (y, marker) of each wall.
WALL_MARKS = {"at bottom wall": (0.0, "v"), "at top wall": (1.0, "^")}


def _mark_walls(ax, xs: list, rows, color) -> None:
    """Grid points where every ok run has the band at one wall: an open triangle on that
    wall (they have no centre to plot, and leaving them out would hide them)."""
    notes = list(rows["band_center_note"]) if "band_center_note" in rows else []
    counts = list(rows["band_center_n"]) if "band_center_n" in rows else []
    for note, (y, marker) in WALL_MARKS.items():
        at = [x for x, n, text in zip(xs, counts, notes, strict=True) if n == 0 and text == note]
        if at:
            label = f"band {note}"
            seen = ax.get_legend_handles_labels()[1]
            ax.plot(at, [y] * len(at), linestyle="none", marker=marker, markersize=8,
                    markerfacecolor="none", color=color,
                    label=None if label in seen else label)  # fmt: skip


def summarize(path: str | Path, out: str | Path | None = None):
    """Summary table of a sweep directory, and one PNG per swept parameter.

    Parameters
    ----------
    path
        A sweep directory.
    out
        Directory of the plots (default ``<path>/plots``); created if needed.

    Returns
    -------
    text : str
        The formatted summary table.
    table : pandas.DataFrame
        :func:`summary_table` of the runs.
    plots : list of Path
        The PNG files written, ``band_vs_<parameter>.png`` for each swept parameter (one of
        a set of parameters that vary in lock-step); for an adaptive sweep its map,
        ``adaptive_<target>.png`` (:mod:`bandsweep.sweep.adaptive_plots`).
    """
    text, table, by = summary(path)
    out = Path(path) / "plots" if out is None else Path(out)
    spec = spec_of(path)
    if spec is not None:  # an adaptive sweep: its map, not one plot per sampled value
        return text, table, write_maps(path, spec, out)
    return text, table, write_plots(table, by, out)


def summary(path: str | Path):
    """(the formatted table, :func:`summary_table`, the swept parameters) of a sweep
    directory, without its plots."""
    runs = load(path, failed=True)  # the runs still without a result count as failed
    by = swept_parameters(runs)
    table = summary_table(runs, by)
    return format_table(table, by), table, by


def write_plots(table, by: Sequence[str], out: Path) -> list[Path]:
    """One PNG per independent swept parameter in ``out`` (made if needed); none when
    nothing is swept or there are no runs."""
    if not by or not len(table):
        return []
    out.mkdir(parents=True, exist_ok=True)
    axes = independent_parameters(table, by)
    return [plot_against(table, x, by, out / f"band_vs_{x}.png") for x in axes]


def _axis_label(x: str) -> str:
    return x.replace(RATIO_SEPARATOR, " / ")

"""Measures of the runs in sweep tables: means with standard errors, phase grids (by the band
criterion, :func:`bandsweep.measures.bands.has_band`), row organisation, power-law width fits and
lattice comparison.

Every band measure is a column of the runs table, measured by the run
(``bandsweep.measures.metrics.run_metrics``) and, for tables of older versions, again from the
stored profiles through the same functions (``tables.refresh_band_metrics``): nothing here measures
a profile again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from bandsweep.engine.params import PRESET_DEFAULTS
from bandsweep.measures.bands import BAND_MIN_R2, has_band
from bandsweep.paper.tables import Tables, at_paper_values, reading_mask

if TYPE_CHECKING:
    import pandas as pd

#: Square against cubic: the band centres agree when they differ by less than this many
#: combined standard errors (replicate scatter), or by less than half a row.
SAME_CENTRE_SE = 2.0


def mean_sem(values, errors=None) -> tuple[float, float, int]:
    """Mean of the finite ``values``, its standard error and their count.

    The standard error is the replicates' scatter over ``sqrt(n)``; with the runs' own stated
    ``errors`` (their ``*_err`` column) it is at least ``sqrt(sum err^2) / n``, the error of a
    mean of ``n`` independent runs: two or three replicates can agree by chance far better than
    their errors allow, and a claim judged "within two standard errors" should not then be
    judged on that chance.
    """
    values = np.asarray(values, dtype=float)
    keep = np.isfinite(values)
    n = int(keep.sum())
    if n == 0:
        return math.nan, math.nan, 0
    sem = float(values[keep].std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    if errors is not None:
        err = np.asarray(errors, dtype=float)[keep]
        if np.all(np.isfinite(err)):
            stated = float(np.sqrt(np.sum(err**2)) / n)
            sem = stated if not math.isfinite(sem) else max(sem, stated)
    return float(values[keep].mean()), sem, n


def measure_sem(rows, name: str) -> tuple[float, float, int]:
    """:func:`mean_sem` of column ``name`` of ``rows``, with the runs' stated errors (its
    ``<name>_err`` column, where the table has one) as the floor of the standard error: a
    claim is never judged on a tolerance narrower than its runs' own errors allow. Where any
    run withholds its error (NaN), the replicates' scatter alone is used."""
    errors = rows.get(f"{name}_err")
    return mean_sem(rows[name], errors)


def fmt(mean: float, sem: float, n: int, digits: int = 3) -> str:
    if not math.isfinite(mean):
        return "n/a"
    if abs(mean) < 0.5 * 10.0**-digits:  # no "-0.000"
        mean = 0.0
    text = f"{mean:.{digits}f}"
    return (text if not math.isfinite(sem) else f"{text} ± {sem:.{digits}f}") + f" (n={n})"


def sweep_files(rows) -> list[str]:
    return sorted({f for f in rows["sweep_file"] if f} or set(rows["sweep"]))


def half_row(rows) -> float:
    return 0.5 / (float(rows["ny"].iloc[0]) - 1.0)


def at_wall_ratio(rows, ratio: float):
    return rows[np.isclose(rows["wall_ratio"].to_numpy(dtype=float), ratio)]


def phase_grid(runs, x: str, y: str):
    """Per point of an (x, y) grid: runs, share with a band, and over the runs with a band the
    mean band width (``width_10_90``, rows) and mean |band_center - 0.5|; the share of
    diverged runs."""
    frame = runs.assign(
        diverged=runs["status"] == "diverged",
        band=has_band(runs),
        width_rows=runs["width_10_90_cells"],
        center_dev=(runs["band_center"] - 0.5).abs(),
    )
    grouped = frame.groupby([x, y], sort=True)
    table = grouped.agg(
        n=("band", "size"), band_share=("band", "mean"), diverged_share=("diverged", "mean")
    )
    banded = frame[frame["band"]].groupby([x, y])
    table["width_rows"] = banded["width_rows"].mean()
    table["center_dev"] = banded["center_dev"].mean()
    return table.reset_index()


#: The pairs of swept parameters that make phase diagrams, when a sweep crosses them.
PHASE_AXES = (("c1", "c2"), ("k_f", "sigma"))


def phase_sweeps(tables: Tables) -> list[tuple[str, str, str, pd.DataFrame]]:
    """(sweep name, x, y, runs) of the sweeps that cross a pair of :data:`PHASE_AXES` over at
    least 3 x 3 values at F1 = F2, every other parameter but sigma_psi fixed. An adaptive
    sweep is not a grid: its map is drawn apart (:mod:`bandsweep.sweep.adaptive_plots`)."""
    found = []
    others = (
        "model", "penalty", "transport", "static_friction", "epsilon", "c1", "c2", "k_f",
        "sigma", "F0", "ny", "nx", "nz", "lattice", "steps",
    )  # fmt: skip
    for name, rows in tables.runs.groupby("sweep", sort=True):
        name = cast(str, name)  # the sweep column holds names
        if name.startswith("search-claims") or name in tables.adaptive:  # not 2-D grids
            continue
        rows = rows[np.isclose(rows["wall_ratio"], 1.0)]
        for x, y in PHASE_AXES:
            fixed = all(rows[c].nunique() == 1 for c in others if c not in (x, y))
            if fixed and rows[x].nunique() >= 3 and rows[y].nunique() >= 3:
                found.append((name, x, y, rows))
    return found


def organisation(snapshots, runs):
    """Per run and snapshot step: ``plus_share`` (interior rows whose mean vx > 0) and
    ``row_order`` (share of moving interior cells whose vx has the sign of their row's mean;
    NaN when no interior cell moves)."""
    import pandas as pd

    rows = []
    for (sweep, rid, step), g in snapshots.groupby(["sweep", "run_id", "step"], sort=True):
        ny, nx = int(g["i"].max()) + 1, int(g["j"].max()) + 1
        vx = g["vx"].to_numpy().reshape(ny, nx)[1:-1]
        mean = vx.mean(axis=1)
        moving = vx != 0
        agree = (np.sign(vx) == np.sign(mean)[:, None]) & moving
        order = agree.sum() / moving.sum() if moving.any() else math.nan
        rows.append((sweep, rid, int(step), float(np.mean(mean > 0)), float(order)))
    frame = pd.DataFrame(rows, columns=["sweep", "run_id", "step", "plus_share", "row_order"])
    keys = ["sweep", "run_id", "model", "penalty", "transport", "wall_ratio", "steps"]
    return frame.merge(runs[keys], on=["sweep", "run_id"], how="left")


def width_in_cells(runs) -> dict[int, tuple[float, float, int]]:
    """10-90 width in cells (mean, s.e., n over ok runs) per gap height ny, F1 = F2."""
    rows = at_wall_ratio(runs, 1.0)
    return {
        int(ny): measure_sem(group, "width_10_90_cells")
        for ny, group in rows.groupby("ny", sort=True)
    }


# -- beyond the paper: band shape and width laws -------------------------------------------------
#: Width laws leave out bands narrower than one row: there the erf width measures how the
#: step falls between two rows, not the band.
MIN_LAW_WIDTH_ROWS = 1.0


@dataclass
class PowerLaw:
    parameter: str
    exponent: float
    exponent_err: float
    prefactor: float
    r2: float
    chi2_dof: float
    n_points: int
    xs: np.ndarray
    widths: np.ndarray
    errors: np.ndarray
    sweep: str
    #: (x, w) of the points left out of the fit (narrower than MIN_LAW_WIDTH_ROWS)
    excluded: tuple = (np.zeros(0), np.zeros(0))

    @property
    def max_deviation(self) -> float:
        """Largest |w / fit - 1| over the fitted points."""
        fit = self.prefactor * self.xs**self.exponent
        return float(np.max(np.abs(self.widths / fit - 1.0)))

    def describe(self) -> str:
        """One line: exponent, fit quality and the verdict (good: R^2 >= 0.95 in log-log and
        chi^2/dof <= 3 with the replicates' standard errors)."""
        quality = "fits well" if self.r2 >= 0.95 and self.chi2_dof <= 3 else "fits badly"
        left_out = ", ".join(f"{x:g}" for x in self.excluded[0])
        return (
            f"w ∝ {self.parameter}^({self.exponent:.2f} ± {self.exponent_err:.1g}), "
            f"R² = {self.r2:.3f} (log-log), χ²/dof = {self.chi2_dof:.1f} over {self.n_points} "
            f"points, largest deviation {self.max_deviation:.0%}: {quality}"
            + (f" (left out, w < {MIN_LAW_WIDTH_ROWS:g} row: {left_out})" if left_out else "")
        )


def fit_power_law(x, w, w_err, parameter: str = "x", sweep: str = "") -> PowerLaw:
    """Weighted least squares of log w = log A + b log x (errors: w_err / w), with
    ``np.polyfit(..., w=1/sigma, cov="unscaled")``; the exponent's error is inflated by the
    scatter when chi^2/dof > 1. Raises ValueError with fewer than three usable points."""
    x, w, w_err = (np.asarray(a, dtype=float) for a in (x, w, w_err))
    keep = np.isfinite(x) & np.isfinite(w) & (w > 0) & (x > 0)
    x, w, w_err = x[keep], w[keep], w_err[keep]
    if x.size < 3:
        raise ValueError(f"{parameter}: at least three points with a band are needed")
    lx, lw = np.log(x), np.log(w)
    sig = np.where(np.isfinite(w_err) & (w_err > 0), w_err / w, np.nanmedian(w_err / w))
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, 0.05)
    (slope, intercept), cov = np.polyfit(lx, lw, 1, w=1.0 / sig, cov="unscaled")
    resid = lw - (slope * lx + intercept)
    dof = max(x.size - 2, 1)
    chi2 = float(np.sum((resid / sig) ** 2) / dof)
    ss_tot = float(np.sum((lw - lw.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else math.nan
    err = math.sqrt(cov[0, 0] * max(chi2, 1.0))
    return PowerLaw(
        parameter, float(slope), err, float(math.exp(intercept)), r2, chi2, int(x.size),
        x, w, w_err, sweep,
    )  # fmt: skip


def width_laws(tables: Tables, failures: list[str] | None = None) -> list[PowerLaw]:
    """Band width (the erf width w, in rows: the quantity Fenistein and van Hecke fit) against
    k_f, sigma and the gap height ny, at F1 = F2 (complete model, other parameters at the
    paper's values). Each law comes from the sweep with the most values. Runs count when their
    erf fit is good (R^2 >= BAND_MIN_R2) and resolves the band (w at least half a row): the
    width is what is measured, so the band criterion's width limit does not apply. A law whose
    fit fails is left out and described in ``failures`` (when given), never raised."""
    failures = [] if failures is None else failures
    runs = tables.runs
    runs = runs[reading_mask(runs, "complete") & np.isclose(runs["wall_ratio"], 1.0)]
    good = (runs["status"] == "ok") & runs["fit_converged"].fillna(False).astype(bool)
    good &= (runs["fit_r2"] >= BAND_MIN_R2) & runs["band_resolved"].fillna(False).astype(bool)
    runs = runs[good].assign(width_rows=lambda r: r["band_width_cells"])
    defaults = tables.reference.to_dict()
    laws = []
    for parameter in ("k_f", "sigma", "ny"):
        fixed = [n for n in ("k_f", "sigma", "ny", "nx", "c1", "c2", "F0") if n != parameter]
        rows = runs
        for name in fixed:
            value = (
                defaults[name] if name not in ("c1", "c2") else PRESET_DEFAULTS["complete"][name]
            )
            rows = rows[np.isclose(rows[name].to_numpy(dtype=float), value)]
        if parameter != "ny":
            rows = rows[np.isclose(rows["steps"], defaults["steps"])]
        best = max(rows.groupby("sweep"), key=lambda kv: kv[1][parameter].nunique(), default=None)
        if best is None or best[1][parameter].nunique() < 3:
            continue
        name, rows = best
        stats = rows.groupby(parameter)["width_rows"].agg(["mean", "std", "count"])
        sem = stats["std"] / np.sqrt(stats["count"])
        wide = (stats["mean"] >= MIN_LAW_WIDTH_ROWS).to_numpy()
        try:
            law = fit_power_law(stats.index[wide], stats["mean"][wide], sem[wide], parameter, name)
        except (ValueError, np.linalg.LinAlgError) as exc:  # one failed fit is a finding
            failures.append(f"{parameter} (`{name}`): no fit ({exc})")
            continue
        law.excluded = (stats.index[~wide].to_numpy(), stats["mean"][~wide].to_numpy())
        laws.append(law)
    return laws


def erf_shape(tables: Tables) -> dict[str, float]:
    """How well an erf describes the band (complete model, F1 = F2, paper's values): mean R^2
    and RMS residual of the runs' erf fits (``fit_r2``, ``fit_rmse``), and of their tanh fits
    on the same rows for comparison (``tanh_rmse``, over the runs whose tanh fit converged;
    ``tanh_failed`` counts the others), both over the erf amplitude ``|erf_amplitude|``."""
    runs = tables.runs
    mask = at_paper_values(runs, tables.reference) & reading_mask(runs, "complete")
    mask &= (runs["status"] == "ok").to_numpy()
    rows = runs[mask & np.isclose(runs["wall_ratio"], 1.0)]
    if rows.empty:
        return {}
    amplitude = rows["erf_amplitude"].abs()
    tanh = (rows["tanh_rmse"] / amplitude).to_numpy(dtype=float)
    fitted = np.isfinite(tanh)
    return {
        "n_runs": len(rows),
        "tanh_failed": int((~fitted).sum()),
        "erf_r2": float(rows["fit_r2"].mean()),
        "erf_rms_over_amplitude": float((rows["fit_rmse"] / amplitude).mean()),
        "tanh_rms_over_amplitude": float(tanh[fitted].mean()) if fitted.any() else math.nan,
        "width_rows": float(rows["band_width_cells"].mean()),
    }


# -- square against cubic lattice -----------------------------------------------------------------
def lattice_comparison(tables: Tables) -> list[dict]:
    """Band centre, width and z drift of each lattice at each F2/F1 of the sweeps that hold
    both lattices (ok runs; other parameters as they are in the sweep), and whether the two
    centres agree (within :data:`SAME_CENTRE_SE` combined standard errors or half a row)."""
    out = []
    runs = tables.runs[tables.runs["status"] == "ok"]
    for sweep, rows in runs.groupby("sweep", sort=True):
        if rows["lattice"].nunique() < 2:
            continue
        for ratio, at_ratio in rows.groupby("wall_ratio", sort=True):
            entry: dict[str, Any] = {
                "sweep": sweep, "sweep_file": sweep_files(at_ratio), "wall_ratio": ratio,
            }  # fmt: skip
            for lattice, part in at_ratio.groupby("lattice"):
                lattice = cast(str, lattice)  # the lattice column holds names
                entry[lattice] = {
                    name: measure_sem(part, name)
                    for name in ("band_center", "band_width", "width_10_90", "vz_mean")
                }
                entry[lattice]["shape"] = (
                    f"{int(part['nx'].iloc[0])} x {int(part['ny'].iloc[0])}"
                    + (f" x {int(part['nz'].iloc[0])}" if lattice == "cubic" else "")
                )
            if {"square", "cubic"} <= entry.keys():
                (cs, es, _), (cc, ec, _) = (
                    entry["square"]["band_center"],
                    entry["cubic"]["band_center"],
                )
                combined = math.hypot(es, ec) if math.isfinite(es) and math.isfinite(ec) else 0.0
                entry["centre_difference"] = cc - cs
                entry["centres_agree"] = abs(cc - cs) <= max(
                    SAME_CENTRE_SE * combined, half_row(at_ratio)
                )
                out.append(entry)
    return out

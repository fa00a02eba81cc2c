"""Every metric of a run, declared once: its name, kind, units, names and display precision.

:data:`METRICS` is the one table a metric is written in. The runs table's schema
(:data:`bandsweep.sweep.schema.METRIC_COLUMNS`), the xarray attrs of
:func:`bandsweep.load_dataset`, the decimals the command line prints and the metric table of
docs/sweeps.md (:func:`docs_table`, which a test holds equal to the file) are read from it.
Its order is the order of the runs table's metric columns and of ``Result.metrics``, which a
test holds equal to what ``bandsweep.simulate`` returns: a new metric is a row here, at the
place its family computes it, and its code.

The families name what computes them: ``band`` (:func:`bandsweep.measures.bands.band_metrics`, on
the interior rows' mass-flux velocity, the profile of record), ``rate`` (the same on the requested
transport rate, :data:`RATE_METRICS`), ``window``
(:func:`bandsweep.measures.blocks.window_metrics`: errors and the convergence check), ``run`` and
``density`` and ``shape`` (:mod:`bandsweep.measures.metrics`), ``agglomeration``
(:mod:`bandsweep.measures.agglomeration`), ``coherence`` (:mod:`bandsweep.measures.coherence`) and
``split`` (:mod:`bandsweep.measures.split_bottom`, NaN in the Couette cell).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

#: The kinds a metric column may have, with the Arrow type the docs name for each.
KINDS = {"float": "float64", "int": "int64", "bool": "bool", "str": "string"}
#: Decimals a metric is printed to (its standard error too) unless it declares others: the band
#: metrics are positions and widths in units of the gap, three decimals resolve a row of a
#: 512-row lattice.
DEFAULT_DECIMALS = 3

UNITLESS = "1"  # a position or length as a fraction of the gap, a share, a count, a z-score
VELOCITY = "capacity / step"


@dataclass(frozen=True)
class MetricSpec:
    """One metric: its column ``name``, ``kind`` (one of :data:`KINDS`), ``units`` (``""``
    for flags and words), ``long_name``, a one-line ``description`` and the ``decimals`` it is
    printed to; ``family`` says what computes it."""

    name: str
    kind: str
    units: str
    long_name: str
    description: str
    family: str
    decimals: int = DEFAULT_DECIMALS


def _family(family: str, *rows: tuple[Any, ...]) -> tuple[MetricSpec, ...]:
    """Rows (name, kind, units, long_name, description[, decimals]) of one family."""
    return tuple(MetricSpec(n, k, u, long, d, family, *rest) for n, k, u, long, d, *rest in rows)


_BAND = _family(
    "band",
    ("band_center", "float", UNITLESS, "band centre y_c",
     "centre y_c of the erf fit v = a + b erf((y - y_c) / w) to the profile: 0 at the bottom "
     "wall, 1 at the top"),
    ("band_width", "float", UNITLESS, "band width w", "width w of the erf fit to the profile"),
    ("erf_offset", "float", VELOCITY, "erf offset a", "the erf fit's offset a"),
    ("erf_amplitude", "float", VELOCITY, "erf amplitude b", "the erf fit's amplitude b"),
    ("fit_r2", "float", UNITLESS, "R^2 of the erf fit",
     "coefficient of determination of the erf fit"),
    ("fit_rmse", "float", VELOCITY, "RMS residual of the erf fit",
     "root-mean-square residual of the erf fit"),
    ("fit_converged", "bool", "", "erf fit converged", "the erf fit's optimiser converged"),
    ("band_resolved", "bool", "", "band resolved",
     "the erf width is at least half a row (else the band is a step between rows: NaN width)"),
    ("band_at_wall", "str", "", "band at a wall",
     "bottom or top when the band sits at that wall and the profile does not change sign "
     "inside (centre and width NaN), else empty"),
    ("band_near_wall", "str", "", "band near a wall",
     "bottom or top when the erf's centre is on that wall's row but the profile changes sign "
     "inside: its position is zero_crossing"),
    ("fit_on_bound", "bool", "", "fit on a bound",
     "the erf centre or width stopped on a bound: its parameters are NaN (a band at a wall, "
     "or no localised band)"),
    ("width_10_90", "float", UNITLESS, "10-90 width",
     "distance between the 10 and 90 percent points of the interior profile normalised "
     "between its extremes (the crossings nearest the transition)"),
    ("width_10_90_cells", "float", "cells", "10-90 width in cells",
     "width_10_90 in rows of the lattice"),
    ("band_width_cells", "float", "cells", "band width w in cells",
     "band_width in rows of the lattice"),
    ("center_moment", "float", UNITLESS, "shear-rate centre",
     "mean position of the shear rate dv/dy across the gap"),
    ("width_moment", "float", UNITLESS, "shear-rate width",
     "standard deviation of the position under the shear rate dv/dy"),
    ("zero_crossing", "float", UNITLESS, "zero crossing",
     "where the velocity profile changes sign (NaN: none, or several)"),
    ("zero_crossings", "int", UNITLESS, "zero crossings",
     "how many times the velocity profile changes sign"),
    ("stagnant_fraction", "float", UNITLESS, "stagnant fraction",
     "share of the interior rows at rest (mean speed below 5% of the wall speed plus the "
     "transport noise's)"),
    ("stagnant_rows_bottom", "int", "rows", "rows at rest at the bottom",
     "rows at rest contiguous from the bottom wall"),
    ("stagnant_rows_top", "int", "rows", "rows at rest at the top",
     "rows at rest contiguous from the top wall"),
    ("wall_decay_length", "float", "rows", "wall decay length",
     "for a band at a wall, rows from it to where the velocity has covered 1 - 1/e of its "
     "change across the interior"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_BY_NAME = {spec.name: spec for spec in _BAND}

#: Band metrics also reported for the requested transport rate (suffix ``_rate``) beside those
#: of the profile of record, the realised mass-flux velocity.
RATE_METRICS = (
    "band_center", "band_width", "width_10_90", "width_10_90_cells", "zero_crossing",
    "fit_r2", "band_at_wall", "stagnant_rows_bottom", "stagnant_rows_top",
)  # fmt: skip


def _rate_twin(spec: MetricSpec) -> MetricSpec:
    return replace(
        spec,
        name=f"{spec.name}_rate",
        long_name=f"{spec.long_name} (requested rate)",
        description=f"{spec.name} of the requested transport rate's profile",
        family="rate",
    )


_WINDOW = _family(
    "window",
    ("band_center_err", "float", UNITLESS, "error of y_c",
     "standard error of band_center, the time blocks' correlation counted (NaN: fewer than 4 "
     "independent band positions in the window)"),
    ("band_width_err", "float", UNITLESS, "error of w",
     "NaN: no within-run error of the erf width covers its seed scatter (1.4-4x below it, "
     "docs/model.md); quote the replicates' scatter (older tables hold the within-run error "
     "here)"),
    ("width_10_90_err", "float", UNITLESS, "error of the 10-90 width",
     "NaN: no within-run error of the 10-90 width covers its seed scatter (1.1-8.8x below it "
     "over runs that pass their check, docs/model.md); quote the replicates' scatter (older "
     "tables hold the within-run error here)"),
    ("width_10_90_cells_err", "float", "cells", "error of the 10-90 width",
     "NaN, as width_10_90_err"),
    ("band_position_err", "float", UNITLESS, "error of the band position",
     "standard error of band_position, as band_center_err"),
    ("band_width_within_err", "float", UNITLESS, "within-run error of w",
     "the erf width's error from this run's time blocks alone, as band_center_err: it misses "
     "the slow and long-lived states of the band, so it is no error bar (band_width_err)"),
    ("width_10_90_within_err", "float", UNITLESS, "within-run error of the 10-90 width",
     "the 10-90 width's error from this run's time blocks alone, as band_center_err: it misses "
     "the slow and long-lived states of the band, so it is no error bar (width_10_90_err)"),
    ("width_10_90_cells_within_err", "float", "cells", "within-run error of the 10-90 width",
     "width_10_90_within_err in cells"),
    ("band_tau", "float", "steps", "band autocorrelation time",
     "the band position's integrated autocorrelation time"),
    ("n_eff", "float", UNITLESS, "independent blocks",
     "the window's effective number of independent band positions (below 4 the errors are "
     "NaN)"),
    ("stationary", "bool", "", "stationary",
     "no band measure nor the speed drifts within the window, and in a symmetric cell the "
     "band sits at its centre (symmetry_z)"),
    ("drift_z", "float", UNITLESS, "drift z-score",
     "largest |z| of a judged series' second half against its first"),
    ("half_z", "float", UNITLESS, "half-split z-score", "the same as drift_z"),
    ("trend_z", "float", UNITLESS, "trend z-score",
     "largest |z| of a line's slope through the blocks (not part of the verdict)"),
    ("symmetry_z", "float", UNITLESS, "symmetry z-score",
     "largest |z| of the band centre or position from where the cell's symmetry puts the "
     "band (0.5 in the Couette cell with F2 = F1 and a penalty that turns with it; NaN "
     "elsewhere): 3 or more is not stationary"),
    ("stationary_from", "float", "steps", "stationary from",
     "step from which the window looks stationary"),
    ("window_start", "int", "steps", "window start",
     "step the averaging window starts at: warmup, later in a run extended with max_steps"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_OVERSHOOT = _family(
    "run",
    ("interior_overshoot", "float", UNITLESS, "interior overshoot",
     "largest mean |v| (rate) of an interior row over the wall speed: above 1, faster than "
     "the wall"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_DENSITY = _family(
    "density",
    ("density_mean", "float", "capacity", "mean density",
     "mean psi of the interior cells in the final state"),
    ("density_spread", "float", "capacity", "density spread",
     "population standard deviation of psi over the interior cells in the final state", 4),
    ("density_min", "float", "capacity", "least density",
     "least psi of the interior cells in the final state"),
    ("density_max", "float", "capacity", "largest density",
     "largest psi of the interior cells in the final state"),
    ("agglomerated_fraction", "float", UNITLESS, "agglomerated fraction",
     "share of cells above 0.6 in the final state"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_VZ = _family(
    "run",
    ("vz_mean", "float", "wall speed", "mean z velocity",
     "the cubic lattice's mean z velocity over the interior rows and the window (NaN on the "
     "square lattice)"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_SHAPE = _family(
    "shape",
    ("wall_step_bottom", "float", UNITLESS, "velocity step at the bottom wall",
     "jump of the mass-flux velocity between the bottom wall row and the interior row next to"
     " it, as a share of the velocity change between the wall rows (with one wall at rest, a "
     "fraction of the moving wall's velocity; NaN when the walls move alike)"),
    ("wall_step_top", "float", UNITLESS, "velocity step at the top wall",
     "as wall_step_bottom, at the top wall"),
    ("density_range", "float", "capacity", "density range",
     "max - min of the interior rows' time-averaged density"),
    ("band_position", "float", UNITLESS, "band position",
     "the sign change of the whole mass-flux profile nearest mid-gap, else the row where its "
     "abs value is least: defined for every run, unlike zero_crossing"),
    ("steepest_at_bottom_wall", "bool", "", "steepest step at the bottom wall",
     "the mass-flux velocity's largest step between neighbouring rows is the one between the "
     "bottom wall row and the first interior row (the band at that wall)"),
    ("tanh_rmse", "float", VELOCITY, "RMS residual of a tanh fit",
     "root-mean-square residual of the fit v = a + b tanh((y - c) / w) to the rows of the erf "
     "fit: the band's shape against a tanh, beside fit_rmse (NaN: flat, or no fit)"),
    ("force_line_residual", "float", UNITLESS, "force profile's departure from a line",
     "rms residual of the interior rows' x force about their least-squares line, over the "
     "force difference between the wall rows (0: a linear stress profile; NaN: equal walls)"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_AGGLOMERATION = _family(
    "agglomeration",
    ("agglomeration_time_fraction", "float", UNITLESS, "agglomerated time fraction",
     "mean share of cells above 0.6 over the window's samples"),
    ("agglomeration_episodes", "int", UNITLESS, "agglomeration episodes",
     "episodes of consecutive samples above 0.6"),
    ("agglomeration_censored_fraction", "float", UNITLESS, "censored episodes",
     "share of the episodes cut by the window's start or end"),
    ("agglomeration_lifetime_mean", "float", "steps", "mean lifetime",
     "mean lifetime of the complete episodes"),
    ("agglomeration_lifetime_p95", "float", "steps", "95th percentile lifetime",
     "95th percentile of the complete episodes' lifetimes"),
    ("agglomeration_lifetime_max", "float", "steps", "longest lifetime",
     "longest complete episode"),
    ("agglomeration_longest_censored", "float", "steps", "longest censored episode",
     "longest censored episode (a lower bound of its lifetime)"),
)  # fmt: skip  # fmt: skip  # fmt: skip
_COHERENCE = _family(
    "coherence",
    ("reversal_share", "float", UNITLESS, "reversal share",
     "share of interior cells whose x rate changes sign from one step to the next (the rows "
     "chatter), mean over the window's sampled step pairs"),
    ("row_coherence", "float", UNITLESS, "row coherence",
     "share of interior cells moving with their row (the sign of vx that of the row's mean "
     "vx), mean over the window's samples"),
)  # fmt: skip
_LIMITERS = _family(
    "limiters",
    ("out_limited_share", "float", UNITLESS, "out-limited share",
     "share of interior cells whose out-limiter bound (asked to give more mass than they "
     "hold: their fluxes scaled by psi / out), mean over the window's sampled steps; per row "
     "in the profiles' out_limited column"),
    ("in_limited_share", "float", UNITLESS, "in-limited share",
     "share of interior cells whose in-limiter bound (offered more mass than their room 1 - "
     "psi: their inflow scaled), mean over the window's sampled steps; per row in the "
     "profiles' in_limited column"),
)  # fmt: skip
_SPLIT = _family(
    "split",
    ("surface_width", "float", "cells", "surface zone width W",
     "W at the surface h = H, the zones table's row there (NaN: no fit, the zone is a step, "
     "or the surface is at or above merge_height)"),
    ("surface_width_err", "float", "cells", "error of W",
     "bootstrap standard error of surface_width over the time blocks"),
    ("surface_centre", "float", "cells", "surface zone centre c",
     "c at the surface (> 0: the zone moved outward, off the strip)"),
    ("surface_centre_err", "float", "cells", "error of c",
     "bootstrap standard error of surface_centre over the time blocks"),
    ("surface_amplitude", "float", "strip speed", "surface amplitude A",
     "A at the surface: the moving side's velocity in strip speeds"),
    ("surface_r2", "float", UNITLESS, "R^2 of the surface fit",
     "R^2 of the surface row's fit on v/V"),
    ("dome_height", "float", "cells", "dome height",
     "height where v/V above the strip centre falls below 1/2: the dome's top"),
    ("reaches_surface", "bool", "", "reaches the surface",
     "the moving region above the strip reaches the surface (no dome)"),
    ("strip_speed", "float", VELOCITY, "strip speed V",
     "V, the moving strip's speed: the unit of the fits"),
    ("strip_rate", "float", VELOCITY, "strip rate",
     "the strip's transport rate, Result.wall_speed (NaN if not known)"),
    ("zone_width_slope", "float", UNITLESS, "zone width slope",
     "dW/dh, least squares over the heights with a resolved width (below merge_height)"),
    ("surface_rest_speed", "float", "strip speed", "surface rest speed",
     "v/V at the surface above the middle of the part at rest (the line farthest from both "
     "splits): 0 when the zone stays near the split, about A when the two zones have met "
     "across the part at rest"),
    ("merge_height", "float", "cells", "merge height",
     "the lowest height where the part at rest moves at more than half the speed over the "
     "strip centre (the two zones have met above it; NaN: never)"),
)  # fmt: skip  # fmt: skip  # fmt: skip

#: Every metric of a run, in the order of the runs table's columns and of ``Result.metrics``.
METRICS: tuple[MetricSpec, ...] = (
    *_BAND,
    *(_rate_twin(_BY_NAME[name]) for name in RATE_METRICS),
    *_WINDOW,
    *_OVERSHOOT,
    *_DENSITY,
    *_VZ,
    *_SHAPE,
    *_AGGLOMERATION,
    *_COHERENCE,
    *_LIMITERS,
    *_SPLIT,
)
#: :data:`METRICS` by name.
SPECS = {spec.name: spec for spec in METRICS}


def names(family: str) -> tuple[str, ...]:
    """The names of one family's metrics, in order."""
    return tuple(spec.name for spec in METRICS if spec.family == family)


def docs_table() -> str:
    """The metric table of docs/sweeps.md, one row per metric (a test holds the file to it)."""
    rows = ["| metric | type | units | meaning |", "|---|---|---|---|"]
    for spec in METRICS:
        rows.append(f"| `{spec.name}` | {KINDS[spec.kind]} | {spec.units} | {spec.description} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(docs_table())

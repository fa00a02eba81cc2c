"""Assemble a run's metrics: band, block, density and window measures, in one namespace.

The measures themselves are pure functions of NumPy arrays: those of one velocity profile in
:mod:`bandsweep.measures.bands`, those over the time blocks of the averaging window in
:mod:`bandsweep.measures.blocks`; both are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from bandsweep.measures import agglomeration
from bandsweep.measures.bands import (  # noqa: F401  (re-exported)
    ERF_10_90,
    MIN_ROWS,
    STAGNANT_LEVEL,
    band_metrics,
    band_position,
    erf_profile,
    tanh_rmse,
)
from bandsweep.measures.blocks import window_metrics
from bandsweep.measures.metric_specs import METRICS, RATE_METRICS, names


def undefined_band_metrics() -> dict[str, float | bool | str]:
    """The keys of ``band_metrics`` and ``window_metrics`` with NaN (False for the flags, ""
    for the walls): what a run that has no valid profile (a diverged one) reports."""
    blank: dict[str, bool | str] = {"bool": False, "str": ""}
    families = ("band", "window")
    return {m.name: blank.get(m.kind, math.nan) for m in METRICS if m.family in families}


def density_metrics(psi) -> dict[str, float]:
    """Summary of a density field ``psi`` (any shape; 1 is a cell's full capacity).

    Returns
    -------
    dict
        ``density_mean``, ``density_spread`` (population standard deviation), ``density_min``,
        ``density_max`` and ``agglomerated_fraction``, the fraction of cells with ``psi > 0.6``
        (the paper's agglomeration: a cell filled above 60% of its capacity).

    Raises
    ------
    ValueError
        If ``psi`` is empty or not finite.
    """
    psi = np.asarray(psi, dtype=float)
    if psi.size == 0 or not np.all(np.isfinite(psi)):
        raise ValueError("psi must be a non-empty array of finite numbers")
    return {
        "density_mean": float(psi.mean()),
        "density_spread": float(psi.std()),
        "density_min": float(psi.min()),
        "density_max": float(psi.max()),
        "agglomerated_fraction": float(np.mean(psi > agglomeration.LEVEL)),
    }


# -- a run's metrics, assembled -------------------------------------------------------------------
def merged(*parts: dict) -> dict:
    """The metric families in one namespace (the columns of a sweep's table): a name defined
    twice would silently overwrite a metric, so it is an error."""
    out: dict = {}
    for part in parts:
        clash = out.keys() & part.keys()
        if clash:
            raise RuntimeError(f"metric names defined twice: {sorted(clash)}")
        out.update(part)
    return out


#: The band is measured on the interior rows: the glued wall rows are boundary conditions,
#: their velocity imposed rather than measured (and not comparable with the interior's once
#: the limiters saturate it, e.g. k_f = 200).
INNER = slice(1, -1)


def profile_band_metrics(
    y, mass_velocity_profile, rate_profile, speed_profile, wall_speed, noise_speed=0.0
) -> dict:
    """The band metrics of a run's time-averaged profiles (glued rows included, ascending y):
    on the interior rows' mass-flux velocity, and the ``RATE_METRICS`` again on the requested
    rate ``rate_profile`` (suffix ``_rate``), "at rest" judged on ``speed_profile`` above
    ``noise_speed``."""
    at_rest = {
        "wall_speed": wall_speed, "speed": speed_profile[INNER], "noise_speed": noise_speed,
    }  # fmt: skip
    record = band_metrics(y[INNER], mass_velocity_profile[INNER], **at_rest)
    rate = band_metrics(y[INNER], rate_profile[INNER], **at_rest)
    return merged(record, {f"{k}_rate": rate[k] for k in RATE_METRICS})


#: The keys of :func:`profile_shape_metrics`.
SHAPE_METRICS = names("shape")


def force_line_residual(y, force_profile) -> float:
    """How far the x force profile across the gap is from a straight line: the rms residual
    of the interior rows' resultant about their least-squares line, in units of the force
    difference between the two wall rows (glued rows included in ``force_profile``, ascending
    y). 0 for the linear stress profile of a Couette cell whose rows pass force on freely; it
    grows when the transfer between rows stops being saturated and the profile turns S-shaped
    (issue 18: 0.008 at ny = 32, 0.10-0.20 at ny >= 64 at the defaults). NaN when the walls
    carry the same force (no difference to scale by) or the profile is not finite."""
    f = np.asarray(force_profile, dtype=float)
    span = abs(float(f[-1] - f[0]))
    if not span > 0 or not np.all(np.isfinite(f)) or f.size < 5:
        return math.nan
    yi, fi = np.asarray(y, dtype=float)[INNER], f[INNER]
    slope, intercept = np.polyfit(yi, fi, 1)
    return float(np.sqrt(np.mean((fi - (slope * yi + intercept)) ** 2)) / span)


def profile_shape_metrics(
    y, mass_velocity_profile, density_profile, force_profile=None
) -> dict[str, float]:
    """How a run's time-averaged profiles (glued rows included, ascending y) meet the walls,
    how uniform the density is and where the band sits.

    Returns
    -------
    dict
        ``wall_step_bottom``, ``wall_step_top``: the jump of the mass-flux velocity between a
        glued wall row and the interior row next to it, as a share of the velocity change
        between the two wall rows (``v[-1] - v[0]``: with one wall at rest, a fraction of the
        moving wall's velocity); NaN when the walls move alike. ``density_range``: max - min
        of the interior rows' density. ``band_position``:
        :func:`bandsweep.measures.bands.band_position`
        of the whole profile. ``steepest_at_bottom_wall``: the largest |step| between
        neighbouring rows of the whole profile is the one between the bottom wall row and the
        first interior row (claims 3 and 4: a band at the resting wall). ``tanh_rmse``:
        :func:`bandsweep.measures.bands.tanh_rmse` of the interior rows, the rows of the erf fit.
        ``force_line_residual``: :func:`force_line_residual` of ``force_profile`` (NaN
        without one).
    """
    v = mass_velocity_profile
    span = v[-1] - v[0]
    return {
        "wall_step_bottom": float((v[1] - v[0]) / span) if span else math.nan,
        "wall_step_top": float((v[-1] - v[-2]) / span) if span else math.nan,
        "density_range": float(np.ptp(density_profile[INNER])),
        "band_position": band_position(y, v),
        "steepest_at_bottom_wall": bool(np.argmax(np.abs(np.diff(v))) == 0),
        "tanh_rmse": tanh_rmse(y[INNER], v[INNER]),
        "force_line_residual": (
            math.nan if force_profile is None else force_line_residual(y, force_profile)
        ),
    }


def run_metrics(
    *, y, mass_velocity_profile, block_mass_velocity, rate_profile, speed_profile, psi,
    block_series, wall_speed, valid, block_steps, window_start, noise_speed=0.0,
    vz_profile=None, density_profile=None, force_profile=None, symmetric_centre=None,
) -> dict:  # fmt: skip
    """Band, density and window metrics of one run (NaN band metrics when not ``valid``).

    The band metrics are measured on the profile of record, the realised mass-flux velocity
    (<flux> / <psi> per row: what the grains did, after the limiters), with errors from its
    time blocks (``block_steps`` steps each, from step ``window_start``) that count their
    correlation in time, and the window's convergence check (:func:`bandsweep.measures.blocks.
    window_metrics`, on the band measures and on ``block_series``, the mean speed and density
    spread of each block, and, where the cell's symmetry puts the band at
    ``symmetric_centre``, the band's distance from it); the main ones are measured on the
    requested transport rate
    ``rate_profile`` too (``RATE_METRICS``, suffix ``_rate``). Both judge "at rest" on the mean
    speed, ``|v|`` averaged over time and the row, above the speed the transport noise alone gives
    (``noise_speed``). ``interior_overshoot`` is the largest mean |v| of an interior row over
    the wall speed: above 1, the interior moves faster than the wall that drives it (the fixed
    force scales c1 and c2 inject force of their own; docs/model.md).

    ``vz_mean`` is the cubic lattice's mean z velocity over the interior rows and the averaging
    window, in units of the wall speed (nothing drives z: it measures a sideways drift); NaN on
    the square lattice and for a diverged run. The :data:`SHAPE_METRICS` are
    :func:`profile_shape_metrics` of the mass-flux velocity and ``density_profile`` (NaN for
    a diverged run, or when no density profile is given).
    """
    parts = []
    if valid:
        parts.append(
            profile_band_metrics(
                y, mass_velocity_profile, rate_profile, speed_profile, wall_speed,
                noise_speed,
            )
        )  # fmt: skip
        window = {"mean_speed": block_series[:, 0], "psi_spread": block_series[:, 1]}
        parts.append(
            window_metrics(
                y[INNER], block_mass_velocity[:, INNER], mass_velocity_profile[INNER],
                block_steps, window_start, window, centre=symmetric_centre,
            )
        )  # fmt: skip
        overshoot = float(np.max(np.abs(rate_profile[1:-1])) / wall_speed)
        parts.append({"interior_overshoot": overshoot})
    else:
        undefined = undefined_band_metrics()
        parts.append(undefined)
        parts.append({f"{k}_rate": undefined[k] for k in RATE_METRICS})
        parts.append({"interior_overshoot": math.nan})
    parts.append(density_metrics(psi[1:-1]))
    vz_mean = math.nan
    if valid and vz_profile is not None:
        vz_mean = float(np.mean(vz_profile[1:-1]) / wall_speed)
    parts.append({"vz_mean": vz_mean})
    if valid and density_profile is not None:
        parts.append(
            profile_shape_metrics(y, mass_velocity_profile, density_profile, force_profile)
        )
    else:
        parts.append(dict.fromkeys(SHAPE_METRICS, math.nan))
    out = merged(*parts)
    if valid and out["band_position"] != band_position(y[INNER], mass_velocity_profile[INNER]):
        # band_position is read off the whole profile, its error off the interior rows: they
        # part only when the sign change is next to a glued row, where no error is measured
        out["band_position_err"] = math.nan
    return out


#: A row whose time-averaged mass is below this holds no grains: it moves none (velocity 0).
EMPTY_ROW = 1e-9


def mass_velocity(flux: np.ndarray, density: np.ndarray) -> np.ndarray:
    """<flux> / <psi> row by row, the profile of record; 0 for a row that holds no mass (the
    printed penalty empties whole rows), which moves none. NaN stays NaN (a diverged run)."""
    has_mass = density > EMPTY_ROW
    with np.errstate(invalid="ignore", divide="ignore"):
        velocity = np.where(has_mass, flux / np.where(has_mass, density, 1.0), 0.0)
    return np.where(np.isnan(density) | np.isnan(flux), np.nan, velocity)

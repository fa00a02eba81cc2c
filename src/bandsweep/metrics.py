"""Shear-band and density measures of a run's time-averaged profiles.

Everything here is a pure function of NumPy arrays. A velocity profile ``v(y)`` is the signed
x velocity of the rows, averaged along the walls and over time, against ``y`` in [0, 1] across
the gap (``y = 0`` at the bottom wall, driven in -x; ``y = 1`` at the top wall, driven in +x).

The band is described three ways, from the most to the least model-dependent:

* an error-function fit ``v(y) = a + b erf((y - y_c) / w)``, the standard form of a shear band's
  velocity profile (Fenistein & van Hecke, Nature 425, 256, 2003): ``band_center = y_c`` and
  ``band_width = w``;
* the 10-90 width of the profile normalised between its end values (for an erf profile it is
  ``2 erfinv(0.8) w``, about ``1.8124 w``);
* the first two moments of the shear rate ``|dv/dy|`` (for an erf profile the shear rate is a
  Gaussian, so ``center_moment = y_c`` and ``width_moment = w / sqrt(2)``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares
from scipy.special import erf, erfinv, ndtri_exp
from scipy.stats import t as student_t

ERF_10_90 = 2.0 * float(erfinv(0.8))  # width_10_90 / band_width for an erf profile (~1.8124)
STAGNANT_LEVEL = 0.05  # a row is stagnant below this fraction of the wall speed
AGGLOMERATION_LEVEL = 0.6  # the paper's agglomeration: a cell filled above 60% of capacity
MIN_ROWS = 5  # four parameters of the erf fit, plus one degree of freedom
WIDTH_BOUNDS = (1e-4, 10.0)  # w > 0, and wide enough to fit a linear (band-free) profile
# y_c stays in the gap: a fit that would put it beyond a wall (an asymmetric profile whose
# short plateau the erf cannot follow) reports the band at that wall, not at y = -0.5
CENTER_MARGIN = 0.0
DRIFT_Z_MAX = 3.0  # stationarity threshold on the drift z-scores
MIN_STATIONARITY_BLOCKS = 4  # two blocks per half at least
BOOTSTRAP_TOL = 1e-6  # optimiser tolerance of the bootstrap refits

_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)
_FIT_KEYS = (
    "band_center",
    "band_width",
    "erf_offset",
    "erf_amplitude",
    "fit_r2",
    "fit_rmse",
)


# -- input checks -----------------------------------------------------------------------------
def _as_profile(name: str, values, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 1-D array of numbers") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{name} has {arr.size} values but y has {n}: they must be aligned")
    if arr.size < MIN_ROWS:
        raise ValueError(f"{name} has {arr.size} values: at least {MIN_ROWS} rows are needed")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    return arr


def _check_y(y) -> np.ndarray:
    y = _as_profile("y", y)
    if np.any(np.diff(y) <= 0):
        raise ValueError("y must be strictly increasing")
    return y


def _check_profile(y, v) -> tuple[np.ndarray, np.ndarray]:
    y = _check_y(y)
    return y, _as_profile("v", v, n=y.size)


def _wall_speed(v: np.ndarray, wall_speed) -> float:
    if wall_speed is None:
        return float(max(abs(v[0]), abs(v[-1])))
    speed = float(wall_speed)
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"wall_speed={wall_speed!r} must be a finite number > 0")
    return speed


# -- model-free measures ----------------------------------------------------------------------
def _shear_rate_moments(y: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Centre and width of the shear rate ``|dv/dy|``, taken as a distribution over ``y``.

    Parameters
    ----------
    y, v : ndarray, shape (n,)
        Row positions (strictly increasing) and velocities.

    Returns
    -------
    center, width : float
        ``c = sum(y_m g dy) / sum(g dy)`` and ``sqrt(sum((y_m - c)^2 g dy) / sum(g dy))`` with
        ``g = |dv/dy|`` at the midpoints ``y_m`` between rows. The weight ``g dy = |dv|`` makes
        the sums integrals, so unevenly spaced rows are weighted correctly (on an even grid this
        is the plain ``g`` weighting). NaN for a flat profile.
    """
    weight = np.abs(np.diff(v))
    total = weight.sum()
    if total == 0:
        return math.nan, math.nan
    y_mid = 0.5 * (y[1:] + y[:-1])
    center = float(np.sum(y_mid * weight) / total)
    width = float(np.sqrt(np.sum((y_mid - center) ** 2 * weight) / total))
    return center, width


def _crossing(y0: float, y1: float, u0: float, u1: float, level: float) -> float:
    return y0 + (level - u0) * (y1 - y0) / (u1 - u0)


def _width_10_90(y: np.ndarray, v: np.ndarray) -> float:
    """Distance between the 10% and 90% points of the profile normalised between its ends.

    ``u = (v - v[0]) / (v[-1] - v[0])`` runs from 0 at the first row to 1 at the last. The 10%
    point is where the running maximum of ``u`` from the first row first reaches 0.1, and the 90%
    point is where the running minimum of ``u`` from the last row first drops to 0.9, both
    linearly interpolated. On a monotonic profile these are the ordinary crossings; on a noisy
    one the envelopes pick the outermost crossings, so the width spans the whole transition and
    is never negative. The definition is symmetric under flipping the gap.

    Returns
    -------
    float
        The width in units of ``y``; NaN when both ends have the same velocity.
    """
    span = v[-1] - v[0]
    if span == 0:
        return math.nan
    u = (v - v[0]) / span
    return float(_rise_from_end(y[::-1], 1.0 - u[::-1], 0.1) - _rise_from_end(y, u, 0.1))


def _rise_from_end(y: np.ndarray, u: np.ndarray, level: float) -> float:
    """Where the running maximum of ``u`` (starting below ``level``) first reaches ``level``."""
    envelope = np.maximum.accumulate(u)
    k = int(np.argmax(envelope >= level))  # k >= 1: u[0] = 0 and u[-1] = 1
    return _crossing(y[k - 1], y[k], envelope[k - 1], envelope[k], level)


def _zero_crossing(y: np.ndarray, v: np.ndarray, near: float) -> float:
    """The ``y`` where ``v`` changes sign, linearly interpolated, closest to ``near``.

    Rows with ``v == 0`` exactly are skipped, so a crossing through them interpolates between
    the nonzero rows either side, and a profile that only touches 0 does not cross. NaN when
    ``v`` never changes sign.
    """
    moving = v != 0
    y, v = y[moving], v[moving]
    k = np.flatnonzero(v[:-1] * v[1:] < 0)
    candidates = y[k] - v[k] * (y[k + 1] - y[k]) / (v[k + 1] - v[k])
    if candidates.size == 0:
        return math.nan
    return float(candidates[np.argmin(np.abs(candidates - near))])


# -- error-function fit -----------------------------------------------------------------------
def erf_profile(y, offset: float, amplitude: float, center: float, width: float) -> np.ndarray:
    """The band model ``v(y) = offset + amplitude * erf((y - center) / width)``."""
    return offset + amplitude * erf((np.asarray(y, dtype=float) - center) / width)


def _erf_residuals(p: np.ndarray, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    return erf_profile(y, *p) - v


def _erf_jacobian(p: np.ndarray, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    _, amplitude, center, width = p
    s = (y - center) / width
    slope = _TWO_OVER_SQRT_PI * np.exp(-s * s) * amplitude / width
    return np.column_stack([np.ones_like(y), erf(s), -slope, -slope * s])


def _fit_bounds(y: np.ndarray) -> tuple[list[float], list[float]]:
    low = [-np.inf, -np.inf, y[0] - CENTER_MARGIN, WIDTH_BOUNDS[0]]
    high = [np.inf, np.inf, y[-1] + CENTER_MARGIN, WIDTH_BOUNDS[1]]
    return low, high


def _erf_start(y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Starting values ``(offset, amplitude, center, width)`` for the erf fit.

    Offset and amplitude come from the end rows (the plateaus at the walls); the centre is the
    crossing of the mid-level nearest the shear-rate centre; the width is ``sqrt(2)`` times the
    shear-rate moment width (exact for an erf), but at least half the finest row spacing so a
    step between two rows still starts with a usable gradient.
    """
    offset, amplitude = 0.5 * (v[-1] + v[0]), 0.5 * (v[-1] - v[0])
    center_m, width_m = _shear_rate_moments(y, v)
    if not math.isfinite(center_m):
        center_m, width_m = 0.5 * (y[0] + y[-1]), 0.25 * (y[-1] - y[0])
    center = _zero_crossing(y, v - offset, near=center_m)
    if not math.isfinite(center):
        center = center_m
    width = max(math.sqrt(2.0) * width_m, 0.5 * float(np.min(np.diff(y))))
    low, high = _fit_bounds(y)
    return np.clip([offset, amplitude, center, width], low, high)


def _fit_erf(
    y: np.ndarray, v: np.ndarray, start: np.ndarray | None = None, tol: float = 1e-10
) -> dict:
    """Least-squares fit of ``v(y) = a + b erf((y - y_c) / w)``; never raises on a valid profile.

    Parameters
    ----------
    y, v : ndarray, shape (n,)
        Checked profile (see :func:`band_metrics`).
    start : ndarray, shape (4,), optional
        Starting ``(a, b, y_c, w)``, e.g. a previous fit (warm start). Default :func:`_erf_start`.
    tol : float
        ``xtol``, ``ftol`` and ``gtol`` of the optimiser.

    Returns
    -------
    dict
        ``band_center`` (y_c), ``band_width`` (w), ``erf_offset`` (a), ``erf_amplitude`` (b),
        ``fit_r2``, ``fit_rmse`` (floats, NaN when the fit failed), ``fit_converged`` (bool) and
        ``band_resolved`` (bool: w is at least half the row spacing at y_c; when False the band
        is a step between two rows, w only tells that it is narrower than that, and y_c is
        known only to lie between those rows).
    """
    failed = dict.fromkeys(_FIT_KEYS, math.nan) | {"fit_converged": False, "band_resolved": False}
    if np.ptp(v) == 0:  # no shear at all: y_c and w are undefined
        return failed
    p0 = _erf_start(y, v) if start is None else np.clip(start, *_fit_bounds(y))
    try:
        fit = least_squares(
            _erf_residuals,
            p0,
            jac=_erf_jacobian,
            bounds=_fit_bounds(y),
            args=(y, v),
            x_scale="jac",
            xtol=tol,
            ftol=tol,
            gtol=tol,
            max_nfev=200,
        )
    except (ValueError, np.linalg.LinAlgError):
        return failed
    if not np.all(np.isfinite(fit.x)):
        return failed
    summary = _fit_summary(y, v, fit.x, fit.fun)
    # Once the band is narrower than a row, w creeps towards 0 along a flat valley of the cost
    # while a, b and y_c have settled: running out of steps there is not a failure.
    if fit.status > 0 or not summary["band_resolved"]:
        return summary
    return failed


def _fit_summary(y: np.ndarray, v: np.ndarray, p: np.ndarray, residuals: np.ndarray) -> dict:
    offset, amplitude, center, width = (float(x) for x in p)
    ss_res = float(np.sum(residuals**2))
    ss_tot = float(np.sum((v - v.mean()) ** 2))
    k = int(np.clip(np.searchsorted(y, center), 1, y.size - 1))
    return {
        "band_center": center,
        "band_width": width,
        "erf_offset": offset,
        "erf_amplitude": amplitude,
        "fit_r2": 1.0 - ss_res / ss_tot,
        "fit_rmse": math.sqrt(ss_res / y.size),
        "fit_converged": True,
        "band_resolved": bool(width >= 0.5 * (y[k] - y[k - 1])),
    }


# -- public measures --------------------------------------------------------------------------
#: A fitted parameter within this fraction of the gap (or of the width bound) of its bound is
#: on the bound: the optimiser stopped there, so the value is not a measurement.
ON_BOUND_TOL = 1e-6
WALL_NAMES = ("bottom", "top")  # y = 0 (the F2 wall) and y = 1 (the F1 wall)
_ERF_PARAMS = ("band_center", "band_width", "erf_offset", "erf_amplitude")


def _measured_only(fit: dict, y: np.ndarray) -> dict:
    """Replace fitted values that sit on a bound of the fit by NaN, and say why.

    - centre on the bound at a wall (y[0] or y[-1]): the band is at that wall;
      ``band_at_wall`` names it and centre, width, offset and amplitude become NaN (the erf
      fitted half a band; its width is not the band's);
    - width on its upper bound: a profile with no localised band (a linear, Couette-like one);
    - width below half a row (``band_resolved`` False): the band is a step between two rows and
      the width is where the optimiser stopped, so it is NaN; the centre lies between the rows.

    ``fit_on_bound`` is True in the first two cases.
    """
    out = dict(fit) | {"band_at_wall": "", "fit_on_bound": False}
    if not fit["fit_converged"]:
        return out
    gap = y[-1] - y[0]
    center, width = fit["band_center"], fit["band_width"]
    at = [abs(center - y[0]) <= ON_BOUND_TOL * gap, abs(center - y[-1]) <= ON_BOUND_TOL * gap]
    if any(at):
        out["band_at_wall"] = WALL_NAMES[at.index(True)]
    if any(at) or width >= WIDTH_BOUNDS[1] * (1 - ON_BOUND_TOL):
        out["fit_on_bound"] = True
        out.update(dict.fromkeys(_ERF_PARAMS, math.nan))
    elif not fit["band_resolved"]:
        out["band_width"] = math.nan
    return out


def _wall_decay_length(y: np.ndarray, v: np.ndarray, wall: str) -> float:
    """Distance, in rows, from the wall row where the band sits to where the velocity has
    covered 1 - 1/e of its change across the gap (the e-folding length of the velocity
    deficit next to that wall, measured with the running maximum as the 10-90 width is)."""
    u = v if wall == "bottom" else v[::-1]
    span = u[-1] - u[0]
    if span == 0:
        return math.nan
    u = (u - u[0]) / span
    rows = np.arange(u.size, dtype=float)
    return float(_rise_from_end(rows, u, 1.0 - math.exp(-1.0)))


def _stagnant_rows_from(speed: np.ndarray, level: float) -> int:
    """Contiguous interior rows from the first one (index 1) whose speed is below ``level``."""
    moving = speed[1:-1] >= level
    return int(np.argmax(moving)) if moving.any() else int(moving.size)


def band_metrics(
    y, v, wall_speed: float | None = None, speed=None
) -> dict[str, float | bool | str]:
    """Position and width of the shear band in a velocity profile.

    Parameters
    ----------
    y : array_like, shape (n,)
        Row positions across the gap, strictly increasing, n >= 5.
    v : array_like, shape (n,)
        Signed x velocity of each row (time- and wall-averaged).
    wall_speed : float, optional
        Speed scale for ``stagnant_fraction``; default ``max(|v[0]|, |v[-1]|)``, the faster of
        the two glued wall rows.

    Returns
    -------
    dict
        From the least-squares fit of ``v = a + b erf((y - y_c) / w)`` (NaN when it failed):

        ``band_center``, ``band_width``, ``erf_offset``, ``erf_amplitude``
            ``y_c``, ``w``, ``a``, ``b``.
        ``fit_r2``, ``fit_rmse``
            Coefficient of determination and root-mean-square residual of the fit.
        ``fit_converged`` : bool
            False when the profile is flat or the fit did not converge.
        ``band_resolved`` : bool
            ``w`` is at least half the row spacing at ``y_c``. When False the band is a step
            between two rows: ``w`` only says it is narrower than that, and ``y_c`` is only
            known to lie between those rows.

        Model-free:

        ``width_10_90``
            Distance between the 10% and 90% points of the profile normalised between its end
            rows (outermost crossings on a noisy profile; see Notes). ``1.8124 w`` for an erf.
        ``center_moment``, ``width_moment``
            Mean and standard deviation of ``y`` weighted by the shear rate ``|dv/dy|``
            between rows. ``y_c`` and ``w / sqrt(2)`` for an erf.
        ``zero_crossing``
            Sign change of ``v`` nearest ``center_moment`` (linear interpolation; NaN if none).
        ``stagnant_fraction``
            Fraction of rows whose mean speed is below ``0.05 wall_speed`` (NaN when the wall
            speed is 0). The mean speed is ``speed`` when given (``|v|`` averaged over time and
            the row, so that cells that chatter in place do not count as at rest), else |v|.
        ``stagnant_rows_bottom``, ``stagnant_rows_top``
            Interior rows at rest by the same test, contiguous from the bottom (top) wall.
        ``width_10_90_cells``
            ``width_10_90`` in rows (lattice cells), for comparing gaps of different height.
        ``band_at_wall``, ``fit_on_bound``, ``wall_decay_length``
            ``"bottom"`` or ``"top"`` when the fitted centre sits on the bound at that wall
            (else ``""``); ``fit_on_bound`` when the centre or the width sits on a bound (the
            erf parameters are then NaN: no metric is a value pinned to a bound). For a band at
            a wall, ``wall_decay_length`` is the distance in rows from that wall's row to where
            the velocity has covered 1 - 1/e of its change across the gap (NaN otherwise).

    Raises
    ------
    ValueError
        If ``y`` or ``v`` is not 1-D, finite and of the same length >= 5, if ``y`` is not
        strictly increasing, or if ``wall_speed`` is not a finite number > 0.

    Notes
    -----
    The 10% point is where the running maximum of the normalised profile, from the first row,
    reaches 0.1; the 90% point is where its running minimum, from the last row, drops to 0.9.
    On a monotonic profile these are the ordinary crossings; on a noisy one they are the
    outermost ones, so the width spans the whole transition and is never negative.

    A linear profile (no localised band) fits with the width at its upper bound, 10: it is
    reported as ``fit_on_bound`` with a NaN width ("no band").

    ``y_c`` is bounded to the gap. The erf has equal plateaus on both sides of the band; when
    one wall is driven much less than the other (F2/F1 below about 0.2) the profile's short
    side cannot be followed and the fit puts the band at that wall (``band_center`` 0 or 1)
    while ``zero_crossing`` still locates the sign change inside the gap: ``band_at_wall``
    then names the wall and the centre is NaN.
    """
    y, v = _check_profile(y, v)
    mean_speed = np.abs(v) if speed is None else _as_profile("speed", speed, n=y.size)
    scale = _wall_speed(v, wall_speed)
    center_m, width_m = _shear_rate_moments(y, v)
    near = center_m if math.isfinite(center_m) else 0.5 * (y[0] + y[-1])
    level = STAGNANT_LEVEL * scale
    if scale > 0:
        stagnant = float(np.mean(mean_speed < level))
        rows_bottom = _stagnant_rows_from(mean_speed, level)
        rows_top = _stagnant_rows_from(mean_speed[::-1], level)
    else:
        stagnant, rows_bottom, rows_top = math.nan, math.nan, math.nan
    fit = _measured_only(_fit_erf(y, v), y)
    wall = fit["band_at_wall"]
    width = _width_10_90(y, v)
    return fit | {
        "width_10_90": width,
        "width_10_90_cells": width / float(np.mean(np.diff(y))),
        "center_moment": center_m,
        "width_moment": width_m,
        "zero_crossing": _zero_crossing(y, v, near=near),
        "stagnant_fraction": stagnant,
        "stagnant_rows_bottom": rows_bottom,
        "stagnant_rows_top": rows_top,
        "wall_decay_length": _wall_decay_length(y, v, wall) if wall else math.nan,
    }


def undefined_metrics() -> dict[str, float | bool]:
    """The keys of ``band_metrics``, ``bootstrap_band`` and ``stationarity`` with NaN (False
    for the flags): what a run that has no valid profile (a diverged one) reports."""
    y = np.linspace(0.0, 1.0, MIN_ROWS)
    keys = {
        **band_metrics(y, y - 0.5),
        **bootstrap_band(y, np.vstack([y - 0.5, y - 0.5]), n_boot=2),
        **stationarity(np.zeros(MIN_STATIONARITY_BLOCKS)),
    }
    flags = ("fit_converged", "band_resolved", "stationary", "fit_on_bound")
    return {k: (False if k in flags else "" if k == "band_at_wall" else math.nan) for k in keys}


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
        "agglomerated_fraction": float(np.mean(psi > AGGLOMERATION_LEVEL)),
    }


def _check_blocks(y, block_v) -> tuple[np.ndarray, np.ndarray]:
    y = _check_y(y)
    block_v = np.asarray(block_v, dtype=float)
    if block_v.ndim != 2 or block_v.shape[1] != y.size or block_v.shape[0] < 1:
        raise ValueError(
            f"block_v must have shape (n_blocks, {y.size}) to match y, got {block_v.shape}"
        )
    if not np.all(np.isfinite(block_v)):
        raise ValueError("block_v must be finite (found NaN or inf)")
    return y, block_v


def bootstrap_band(y, block_v, n_boot: int = 200, seed: int = 0) -> dict[str, float | int]:
    """Bootstrap errors of the band centre and width over time blocks.

    Parameters
    ----------
    y : array_like, shape (n,)
        Row positions, strictly increasing.
    block_v : array_like, shape (n_blocks, n)
        Velocity profile averaged over each of ``n_blocks`` consecutive time blocks. Blocks
        should be longer than the flow's correlation time, so that they are nearly independent.
    n_boot : int
        Number of resamples (>= 2).
    seed : int
        Seed of the resampling generator (``np.random.default_rng(seed)``): the same inputs
        and seed give the same errors.

    Returns
    -------
    dict
        ``band_center_err`` and ``band_width_err``: standard deviation (ddof=1) of the fitted
        ``y_c`` and ``w`` over resamples of the blocks with replacement, each refitted on the
        mean profile of its resample; resamples whose fit fails are left out.
        ``n_boot_converged`` (int) counts the fits kept. Both errors are NaN with a single
        block, or when fewer than two fits converged; ``band_width_err`` is also NaN when the
        band of the mean profile is narrower than a row (``band_resolved`` False), since the
        fitted ``w`` is then where the optimiser stopped, not a measurement.
    """
    y, block_v = _check_blocks(y, block_v)
    if seed is None:
        raise ValueError("seed must be given: bootstrap errors are meant to be reproducible")
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 2:
        raise ValueError(f"n_boot={n_boot!r} must be an integer >= 2")
    nan = {"band_center_err": math.nan, "band_width_err": math.nan, "n_boot_converged": 0}
    n_blocks = block_v.shape[0]
    if n_blocks < 2:
        return nan
    raw = _fit_erf(y, block_v.mean(axis=0))
    full = _measured_only(raw, y)
    if full["fit_on_bound"]:  # the band at a wall or none: no centre or width to resample
        return nan
    # Resamples are close to the full data: starting from its fit cuts the steps by half or more.
    start = _fit_params(raw) if raw["fit_converged"] else None
    picks = np.random.default_rng(seed).integers(0, n_blocks, size=(n_boot, n_blocks))
    # an error bar needs two digits, not ten: a looser tolerance halves the cost of the refits
    fits = (_fit_erf(y, block_v[p].mean(axis=0), start, tol=BOOTSTRAP_TOL) for p in picks)
    params = np.array([_fit_params(fit) for fit in fits])
    kept = params[np.all(np.isfinite(params), axis=1)]
    if len(kept) < 2:
        return nan | {"n_boot_converged": len(kept)}
    center_err, width_err = kept[:, 2:].std(axis=0, ddof=1)
    return {
        "band_center_err": float(center_err),
        "band_width_err": float(width_err) if full["band_resolved"] else math.nan,
        "n_boot_converged": len(kept),
    }


def _fit_params(fit: dict) -> np.ndarray:
    keys = ("erf_offset", "erf_amplitude", "band_center", "band_width")
    return np.array([fit[k] for k in keys])


def stationarity(block_values, z_max: float = DRIFT_Z_MAX) -> dict[str, float | bool]:
    """Whether per-block means look stationary over the averaging window.

    Two drift tests are run on each column, each an exact Student t-test for white block
    noise, so that neither is blinded by the drift the other one looks for:

    * half-split: difference of the means of the second and first halves of the blocks over its
      standard error, with the scatter pooled within the halves (a step change between the
      halves does not inflate it);
    * trend: least-squares slope against block index over its standard error, with the scatter
      of the residuals about the line (a linear drift does not inflate it).

    Each t (``n_blocks - 2`` degrees of freedom) is reported as the standard-normal z with the
    same tail probability, so ``z_max = 3`` means a false-alarm rate of 0.27% per test for any
    number of blocks (a plain ``|t| < 3`` would flag 2.4% of stationary 8-block series).

    Parameters
    ----------
    block_values : array_like, shape (n_blocks,) or (n_blocks, k)
        Means of ``k`` quantities (e.g. mean speed, band centre) over consecutive time blocks.
        NaN entries (e.g. a failed fit in one block) are left out of their column.
    z_max : float
        Largest acceptable ``|z|``.

    Returns
    -------
    dict
        ``stationary`` (bool): every column has at least 4 finite blocks and all ``|z| < z_max``;
        ``drift_z``: the largest ``|z|`` over columns and both tests; ``half_z`` and
        ``trend_z``: the largest ``|z|`` of each test.

    Raises
    ------
    ValueError
        If ``block_values`` has another shape, no rows, or an infinite entry.

    Notes
    -----
    With fewer than 4 finite blocks in some column stationarity cannot be tested: the result
    is ``stationary=False`` with NaN z-scores, so that a too-short run asks for more blocks
    rather than passing silently. Blocks shorter than the correlation time of the flow are
    positively correlated, which shrinks the scatter and also errs towards ``stationary=False``.
    """
    values = _check_block_values(block_values)
    z = np.array([_drift_z(column[np.isfinite(column)]) for column in values.T])
    if np.any(np.isnan(z)):
        return {"stationary": False, "drift_z": math.nan, "half_z": math.nan, "trend_z": math.nan}
    half_z, trend_z = np.abs(z).max(axis=0)
    drift_z = max(half_z, trend_z)
    return {
        "stationary": bool(drift_z < z_max),
        "drift_z": float(drift_z),
        "half_z": float(half_z),
        "trend_z": float(trend_z),
    }


def _check_block_values(block_values) -> np.ndarray:
    values = np.asarray(block_values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] == 0:
        shape = np.shape(block_values)
        raise ValueError(f"block_values must have shape (n_blocks,) or (n_blocks, k), got {shape}")
    if np.any(np.isinf(values)):
        raise ValueError("block_values must not contain inf")
    return values


def _drift_z(x: np.ndarray) -> tuple[float, float]:
    """Half-split and trend z-scores of one series (NaN when it has too few blocks)."""
    n = x.size
    if n < MIN_STATIONARITY_BLOCKS:
        return math.nan, math.nan
    first, second = x[: n // 2], x[n // 2 :]
    pooled_ss = np.sum((first - first.mean()) ** 2) + np.sum((second - second.mean()) ** 2)
    half_se = math.sqrt(pooled_ss / (n - 2) * (1 / first.size + 1 / second.size))
    t = np.arange(n) - (n - 1) / 2.0
    slope = np.sum(t * (x - x.mean())) / np.sum(t * t)
    residual_ss = np.sum((x - x.mean() - slope * t) ** 2)
    trend_se = math.sqrt(residual_ss / (n - 2) / np.sum(t * t))
    return (
        _t_as_z(second.mean() - first.mean(), half_se, n - 2),
        _t_as_z(slope, trend_se, n - 2),
    )


def _t_as_z(estimate: float, std_error: float, dof: int) -> float:
    """|z| of the standard normal with the same upper tail as ``|estimate| / std_error``."""
    if estimate == 0:
        return 0.0
    if std_error == 0:  # a drift without any scatter (e.g. an exact ramp)
        return math.inf
    # log-tail keeps large t finite instead of rounding the tail probability to 0
    return float(-ndtri_exp(student_t.logsf(abs(estimate) / std_error, dof)))


# -- a run's metrics, assembled -------------------------------------------------------------------
#: Bootstrap resamples of the band centre and width: a 7 percent relative error on the errors,
#: at a tenth of the cost of a default run (32 x 32, 20000 steps).
BOOTSTRAP_SAMPLES = 100
#: Band metrics also reported for the requested transport rate (suffix ``_rate``) beside those
#: of the profile of record, the realised mass flux.
RATE_METRICS = (
    "band_center", "band_width", "width_10_90", "width_10_90_cells", "zero_crossing",
    "fit_r2", "band_at_wall", "stagnant_rows_bottom", "stagnant_rows_top",
)  # fmt: skip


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


def run_metrics(
    *, y, flux_profile, block_flux, velocity_profile, speed_profile, psi, block_series,
    wall_speed, valid, seed, vz_profile=None,
) -> dict:  # fmt: skip
    """Band, density and window metrics of one run (NaN band metrics when not ``valid``).

    The band metrics are measured on the profile of record, the realised mass flux (what the
    grains did, after the limiters), with bootstrap errors over its time blocks; the main ones
    are measured on the requested transport rate too (``RATE_METRICS``, suffix ``_rate``).
    Both judge "at rest" on the mean speed, ``|v|`` averaged over time and the row.

    ``vz_mean`` is the cubic lattice's mean z velocity over the interior rows and the averaging
    window, in units of the wall speed (nothing drives z: it measures a sideways drift); NaN on
    the square lattice and for a diverged run.
    """
    parts = []
    if valid:
        speed = speed_profile
        parts.append(band_metrics(y, flux_profile, wall_speed=wall_speed, speed=speed))
        rate = band_metrics(y, velocity_profile, wall_speed=wall_speed, speed=speed)
        parts.append({f"{k}_rate": rate[k] for k in RATE_METRICS})
        parts.append(bootstrap_band(y, block_flux, n_boot=BOOTSTRAP_SAMPLES, seed=seed % 2**32))
        parts.append(stationarity(block_series))
    else:
        undefined = undefined_metrics()
        parts.append(undefined)
        parts.append({f"{k}_rate": undefined[k] for k in RATE_METRICS})
    parts.append(density_metrics(psi[1:-1]))
    vz_mean = math.nan
    if valid and vz_profile is not None:
        vz_mean = float(np.mean(vz_profile[1:-1]) / wall_speed)
    parts.append({"vz_mean": vz_mean})
    return merged(*parts)

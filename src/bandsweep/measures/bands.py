"""Band measures of one time-averaged velocity profile: the erf fit, 10-90 width, moments.

Everything here is a pure function of NumPy arrays. A velocity profile ``v(y)`` is the signed
x velocity of the rows, averaged along the walls and over time, against ``y`` in [0, 1] across
the gap (``y = 0`` at the bottom wall, driven in -x; ``y = 1`` at the top wall, driven in +x).

The band is described three ways, from the most to the least model-dependent:

* an error-function fit ``v(y) = a + b erf((y - y_c) / w)``, the standard form of a shear band's
  velocity profile (Fenistein & van Hecke, Nature 425, 256, 2003): ``band_center = y_c`` and
  ``band_width = w``;
* the 10-90 width of the profile normalised between its plateaus (for an erf profile it is
  ``2 erfinv(0.8) w``, about ``1.8124 w``);
* the first two moments of the shear rate ``|dv/dy|`` (for an erf profile the shear rate is a
  Gaussian, so ``center_moment = y_c`` and ``width_moment = w / sqrt(2)``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import least_squares
from scipy.special import erf, erfinv

ERF_10_90 = 2.0 * float(erfinv(0.8))  # width_10_90 / band_width for an erf profile (~1.8124)
STAGNANT_LEVEL = 0.05  # a row is stagnant below this fraction of the wall speed
MIN_ROWS = 5  # four parameters of the erf fit, plus one degree of freedom
WIDTH_BOUNDS = (1e-4, 10.0)  # w > 0, and wide enough to fit a linear (band-free) profile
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


def check_y(y) -> np.ndarray:
    y = _as_profile("y", y)
    if np.any(np.diff(y) <= 0):
        raise ValueError("y must be strictly increasing")
    return y


def _check_profile(y, v) -> tuple[np.ndarray, np.ndarray]:
    y = check_y(y)
    return y, _as_profile("v", v, n=y.size)


def _wall_speed(v: np.ndarray, wall_speed) -> float:
    if wall_speed is None:
        return float(max(abs(v[0]), abs(v[-1])))
    speed = float(wall_speed)
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"wall_speed={wall_speed!r} must be a finite number > 0")
    return speed


# -- model-free measures ----------------------------------------------------------------------
def shear_rate_moments(y: np.ndarray, v: np.ndarray) -> tuple[float, float]:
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


def width_10_90_of(y: np.ndarray, v: np.ndarray) -> float:
    """Distance between the 10% and 90% points of the profile normalised between its extremes.

    With the profile oriented to rise (``w = sign(v[-1] - v[0]) v``), ``u = (w - min w) /
    (max w - min w)`` runs from 0 to 1: its extremes are the two plateaus even when the rows
    next to a wall lag behind their plateau (which normalising between the end rows would
    mistake for the transition). From the middle of the transition (the first interval where
    ``u`` reaches 0.5) the 10% point is the first crossing of 0.1 toward the start and the 90%
    point the first crossing of 0.9 toward the end, linearly interpolated: the crossings nearest
    the transition, not what the rows next to the walls do. The definition is symmetric under
    flipping the gap.

    Returns
    -------
    float
        The width in units of ``y``; NaN when both ends have the same velocity, or when a
        plateau is not on its own side of the transition.
    """
    span = v[-1] - v[0]
    if span == 0:
        return math.nan
    w = np.sign(span) * v
    u = (w - w.min()) / (w.max() - w.min())
    mid = max(int(np.argmax(u >= 0.5)), 1)  # u[mid - 1] < 0.5 <= u[mid]
    low = _first_crossing(y[: mid + 1][::-1], u[: mid + 1][::-1], 0.1, below=True)
    high = _first_crossing(y[mid - 1 :], u[mid - 1 :], 0.9, below=False)
    return float(high - low)


def _first_crossing(y: np.ndarray, u: np.ndarray, level: float, below: bool) -> float:
    """Where ``u``, walked from its first element, first reaches ``level`` (from above when
    ``below``, else from below), linearly interpolated; NaN if it never does."""
    hit = u <= level if below else u >= level
    if not hit.any():
        return math.nan
    k = int(np.argmax(hit))
    if k == 0:
        return float(y[0])
    return _crossing(y[k - 1], y[k], u[k - 1], u[k], level)


def _rise_from_end(y: np.ndarray, u: np.ndarray, level: float) -> float:
    """Where the running maximum of ``u`` (starting below ``level``) first reaches ``level``."""
    envelope = np.maximum.accumulate(u)
    k = int(np.argmax(envelope >= level))  # k >= 1: u[0] = 0 and u[-1] = 1
    return _crossing(y[k - 1], y[k], envelope[k - 1], envelope[k], level)


def _crossings(y: np.ndarray, v: np.ndarray, floor: float | None = 0.0) -> np.ndarray:
    """Where ``v`` changes sign, linearly interpolated. Rows with |v| <= ``floor`` are skipped,
    so a crossing through them interpolates between the rows either side, and a profile that
    only touches 0 does not cross. With ``floor`` None no row is skipped: only a strict sign
    change between two neighbouring rows counts (by their signs: a product of two tiny
    velocities could underflow to 0)."""
    if floor is None:
        sign = np.sign(v)
        k = np.flatnonzero(sign[:-1] * sign[1:] < 0)
    else:
        moving = np.abs(v) > floor
        y, v = y[moving], v[moving]
        k = np.flatnonzero(v[:-1] * v[1:] < 0)
    return y[k] - v[k] * (y[k + 1] - y[k]) / (v[k + 1] - v[k])


def _zero_crossing(y: np.ndarray, v: np.ndarray, near: float) -> float:
    """The sign change of ``v`` (exact zeros skipped) closest to ``near``; NaN if none."""
    candidates = _crossings(y, v)
    if candidates.size == 0:
        return math.nan
    return float(candidates[np.argmin(np.abs(candidates - near))])


def band_position(y: np.ndarray, v: np.ndarray) -> float:
    """The band's position: the strict sign change of ``v`` between neighbouring rows nearest
    mid-gap (linear interpolation), else the row where |v| is least (the paper's Figure 1d:
    "its module is almost zero"). Defined for every profile, unlike ``zero_crossing``."""
    crossings = _crossings(y, v, floor=None)
    if crossings.size == 0:
        return float(y[np.argmin(np.abs(v))])
    return float(crossings[np.argmin(np.abs(crossings - 0.5 * (y[0] + y[-1])))])


# -- error-function fit -----------------------------------------------------------------------
def erf_profile(y, offset: float, amplitude: float, center: float, width: float) -> np.ndarray:
    """The band model ``v(y) = offset + amplitude * erf((y - center) / width)``."""
    return offset + amplitude * erf((np.asarray(y, dtype=float) - center) / width)


def _erf_residuals(p: np.ndarray, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    return erf_profile(y, *p) - v


_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


def erf_slope(s):
    """d erf(s) / ds = 2 / sqrt(pi) exp(-s^2), for the fits' Jacobians."""
    return _TWO_OVER_SQRT_PI * np.exp(-s * s)


def erf_jacobian(p: np.ndarray, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    _, amplitude, center, width = p
    s = (y - center) / width
    slope = erf_slope(s) * amplitude / width
    return np.column_stack([np.ones_like(y), erf(s), -slope, -slope * s])


def _fit_bounds(y: np.ndarray) -> tuple[list[float], list[float]]:
    """Bounds of (offset, amplitude, centre, width): y_c stays in the gap, so a fit that would
    put it beyond a wall (an asymmetric profile whose short plateau the erf cannot follow)
    reports the band at that wall, not at y = -0.5."""
    low = [-np.inf, -np.inf, y[0], WIDTH_BOUNDS[0]]
    high = [np.inf, np.inf, y[-1], WIDTH_BOUNDS[1]]
    return low, high


def _erf_start(y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Starting values ``(offset, amplitude, center, width)`` for the erf fit.

    Offset and amplitude come from the end rows (the plateaus at the walls); the centre is the
    crossing of the mid-level nearest the shear-rate centre; the width is ``sqrt(2)`` times the
    shear-rate moment width (exact for an erf), but at least half the finest row spacing so a
    step between two rows still starts with a usable gradient.
    """
    offset, amplitude = 0.5 * (v[-1] + v[0]), 0.5 * (v[-1] - v[0])
    center_m, width_m = shear_rate_moments(y, v)
    if not math.isfinite(center_m):
        center_m, width_m = 0.5 * (y[0] + y[-1]), 0.25 * (y[-1] - y[0])
    center = _zero_crossing(y, v - offset, near=center_m)
    if not math.isfinite(center):
        center = center_m
    width = max(math.sqrt(2.0) * width_m, 0.5 * float(np.min(np.diff(y))))
    low, high = _fit_bounds(y)
    return np.clip([offset, amplitude, center, width], low, high)


def fit_erf(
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
    y, v = np.asarray(y, dtype=float), np.asarray(v, dtype=float)
    first = None if start is None else np.asarray(start, dtype=float).tobytes()
    return dict(fit_erf_of(y.tobytes(), v.tobytes(), first, tol))


#: A run fits its mean profile twice, for its band metrics and for the linearisation of its
#: errors (``blocks.band_block_series``): the fits of the latest inputs are kept, some
#: milliseconds of the optimiser's Python each.
FITS_KEPT = 8


@functools.lru_cache(maxsize=FITS_KEPT)
def fit_erf_of(y_bytes: bytes, v_bytes: bytes, start_bytes: bytes | None, tol: float) -> dict:
    """:func:`fit_erf` of the profile, and start, given as their float64 bytes."""
    y, v = np.frombuffer(y_bytes), np.frombuffer(v_bytes)
    start = None if start_bytes is None else np.frombuffer(start_bytes)
    failed = dict.fromkeys(_FIT_KEYS, math.nan) | {"fit_converged": False, "band_resolved": False}
    if np.ptp(v) == 0:  # no shear at all: y_c and w are undefined
        return failed
    p0 = _erf_start(y, v) if start is None else np.clip(start, *_fit_bounds(y))
    try:
        fit = least_squares(
            _erf_residuals,
            p0,
            jac=erf_jacobian,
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


def tanh_rmse(y, v) -> float:
    """Root-mean-square residual of the least-squares fit ``v(y) = a + b tanh((y - c) / w)``:
    the band's shape against a tanh, beside the erf fit's ``fit_rmse`` on the same rows.

    Unbounded Levenberg-Marquardt (scipy's ``method="lm"``, as ``curve_fit``), from the erf
    fit's start (:func:`_erf_start`); NaN for a flat profile, one of fewer rows than the
    erf fit needs (``MIN_ROWS``), or a fit that failed."""
    y, v = np.asarray(y, dtype=float), np.asarray(v, dtype=float)
    if y.size < MIN_ROWS or np.ptp(v) == 0:
        return math.nan

    def residuals(p: np.ndarray) -> np.ndarray:
        # libm's tanh, one value at a time: NumPy's vectorised tanh gave values a few ulp
        # apart for the same input in some processes (its lanes and its scalar path round
        # differently, and which one a call takes depends on more than the values), which
        # a degenerate fit's last digits then showed (the batch review: 1-2 of 288 runs)
        t = (y - p[2]) / p[3]
        return p[0] + p[1] * np.fromiter(map(math.tanh, t), float, t.size) - v

    try:
        with np.errstate(all="ignore"):  # a trial step may take w through 0: its cost is inf
            fit = least_squares(residuals, _erf_start(y, v), method="lm", max_nfev=5000)
    except (ValueError, np.linalg.LinAlgError):
        return math.nan
    if fit.status <= 0 or not np.all(np.isfinite(fit.fun)):
        return math.nan
    return float(np.sqrt(np.mean(fit.fun**2)))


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


def measured_only(fit: dict, y: np.ndarray, crosses_inside: bool = False) -> dict:
    """Replace fitted values that are not measurements by NaN, and say why.

    - centre on its bound at a wall (y[0] or y[-1]) or within half a row of that wall's row
      (closer than the lattice resolves): when the profile does not change sign among the
      interior rows, the band is at that wall, ``band_at_wall`` names it; when it does
      (``crosses_inside``: a band close to the wall, with rows running backwards beside it, that
      the erf's equal plateaus cannot follow) the position is ``zero_crossing``'s. Either way
      centre, width, offset and amplitude become NaN: the erf fitted half a band;
    - width on its upper bound: a profile with no localised band (a linear, Couette-like one);
    - width below half a row (``band_resolved`` False): the band is a step between two rows and
      the width is where the optimiser stopped, so it is NaN; the centre lies between the rows.

    ``fit_on_bound`` is True in the first two cases; ``band_near_wall`` names the wall in the
    second part of the first one.
    """
    out = dict(fit) | {"band_at_wall": "", "band_near_wall": "", "fit_on_bound": False}
    if not fit["fit_converged"]:
        return out
    gap = y[-1] - y[0]
    center, width = fit["band_center"], fit["band_width"]
    reach = (0.5 * (y[1] - y[0]), 0.5 * (y[-1] - y[-2]))
    at = [
        center - y[0] <= max(reach[0], ON_BOUND_TOL * gap),
        y[-1] - center <= max(reach[1], ON_BOUND_TOL * gap),
    ]
    if any(at):
        side = "band_near_wall" if crosses_inside else "band_at_wall"
        out[side] = WALL_NAMES[at.index(True)]
    if any(at) or width >= WIDTH_BOUNDS[1] * (1 - ON_BOUND_TOL):
        out["fit_on_bound"] = True
        out.update(dict.fromkeys(_ERF_PARAMS, math.nan))
    elif not fit["band_resolved"]:
        out["band_width"] = math.nan
    return out


def wall_decay_length(v: np.ndarray, wall: str) -> float:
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


#: A row's mean velocity counts as zero when below this fraction of the wall speed: the time
#: mean of a row held at rest by static friction is its transport noise averaged over nx
#: (steps - warmup) draws, ~1e-4 of the wall speed at the defaults (docs/model.md).
ZERO_LEVEL = 1e-3


def at_rest_level(wall_speed: float, noise_speed: float = 0.0) -> float:
    """The mean speed below which a row is at rest: STAGNANT_LEVEL of the wall speed above
    what the transport noise alone gives a cell that does not move (``noise_speed``)."""
    return STAGNANT_LEVEL * wall_speed + noise_speed


def stagnant_rows(speed: np.ndarray, level: float) -> int:
    """Contiguous rows from the first one whose speed is below ``level``."""
    moving = speed >= level
    return int(np.argmax(moving)) if moving.any() else int(moving.size)


def band_metrics(
    y, v, wall_speed: float | None = None, speed=None, noise_speed: float = 0.0
) -> dict[str, float | bool | str]:
    """Position and width of the shear band in a velocity profile.

    Parameters
    ----------
    y : array_like, shape (n,)
        Row positions across the gap, strictly increasing, n >= 5. A run passes its interior
        rows (the glued wall rows are boundary conditions, not measurements).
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
        ``zero_crossing``, ``zero_crossings``
            The sign change of ``v`` (linear interpolation, rows with |v| below 1e-3 of the wall
            speed skipped), NaN when there is none or more than one (their count: a profile
            that changes sign several times has no single band position).
        ``stagnant_fraction``
            Fraction of the rows at rest: mean speed below
            ``0.05 wall_speed + noise_speed`` (NaN when the wall speed is 0). The mean speed is
            ``speed`` when given (``|v|`` averaged over time and the row, so that cells that
            chatter in place do not count as at rest), else |v|; ``noise_speed`` is the mean
            speed that the transport noise alone gives a cell at rest (sigma_psi sqrt(2/pi)).
        ``stagnant_rows_bottom``, ``stagnant_rows_top``
            Rows at rest by the same test, contiguous from the first (last) row.
        ``width_10_90_cells``, ``band_width_cells``
            ``width_10_90`` and ``w`` in rows (lattice cells), for comparing gaps of different
            height.
        ``band_at_wall``, ``band_near_wall``, ``fit_on_bound``, ``wall_decay_length``
            ``"bottom"`` or ``"top"`` when the fitted centre sits on (within half a row of) the
            bound at that wall and the profile does not change sign inside (else ``""``);
            ``band_near_wall`` the same when it does (a band close to the wall, rows running
            backwards beside it: its position is ``zero_crossing``); ``fit_on_bound`` when the
            centre or the width sits on a bound (the erf parameters are then NaN: no metric is a
            value pinned to a bound). For a band at
            a wall, ``wall_decay_length`` is the distance in rows from the profile's row next to
            that wall to where the velocity has covered 1 - 1/e of its change across the
            profile (NaN otherwise).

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
    center_m, width_m = shear_rate_moments(y, v)
    level = at_rest_level(scale, float(noise_speed))
    rows_bottom: float  # rows at rest, or NaN
    rows_top: float
    if scale > 0:
        stagnant = float(np.mean(mean_speed < level))
        rows_bottom = stagnant_rows(mean_speed, level)
        rows_top = stagnant_rows(mean_speed[::-1], level)
    else:
        stagnant, rows_bottom, rows_top = math.nan, math.nan, math.nan
    crossings = _crossings(y, v, ZERO_LEVEL * float(max(abs(v[0]), abs(v[-1]))))
    inside = bool(np.any((crossings > y[0]) & (crossings < y[-1])))
    fit = measured_only(fit_erf(y, v), y, crosses_inside=inside)
    wall = fit["band_at_wall"]
    width = width_10_90_of(y, v)
    row = float(np.mean(np.diff(y)))
    return fit | {
        "width_10_90": width,
        "width_10_90_cells": width / row,
        "band_width_cells": fit["band_width"] / row,
        "center_moment": center_m,
        "width_moment": width_m,
        "zero_crossing": float(crossings[0]) if crossings.size == 1 else math.nan,
        "zero_crossings": int(crossings.size),
        "stagnant_fraction": stagnant,
        "stagnant_rows_bottom": rows_bottom,
        "stagnant_rows_top": rows_top,
        "wall_decay_length": wall_decay_length(v, wall) if wall else math.nan,
    }


# --- the band criterion of a run, on its metrics (a runs table or a dict of columns) ---

#: A band is a localised transition: an erf fit that converged inside the gap (not on a bound)
#: and explains at least 90 percent of the profile's variance (``fit_r2``), and a 10-90
#: transition narrower than a third of the gap, so that at least two thirds of the gap move
#: with one wall or the other to within 10 percent: most of the material moves as blocks and
#: the shear is confined to a minority of it. (A linear, Couette-like profile spans 0.8 of the
#: gap; the default complete model at 32 x 32 spans 0.45.)
BAND_MAX_WIDTH = 1.0 / 3.0
BAND_MIN_R2 = 0.9
#: ... and the cells of a row move together: a time-averaged profile of rows whose cells
#: chatter (reverse their x rate from step to step, or move against their row) can be fitted
#: by an erf with R^2 near 1 and is a mixture, not a band (issue 18: epsilon = 1e-3, F2 = 0,
#: centre 0.86, R^2 0.998 beside 21 percent of cells reversing per step). Measured at 32 x 32
#: (docs/model.md, "Chatter and row coherence"): 0.2 percent reverse and 99.8 percent move
#: with their row at the defaults, 19-21 and 68-72 percent at epsilon = 1e-3; the bounds sit
#: in that gap.
BAND_MAX_REVERSAL = 0.05
BAND_MIN_COHERENCE = 0.9


def has_band(runs):
    """The band criterion of a run: ok, erf fit converged inside the gap (not on a bound) with
    R^2 >= BAND_MIN_R2, a transition (``width_10_90``) narrower than BAND_MAX_WIDTH of the
    gap, and rows whose cells move together: at most BAND_MAX_REVERSAL of the cells reverse
    per step (``reversal_share``) and at least BAND_MIN_COHERENCE move with their row
    (``row_coherence``). All on the profile of record, the realised mass flux. Tables written
    before the two shares were measured (NaN, or no column) are judged without them."""
    ok = (runs["status"] == "ok").to_numpy()
    fit = runs["fit_converged"].fillna(False).astype(bool).to_numpy().copy()
    if "fit_on_bound" in runs:
        fit &= ~runs["fit_on_bound"].fillna(False).astype(bool).to_numpy()
    r2 = runs["fit_r2"].to_numpy(dtype=float)
    width = runs["width_10_90"].to_numpy(dtype=float)
    band = ok & fit & (r2 >= BAND_MIN_R2) & (width <= BAND_MAX_WIDTH)
    for name, chatters in (
        ("reversal_share", lambda x: x > BAND_MAX_REVERSAL),
        ("row_coherence", lambda x: x < BAND_MIN_COHERENCE),
    ):
        if name in runs:
            share = runs[name].to_numpy(dtype=float)
            band &= ~(np.isfinite(share) & chatters(share))
    return band

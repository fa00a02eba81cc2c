"""Measures over the time blocks of a run: errors of the band measures that count the blocks'
correlation in time, and the convergence check of the averaging window.

A run's averaging window is cut into many short time blocks (``run.N_BLOCKS``), each with its
own mean profile. Two steps turn them into errors:

1. **Per-block values by the delta method.** Each band measure ``theta`` of the window's mean
   profile ``v`` (the erf fit's centre and width, the 10-90 width, the band position) is
   linearised about ``v``: block ``b`` gets ``theta_b = theta(v) + grad theta(v) . (v_b - v)``.
   The gradient of the erf parameters is the least-squares pseudo-inverse of the fit's
   Jacobian (no refit); that of the model-free measures, a central difference over the rows.
   The series ``theta_b`` has the window's value as its mean, and its fluctuations are those
   of ``theta`` to first order, without the bias a fit of each noisy block would carry.
2. **The error of a correlated mean.** The blocks are short (tens of steps) and strongly
   correlated, so their scatter is not an error. The integrated autocorrelation time ``tau``
   of the series (in blocks; Sokal's adaptive window as :mod:`emcee.autocorr` computes it)
   sets the effective number of independent blocks, ``n / tau``, and the error of the mean is
   ``s sqrt(tau / n) / sqrt(1 - tau / n)`` (``s`` the blocks' standard deviation; the last
   factor undoes the shrinking of ``s`` about a mean that is itself estimated).

The window is judged converged (:func:`convergence`) when no band measure, nor the mean
speed or the density spread, differs between its halves by ``DRIFT_Z_MAX`` or more of its
correlated error. A trend test and the start of the stationary part found by Chodera's method
(J. Chem. Theory Comput. 12, 1799, 2016: the start ``t0`` that maximises the effective number
of independent blocks after it) are reported beside the verdict, not part of it.
docs/model.md ("Errors and convergence") says what was measured to choose these, and the
known limits.
"""

from __future__ import annotations

import math

import numpy as np
from emcee.autocorr import auto_window, function_1d
from scipy.special import ndtri_exp, stdtr, stdtrit

from bandsweep.measures.bands import (
    band_position,
    check_y,
    erf_jacobian,
    fit_erf,
    measured_only,
    width_10_90_of,
)

#: Largest acceptable |z| of a drift (half-split or trend) against its correlated error.
DRIFT_Z_MAX = 3.0
#: Fewest blocks a convergence check or an error needs (two per half, and a usable tau).
MIN_STATIONARITY_BLOCKS = 8
#: Sokal's window constant: the autocorrelation function is summed up to the first lag M with
#: M >= C tau(M) (emcee's default; 5 keeps the window's noise low when tau is ~n/10).
AUTOCORR_WINDOW = 5.0
#: The fewest effective independent blocks a window is taken to hold: tau is capped at
#: n / MIN_EFFECTIVE_BLOCKS (below two, no variance could be measured at all).
MIN_EFFECTIVE_BLOCKS = 2.0
#: The fewest independent band positions a window must hold for its errors and its
#: convergence to be judged: with fewer, the band has not wandered through its range often
#: enough for either (measured: at 64 x 64 and 80000 steps the median window holds 3.2, and
#: the stated errors there are half the seed scatter), and both are withheld.
MIN_JUDGED_BLOCKS = 4.0
#: The widest summation window of the autocorrelation function, as a share of the series:
#: beyond a quarter the estimate is mostly noise and its bias correction large.
MAX_WINDOW_SHARE = 0.25
#: Candidate starts of the stationary part tried by :func:`stationary_start`, per window.
EQUILIBRATION_CANDIDATES = 40
#: The band measures that get correlated errors (``*_err``), in the order of their series.
ERROR_MEASURES = (
    "band_center", "band_width", "width_10_90", "width_10_90_cells", "band_position"
)  # fmt: skip
#: The band measures whose ``*_err`` is withheld (NaN), their within-run error kept as
#: ``*_within_err``: it does not cover their seed scatter (docs/model.md).
WITHHELD_MEASURES = ("band_width", "width_10_90", "width_10_90_cells")
#: The band measures whose drift the convergence check tests.
DRIFT_MEASURES = ("band_center", "band_position", "width_10_90")
#: The band measures a symmetric cell's check holds to its centre of symmetry.
SYMMETRIC_MEASURES = ("band_center", "band_position")
#: A band this close to the centre (in units of the gap) sits on it: the rounding of a run
#: without noise, whose series have no scatter at all.
CENTRE_ROUNDING = 1e-9
_ERF_PARAMS = ("erf_offset", "erf_amplitude", "band_center", "band_width")


def _check_blocks(y, block_v) -> tuple[np.ndarray, np.ndarray]:
    y = check_y(y)
    block_v = np.asarray(block_v, dtype=float)
    if block_v.ndim != 2 or block_v.shape[1] != y.size or block_v.shape[0] < 1:
        raise ValueError(
            f"block_v must have shape (n_blocks, {y.size}) to match y, got {block_v.shape}"
        )
    if not np.all(np.isfinite(block_v)):
        raise ValueError("block_v must be finite (found NaN or inf)")
    return y, block_v


# -- per-block values of the band measures (delta method) ----------------------------------------
def band_block_series(y, block_v, mean_v=None) -> dict[str, np.ndarray]:
    """Per-block values of each of :data:`ERROR_MEASURES`, linearised about the mean profile.

    Parameters
    ----------
    y : array_like, shape (n,)
        Row positions, strictly increasing.
    block_v : array_like, shape (n_blocks, n)
        The velocity profile of each time block.
    mean_v : array_like, shape (n,), optional
        The window's mean profile (the blocks' weighted mean); default the plain mean.

    Returns
    -------
    dict
        One array of ``n_blocks`` values per measure, ``theta(mean_v) + grad theta . (v_b -
        mean_v)``; all NaN where the measure is not defined on ``mean_v`` (the erf centre and
        width of a band at a wall or of no band, the width of a band narrower than a row), so
        that no error is given for a value that is not reported.
    """
    y, block_v = _check_blocks(y, block_v)
    v = block_v.mean(axis=0) if mean_v is None else np.asarray(mean_v, dtype=float)
    deviations = block_v - v
    nan = np.full(block_v.shape[0], math.nan)
    out = dict.fromkeys(ERROR_MEASURES, nan)
    raw = fit_erf(y, v)
    fit = measured_only(raw, y)
    if raw["fit_converged"] and math.isfinite(fit["band_center"]):
        p = np.array([raw[k] for k in _ERF_PARAMS])
        # the fit's response to a change dv of the profile: dp = pinv(J) dv (Gauss-Newton)
        response = np.linalg.pinv(erf_jacobian(p, y, v))
        blocks_p = p + deviations @ response.T
        linear = _responds_linearly(y, block_v, deviations, p, blocks_p)
        if 2 in linear:
            out["band_center"] = blocks_p[:, 2]
        if 3 in linear and fit["band_resolved"]:
            out["band_width"] = blocks_p[:, 3]
    cells = 1.0 / float(np.mean(np.diff(y)))
    width = _linearised(width_10_90_of, y, v, deviations)
    out["width_10_90"] = width
    out["width_10_90_cells"] = width * cells
    out["band_position"] = _linearised(band_position, y, v, deviations)
    return out


def _responds_linearly(y, block_v, deviations, p: np.ndarray, blocks_p: np.ndarray) -> list:
    """Which of the erf centre and width (indices 2 and 3 of ``p``) respond linearly at the
    scale of the window mean's own fluctuation: the mean profile moved along the farthest
    block's deviation, scaled to one standard deviation of a mean of ``n`` blocks (``1 /
    sqrt(n)`` of it), and refitted (one fit, started from the mean's), must land where the
    linearisation puts it, to within half of the larger of the two moves (and 1e-6 of the
    gap). A fit near degeneracy (an amplitude near 0, a width near its bound) responds far
    from linearly, and its linearised values, of any size, are no errors (measured: centre
    errors up to 3e11 in the claims search before this check). Not a single block's refit: at
    50 steps a block's own noise moves the width nonlinearly in a well-defined band too."""
    n = deviations.shape[0]
    far = int(np.argmax(np.sum(deviations**2, axis=1)))
    scale = min(1.0, 1.0 / math.sqrt(n))
    mean_v = block_v[far] - deviations[far]
    refit = fit_erf(y, mean_v + scale * deviations[far], p)
    if not refit["fit_converged"]:
        return []
    linear = []
    for k, name in ((2, "band_center"), (3, "band_width")):
        predicted, landed = scale * (blocks_p[far, k] - p[k]), refit[name] - p[k]
        if abs(predicted - landed) <= 0.5 * max(abs(predicted), abs(landed)) + 1e-6:
            linear.append(k)
    return linear


def _linearised(measure, y: np.ndarray, v: np.ndarray, deviations: np.ndarray) -> np.ndarray:
    """``measure(y, v) + grad . deviations`` with the gradient by central differences. The
    model-free measures are piecewise linear in ``v`` (interpolated crossings), so a small
    step gives their exact local slope."""
    value = measure(y, v)
    if not math.isfinite(value):
        return np.full(deviations.shape[0], math.nan)
    step = 1e-7 * max(float(np.ptp(v)), 1e-300)
    grad = np.empty(v.size)
    for i in range(v.size):
        up, down = v.copy(), v.copy()
        up[i] += step
        down[i] -= step
        grad[i] = (measure(y, up) - measure(y, down)) / (2.0 * step)
    if not np.all(np.isfinite(grad)):
        return np.full(deviations.shape[0], math.nan)
    return value + deviations @ grad


# -- the error of a correlated mean --------------------------------------------------------------
def _window(x: np.ndarray) -> tuple[np.ndarray, int]:
    """The normalised autocorrelation function of ``x`` and Sokal's window for it."""
    acf = function_1d(x)
    return acf, int(auto_window(2.0 * np.cumsum(acf) - 1.0, AUTOCORR_WINDOW))


def _judgeable(x: np.ndarray) -> bool:
    return x.size >= MIN_STATIONARITY_BLOCKS and bool(np.all(np.isfinite(x))) and np.ptp(x) > 0


def autocorrelation_time(x, window: int | None = None, means: int = 1) -> float:
    """Integrated autocorrelation time of a series, in samples (1 for white noise).

    Sokal's estimator, ``1 + 2 sum_{k=1..M} rho_k``, on the normalised autocorrelation
    function of :func:`emcee.autocorr.function_1d`, over the window ``M`` that
    :func:`emcee.autocorr.auto_window` picks (window constant :data:`AUTOCORR_WINDOW`) unless
    ``window`` is given, capped at :data:`MAX_WINDOW_SHARE` of the series; then corrected to
    first order for its bias on a short series (:func:`_unbiased_tau`). At least 1; NaN for a
    constant series, a non-finite one or one of fewer than :data:`MIN_STATIONARITY_BLOCKS`.
    ``means`` > 1 says that ``x`` are residuals about that many means fitted to stretches of
    the series (the halves of a drift test): the bias is then that of a series ``means``
    times shorter.
    """
    x = np.asarray(x, dtype=float)
    if not _judgeable(x):
        return math.nan
    acf, own = _window(x)
    return _windowed_tau(acf, own if window is None else window, x.size // means)


def _windowed_tau(acf: np.ndarray, window: int, n: int) -> float:
    """Sokal's estimate over ``window`` lags (capped at :data:`MAX_WINDOW_SHARE` of ``acf``),
    unbiased for a series of ``n``: the part of :func:`autocorrelation_time` after the ACF."""
    m = max(1, min(window, int(MAX_WINDOW_SHARE * acf.size)))
    tau_hat = max(1.0, 2.0 * float(acf[: m + 1].sum()) - 1.0)
    return _unbiased_tau(tau_hat, m, n)


def _unbiased_tau(tau_hat: float, window: int, n: int) -> float:
    """The autocorrelation time whose windowed estimate is expected to be ``tau_hat``.

    The sample autocorrelation of a series of ``n`` about its own mean is low by about the
    variance of that mean at every lag, ``tau / n``, and the estimator's ``1/n`` normalisation
    shrinks lag ``k`` by ``1 - k/n``: summed over the window of ``M`` lags, ``E[tau_hat] - 1
    = (tau - 1 - (tau^2 - 1) / (2n) - 2 M tau / n) / (1 - tau / n)`` to first order in
    ``tau / n`` (the ``tau^2`` term is an exponential decay's, ``sum_k k rho_k = (tau^2 - 1)
    / 4``). At ``n / tau = 20`` and ``M = 5 tau`` the raw estimate is 0.55 of ``tau``, so an
    error from it would be 1.35x too small. Solved for ``tau`` (the root that tends to
    ``tau_hat`` for long series); when ``tau_hat`` is above what any ``tau`` is expected to
    give (the series holds only a few correlation times), the ``tau`` of that largest
    expected value, a lower bound.
    """
    a = 0.5 / n
    b = -1.0 + (2.0 * window - tau_hat + 1.0) / n
    c = tau_hat - 0.5 / n
    disc = b * b - 4.0 * a * c
    tau = -b / (2.0 * a) if disc < 0 else (-b - math.sqrt(disc)) / (2.0 * a)
    return min(max(1.0, tau), n / MIN_EFFECTIVE_BLOCKS)


def correlated_error(x, window: int | None = None) -> tuple[float, float]:
    """Standard error of the mean of a correlated series, and its autocorrelation time.

    ``s sqrt(tau / n) / sqrt(1 - tau / n)``: ``n / tau`` independent samples
    (:func:`autocorrelation_time`, over ``window`` lags when given), and the sample variance
    ``s^2`` (ddof=1) corrected for the mean being estimated from the same correlated samples
    (its expectation is ``sigma^2 (1 - tau / n)`` to first order in ``tau / n``).

    Returns
    -------
    (float, float)
        The error (NaN when the series is too short or not finite; 0 for a constant series)
        and ``tau`` (samples).
    """
    x = np.asarray(x, dtype=float)
    if x.size < MIN_STATIONARITY_BLOCKS or not np.all(np.isfinite(x)):
        return math.nan, math.nan
    if np.ptp(x) == 0:
        return 0.0, 1.0
    tau = autocorrelation_time(x, window)
    n_eff = x.size / tau
    err = float(x.std(ddof=1)) * math.sqrt(1.0 / n_eff / (1.0 - 1.0 / n_eff))
    return err, tau


def common_window(series: dict[str, np.ndarray]) -> int:
    """The widest of Sokal's windows over the judgeable series: one window for all the band
    measures of a run, so that a measure whose fast fluctuations hide a slower part that the
    band's other measures show (the erf width and the 10-90 width, beside the centre) is
    summed over the lags where that part lives."""
    windows = [_window(x)[1] for x in series.values() if _judgeable(np.asarray(x, dtype=float))]
    return max(windows, default=1)


# -- convergence of the window -------------------------------------------------------------------
def stationary_start(x) -> int:
    """The first block of the stationary part of a series, by Chodera's method.

    Of :data:`EQUILIBRATION_CANDIDATES` evenly spaced starts ``t0`` in the first half, the one
    that maximises the effective number of independent samples after it, ``(n - t0) /
    tau(x[t0:])`` (J. Chem. Theory Comput. 12, 1799, 2016; what
    ``pymbar.timeseries.detect_equilibration`` does). A transient inflates ``tau`` of every
    start before its end, so the maximum falls after it. 0 when the series cannot be judged.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 * MIN_STATIONARITY_BLOCKS or not np.all(np.isfinite(x)):
        return 0
    starts = np.unique(np.linspace(0, n // 2, EQUILIBRATION_CANDIDATES).astype(int))
    best, best_eff = 0, -math.inf
    for t0, tau in zip(starts, _suffix_taus(x, starts), strict=True):
        eff = (n - t0) / tau if math.isfinite(tau) else -math.inf
        if eff > best_eff:
            best, best_eff = int(t0), eff
    return best


def _suffix_taus(x: np.ndarray, starts: np.ndarray) -> list[float]:
    """``autocorrelation_time(x[t0:])`` of each start, bit for bit, in one FFT and one inverse
    per padded length instead of a pair per start (tests/test_metrics.py checks them against
    the calls one by one). ``x`` is finite and every suffix at least
    :data:`MIN_STATIONARITY_BLOCKS` long (what :func:`stationary_start` checks).

    :func:`emcee.autocorr.function_1d`'s steps on a stack of the suffixes: each less its mean,
    zero-padded to twice the power of two at or above its length (two lengths among the
    candidates of :func:`stationary_start`), transformed row by row (NumPy's FFT of a stack is
    that of each row), ``f conj(f)``, transformed back, the real part over the suffix's length
    divided by its lag 0; then Sokal's window (:func:`_auto_windows`) and :func:`_windowed_tau`
    as :func:`autocorrelation_time` has them. A call per start cost some hundred microseconds
    of Python each, 200 of them a run: most of the time of its convergence check.
    """
    taus = [math.nan] * len(starts)
    # x is finite and every suffix long enough (stationary_start): judgeable unless constant
    varies = np.maximum.accumulate(x[::-1])[::-1] > np.minimum.accumulate(x[::-1])[::-1]
    groups: dict[int, list[int]] = {}
    for r, t0 in enumerate(starts):
        if varies[t0]:
            groups.setdefault(_next_pow_two(x.size - int(t0)), []).append(r)
    for size, rows in groups.items():
        lengths = np.array([x.size - int(starts[r]) for r in rows])
        padded = np.zeros((len(rows), 2 * size))
        for k, r in enumerate(rows):
            suffix = x[starts[r] :]
            padded[k, : suffix.size] = suffix - np.mean(suffix)
        f = np.fft.fft(padded, axis=1)
        # named, not ``f * np.conjugate(f)``: on a stack above 256 KiB NumPy would reuse that
        # temporary in place, conj(f) * f, which rounds apart from function_1d's f * conj(f)
        conj = np.conjugate(f)
        acf = np.fft.ifft(f * conj, axis=1).real[:, : lengths.max()]
        acf /= acf[:, :1].copy()
        windows = _auto_windows(2.0 * np.cumsum(acf, axis=1) - 1.0, lengths)
        for k, r in enumerate(rows):
            taus[r] = _windowed_tau(acf[k, : lengths[k]], int(windows[k]), int(lengths[k]))
    return taus


def _next_pow_two(n: int) -> int:
    return 1 << max(0, n - 1).bit_length()


def _auto_windows(taus: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """:func:`emcee.autocorr.auto_window` (constant :data:`AUTOCORR_WINDOW`) of each row's
    first ``lengths`` entries: the first lag ``M`` with ``M >= c tau(M)`` (0 if every lag is
    below, as there), else the last lag."""
    lag = np.arange(taus.shape[1])
    inside = lag < lengths[:, None]
    below = (lag < AUTOCORR_WINDOW * taus) & inside
    reached = ~below & inside
    first = np.where(reached.any(axis=1), np.argmax(reached, axis=1), 0)
    return np.where(below.any(axis=1), first, lengths - 1)


def convergence(series: dict[str, np.ndarray], z_max: float = DRIFT_Z_MAX) -> dict:
    """Whether the window's block series look converged, and from which block.

    Parameters
    ----------
    series : dict of name -> array, shape (n_blocks,)
        Per-block values: the band measures (:func:`band_block_series`) and window quantities
        such as the mean speed. An all-NaN series (a measure the run does not report) is
        skipped; a series with some NaN blocks is judged on its finite ones.
    z_max : float
        Largest acceptable drift ``|z|``.

    Returns
    -------
    dict
        ``stationary`` (bool): no judged series' second half differs from its first by
        ``z_max`` or more of its correlated error; ``drift_z``, that largest half-split
        ``|z|`` (also as ``half_z``); ``trend_z``, the largest ``|z|`` of a line's slope
        through the blocks (reported, not part of the verdict); ``stationary_block``: the
        latest first block of a stationary part over the series (:func:`stationary_start`;
        0 when all of the window looks stationary).

    Notes
    -----
    Each statistic is read against its error with the blocks' correlation counted (their
    autocorrelation time, from the residuals about the halves' means or the line, so that the
    drift tested does not inflate it) as a Student t with ``n / tau - 2`` degrees of freedom,
    reported as the normal ``z`` of the same tail. Measured on 144 runs of 2000 to 64000 steps
    against runs four times longer (docs/model.md, "Errors and convergence"), the half-split
    test at ``z_max = 3`` caught 90 percent of the windows that had not converged and flagged
    14 percent of those that had (8 percent from 8000 steps on); the trend test and Chodera's
    start, made part of the verdict, raised the false alarms to 21 and 39 percent for at most
    4 percent more caught, so they are reported, not judged on. A window with fewer than
    :data:`MIN_STATIONARITY_BLOCKS` blocks in a series, or in which no series can be judged,
    is not stationary (NaN z-scores).
    """
    half, trend, start = [], [], 0
    for x in series.values():
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        if x.size < MIN_STATIONARITY_BLOCKS:
            return _not_judged()
        h, t = _drift_z(x)
        half.append(h)
        trend.append(t)
        start = max(start, stationary_start(x))
    if not half or np.isnan(half).any() or np.isnan(trend).any():
        return _not_judged()
    half_z, trend_z = float(np.max(half)), float(np.max(trend))
    return {
        "stationary": bool(half_z < z_max),
        "drift_z": half_z,
        "half_z": half_z,
        "trend_z": trend_z,
        "stationary_block": start,
    }


def _not_judged() -> dict:
    nan = math.nan
    return {
        "stationary": False, "drift_z": nan, "half_z": nan, "trend_z": nan,
        "stationary_block": 0,
    }  # fmt: skip


def _drift_z(x: np.ndarray) -> tuple[float, float]:
    """|z| of the half-split difference and of the trend of one series, correlation counted.

    Each statistic's variance is that of its residuals (about the halves' means, about the
    line: the drift tested does not inflate it) times their autocorrelation time, corrected
    for a bias that two fitted means make twice that of one (``means=2``). Measured on
    stationary AR(1) series of 200 blocks and 10 to 40 independent ones, the 3-sigma tests
    then alarm on 0 to 1 percent of them (tests/test_metrics.py).
    """
    n = x.size
    first, second = x[: n // 2], x[n // 2 :]
    step = float(second.mean() - first.mean())
    t = np.arange(n) - (n - 1) / 2.0
    slope = float(np.sum(t * (x - x.mean())) / np.sum(t * t))
    halves = np.concatenate([first - first.mean(), second - second.mean()])
    line = x - x.mean() - slope * t
    return (
        _z(step, *_residual_variance(halves, 1 / first.size + 1 / second.size)),
        _z(slope, *_residual_variance(line, 1 / float(np.sum(t * t)))),
    )


def _residual_variance(residuals: np.ndarray, scale: float) -> tuple[float, float]:
    """The variance of a statistic that is ``scale`` times a sum of white residuals, with
    their correlation counted, and its degrees of freedom."""
    if np.ptp(residuals) == 0:
        return 0.0, 1.0
    tau = autocorrelation_time(residuals, means=2)
    n_eff = residuals.size / tau
    var = float(np.sum(residuals**2)) / (residuals.size - 2) * tau / (1.0 - 2.0 / n_eff)
    return var * scale, max(n_eff - 2.0, 1.0)


def _z(estimate: float, variance: float, dof: float) -> float:
    """|z| of the standard normal with the tail of the Student t ``|estimate| / sqrt(var)``."""
    if estimate == 0:
        return 0.0
    if variance == 0:  # a drift without any scatter (an exact ramp or step)
        return math.inf
    t = abs(estimate) / math.sqrt(variance)
    # log-tail keeps large t finite instead of rounding the tail probability to 0
    return float(-ndtri_exp(_t_logsf(t, dof)))


def _t_logsf(t: float, dof: float) -> float:
    """``scipy.stats.t.logsf(t, dof)``, bit for bit (tests/test_metrics.py), by its own formula:
    the log of the upper tail ``stdtr(dof, -t)`` above the median, else ``log1p`` of the lower
    one. The distribution's argument checks and broadcasting cost half a millisecond a call,
    ten calls a run."""
    if math.isnan(t) or math.isnan(dof):
        return math.nan  # the distribution's "bad value"
    x = np.array([t])  # an array of one, as the distribution evaluates it
    with np.errstate(divide="ignore"):
        if t > stdtrit(dof, 0.5):
            return float(np.log(stdtr(dof, -x))[0])
        return float(np.log1p(-stdtr(dof, x))[0])


# -- a run's window, measured ------------------------------------------------------------------
def symmetry_z(
    series: dict[str, np.ndarray],
    centre: float,
    window: int,
    errors: dict[str, tuple[float, float]] | None = None,
) -> float:
    """How far the band sits from the centre a symmetric cell puts it at: the largest |z| of
    the means of the :data:`SYMMETRIC_MEASURES`' per-block series from ``centre``, each against
    its correlated error over ``window`` lags (:func:`correlated_error`), read as a Student t
    with ``n / tau - 1`` degrees of freedom (at least ``MIN_JUDGED_BLOCKS - 1``) and given as
    a normal deviate. The error is the within-run one even where the window's errors are
    withheld (``n_eff`` below :data:`MIN_JUDGED_BLOCKS`): there it is too small, which can
    only make a displaced band look more displaced, and such a window has not converged either
    way. 0 for a series without scatter on the centre (a run without noise); NaN when no
    measure has an error (a band at a wall has no centre, a profile that never moved no
    position). ``errors`` are the series' ``(error, tau)`` over ``window`` where the caller
    has them already (:func:`window_metrics` does), else they are computed here.
    """
    zs = []
    for name in SYMMETRIC_MEASURES:
        x = np.asarray(series[name], dtype=float)
        err, tau = correlated_error(x, window) if errors is None else errors[name]
        if not math.isfinite(err):
            continue
        offset = float(x.mean()) - centre
        if err == 0.0 and abs(offset) <= CENTRE_ROUNDING:
            zs.append(0.0)  # a run without noise, its band on the centre to rounding
            continue
        # below MIN_JUDGED_BLOCKS the Student t's own few degrees of freedom would let a band
        # held 0.2 of the gap off the centre pass (the second review: t tails of 1-2 degrees
        # of freedom never reach 3); the window then has the fewest a judged one may have
        dof = max(x.size / tau, MIN_JUDGED_BLOCKS) - 1.0
        zs.append(_z(offset, err * err, dof))
    return max(zs, default=math.nan)


def window_metrics(
    y,
    block_v,
    mean_v,
    block_steps: float,
    window_start: int,
    series: dict[str, np.ndarray],
    centre: float | None = None,
) -> dict:
    """The errors and the convergence check of a run's averaging window.

    Parameters
    ----------
    y, block_v, mean_v
        As for :func:`band_block_series` (the interior rows of the profile of record).
    block_steps : float
        Steps per block.
    window_start : int
        The step at which the window starts (the end of the warm-up).
    series : dict of name -> array, shape (n_blocks,)
        Further per-block quantities whose drift is checked (the mean speed, the density
        spread).
    centre : float, optional
        Where the cell's symmetry puts the band (in ``y``), when it has one (the Couette cell
        with equal wall forces: 0.5): the window is then stationary only if the band sits
        there within ``DRIFT_Z_MAX`` of its correlated error too (:func:`symmetry_z`; a band
        held off the centre for longer than the window passes every drift test, docs/model.md).

    Returns
    -------
    dict
        ``<measure>_err`` for each of :data:`ERROR_MEASURES` (:func:`correlated_error` of its
        per-block series over the :func:`common_window` of all of them; NaN where the measure
        is not reported), ``band_tau`` (the band position's autocorrelation time, in steps:
        every profile has a band position) and ``n_eff`` (the window's effective number of
        independent blocks, ``n_blocks / tau`` of the band position); :func:`convergence`'s
        keys (tested on the band measures of :data:`DRIFT_MEASURES` and on ``series``) with
        ``stationary_block`` given as ``stationary_from``, the step from which the window
        looks stationary, and ``window_start``. With fewer than :data:`MIN_JUDGED_BLOCKS`
        independent band positions in the window the errors are NaN: the window is too short
        for them to be a claim (the drift test still judges it). ``symmetry_z`` is
        :func:`symmetry_z` (NaN without a ``centre``). The ``*_err`` of the
        :data:`WITHHELD_MEASURES` (the erf and 10-90 widths) are always NaN and their errors
        are ``*_within_err``: no error from one run's blocks covers the widths' seed scatter
        (docs/model.md).
    """
    band = band_block_series(y, block_v, mean_v)
    window = common_window(band)
    out: dict = {}
    gap = float(np.ptp(y))
    found: dict[str, tuple[float, float]] = {}  # (error, tau) of each measure's series
    for name in ERROR_MEASURES:
        found[name] = correlated_error(band[name], window)
        err = found[name][0]
        # an error beyond the measure's whole range (the gap, or its rows) is no measurement:
        # a linearisation that does not hold (a profile with no shape to speak of)
        span = gap / float(np.mean(np.diff(y))) if name.endswith("_cells") else gap
        out[f"{name}_err"] = err if err <= span else math.nan
    # The widths' within-run errors are kept apart and their *_err withheld: measured on 32
    # seeds (docs/model.md, "Errors and convergence") the erf width's is 1.4-4x below the
    # seeds' scatter at 20000 and at 128000 steps alike, the 10-90 width's 1.1-8.8x over the
    # runs that pass their check (2.0 at 64 x 64), from a slow part of the bulk and states of
    # the band that outlive the window; an error bar that small is a wrong claim.
    for name in WITHHELD_MEASURES:
        out[f"{name}_within_err"] = out[f"{name}_err"]
        out[f"{name}_err"] = math.nan
    # the band position's tau, from its error's own estimate (1 for a band held in place)
    tau = found["band_position"][1]
    out["band_tau"] = tau * block_steps
    out["n_eff"] = len(band["band_position"]) / tau
    check = convergence({**{k: band[k] for k in DRIFT_MEASURES}, **series})
    start = check.pop("stationary_block")
    check["symmetry_z"] = (
        math.nan if centre is None else symmetry_z(band, centre, window, errors=found)
    )
    if check["symmetry_z"] >= DRIFT_Z_MAX:  # NaN: nothing to hold to the centre
        check["stationary"] = False
    if not out["n_eff"] >= MIN_JUDGED_BLOCKS:  # NaN too: a band position that never moved
        # the band has not wandered through its range often enough: no error is a claim
        for name in (*ERROR_MEASURES, *(f"{m}_within" for m in WITHHELD_MEASURES)):
            out[f"{name}_err"] = math.nan
    out.update(check)
    out["stationary_from"] = float(window_start + start * block_steps)
    out["window_start"] = window_start
    return out

"""Measures over the time blocks of a run: bootstrap errors of the band, the stationarity check."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erfinv, ndtri_exp
from scipy.stats import t as student_t

from bandsweep.bands import check_y, fit_erf, measured_only

DRIFT_Z_MAX = 3.0  # stationarity threshold on the drift z-scores
MIN_STATIONARITY_BLOCKS = 4  # two blocks per half at least
BOOTSTRAP_TOL = 1e-6  # optimiser tolerance of the bootstrap refits

ERF_10_90 = 2.0 * float(erfinv(0.8))  # width_10_90 / band_width for an erf profile (~1.8124)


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
    raw = fit_erf(y, block_v.mean(axis=0))
    full = measured_only(raw, y)
    if full["fit_on_bound"]:  # the band at a wall or none: no centre or width to resample
        return nan
    # Resamples are close to the full data: starting from its fit cuts the steps by half or more.
    start = _fit_params(raw) if raw["fit_converged"] else None
    picks = np.random.default_rng(seed).integers(0, n_blocks, size=(n_boot, n_blocks))
    # an error bar needs two digits, not ten: a looser tolerance halves the cost of the refits
    fits = (fit_erf(y, block_v[p].mean(axis=0), start, tol=BOOTSTRAP_TOL) for p in picks)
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

"""Tests of the shear-band and density measures on profiles whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erf, erfinv

from bandsweep.measures import blocks
from bandsweep.measures.blocks import (
    ERROR_MEASURES,
    autocorrelation_time,
    band_block_series,
    convergence,
    correlated_error,
    stationary_start,
    window_metrics,
)
from bandsweep.measures.metrics import ERF_10_90, band_metrics, band_position, density_metrics

# Noise-free fits: the optimiser stops at a relative step of 1e-10, far below this.
EXACT_TOL = 1e-6
# Noisy fits and bootstrap errors are compared with the linearised standard error of the fit:
# 5 standard errors, so the fixed-seed checks would hold for almost any seed.
N_SE = 5.0


def erf_band(y, center, width, offset=0.0, amplitude=1.0):
    return offset + amplitude * erf((np.asarray(y) - center) / width)


def erf_standard_errors(y, center, width, amplitude, sigma):
    """Standard errors of (a, b, y_c, w) for white noise sigma, from the fit's Jacobian."""
    s = (y - center) / width
    slope = 2 / np.sqrt(np.pi) * np.exp(-s * s) * amplitude / width
    jac = np.column_stack([np.ones_like(y), erf(s), -slope, -slope * s])
    return sigma * np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))


# -- erf fit ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("ny", "center", "width", "offset", "amplitude"),
    [
        (64, 0.5, 0.08, 0.0, 1.0),  # symmetric walls, F1 = F2
        (64, 0.4, 0.07, 0.1, 0.9),  # offset: top wall faster
        (32, 0.15, 0.05, 0.45, 0.55),  # band near the bottom wall
        (512, 0.7, 0.02, 0.0, 2.0),  # fine lattice, narrow band
        (64, 0.5, 0.08, 0.0, -1.0),  # reversed profile
    ],
)
def test_exact_erf_profile_is_recovered(ny, center, width, offset, amplitude):
    y = np.linspace(0, 1, ny)
    m = band_metrics(y, erf_band(y, center, width, offset, amplitude))
    assert m["fit_converged"] is True
    assert m["band_resolved"] is True
    assert m["band_center"] == pytest.approx(center, abs=EXACT_TOL)
    assert m["band_width"] == pytest.approx(width, rel=EXACT_TOL)
    assert m["erf_offset"] == pytest.approx(offset, abs=EXACT_TOL)
    assert m["erf_amplitude"] == pytest.approx(amplitude, rel=EXACT_TOL)
    assert m["fit_r2"] == pytest.approx(1.0, abs=1e-12)
    assert m["fit_rmse"] < 1e-8


def test_noisy_erf_is_recovered_within_standard_errors():
    y = np.linspace(0, 1, 64)
    center, width, offset, amplitude, sigma = 0.4, 0.07, 0.1, 0.9, 0.02
    rng = np.random.default_rng(7)
    v = erf_band(y, center, width, offset, amplitude) + sigma * rng.standard_normal(y.size)
    m = band_metrics(y, v)
    se = erf_standard_errors(y, center, width, amplitude, sigma)
    assert m["fit_converged"]
    assert abs(m["band_center"] - center) < N_SE * se[2]
    assert abs(m["band_width"] - width) < N_SE * se[3]
    assert m["fit_rmse"] == pytest.approx(sigma, rel=0.3)  # 64 residuals: ~10% scatter
    assert m["fit_r2"] > 0.99


def test_sharp_step_fits_between_the_two_rows_and_is_flagged_unresolved():
    y = np.linspace(0, 1, 33)  # the step falls between rows 16 (y=0.5) and 17
    v = np.where(y <= 0.5, -1.0, 1.0)
    dy = y[1] - y[0]
    m = band_metrics(y, v)
    assert m["fit_converged"] is True
    assert m["band_resolved"] is False
    assert 0.5 < m["band_center"] < 0.5 + dy
    # narrower than a row: the width is where the optimiser stopped, not a measurement
    assert math.isnan(m["band_width"]) and not m["fit_on_bound"]
    assert m["fit_r2"] == pytest.approx(1.0, abs=1e-9)
    assert m["width_10_90"] == pytest.approx(0.8 * dy)  # linear between the two rows
    assert m["zero_crossing"] == pytest.approx(0.5 + 0.5 * dy)


def test_noisy_sharp_step_converges_on_a_fine_lattice():
    # Here the width creeps towards 0 along a flat valley of the cost: the fit must still
    # report a, b and y_c instead of running out of steps.
    y = np.linspace(0, 1, 290)
    rng = np.random.default_rng(0)
    v = np.where(y < 0.6871, 0.0, 1.0) + 0.01 * rng.standard_normal(y.size)
    m = band_metrics(y, v)
    k = np.searchsorted(y, 0.6871)
    assert m["fit_converged"] and not m["band_resolved"]
    assert y[k - 1] - 0.5 * (y[1] - y[0]) < m["band_center"] < y[k]
    assert m["erf_amplitude"] == pytest.approx(0.5, abs=0.01)


def test_linear_profile_has_no_localised_band():
    y = np.linspace(0, 1, 41)
    m = band_metrics(y, 2 * y - 1)
    assert m["fit_converged"]
    # the erf fits it only with its width on the upper bound: no band, so no centre or width
    assert m["fit_on_bound"] and m["band_at_wall"] == ""
    assert math.isnan(m["band_center"]) and math.isnan(m["band_width"])
    assert m["width_10_90"] == pytest.approx(0.8, abs=1e-12)
    n_mid, dy = y.size - 1, y[1] - y[0]
    assert m["width_moment"] == pytest.approx(dy * math.sqrt((n_mid**2 - 1) / 12))
    assert m["center_moment"] == pytest.approx(0.5)
    assert m["zero_crossing"] == pytest.approx(0.5)


def test_flat_profile_reports_a_failed_fit_without_raising():
    y = np.linspace(0, 1, 16)
    m = band_metrics(y, np.full(16, 0.3))
    assert m["fit_converged"] is False
    for key in ("band_center", "band_width", "fit_r2", "width_10_90", "center_moment"):
        assert math.isnan(m[key])
    assert math.isnan(m["zero_crossing"])
    assert m["stagnant_fraction"] == 0.0


def test_pure_noise_never_raises():
    rng = np.random.default_rng(11)
    for ny in (5, 17, 200):
        m = band_metrics(np.linspace(0, 1, ny), rng.standard_normal(ny))
        assert isinstance(m["fit_converged"], bool)
        # a width, or NaN when a plateau is not on its own side of the transition
        assert math.isnan(m["width_10_90"]) or m["width_10_90"] >= 0


# -- model-free measures ----------------------------------------------------------------------
def test_moments_of_a_hand_built_profile():
    y = np.arange(5.0)
    v = np.array([0.0, 0.0, 1.0, 3.0, 3.0])  # |dv| = 1 at y=1.5, 2 at y=2.5
    m = band_metrics(y, v)
    center = (1.5 * 1 + 2.5 * 2) / 3
    assert m["center_moment"] == pytest.approx(center)
    assert m["width_moment"] == pytest.approx(
        math.sqrt((1 * (1.5 - center) ** 2 + 2 * (2.5 - center) ** 2) / 3)
    )


def test_moments_of_an_erf_profile_are_those_of_its_gaussian_shear_rate():
    y = np.linspace(0, 1, 201)
    dy, center, width = y[1] - y[0], 0.45, 0.06
    m = band_metrics(y, erf_band(y, center, width))
    assert m["center_moment"] == pytest.approx(center, abs=1e-9)
    # |dv| between rows is the Gaussian binned at dy: Sheppard's correction adds dy^2 / 12.
    assert m["width_moment"] == pytest.approx(math.sqrt(width**2 / 2 + dy**2 / 12), rel=1e-3)


def test_10_90_width_of_an_erf_is_1_8124_w():
    assert pytest.approx(2 * erfinv(0.8)) == ERF_10_90
    assert pytest.approx(1.8124, abs=1e-4) == ERF_10_90
    y = np.linspace(0, 1, 201)
    dy, width = y[1] - y[0], 0.1
    m = band_metrics(y, erf_band(y, 0.5, width))
    # Linear interpolation misplaces a crossing by at most dy^2/8 |u''/u'|, with
    # |u''/u'| = 2 s / w at s = erfinv(0.8); doubled for two crossings and for the slack of
    # evaluating the ratio over a whole row interval.
    tol = 2 * 2 * dy**2 / 8 * 2 * erfinv(0.8) / width
    assert m["width_10_90"] == pytest.approx(ERF_10_90 * width, abs=tol)


def test_10_90_width_uses_the_crossings_nearest_the_transition():
    y = np.arange(7.0)
    v = np.array([0.0, 0.2, 0.05, 0.5, 0.95, 0.85, 1.0])
    # from the middle (u = 0.5 at y = 3): 10% between y = 2 and 3, 90% between y = 3 and 4;
    # the bump at y = 1 and the dip at y = 5 are outside the transition
    assert band_metrics(y, v)["width_10_90"] == pytest.approx(2 * 0.4 / 0.45)


def test_zero_crossing():
    y = np.arange(6.0)
    assert band_metrics(y, [-1, -0.5, 0.5, 1, 1, 1])["zero_crossing"] == pytest.approx(1.5)
    # exact zeros are passed through, and touching zero is no crossing
    assert band_metrics(y, [-1, 0, 0, 1, 1, 1])["zero_crossing"] == pytest.approx(1.5)
    assert math.isnan(band_metrics(y, [-1, 0, 0, -1, -1, -1])["zero_crossing"])
    # several crossings (3.5, ~6, 6.5): no single band position, and the count says why
    v = [-1, -1, -1, -1, 1, 1, -0.01, 0.01]
    m = band_metrics(np.arange(8.0), v)
    assert math.isnan(m["zero_crossing"]) and m["zero_crossings"] == 3
    # a sign flip below 1e-3 of the end speeds is noise (a row held at rest), not a crossing
    v = [2e-4, -1e-4, 0.3, 0.6, 0.8, 1.0]
    m = band_metrics(y, v)
    assert m["zero_crossings"] == 0 and math.isnan(m["zero_crossing"])


def test_stagnant_fraction():
    y = np.arange(7.0)
    v = [-1.0, -0.5, -0.04, 0.0, 0.03, 0.5, 1.0]
    assert band_metrics(y, v)["stagnant_fraction"] == pytest.approx(3 / 7)
    assert band_metrics(y, v, wall_speed=2.0)["stagnant_fraction"] == pytest.approx(3 / 7)
    assert band_metrics(y, v, wall_speed=20.0)["stagnant_fraction"] == pytest.approx(5 / 7)
    # both wall rows at rest: no speed scale
    assert math.isnan(band_metrics(y[:5], [0, -0.1, 0.2, 0.1, 0])["stagnant_fraction"])


# -- density ----------------------------------------------------------------------------------
def test_density_metrics_of_a_hand_built_field():
    psi = np.array([[0.5, 0.7], [0.6, 0.2]])  # 0.6 itself is not above the agglomeration level
    d = density_metrics(psi)
    assert d["density_mean"] == pytest.approx(0.5)
    assert d["density_spread"] == pytest.approx(math.sqrt((0 + 0.04 + 0.01 + 0.09) / 4))
    assert d["density_min"] == pytest.approx(0.2)
    assert d["density_max"] == pytest.approx(0.7)
    assert d["agglomerated_fraction"] == pytest.approx(0.25)
    assert density_metrics(np.full((2, 3, 4), 0.5))["agglomerated_fraction"] == 0.0


@pytest.mark.parametrize("psi", [[], [[0.5, np.nan]], np.array([np.inf])])
def test_density_metrics_rejects_empty_or_non_finite(psi):
    with pytest.raises(ValueError, match="psi"):
        density_metrics(psi)


# -- errors of a correlated window ----------------------------------------------------------
def noisy_blocks(y, n_blocks, sigma, seed, center=0.4, width=0.07):
    rng = np.random.default_rng(seed)
    return erf_band(y, center, width) + sigma * rng.standard_normal((n_blocks, y.size))


def ar1(rng, n, rho):
    """A stationary AR(1) series: autocorrelation rho^k, integrated time (1 + rho)/(1 - rho)."""
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - rho * rho)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def test_linearised_block_values_average_to_the_measure_of_the_mean_profile():
    y = np.linspace(0, 1, 32)
    blocks = noisy_blocks(y, 40, 0.02, seed=1)
    mean = blocks.mean(axis=0)
    series = band_block_series(y, blocks, mean)
    m = band_metrics(y, mean) | {"band_position": band_position(y, mean)}
    for name in ERROR_MEASURES:
        assert series[name].shape == (40,)
        # the deviations sum to zero, so the linearised values average to the measure itself
        assert series[name].mean() == pytest.approx(m[name], rel=1e-9)


def test_linearised_block_values_follow_a_refit_to_first_order():
    # a block a little off the mean: its linearised centre and width match a refit of it
    y = np.linspace(0, 1, 32)
    mean = erf_band(y, 0.45, 0.08)
    shift = 1e-3 * np.random.default_rng(2).standard_normal(y.size)
    series = band_block_series(y, np.vstack([mean + shift, mean - shift]), mean)
    refit = band_metrics(y, mean + shift)
    for name in ("band_center", "band_width"):
        change = refit[name] - band_metrics(y, mean)[name]
        # first order: the residual is second order in a 1e-3 shift (~1e-6 of the change)
        assert series[name][0] - band_metrics(y, mean)[name] == pytest.approx(change, rel=2e-2)


def test_errors_of_independent_blocks_match_the_fit_standard_error():
    # white blocks: the error of the mean profile's fit is the linearised standard error
    y = np.linspace(0, 1, 64)
    n_blocks, sigma = 200, 0.05
    blocks = noisy_blocks(y, n_blocks, sigma, seed=3)
    se = erf_standard_errors(y, 0.4, 0.07, 1.0, sigma / math.sqrt(n_blocks))
    out = window_metrics(y, blocks, blocks.mean(axis=0), 1.0, 0, {})
    # the error of an error from 200 white blocks scatters by 5-10 percent: 3 of those
    assert 0.7 < out["band_center_err"] / se[2] < 1.3
    assert 0.7 < out["band_width_within_err"] / se[3] < 1.3
    assert math.isnan(out["band_width_err"])  # withheld: no claim (docs/model.md)
    # so are the 10-90 width's, their within-run numbers kept
    assert math.isnan(out["width_10_90_err"]) and math.isnan(out["width_10_90_cells_err"])
    cells = out["width_10_90_cells_within_err"] / out["width_10_90_within_err"]
    assert out["width_10_90_within_err"] > 0 and cells == pytest.approx(y.size - 1)
    assert out["n_eff"] == pytest.approx(n_blocks, rel=0.3)


@pytest.mark.parametrize(("rho", "low", "high"), [(0.0, 0.9, 1.1), (0.8, 0.95, 1.3)])
def test_correlated_error_covers_the_scatter_of_ar1_means(rho, low, high):
    # 400 series of 200 samples: the scatter of their means against the median stated error.
    # With 400 series the scatter is known to 3.5 percent; rho = 0.8 has n / tau = 22, where
    # the first-order bias correction leaves a residual of about 10 percent (docs/model.md).
    rng = np.random.default_rng(4)
    xs = [ar1(rng, 200, rho) for _ in range(400)]
    means = np.array([x.mean() for x in xs])
    errors = np.array([correlated_error(x)[0] for x in xs])
    assert low < means.std(ddof=1) / np.median(errors) < high
    # about 68 percent of the means lie within one stated error of the truth (0)
    assert 0.55 < np.mean(np.abs(means) <= errors) < 0.8


def test_uncorrected_estimate_would_be_too_small():
    # the reason for _unbiased_tau: at n / tau ~ 20 the raw window sum is about half of tau
    rng = np.random.default_rng(5)
    taus = [autocorrelation_time(ar1(rng, 200, 0.8)) for _ in range(200)]
    assert 6.5 < np.median(taus) < 11  # the truth is 9; the raw estimate's median is ~5


def test_errors_of_a_constant_or_short_series():
    assert correlated_error(np.ones(50)) == (0.0, 1.0)
    assert all(math.isnan(v) for v in correlated_error(np.arange(5.0)))
    assert all(math.isnan(v) for v in correlated_error([1.0, np.nan] * 10))


def test_no_error_for_a_measure_that_is_not_reported():
    # a linear profile has no localised band: no erf centre, so no centre error either
    y = np.linspace(0, 1, 32)
    rng = np.random.default_rng(6)
    blocks = (2 * y - 1) + 0.01 * rng.standard_normal((40, y.size))
    out = window_metrics(y, blocks, blocks.mean(axis=0), 1.0, 0, {})
    assert math.isnan(out["band_center_err"]) and math.isnan(out["band_width_within_err"])
    assert math.isfinite(out["band_position_err"])


def test_an_unresolved_step_has_no_width_error():
    y = np.linspace(0, 1, 32)
    rng = np.random.default_rng(7)
    blocks = np.where(y < 0.5013, -1.0, 1.0) + 0.01 * rng.standard_normal((40, y.size))
    out = window_metrics(y, blocks, blocks.mean(axis=0), 1.0, 0, {})
    assert math.isnan(out["band_width_within_err"])


@pytest.mark.parametrize("block_v", [np.zeros((4, 31)), np.zeros(32), np.full((4, 32), np.nan)])
def test_block_series_rejects_bad_input(block_v):
    with pytest.raises(ValueError, match="block_v"):
        band_block_series(np.linspace(0, 1, 32), block_v)


# -- convergence --------------------------------------------------------------------------------
def test_stationary_correlated_series_pass():
    # the false-alarm rate on stationary AR(1) series with 10 to 40 independent samples: the
    # half-split test at 3 sigma alarmed on 0.5-1 percent of them (measured, 400 series)
    rng = np.random.default_rng(8)
    alarms = sum(not convergence({"x": ar1(rng, 200, 0.8)})["stationary"] for _ in range(200))
    assert alarms <= 8  # 4 percent: four times the measured rate


def test_a_drift_is_flagged():
    rng = np.random.default_rng(9)
    x = ar1(rng, 200, 0.8) + np.linspace(0, 16, 200)  # 10 sigma of the series over the window
    result = convergence({"x": x})
    assert result["stationary"] is False
    assert result["half_z"] > 3 and result["trend_z"] > 3


def test_a_step_between_halves_is_flagged_in_any_series():
    rng = np.random.default_rng(10)
    quiet, jump = ar1(rng, 200, 0.5), ar1(rng, 200, 0.5)
    jump[100:] += 3.0
    result = convergence({"quiet": quiet, "jump": jump})
    assert result["stationary"] is False
    assert result["drift_z"] == result["half_z"] > 3


def test_a_transient_is_found_where_it_ends():
    rng = np.random.default_rng(11)
    x = ar1(rng, 400, 0.5) + 20 * np.exp(-np.arange(400) / 20.0)
    start = stationary_start(x)
    assert 40 <= start <= 140  # the transient has fallen below the noise by 60-100 blocks
    assert stationary_start(ar1(rng, 400, 0.5)) <= 40


def stationary_start_one_by_one(x):
    """Chodera's start as written first: one autocorrelation_time call per candidate."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 * blocks.MIN_STATIONARITY_BLOCKS or not np.all(np.isfinite(x)):
        return 0
    starts = np.unique(np.linspace(0, n // 2, blocks.EQUILIBRATION_CANDIDATES).astype(int))
    best, best_eff = 0, -math.inf
    for t0 in starts:
        tau = autocorrelation_time(x[t0:])
        eff = (n - t0) / tau if math.isfinite(tau) else -math.inf
        if eff > best_eff:
            best, best_eff = int(t0), eff
    return best


def test_the_stacked_suffix_taus_are_the_calls_one_by_one_bit_for_bit():
    # random walks, near-constant noise, AR(1) on a ramp, series with constant suffixes; the
    # lengths span both FFT sizes of the candidates and stacks above NumPy's 256 KiB temporary
    rng = np.random.default_rng(5)
    for trial in range(120):
        n = int(rng.integers(16, 3000 if trial % 10 == 0 else 600))
        kind = trial % 4
        if kind == 0:
            x = np.cumsum(rng.standard_normal(n))
        elif kind == 1:
            x = 0.3 + 1e-3 * rng.standard_normal(n)
        elif kind == 2:
            x = ar1(rng, n, 0.95) + np.linspace(0.0, 5.0, n)
        else:
            x = np.round(rng.standard_normal(n))
            x[n // 2 - 3 :] = 1.0  # the latest candidates are constant: not judgeable
        starts = np.unique(np.linspace(0, n // 2, blocks.EQUILIBRATION_CANDIDATES).astype(int))
        stacked = blocks._suffix_taus(x, starts)
        one_by_one = [autocorrelation_time(x[t0:]) for t0 in starts]
        assert np.array(stacked).tobytes() == np.array(one_by_one).tobytes()
        assert stationary_start(x) == stationary_start_one_by_one(x)


def test_the_t_tail_is_scipys_bit_for_bit():
    from scipy.stats import t as student_t

    rng = np.random.default_rng(2)
    ts = np.exp(rng.uniform(-12, 4, 3000))
    dofs = np.maximum(np.exp(rng.uniform(-1, 7, 3000)) - 2, 1)
    ts = np.concatenate([ts, [0.0, 1e-300, 40.0, np.inf, np.nan, 2.0]])
    dofs = np.concatenate([dofs, [1, 1, 500, 3, 3, np.nan]])
    for t, dof in zip(ts, dofs, strict=True):
        expected = float(student_t.logsf(t, dof))
        assert np.float64(blocks._t_logsf(float(t), float(dof))).tobytes() == (
            np.float64(expected).tobytes()
        )  # fmt: skip


def test_too_few_blocks_is_not_judged():
    result = convergence({"x": np.arange(5.0)})
    assert result["stationary"] is False
    assert math.isnan(result["drift_z"])
    # NaN blocks (a measure undefined in some blocks) are dropped before counting; an
    # all-NaN series (a measure the run does not report) is skipped
    assert convergence({"x": np.full(20, np.nan), "y": np.ones(20)})["stationary"] is True
    assert math.isnan(convergence({"x": np.full(20, np.nan)})["drift_z"])


def test_constant_and_exact_ramp():
    assert convergence({"x": np.ones(20)})["stationary"] is True
    ramp = convergence({"x": np.arange(20.0)})
    assert ramp["stationary"] is False and ramp["half_z"] > 3
    step = convergence({"x": np.repeat([0.0, 1.0], 10)})  # a step with no scatter about it
    assert step["stationary"] is False and step["half_z"] == math.inf


# -- validation -------------------------------------------------------------------------------
Y = np.linspace(0, 1, 8)


@pytest.mark.parametrize(
    ("y", "v", "match"),
    [
        (Y.reshape(2, 4), Y.reshape(2, 4), "y must be 1-D"),
        (Y, Y.reshape(2, 4), "v must be 1-D"),
        (Y, Y[:-1], "v has 7 values"),
        (Y[:4], Y[:4], "y has 4 values"),
        (np.r_[Y[:-1], np.nan], Y, "y must be finite"),
        (Y, np.r_[Y[:-1], np.inf], "v must be finite"),
        (Y[::-1], Y, "y must be strictly increasing"),
        (np.r_[0.0, 0.0, Y[2:]], Y, "y must be strictly increasing"),
        (Y, ["a"] * 8, "v must be"),
    ],
)
def test_band_metrics_rejects_bad_input(y, v, match):
    with pytest.raises(ValueError, match=match):
        band_metrics(y, v)


@pytest.mark.parametrize("wall_speed", [0.0, -1.0, np.nan])
def test_band_metrics_rejects_bad_wall_speed(wall_speed):
    with pytest.raises(ValueError, match="wall_speed"):
        band_metrics(Y, 2 * Y - 1, wall_speed=wall_speed)


def test_band_at_a_wall_is_named_and_no_value_sits_on_a_fit_bound():
    # F2 = 0: the velocity rises from the resting bottom wall like 1 - exp(-d / 4 rows)
    y = np.linspace(0, 1, 33)
    rows = np.arange(y.size)
    v = 1 - np.exp(-rows / 4.0)
    m = band_metrics(y, v)
    assert m["band_at_wall"] == "bottom" and m["fit_on_bound"]
    for key in ("band_center", "band_width", "erf_offset", "erf_amplitude"):
        assert math.isnan(m[key]), key
    # the e-folding length of the deficit, measured against the far end (v[-1] < 1)
    expected = -4.0 * math.log(1 - (1 - math.exp(-1)) * v[-1])
    assert m["wall_decay_length"] == pytest.approx(expected, abs=0.05)  # linear interpolation
    flipped = band_metrics(y, -v[::-1])
    assert flipped["band_at_wall"] == "top"
    assert flipped["wall_decay_length"] == pytest.approx(m["wall_decay_length"])
    assert math.isnan(band_metrics(y, np.tanh((y - 0.5) / 0.1))["wall_decay_length"])


def test_stagnant_is_judged_on_the_mean_speed_not_the_signed_mean():
    y = np.linspace(0, 1, 21)
    v = np.where(y < 0.3, 0.0, 1.0)  # signed mean 0 in the six bottom rows
    chatter = np.where(y < 0.3, 0.5, 1.0)  # ... where the cells move back and forth
    at_rest = band_metrics(y, v, wall_speed=1.0)
    assert at_rest["stagnant_rows_bottom"] == 6  # rows 0-5
    assert at_rest["stagnant_rows_top"] == 0
    moving = band_metrics(y, v, wall_speed=1.0, speed=chatter)
    assert moving["stagnant_rows_bottom"] == 0 and moving["stagnant_fraction"] == 0.0
    assert at_rest["width_10_90_cells"] == pytest.approx(at_rest["width_10_90"] * 20)


def test_a_band_beside_a_weak_wall_is_near_it_not_at_it():
    # F2/F1 = 0.1: rows run backwards next to the bottom wall and the sign change is inside
    y = np.linspace(0, 1, 31)
    v = np.where(y < 0.1, -0.5 * (1 - y / 0.1) - 0.05, 1 - np.exp(-(y - 0.1) / 0.25))
    m = band_metrics(y, v)
    # the erf cannot follow the short side and puts its centre on the wall: no value on a bound
    assert m["fit_on_bound"] and math.isnan(m["band_center"])
    assert m["band_at_wall"] == "" and m["band_near_wall"] == "bottom"
    assert 0.05 < m["zero_crossing"] < 0.15 and m["zero_crossings"] == 1
    # a sharper rise is followed by the erf: a measured centre, near the crossing
    sharp = np.where(y < 0.1, -0.5 * (1 - y / 0.1) - 0.05, 1 - np.exp(-(y - 0.1) / 0.08))
    m = band_metrics(y, sharp)
    assert not m["fit_on_bound"] and 0.05 < m["band_center"] < 0.15


def test_rows_lagging_their_plateau_next_to_a_wall_do_not_count_as_the_transition():
    # an erf band at mid-gap whose first and last rows lag their plateaus (as the mass-flux
    # velocity next to the glued rows does on tall lattices): the 10-90 width is the band's
    y = np.linspace(0, 1, 61)
    v = erf((y - 0.5) / 0.05)
    lagging = v.copy()
    lagging[[0, -1]] *= 0.8
    clean = band_metrics(y, v)["width_10_90"]
    assert band_metrics(y, lagging)["width_10_90"] == pytest.approx(clean, rel=1e-9)
    # linear interpolation between rows 1/60 apart: within 5 percent of 2 erfinv(0.8) w
    assert clean == pytest.approx(2 * float(erfinv(0.8)) * 0.05, rel=0.05)


def test_profile_shape_metrics_of_a_profile_resting_at_the_bottom_wall():
    from bandsweep.measures.metrics import SHAPE_METRICS, profile_shape_metrics

    y = np.linspace(0.0, 1.0, 6)
    v = np.array([0.0, 0.5, 0.6, 0.7, 0.9, 1.0])  # bottom wall at rest, top wall at 1
    density = np.array([0.9, 0.5, 0.52, 0.47, 0.5, 0.1])  # wall rows left out of the range
    m = profile_shape_metrics(y, v, density)
    assert tuple(m) == SHAPE_METRICS
    assert m["wall_step_bottom"] == pytest.approx(0.5)
    assert m["wall_step_top"] == pytest.approx(0.1)
    assert m["density_range"] == pytest.approx(0.05)
    assert m["band_position"] == 0.0  # no sign change: the row where |v| is least
    assert m["steepest_at_bottom_wall"] is True  # 0.5 of the 1.0: the largest step
    assert math.isnan(m["tanh_rmse"])  # four interior rows: too few for a fit
    same = profile_shape_metrics(y, np.ones(6), density)
    assert math.isnan(same["wall_step_bottom"]) and math.isnan(same["wall_step_top"])
    inside = profile_shape_metrics(y, np.array([0.0, 0.1, 0.5, 0.9, 0.95, 1.0]), density)
    assert inside["steepest_at_bottom_wall"] is False
    assert math.isnan(m["force_line_residual"])  # no force profile given


def test_force_line_residual_is_zero_on_a_line_and_grows_with_an_s_shape():
    from bandsweep.measures.metrics import force_line_residual

    y = np.linspace(0.0, 1.0, 34)
    line = 4.0 * y - 2.0  # walls at -2 and +2, the rows between on the line
    assert force_line_residual(y, line) == pytest.approx(0.0, abs=1e-12)
    # an S about the line: the rows near each wall hold the wall's force, the middle turns
    s_shape = 2.0 * np.tanh(6.0 * (y - 0.5))
    s_shape[[0, -1]] = [-2.0, 2.0]
    expected = np.std(s_shape[1:-1] - np.polyval(np.polyfit(y[1:-1], s_shape[1:-1], 1),
                                                     y[1:-1])) / 4.0  # fmt: skip
    assert force_line_residual(y, s_shape) == pytest.approx(expected)
    assert 0.05 < expected < 0.2  # a clear S, on the scale the issue measured
    # the interior alone decides: moving the wall rows' own values off the line changes only
    # the scale
    assert force_line_residual(y, np.where(y == 0, -4.0, line)) == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(force_line_residual(y, np.ones_like(y)))  # equal walls: no scale
    assert math.isnan(force_line_residual(y, np.full_like(y, np.nan)))


def test_tanh_rmse_is_the_residual_of_a_tanh_fit():
    from bandsweep.measures.bands import fit_erf, tanh_rmse

    y = np.linspace(0.0, 1.0, 31)
    assert tanh_rmse(y, 0.2 + 0.7 * np.tanh((y - 0.4) / 0.1)) < 1e-8  # a tanh: no residual
    erf_band = erf((y - 0.5) / 0.12)
    # an erf is not a tanh: a residual of about a percent of the amplitude, where the erf
    # fit has none
    assert 1e-3 < tanh_rmse(y, erf_band) < 0.03
    assert fit_erf(y, erf_band)["fit_rmse"] < 1e-8
    assert math.isnan(tanh_rmse(y, np.ones(31)))


def test_band_position_is_the_sign_change_nearest_mid_gap():
    from bandsweep.measures.bands import band_position

    y = np.linspace(0.0, 1.0, 5)
    assert band_position(y, np.array([-1.0, -0.5, 0.5, 1.0, 1.0])) == pytest.approx(0.375)
    # a row at exactly 0 is no sign change (unlike zero_crossing, which skips it)
    assert band_position(y, np.array([-1.0, 0.0, 1.0, 2.0, 3.0])) == 0.25


def test_a_run_reports_its_shape_metrics():
    from bandsweep import Params, simulate
    from bandsweep.measures.metrics import SHAPE_METRICS

    result = simulate(Params(nx=8, ny=8, steps=60, warmup=20, seed=3))
    assert all(math.isfinite(result.metrics[k]) for k in SHAPE_METRICS)
    v = result.metrics
    assert v["density_range"] == pytest.approx(np.ptp(result.density_profile[1:-1]))


def test_a_fit_that_does_not_respond_linearly_has_no_error():
    # the claims search found runs whose erf fit was near degenerate (R^2 0.4-0.5, amplitude
    # near 0) with centre errors up to 3e11: where the fit does not respond linearly no error
    # is stated, and no error is ever larger than the gap; a well-defined band keeps them
    y = np.linspace(0, 1, 30)
    for seed in range(12, 18):
        rng = np.random.default_rng(seed)
        flat = 0.002 * erf_band(y, 0.45, 0.1) + 0.05 * rng.standard_normal((200, y.size))
        out = window_metrics(y, flat, flat.mean(axis=0), 1.0, 0, {})
        for name in ERROR_MEASURES:
            err = out[f"{name}_err"]
            assert math.isnan(err) or err <= (29.0 if name.endswith("cells") else 1.0)
        if seed == 12:  # measured: R^2 0.19, neither centre nor width responds linearly
            assert math.isnan(out["band_center_err"])
            assert math.isnan(out["band_width_within_err"])
    rng = np.random.default_rng(12)
    band = erf_band(y, 0.45, 0.08) + 0.05 * rng.standard_normal((200, y.size))
    out = window_metrics(y, band, band.mean(axis=0), 1.0, 0, {})
    assert 0 < out["band_center_err"] < 0.01 and 0 < out["band_width_within_err"] < 0.01


def test_tanh_rmse_is_a_function_of_its_inputs_alone():
    # the batch review's degenerate fit (w = 0.011): NumPy's tanh made it differ in its last
    # digits from one process to the next; libm's is the same wherever the arrays lie
    from bandsweep.measures.bands import tanh_rmse

    y = np.linspace(0.0, 1.0, 9)[1:-1]
    v = np.where(y > 0.887, 2.75, 0.0) + 0.01 * np.sin(7.0 * y)
    first = tanh_rmse(y, v)
    keep = []
    for k in range(200):  # move the allocator about, as other work in a process does
        keep.append(np.empty(k * 3 % 97 + 1))
        assert tanh_rmse(y.copy(), v.copy()) == first
    assert first == tanh_rmse(y, v) and math.isfinite(first)

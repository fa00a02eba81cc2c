"""Statistics and determinism of the counter-based Gaussian noise.

Tolerances: with n = 4e6 draws the standard errors are 5e-4 (mean), 7e-4 (variance),
1.2e-3 (skewness) and 2.4e-3 (excess kurtosis); the bounds below are 5 standard errors, so a
correct generator fails with probability below 1e-5 per check (the seed is fixed anyway).
"""

import numpy as np
import pytest
from scipy import stats

from bandsweep.kernels import rng

N = 4_000_000


@pytest.fixture(scope="module")
def draws():
    out = np.empty(N)
    rng.fill_normals(rng.seed_key(20261212), out)
    return out


def test_moments(draws):
    se = 1 / np.sqrt(N)
    assert abs(draws.mean()) < 5 * se
    assert abs(draws.var() - 1) < 5 * np.sqrt(2) * se
    assert abs(stats.skew(draws)) < 5 * np.sqrt(6) * se
    assert abs(stats.kurtosis(draws)) < 5 * np.sqrt(24) * se


def test_distribution_matches_the_normal(draws):
    assert stats.kstest(draws[:1_000_000], "norm").pvalue > 1e-3


@pytest.mark.parametrize("cut", [2.0, 3.0, 3.6541528853610088, 4.0, 4.5])
def test_tails(draws, cut):
    # beyond the ziggurat's base strip (r = 3.654) every draw comes from the tail algorithm
    expected = 2 * stats.norm.sf(cut) * N
    observed = np.count_nonzero(np.abs(draws) > cut)
    assert abs(observed - expected) < 5 * np.sqrt(expected) + 1


def test_largest_draws_are_plausible(draws):
    # max |z| of 4e6 normals is about 5.3; the tail must reach beyond the base strip
    assert 4.5 < np.abs(draws).max() < 7.0


def test_step_noise_is_a_function_of_seed_step_row_cell():
    a = np.empty((rng.NDRAW, 6, 5))
    b = np.empty_like(a)
    rng.fill_step_noise(rng.seed_key(1), 7, a)
    rng.fill_step_noise(rng.seed_key(1), 7, b)
    np.testing.assert_array_equal(a, b)
    rng.fill_step_noise(rng.seed_key(1), 8, b)
    assert not np.any(a == b)
    rng.fill_step_noise(rng.seed_key(2), 7, b)
    assert not np.any(a == b)


def test_neighbouring_rows_steps_and_seeds_are_uncorrelated():
    shape = (rng.NDRAW, 64, 64)
    base, other_step, other_seed = (np.empty(shape) for _ in range(3))
    rng.fill_step_noise(rng.seed_key(5), 0, base)
    rng.fill_step_noise(rng.seed_key(5), 1, other_step)
    rng.fill_step_noise(rng.seed_key(6), 0, other_seed)
    n = base.size
    bound = 5 / np.sqrt(n)
    for other in (other_step, other_seed):
        assert abs(np.corrcoef(base.ravel(), other.ravel())[0, 1]) < bound
    rows = base.transpose(1, 0, 2).reshape(64, -1)
    assert abs(np.corrcoef(rows[:-1].ravel(), rows[1:].ravel())[0, 1]) < 5 / np.sqrt(rows[1:].size)


def test_seed_key_is_unsigned_64_bit():
    key = rng.seed_key(0)
    assert isinstance(key, np.uint64)
    assert rng.seed_key(2**64 - 1) != rng.seed_key(0)

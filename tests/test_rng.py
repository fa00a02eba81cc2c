"""Statistics and determinism of the counter-based Gaussian noise.

Tolerances: with n = 4e6 draws the standard errors are 5e-4 (mean), 7e-4 (variance),
1.2e-3 (skewness) and 2.4e-3 (excess kurtosis); the bounds below are 5 standard errors, so a
correct generator fails with probability below 1e-5 per check (the seed is fixed anyway).

The second part checks the kernels' draws bit for bit against the noise's definition written
one draw at a time (tests/naive_rng.py), over many counters and at the edges of the layers.
"""

import hashlib

import numpy as np
import pytest
from scipy import stats

import naive_rng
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


# -- the vectorised fill against the noise's definition (tests/naive_rng.py) ----------------------
def kernel_row(rkey: int, n: int) -> np.ndarray:
    bits, out = np.empty(n, dtype=np.uint64), np.empty(n)
    rng.fill_row_noise(np.uint64(rkey), bits, out)
    return out


def assert_same_bits(actual, expected):
    np.testing.assert_array_equal(actual.view(np.uint64), np.asarray(expected).view(np.uint64))


def test_the_reference_tables_are_the_kernels():
    assert rng._KI.tolist() == naive_rng.KI and naive_rng.R == rng._ZIG_R
    assert_same_bits(rng._WI, naive_rng.WI)
    assert_same_bits(rng._FI, naive_rng.FI)


def test_row_fill_is_the_definition_bit_for_bit():
    # 1001 rows of lengths on each side of the 64-draw blocks, 239000 draws: about 3500 go
    # through a wedge and 55 through the tail
    paths = []
    for r, n in enumerate([1, 2, 3, 5, 42, 63, 64, 65, 129, 383, 384, 960, 1000] * 77):
        rkey = naive_rng.row_key(naive_rng.seed_key(20261217), r, n)
        expected, p = naive_rng.row_draws(rkey, n)
        assert_same_bits(kernel_row(rkey, n), expected)
        paths += p
    assert paths.count("wedge") > 2000 and paths.count("tail") > 20


@pytest.mark.parametrize("layer", [0, 1, 2, 128, 254, 255])
def test_row_fill_at_the_edges_of_the_layers(layer):
    # chosen bits, placed in a row (the counter inverted through mix64) at every position of a
    # 42-draw row, at each end of a 64-draw block and as the only draw of a row: both signs,
    # the abscissa's extremes and each side of the rectangle's edge (layer 1 has no
    # rectangle: k = 0)
    ki = naive_rng.KI[layer]
    edges = sorted(r for r in {0, 1, ki - 1, ki, ki + 1, 2**52 - 1} if 0 <= r < 2**52)
    cases = [(sign, rabs) for sign in (0, 1) for rabs in edges]
    for case, (sign, rabs) in enumerate(cases):
        bits = (rabs << 9) | (sign << 8) | layer
        for n, position in ((42, case % 42), (42, 41), (1, 0), (65, 63), (65, 64), (130, 128)):
            rkey = (naive_rng.unmix64(bits) - (position + 1) * naive_rng.GOLDEN) % 2**64
            expected, paths = naive_rng.row_draws(rkey, n)
            assert paths[position] == ("rectangle" if rabs < ki else
                                       "tail" if layer == 0 else "wedge")  # fmt: skip
            assert_same_bits(kernel_row(rkey, n), expected)


# The draws of fill_row_noise as it was before the 64-draw blocks (issue 19, item 1): 3000 rows
# of lengths on each side of the blocks, 700000 draws (10142 wedges, 169 tails), hashed.
FROZEN_ROWS = [1, 2, 3, 5, 42, 63, 64, 65, 127, 128, 129, 383, 384, 385, 960, 1000]
FROZEN_DIGEST = "df752a703c5237dd8e9a9044485414efdb3af1828d04d2fa4b4192f72422dd8b"


def test_row_fill_is_the_frozen_generators():
    digest = hashlib.sha256()
    key = rng.seed_key(20261219)
    for r in range(3000):
        n = FROZEN_ROWS[r % len(FROZEN_ROWS)]
        digest.update(kernel_row(rng.row_key(key, r // 7, r), n).tobytes())
    assert digest.hexdigest() == FROZEN_DIGEST


def test_step_noise_is_the_definition_on_both_lattices():
    square = np.empty((rng.NDRAW, 5, 7))
    cubic = np.empty((rng.NDRAW_CUBIC, 3, 2, 5))
    for step in (0, 9):
        rng.fill_step_noise(rng.seed_key(4), step, square)
        assert_same_bits(square, naive_rng.step_noise(4, step, square.shape))
        rng.fill_step_noise_cubic(rng.seed_key(4), step, cubic)
        assert_same_bits(cubic, naive_rng.step_noise(4, step, cubic.shape))


def test_the_scalar_normal_is_the_definition():
    out = np.empty(20000)
    rng.fill_normals(rng.seed_key(3), out)
    expected, _ = naive_rng.row_draws(naive_rng.row_key(naive_rng.seed_key(3), 0, 0), out.size)
    assert_same_bits(out, expected)

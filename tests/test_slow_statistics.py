"""Long statistical runs (``pytest -m slow``): deeper tails, converged lattices, many seeds."""

import numpy as np
import pytest
from scipy import stats

from bandsweep import Params, simulate
from bandsweep.kernels import rng
from test_physics import discrete_center

pytestmark = pytest.mark.slow


def test_far_tails_of_the_noise():
    # 1e8 draws: 57 expected beyond 5 sigma, 0.2 beyond 6; counts are Poisson, 5 sd bounds
    n, chunk = 100_000_000, 10_000_000
    counts = np.zeros(3, dtype=np.int64)
    out = np.empty(chunk)
    for c in range(n // chunk):
        rng.fill_normals(rng.seed_key(1000 + c), out)
        counts += [np.count_nonzero(np.abs(out) > k) for k in (4.0, 5.0, 6.0)]
    for k, observed in zip((4.0, 5.0, 6.0), counts, strict=True):
        expected = 2 * stats.norm.sf(k) * n
        assert abs(observed - expected) < 5 * np.sqrt(expected) + 2


def test_simple_model_converged_at_32_rows():
    # 30000 steps is 15 relaxation times at ny = 32: the zero crossing of the velocity lands
    # within a quarter row of the lattice value (measured 0.337 against 0.336)
    r = simulate(Params(model="simple", nx=32, ny=32, steps=30000, warmup=15000, F1=2.0))
    assert abs(r.metrics["zero_crossing"] - discrete_center(2.0, 1.0, ny=32)) < 0.25 / 31


def test_complete_model_band_position_over_seeds():
    # F1 = 2 F2: six seeds agree on the band centre to 0.01 (measured sd 0.004)
    centers = [
        simulate(Params(F1=2.0, F2=1.0, steps=20000, warmup=10000, seed=s)).metrics["band_center"]
        for s in range(6)
    ]
    assert np.std(centers) < 0.01
    assert 0.30 < np.mean(centers) < 0.40

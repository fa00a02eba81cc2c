"""The convergence check of a symmetric cell: the band must sit where the symmetry puts it
(bandsweep.measures.blocks.symmetry_z, geometry.couette_centre)."""

import math

import numpy as np
import pytest

from bandsweep import simulate
from bandsweep.engine.params import Params
from bandsweep.measures import blocks
from bandsweep.simulation.geometry import COUETTE, SPLIT_BOTTOM, couette_centre


def _ar1(rng, n, rho, mean, sd=0.01):
    x = np.empty(n)
    x[0] = rng.normal(0.0, sd)
    for k in range(1, n):
        x[k] = rho * x[k - 1] + rng.normal(0.0, sd * math.sqrt(1 - rho * rho))
    return mean + x


def test_a_band_at_the_centre_passes_and_a_displaced_one_fails():
    """200 blocks of an AR(1) band position (rho 0.8, tau 9 blocks), over Sokal's own window
    as a run takes it: at the centre the test alarms on about 2 percent of such series
    (measured: 2.1 percent of 1000; 1.2 at rho 0.5, 2.3 at 0.9, as the half-split test's 1-3.5
    percent), so at most 5 percent of these 200 (2.8 binomial sds above the expected 4);
    displaced by 10 of its errors it fails in 95 percent of them (measured on 2000: the error
    is estimated from the series itself, and too large in the odd one), so in at least 90
    percent of these (3.3 binomial sds below)."""
    rng = np.random.default_rng(3)
    rho, n = 0.8, 200
    error = 0.01 * math.sqrt(9.0 / n)  # sd sqrt(tau / n): tau = (1 + rho) / (1 - rho)
    centred, displaced = [], []
    for _ in range(200):
        for shift, out in ((0.0, centred), (10 * error, displaced)):
            x = _ar1(rng, n, rho, 0.5 + shift)
            series = {"band_center": x, "band_position": x}
            out.append(blocks.symmetry_z(series, 0.5, blocks.common_window(series)))
    assert np.mean(np.array(centred) >= blocks.DRIFT_Z_MAX) <= 0.05
    assert np.mean(np.array(displaced) >= blocks.DRIFT_Z_MAX) >= 0.9


def test_no_error_no_verdict():
    """A band at a wall has no centre and a constant series no scatter to judge by."""
    nan = np.full(50, np.nan)
    series = {"band_center": nan, "band_position": nan}
    assert math.isnan(blocks.symmetry_z(series, 0.5, 10))
    x = np.linspace(0.4, 0.6, 50)
    assert blocks.symmetry_z({"band_center": nan, "band_position": x}, 0.5, 10) < 1e-9


@pytest.mark.parametrize(
    ("changes", "centre"),
    [
        ({}, 0.5),  # the defaults: F2 = F1
        ({"F2": 0.5}, None),
        ({"F2": 0.0}, None),
        ({"penalty": "printed"}, None),  # s(d+) + s(d-) keeps its sign under the half turn
        ({"penalty": "printed", "c2": 0.0}, 0.5),  # ... unless there is no penalty at all
        ({"model": "simple"}, 0.5),  # c2 = 0 by the preset
        ({"lattice": "cubic", "nz": 4}, 0.5),
        ({"F2": 1.0 + 1e-9}, 0.5),  # equal to rounding: the centre moves by as much
        ({"F2": 1.001}, None),
    ],
)
def test_the_couette_cell_is_symmetric_when_its_walls_are(changes, centre):
    assert couette_centre(Params(**changes)) == centre
    assert COUETTE.symmetric_centre(Params(**changes)) == centre


def test_the_split_bottom_cell_has_no_symmetric_centre():
    params = Params(lattice="cubic", geometry="split-bottom", nx=4, ny=8, nz=12)
    assert SPLIT_BOTTOM.symmetric_centre(params) is None


def test_a_run_reports_its_symmetry_z_and_judges_by_it():
    symmetric = simulate(Params(nx=16, ny=16, steps=6000, warmup=3000, seed=2))
    z = symmetric.metrics["symmetry_z"]
    assert math.isfinite(z)
    if z >= blocks.DRIFT_Z_MAX:
        assert symmetric.metrics["stationary"] is False
    asymmetric = simulate(Params(nx=16, ny=16, steps=6000, warmup=3000, seed=2, F2=0.5))
    assert math.isnan(asymmetric.metrics["symmetry_z"])


def test_a_displaced_band_is_not_stationary():
    """The window's own series moved off the centre: every drift test passes (the series is
    the same, shifted), the symmetry test does not."""
    rng = np.random.default_rng(7)
    n, ny = 200, 12
    y = np.linspace(0.0, 1.0, ny)
    centre = 0.5 + 0.05  # a band held 0.05 off the centre for the whole window
    v = np.tanh((y - centre) / 0.1)
    block_v = v + rng.normal(0.0, 0.02, (n, ny))
    series = {"mean_speed": rng.normal(1.0, 0.01, n), "psi_spread": rng.normal(0.1, 0.001, n)}
    args = (y, block_v, block_v.mean(axis=0), 50.0, 1000, series)
    free = blocks.window_metrics(*args)
    held = blocks.window_metrics(*args, centre=0.5)
    assert free["stationary"] and math.isnan(free["symmetry_z"])
    assert held["symmetry_z"] >= blocks.DRIFT_Z_MAX and not held["stationary"]
    assert held["half_z"] == free["half_z"]


def test_few_independent_blocks_still_see_a_band_held_off_the_centre():
    """A slow wander (rho 0.995: n_eff of about 2) held 0.2 of the gap off the centre: with
    the series' own 1-2 degrees of freedom the t tail never reaches 3 (the second review: bands
    at 0.70 and 0.39 passed); with the judged window's fewest, 3, it does."""
    rng = np.random.default_rng(5)
    flagged = few = 0
    for _ in range(20):
        x = _ar1(rng, 200, 0.995, 0.7, sd=0.02)
        series = {"band_center": x, "band_position": x}
        window = blocks.common_window(series)
        few += 200 / blocks.correlated_error(x, window)[1] < blocks.MIN_JUDGED_BLOCKS
        flagged += blocks.symmetry_z(series, 0.5, window) >= blocks.DRIFT_Z_MAX
    assert few >= 15  # the regime of the finding: most windows hold fewer than 4
    assert flagged == 20


def test_a_run_without_noise_on_the_centre_is_stationary():
    """No noise, equal walls: the band sits on the centre to rounding with no scatter at all;
    that is the symmetric state, not an infinitely significant offset (the second review)."""
    result = simulate(
        Params(nx=8, ny=12, steps=3000, warmup=1500, sigma=0.0, sigma_psi=0.0, seed=1)
    )
    assert result.metrics["symmetry_z"] == 0.0
    series = {"band_center": np.full(50, 0.5 + 1e-12), "band_position": np.full(50, 0.5)}
    assert blocks.symmetry_z(series, 0.5, 10) == 0.0
    held = {"band_center": np.full(50, 0.6), "band_position": np.full(50, 0.6)}
    assert blocks.symmetry_z(held, 0.5, 10) == math.inf

"""Physics the model must show: where the band sits.

Simple model (eqs 2-6): the mean x force obeys a linear recursion (each edge is the mean of its
neighbours in the chain x+_i, x-_i, x+_{i+1}, ... between the walls), so in the steady state it
is a straight line from -F2 at the bottom wall to +F1 at the top, and the band (the sign change
of v) sits where it crosses zero: y = F2 / (F1 + F2) in the continuum. On the lattice the chain
has 2 ny - 3 links between the wall edges and the resultant of row i sits half a link off the
row, which moves the crossing to ``discrete_center`` (0.339 instead of 1/3 at ny = 16).

Tolerance: half a row spacing, 1 / (2 (ny - 1)) = 0.033 at ny = 16. The erf centre of the
asymmetric, logarithm-shaped profile at F1 = 2 F2 sits 0.2 to 0.3 rows from the zero crossing
(measured), and seed-to-seed scatter of the centre is 0.002 (sd over 4 seeds), far inside.
The relaxation time of the slowest force mode is about (2 ny)^2 / (pi^2 D) with D = 1/5 link^2
per step, 520 steps at ny = 16: warm-up 4000 steps is eight of them.
"""

import numpy as np
import pytest

from bandsweep import Params, simulate

NY = 16
HALF_ROW = 0.5 / (NY - 1)


def discrete_center(F1, F2, ny=NY):
    """Zero of the steady mean resultant x force on the lattice (simple model)."""
    links = 2 * ny - 3  # from the top wall's x- edge (+F1) to the bottom wall's x+ edge (-F2)
    position = links * F1 / (F1 + F2)  # chain position of the zero, from the top
    row = (position + 0.5) / 2  # row i's resultant sits at chain position 2 i - 1/2
    return 1 - row / (ny - 1)


@pytest.mark.parametrize(("F1", "F2"), [(1.0, 1.0), (2.0, 1.0), (1.0, 2.0)])
def test_simple_model_band_sits_where_the_linear_force_crosses_zero(F1, F2):
    r = simulate(Params(model="simple", nx=32, ny=NY, steps=8000, warmup=4000, F1=F1, F2=F2))
    expected = discrete_center(F1, F2)
    assert abs(expected - F2 / (F1 + F2)) < HALF_ROW / 4
    assert abs(r.metrics["band_center"] - expected) < HALF_ROW
    assert abs(r.metrics["zero_crossing"] - expected) < HALF_ROW
    # and the stress profile is the straight line itself (interior rows)
    y, force = r.y[1:-1], r.force_profile[1:-1]
    slope, offset = np.polyfit(y, force, 1)
    assert np.abs(np.polyval([slope, offset], y) - force).max() < 0.02 * (F1 + F2)
    assert abs(-offset / slope - expected) < HALF_ROW / 2


@pytest.mark.parametrize("seed", [0, 1])
def test_complete_model_band_sits_in_the_middle_for_equal_walls(seed):
    # by symmetry the expected centre is 0.5; the seed-to-seed sd is 0.002 (6 seeds), so 0.02
    # is ten of them and still less than a row spacing (1/31)
    r = simulate(Params(model="complete", F1=1.0, F2=1.0, seed=seed))
    assert r.ok
    assert abs(r.metrics["band_center"] - 0.5) < 0.02
    assert r.metrics["fit_r2"] > 0.95


def test_complete_model_band_moves_toward_the_weaker_wall():
    centers = [
        simulate(Params(model="complete", F1=F1, F2=1.0, steps=8000, warmup=4000)).metrics[
            "band_center"
        ]
        for F1 in (1.0, 2.0)
    ]
    assert centers[1] < centers[0] - 0.05


def test_gradient_penalty_keeps_the_density_profile_flat():
    # the paper's Figures 5-7: the density stays uniform across the gap
    r = simulate(Params(model="complete", steps=8000, warmup=4000))
    assert np.abs(r.density_profile - 0.5).max() < 0.02


def test_simple_model_density_separates():
    # no density feedback in eqs 2-6: the mass piles up into nearly full and nearly empty
    # regions, which drift (docs/model.md). Measured cell spreads at 32 x 32: 0.41 and 0.45
    # (seeds 0, 1) against 0.09 for the complete model.
    simple = simulate(Params(model="simple", steps=8000, warmup=4000))
    complete = simulate(Params(model="complete", steps=8000, warmup=4000))
    assert simple.metrics["density_spread"] > 0.3
    assert simple.metrics["density_spread"] > 3 * complete.metrics["density_spread"]

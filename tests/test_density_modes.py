"""Where the row-to-row (period-2) alternation of the time-averaged density comes from.

The c2 term of a cell's y forces (eqs 9-10, gradient reading) is s(d-) - s(d+), with d+ and d-
the density differences to the cells above and below: a central difference of the density, as
any penalty must be that is odd under the reflection i -> -i and acts through one force per
direction and cell. On a density that alternates from row to row, d+ = d- in every cell, so
the term vanishes exactly: the penalty does not see the period-2 mode across the gap (the
odd-even decoupling of a collocated central-difference scheme). Nothing else in the model
restores it but the noise and the walls, so it shows up in the time average (docs/model.md,
"What the presets do"). Every other mode gives the y forces a push at the first step.
"""

import numpy as np
import pytest

from bandsweep import Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.stepper import advance
from bandsweep.kernels.arch import YM, YP

NY = 24
ROWS = np.arange(NY)
# rows whose two neighbours are both interior rows carrying the pattern
MIDDLE = slice(2, NY - 2)


def y_forces_after_one_step(density_mode):
    p = Params(nx=8, ny=NY, F1=1.0, F2=1.0, sigma=0.0, sigma_psi=0.0, steps=2, warmup=1)
    state = initial_state(p)
    state.psi[1:-1] = (0.5 + 0.05 * density_mode[1:-1])[:, None]
    advance(state, p, 1)
    return state.force[[YP, YM], MIDDLE]


def test_the_gradient_penalty_is_blind_to_the_period_two_mode_across_the_gap():
    forces = y_forces_after_one_step((-1.0) ** ROWS)
    np.testing.assert_array_equal(forces, 0.0)  # exactly: d+ = d- in every middle cell


@pytest.mark.parametrize("period", [3, 4, 8, 2 * (NY - 2)])
def test_every_other_mode_pushes_the_y_forces(period):
    forces = y_forces_after_one_step(np.cos(2 * np.pi * ROWS / period))
    assert np.abs(forces).max() > 1e-3  # c2 |d| / (1 + |d|) with |d| >= 0.05 (1 - cos(2 pi/p))


def test_the_printed_penalty_sees_it():
    # s(d+) + s(d-) = 2 s(d) on the alternating density: the printed sign is not blind
    p = Params(nx=8, ny=NY, sigma=0.0, sigma_psi=0.0, steps=2, warmup=1, penalty="printed")
    state = initial_state(p)
    state.psi[1:-1] = (0.5 + 0.05 * (-1.0) ** ROWS[1:-1])[:, None]
    advance(state, p, 1)
    assert np.abs(state.force[[YP, YM], MIDDLE]).min() > 1e-3

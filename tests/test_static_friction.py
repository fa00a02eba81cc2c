"""Static friction next to a resting wall (end of section 4b, docs/model.md "Static friction").

The paper's purpose: "a condition of no transportation of grains laterally between cells,
simulating the static friction". The default reading (``static_friction = "hold"``) does that:
while the cell's lateral force is below F0, the wall-side force cancels it and the row next to
the resting wall gets no transport from its forces. The printed equality (``"printed"``,
x- := x+) doubles the resultant instead, so raising F0 speeds the held row up.

Tolerances. A held cell moves only by its transport noise, sd sigma_psi = 0.01 per cell and
step, so the row's time mean over nx (steps - warmup) samples has sd 0.01 / sqrt(24 * 3000) =
4e-5, 1e-4 of the wall speed (0.37): the 5 percent the issue asks for is far above it, and
"never faster" is checked to 1e-3 of the wall speed (10 sd). A row that a permanent slip has
released moves freely, and its time mean scatters by 0.0031 of the wall speed between seeds
(8 seeds at F0 = 0, measured): for it "never faster" is checked to 3 of those,
:data:`FREE_ROW_TOL` (the AMD EPYC runs gave 0.1213 at F0 = 0.05 against 0.1193 at F0 = 0).
"""

import itertools

import numpy as np
import pytest

from bandsweep import Params, simulate

BASE = dict(nx=24, ny=24, F1=1.0, F2=0.0, steps=6000, warmup=3000, seed=1)
F0_LADDER = (0.0, 0.05, 0.1, 0.3, 1.0)
NOISE_TOL = 1e-3
FREE_ROW_TOL = 0.01


def held_row_velocity(**kw):
    """Mean x velocity of the first interior row next to the resting bottom wall, in units of
    the moving wall's velocity (the row at y = 1/(ny - 1): index 1 of the ascending profile)."""
    r = simulate(Params(**{**BASE, **kw}))
    assert r.ok
    return r.rate_profile[1] / r.wall_speed


@pytest.mark.parametrize("slip", ["reversible", "permanent"])
def test_hold_keeps_the_row_next_to_the_resting_wall_at_rest_and_f0_never_speeds_it(slip):
    v = [held_row_velocity(F0=f0, static_slip=slip) for f0 in F0_LADDER]
    assert v[0] > 0.05  # without static friction the row moves (0.12 measured)
    assert abs(v[-1]) < 0.05  # held: at rest
    tol = NOISE_TOL if slip == "reversible" else FREE_ROW_TOL
    assert all(b <= a + tol for a, b in itertools.pairwise(v)), v


def test_reversible_hold_releases_nothing_the_permanent_one_keeps():
    # F0 = 0.1: one noise kick takes a cell's drive past F0 during the transient, and a
    # permanent release then leaves the row free for good (measured 0.118 of the wall speed);
    # re-sticking at every step holds it (0.000)
    reversible = held_row_velocity(F0=0.1, static_slip="reversible")
    permanent = held_row_velocity(F0=0.1, static_slip="permanent")
    assert abs(reversible) < 0.05 < permanent


def test_printed_equality_pushes_the_row_it_should_hold():
    # x- := x+ doubles F_Rx = x+ + x-: the measured defect (0.12, 0.36, 0.86 for F0 = 0, 0.1, 1
    # at 24 x 24, 8000 steps), kept as the literal reading
    v = [held_row_velocity(F0=f0, static_friction="printed") for f0 in (0.0, 0.1, 1.0)]
    assert v[0] < v[1] < v[2]
    assert v[2] > 0.5


def test_hold_cancels_the_resultant_exactly_on_held_cells():
    r = simulate(Params(**{**BASE, "steps": 200, "warmup": 100, "F0": 1.0}))
    row = BASE["ny"] - 2  # lattice order: the bottom wall's neighbour
    xp, xm = r.fields["force_xp"][row], r.fields["force_xm"][row]
    assert np.all(np.abs(xp) < 1.0)
    np.testing.assert_array_equal(xp + xm, 0.0)


def test_the_top_wall_at_rest_is_held_the_same_way():
    r = simulate(Params(**{**BASE, "F1": 0.0, "F2": 1.0, "F0": 1.0}))
    assert abs(r.rate_profile[-2] / r.wall_speed) < 0.05


def test_cubic_hold_stops_x_and_z_transport_of_the_held_row():
    r = simulate(
        Params(lattice="cubic", nx=12, ny=12, nz=4, F1=1.0, F2=0.0, F0=1.0, steps=3000,
               warmup=1500, seed=2)
    )  # fmt: skip
    assert r.ok
    row = r.params.ny - 2
    f = r.fields
    drive_x = f["force_xp"][row] + f["force_xf"][row] + f["force_xb"][row]
    drive_z = f["force_zu"][row] + f["force_zr"][row] + f["force_zl"][row]
    np.testing.assert_allclose(drive_x + f["force_xm"][row], 0.0, atol=1e-15)
    np.testing.assert_allclose(drive_z + f["force_zd"][row], 0.0, atol=1e-15)
    assert abs(r.rate_profile[1] / r.wall_speed) < 0.05
    free = simulate(r.params.replace(F0=0.0))
    assert free.rate_profile[1] / free.wall_speed > 0.05

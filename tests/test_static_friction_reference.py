"""Static friction next to a resting wall (end of section 4b): the kernels against the reference
(tests/naive.py) for each reading and slip mode, and the reference's own rule.

The rule (docs/model.md, "Static friction"): next to a wall whose force is exactly zero (F2 = 0:
row ny-2; F1 = 0: row 1), after the force update and before the transport rates,

- ``printed``: the wall-side x force equals the opposite one, x- := x+ (bottom) / x+ := x-
  (top), where that force is below F0 in magnitude;
- ``hold``: the wall-side force cancels the rest of the cell's force along x, so that F_Rx = 0:
  x- := -x+ / x+ := -x-; on the cubic lattice with D the cell's x force but its wall face,
  (XP + XF) + XB at the bottom, and the same along z, ZD := -((ZU + ZR) + ZL);
- ``reversible``: checked at every step; ``permanent``: a cell starts engaged and is released for
  good at the first step its condition fails.

F0 is chosen so that on these small lattices the rule holds some cells and not others, and the
permanent mode releases cells during the run (checked: ``rule_counts``).
"""

import itertools

import numpy as np
import pytest

from bandsweep.engine.params import MODELS
from bandsweep.kernels import arch
from test_cubic import cubic, run_with_profile
from test_kernels import small_params

import naive
from conftest import KERNEL_ATOL, KERNEL_RTOL, NO_JIT, reference_only, steps
from naive import XB, XF, XM, XP, ZD, ZL, ZR, ZU

READINGS = ("hold", "printed")
SLIPS = ("reversible", "permanent")
STATIC_WALLS = ("bottom-static", "top-static")
F0_SQUARE = 0.3  # square and planar cubic lattices (the x forces alone)
F0_SIMPLE = 0.05  # no penalty kicks: the forces next to the resting wall stay smaller
F0_CUBIC = 1.0  # hold, all components: D also carries XF + XB, which grow faster
CLOSE = dict(rtol=KERNEL_RTOL, atol=KERNEL_ATOL)


def assert_matches(state, prof, reference):
    force, psi, rate, prof_ref = reference
    np.testing.assert_allclose(state.force, force, **CLOSE)
    np.testing.assert_allclose(state.psi, psi, **CLOSE)
    np.testing.assert_allclose(state.rate, rate, **CLOSE)
    np.testing.assert_allclose(prof[: arch.N_PROF], prof_ref, **CLOSE)


def conditions(force, params, planar=True):
    """The static-friction conditions of the held row, {direction: |compared force| < F0}."""
    bottom = params.F2 == 0
    i = params.ny - 2 if bottom else 1
    opposite = XP if bottom else XM
    if params.static_friction == "printed" or planar:
        return {"x": np.abs(force[opposite, i]) < params.F0}
    z_opposite = ZU if bottom else ZD
    d = (force[opposite, i] + force[XF, i]) + force[XB, i]
    dz = (force[z_opposite, i] + force[ZR, i]) + force[ZL, i]
    return {"x": np.abs(d) < params.F0, "z": np.abs(dz) < params.F0}


def rule_counts(params, n_steps):
    """Cells the rule acts on at each step of the reference run, per direction."""
    return [
        {direction: int(mask.sum()) for direction, mask in held.items()}
        for *_, held in held_row_steps(params, n_steps)
    ]


def assert_rule_is_exercised(params, n_steps):
    if NO_JIT:  # a second reference run, and a property of the reference alone
        return
    counts = rule_counts(params, n_steps)
    cells = params.nx * params.nz
    for direction in counts[0]:
        series = [step[direction] for step in counts]
        assert max(series) > 0, direction  # the rule acts
        assert min(series) < cells, direction  # and lets go
        if params.static_slip == "permanent":
            assert series[1] > series[-1], direction  # releases during the run


@pytest.mark.parametrize("walls", STATIC_WALLS)
@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("reading", READINGS)
@pytest.mark.parametrize("model", MODELS)
def test_square_kernel_matches_reference_with_static_friction(model, reading, slip, walls):
    params = small_params(
        model, "gradient", "log1p", walls, F0=F0_SIMPLE if model == "simple" else F0_SQUARE,
        static_friction=reading, static_slip=slip,
    )  # fmt: skip
    state, prof, _, diverged = run_with_profile(params, steps(100))
    assert not diverged
    assert_matches(state, prof, naive.run(params, steps(100)))
    assert_rule_is_exercised(params, 100)


@pytest.mark.parametrize("walls", STATIC_WALLS)
@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("reading", READINGS)
@pytest.mark.parametrize("components", ["all", "planar"])
def test_cubic_kernel_matches_reference_with_static_friction(components, reading, slip, walls):
    f0 = F0_CUBIC if (components, reading) == ("all", "hold") else F0_SQUARE
    square = small_params(
        "complete", "gradient", "log1p", walls, nx=6, ny=9, F0=f0, static_friction=reading,
        static_slip=slip,
    )  # fmt: skip
    params = cubic(square, nz=4, components=components)
    state, prof, _, diverged = run_with_profile(params, steps(60))
    assert not diverged
    assert_matches(state, prof, naive.run_cubic(params, steps(60)))
    assert_rule_is_exercised(params, 60)


# -- the reference's rule on its own ------------------------------------------------------------
def held_row_steps(params, n_steps):
    """Yield (force, rate, noise, held) after each reference step; held: {direction: mask} of
    the cells the rule acted on at that step."""
    c = naive.Coefficients.from_params(params)
    planar = not params.cubic or params.components == "planar"
    if params.cubic:
        force, psi, rate = naive.initial_state_cubic(params)
    else:
        force, psi, rate = naive.initial_state(params)
    slip = {}
    for t in range(n_steps):
        if params.cubic:
            noise = naive.kernel_noise_cubic(params, t)
            force, psi, _ = naive.step_cubic(force, psi, rate, c, noise, planar, slip)
        else:
            noise = naive.kernel_noise(params, t)
            force, psi, _ = naive.step(force, psi, rate, c, noise, slip)
        if c.permanent:
            held = {key[1]: mask for key, mask in slip.items()}
        else:
            held = conditions(force, params, planar)
        yield force, rate, noise, held


@reference_only
@pytest.mark.parametrize("walls", STATIC_WALLS)
@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("lattice", ["square", "planar"])
def test_hold_makes_the_resultant_exactly_zero_on_held_cells(lattice, slip, walls):
    params = small_params("complete", "gradient", "log1p", walls, F0=F0_SQUARE, static_slip=slip)
    if lattice == "planar":
        params = cubic(params, nz=3, components="planar")
    i = params.ny - 2 if params.F2 == 0 else 1
    held_somewhere = 0
    for force, rate, noise, held in held_row_steps(params, 100):
        mask = held["x"]
        f_rx = force[XP, i] + force[XM, i]
        np.testing.assert_array_equal(f_rx[mask], 0.0)
        # no lateral transport from the forces: the held cells move by their noise alone
        eta = params.sigma_psi * noise[naive.TERM_PSI_X, i]
        np.testing.assert_array_equal(rate[0, i][mask], eta[mask])
        held_somewhere += mask.sum()
    assert held_somewhere > 0


@reference_only
@pytest.mark.parametrize("walls", STATIC_WALLS)
@pytest.mark.parametrize("slip", SLIPS)
def test_cubic_hold_cancels_x_and_z_on_held_cells(slip, walls):
    params = cubic(
        small_params("complete", "gradient", "log1p", walls, nx=6, ny=9, F0=F0_CUBIC,
                     static_slip=slip),
        nz=4, components="all",
    )  # fmt: skip
    bottom = params.F2 == 0
    i = params.ny - 2 if bottom else 1
    x_wall, x_opp, z_wall, z_opp = (XM, XP, ZD, ZU) if bottom else (XP, XM, ZU, ZD)
    held_somewhere = 0
    for force, _, _, held in held_row_steps(params, 60):
        f = force[:, i]
        d = (f[x_opp] + f[XF]) + f[XB]
        dz = (f[z_opp] + f[ZR]) + f[ZL]
        np.testing.assert_array_equal(f[x_wall][held["x"]], -d[held["x"]])
        np.testing.assert_array_equal(f[z_wall][held["z"]], -dz[held["z"]])
        # F_Rx = (XP + XM) + (XF + XB) sums in another order than D: zero to rounding only
        scale = np.abs(f[x_opp]) + np.abs(f[XF]) + np.abs(f[XB])
        f_rx = naive.resultant_x(force)[i]
        assert (np.abs(f_rx) <= 4 * np.finfo(float).eps * scale)[held["x"]].all()
        scale_z = np.abs(f[z_opp]) + np.abs(f[ZR]) + np.abs(f[ZL])
        f_rz = naive.resultant_z(force)[i]
        assert (np.abs(f_rz) <= 4 * np.finfo(float).eps * scale_z)[held["z"]].all()
        held_somewhere += held["x"].sum() + held["z"].sum()
    assert held_somewhere > 0


@reference_only
@pytest.mark.parametrize("walls", STATIC_WALLS)
def test_printed_reading_doubles_the_resultant_on_held_cells(walls):
    params = small_params(
        "complete", "gradient", "log1p", walls, F0=F0_SQUARE, static_friction="printed"
    )
    bottom = params.F2 == 0
    i, opposite = (params.ny - 2, XP) if bottom else (1, XM)
    held_somewhere = 0
    for force, _, _, held in held_row_steps(params, 100):
        f_rx = force[XP, i] + force[XM, i]
        np.testing.assert_array_equal(f_rx[held["x"]], 2 * force[opposite, i][held["x"]])
        held_somewhere += held["x"].sum()
    assert held_somewhere > 0


@reference_only
def test_permanent_release_is_for_good():
    # once a cell's condition fails it follows the regular equation: its mask never comes back
    params = small_params(
        "complete", "gradient", "log1p", "bottom-static", F0=F0_SQUARE, static_slip="permanent"
    )
    previous = None
    for force, _, _, held in held_row_steps(params, 100):
        cond = conditions(force, params)["x"]
        if previous is not None:
            assert not (held["x"] & ~previous).any()
            np.testing.assert_array_equal(held["x"], previous & cond)
        previous = held["x"].copy()
    assert not previous.all()


@reference_only
@pytest.mark.parametrize(("reading", "slip"), list(itertools.product(READINGS, SLIPS)))
def test_no_static_friction_when_both_walls_are_driven(reading, slip):
    # the rule applies only next to a wall whose force is exactly zero
    params = small_params("complete", "gradient", "log1p", "both", F0=10.0)
    held = params.replace(static_friction=reading, static_slip=slip)
    for a, b in zip(naive.run(params, 30), naive.run(held, 30), strict=True):
        np.testing.assert_array_equal(a, b)

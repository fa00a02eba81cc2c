"""The split-bottom cell's invariants on the kernels (docs/model.md, "The split-bottom cell").

Mass is conserved and bounded, the empty row above the free surface stays empty, the glued
bottom moves at its wall velocity (strip) or rests, static friction with a large F0 holds the
row above the resting part, the velocity field follows the split, and the runs are
deterministic and independent of the threads. The kernel against the NumPy reference is in
``test_split_bottom_reference.py``.
"""

import numpy as np
import pytest

from bandsweep import Params, simulate
from bandsweep.engine.state import initial_state, n_profiles
from bandsweep.engine.stepper import advance
from bandsweep.kernels import arch
from bandsweep.kernels.arch3d import XB, XF, ZD, ZL, ZR, ZU

XP, XM = arch.XP, arch.XM


def split_params(**kw):
    defaults = dict(
        lattice="cubic", geometry="split-bottom", nx=4, nz=8, ny=8, strip_width=3, steps=400,
        warmup=200, seed=3,
    )  # fmt: skip
    return Params(**{**defaults, **kw})


def strip_mask(params):
    """(nz, nx) bool: the cells of a row above the moving strip."""
    mask = np.zeros((params.nz, params.nx), dtype=bool)
    mask[params.strip.start : params.strip.stop] = True
    return mask


def wall_speed(params, force):
    return params.K * np.log1p(2 * params.k_f * force)


@pytest.mark.parametrize(
    "changes",
    [{}, {"model": "simple"}, {"F2": 0.5}, {"sigma": 0.3, "sigma_psi": 0.3}],
    ids=["complete", "simple", "both-moving", "large-noise"],
)
def test_mass_bounds_and_the_empty_row(changes):
    params = split_params(**changes)
    state = initial_state(params)
    mass = state.psi.sum()
    bottom = state.force[:, -1].copy(), state.psi[-1].copy(), state.rate[:, -1].copy()
    np.testing.assert_array_equal(state.psi[0], 0.0)
    for _ in range(300):
        series, diverged = advance(state, params, 1)
        assert not diverged
        assert abs(state.psi.sum() - mass) <= 1e-9 * mass
        assert abs(series[arch.SERIES_MASS, 0] - mass) <= 1e-9 * mass
        assert state.psi.min() >= 0.0 and state.psi.max() <= 1.0
        # no mass ever crosses into the empty row above the free surface, and it has no force
        assert not state.psi[0].any()
        assert not state.force[:, 0].any()
        assert not state.rate[:, 0].any()
    # the glued bottom keeps its forces, mass and velocity
    np.testing.assert_array_equal(state.force[:, -1], bottom[0])
    np.testing.assert_array_equal(state.psi[-1], bottom[1])
    np.testing.assert_array_equal(state.rate[:, -1], bottom[2])
    # and the grains did move (the check is not vacuous): row 1 changed mass
    assert np.abs(state.psi[1] - 0.5).max() > 1e-3


@pytest.mark.parametrize("strip_width", [3, 4])
def test_the_strip_moves_at_the_wall_velocity_and_the_rest_of_the_bottom_rests(strip_width):
    params = split_params(strip_width=strip_width)
    state = initial_state(params)
    advance(state, params, 50)
    strip = strip_mask(params)
    vx = state.rate[0, -1]
    # K ln(1 + 2 k_f F1), with NumPy's log (the kernel's is within 1 ulp of it)
    np.testing.assert_allclose(vx[strip], wall_speed(params, params.F1), rtol=1e-15, atol=0)
    np.testing.assert_array_equal(vx[~strip], 0.0)
    np.testing.assert_array_equal(state.rate[1:, -1], 0.0)  # no y or z motion of the bottom
    # the glued forces: +F1 on the strip's x faces, 0 (F2 = 0) on the rest, 0 elsewhere
    for face in (XP, XM):
        np.testing.assert_array_equal(state.force[face, -1][strip], params.F1)
        np.testing.assert_array_equal(state.force[face, -1][~strip], 0.0)
    others = [c for c in range(state.force.shape[0]) if c not in (XP, XM)]
    np.testing.assert_array_equal(state.force[others, -1], 0.0)


def test_both_parts_move_when_F2_is_not_zero():
    params = split_params(F2=0.5)
    state = initial_state(params)
    advance(state, params, 10)
    strip = strip_mask(params)
    vx = state.rate[0, -1]
    np.testing.assert_allclose(vx[strip], wall_speed(params, params.F1), rtol=1e-15, atol=0)
    np.testing.assert_allclose(vx[~strip], -wall_speed(params, params.F2), rtol=1e-15, atol=0)


def test_a_large_F0_holds_the_row_above_the_resting_part():
    # hold, F0 = 1e3 above any force of the run: every cell above the resting part is held
    # along x and z for good; with sigma_psi = 0 its rates are those of F_Rx = F_Rz = 0
    params = split_params(F0=1e3, sigma_psi=0.0, static_friction="hold")
    state = initial_state(params)
    resting = ~strip_mask(params)
    i = params.ny - 2
    for _ in range(100):
        _, diverged = advance(state, params, 2)
        assert not diverged
        f = state.force[:, i]
        # the hold rule: XM = -((XP + XF) + XB) and ZD = -((ZU + ZR) + ZL), exactly
        np.testing.assert_array_equal(f[XM][resting], -((f[XP] + f[XF]) + f[XB])[resting])
        np.testing.assert_array_equal(f[ZD][resting], -((f[ZU] + f[ZR]) + f[ZL])[resting])
        # F_Rx = (XP + XM) + (XF + XB) sums in another order than the rule: zero to rounding,
        # and its rate K ln(1 + k_f |F_Rx|) <= K k_f |F_Rx|
        f_rx = (f[XP] + f[XM]) + (f[XF] + f[XB])
        f_rz = (f[ZU] + f[ZD]) + (f[ZR] + f[ZL])
        scale_x = np.abs(f[XP]) + np.abs(f[XF]) + np.abs(f[XB])
        scale_z = np.abs(f[ZU]) + np.abs(f[ZR]) + np.abs(f[ZL])
        eps = np.finfo(float).eps
        assert (np.abs(f_rx) <= 4 * eps * scale_x)[resting].all()
        assert (np.abs(f_rz) <= 4 * eps * scale_z)[resting].all()
        rate_bound = params.K * params.k_f * 4 * eps
        assert (np.abs(state.rate[0, i]) <= rate_bound * scale_x)[resting].all()
        assert (np.abs(state.rate[2, i]) <= rate_bound * scale_z)[resting].all()
    # the cells above the strip are not held: they are driven along x by the strip below
    assert (state.rate[0, i][~resting] > 0.1 * wall_speed(params, params.F1)).all()


def test_the_velocity_field_follows_the_split():
    # nz = 16 with an 8-line strip (k = 4 .. 11): lines 0, 1, 14, 15 lie 2.5 cells or more
    # from a split. Measured (seeds 1, 2; F0 = 0.1, 0.2): over the strip the two rows above
    # the bottom move at 0.89-0.96 of the bottom row's field value (the bottom's flux over
    # its mass, 2 K ln(1 + 2 k_f F1)), the lines far from it at most 0.03 of it. Tolerances:
    # 0.8 (twice the measured lag) and 0.1 (three times the largest far value; the cubic
    # interior drifts sideways by up to 0.1 of the wall speed, docs/model.md).
    params = split_params(nz=16, ny=10, strip_width=8, steps=3000, warmup=1000, seed=1,
                          face_average="line")  # fmt: skip
    result = simulate(params)
    assert result.ok
    v = result.velocity_field  # ascending height: row 0 the bottom row
    strip = list(params.strip)
    bottom = v[0, strip]
    np.testing.assert_allclose(bottom, 2 * wall_speed(params, params.F1), rtol=1e-12)
    far = [0, 1, params.nz - 2, params.nz - 1]
    for h in (1, 2):
        assert (v[h, strip] > 0.8 * bottom).all(), h
        assert (v[h, strip] <= bottom * (1 + 1e-12)).all(), h
        assert (np.abs(v[h, far]) < 0.1 * bottom[0]).all(), h


def test_with_plane_averages_the_zone_widens_with_height_and_mirrors_at_the_splits():
    # the default face_average = "plane" couples the lines across z. Measured (seed 1, nz 32,
    # strip k = 8 .. 23): at h = 1 the velocity falls from 0.75 to 0.03 of the strip's over
    # three lines at each split (0.27 in the line just outside), at h = 2 over the whole
    # resting part (0.19 .. 0.71); the two splits agree within 0.05. Tolerances: 0.1 of the
    # strip speed for the mirror, and "wider" as a count of lines between 20 and 80 percent.
    params = split_params(nz=32, ny=10, strip_width=16, steps=3000, warmup=1000, seed=1)
    assert params.face_average == "plane"
    v = simulate(params).velocity_field
    u = v / v[0, params.strip.start]
    k0, k1 = params.strip.start, params.strip.stop

    def zone_lines(h):
        top = u[h].max()
        return int(((u[h] > 0.2 * top) & (u[h] < 0.8 * top)).sum())

    assert 0.1 < u[1, k0 - 1] < 0.6 and 0.1 < u[1, k1] < 0.6  # not a one-line step
    assert 2 <= zone_lines(1) < zone_lines(2)
    np.testing.assert_allclose(u[1:4, k0 - 4 : k0 + 4], u[1:4, k1 + 3 : k1 - 5 : -1], atol=0.1)


def test_serial_and_row_parallel_are_bit_identical():
    params = split_params(sigma=0.1, sigma_psi=0.1)
    runs = []
    for threads, force_parallel in ((1, False), (2, True)):
        state = initial_state(params)
        prof = np.zeros((n_profiles(params), params.ny))
        field = np.zeros((2, params.ny, params.nz))
        series, _ = advance(
            state, params, 120, prof=prof, field=field, threads=threads,
            force_parallel=force_parallel,
        )  # fmt: skip
        runs.append((state.force, state.psi, state.rate, state.engaged, prof, field, series))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def _outputs(result):
    return (
        result.rate_profile, result.density_profile, result.flux_profile,
        result.density_field, result.flux_field, result.block_density_field,
        result.block_flux_field, *result.fields.values(), *result.series.values(),
    )  # fmt: skip


def test_same_params_and_seed_are_bit_identical():
    params = split_params(steps=200, warmup=100)
    a, b = simulate(params), simulate(params)
    for x, y in zip(_outputs(a), _outputs(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert repr(sorted(a.metrics.items())) == repr(sorted(b.metrics.items()))
    c = simulate(params.replace(seed=params.seed + 1))
    assert not np.array_equal(a.flux_field, c.flux_field)


def test_simulate_gives_fields_of_shape_ny_nz():
    params = split_params(steps=200, warmup=100)
    result = simulate(params)
    assert result.ok
    shape = (params.ny, params.nz)
    for name in ("velocity_field", "density_field", "flux_field"):
        field = getattr(result, name)
        assert field.shape == shape, name
        assert np.isfinite(field).all(), name
    # ascending height: row 0 is the glued bottom (psi 0.5), the last row the empty space
    # (the window's mean is the weighted mean of its blocks' means: rounding at 1e-16)
    np.testing.assert_allclose(result.density_field[0], 0.5, rtol=1e-14)
    np.testing.assert_array_equal(result.density_field[-1], 0.0)
    np.testing.assert_array_equal(result.velocity_field[-1], 0.0)
    assert result.block_flux_field.shape[1:] == shape


def test_a_one_line_strip_drives_only_its_line_with_line_averages_and_spreads_with_plane():
    """The zone's width across z is zero by construction with face_average = "line": nothing
    couples the x force of line k to lines k -+ 1 (docs/model.md, "The split-bottom cell").
    A strip one line wide then moves its line alone, at every height; with "plane" the x
    force spreads across z and the neighbours move with it."""
    from bandsweep import simulate

    base = dict(lattice="cubic", geometry="split-bottom", nx=4, nz=12, ny=10, strip_width=1,
                steps=3000, warmup=1500, seed=3)  # fmt: skip
    speeds = {}
    for face_average in ("line", "plane"):
        result = simulate(Params(**base, face_average=face_average))
        k = result.params.strip.start
        v = result.velocity_field[1:-1] / result.velocity_field[0, k]
        speeds[face_average] = (v[:, k].min(), np.abs(v[:, [k - 1, k + 1]]).mean())
    strip, beside = speeds["line"]
    # measured (seed 3): the strip's line at 0.88-0.97 of the glued strip at every height, its
    # neighbours at 0.00-0.26 (one of them drifts); with "plane" the one-line drive is averaged
    # with the resting lines and dies out within two rows: 0.22 at h = 1, below 0.04 above
    assert strip > 0.7 and beside < 0.15
    plane_strip = speeds["plane"][0]
    assert plane_strip < 0.1

"""The cubic lattice: a strict extension of the square one, its invariants, and its band.

The strict-extension check (docs/model.md, "The cubic lattice"): a planar cubic lattice one cell
thick runs the square lattice's arithmetic on the square lattice's noise, so it must agree bit
for bit, for every preset and option. The kernel against the NumPy reference of the full
twelve-component update is in ``test_kernel_matches_reference_cubic`` below.
"""

import numpy as np
import pytest

from bandsweep import Params, simulate
from bandsweep.engine.params import MODELS, PENALTIES, TRANSPORTS
from bandsweep.engine.state import initial_state, n_profiles
from bandsweep.engine.stepper import advance
from bandsweep.engine.workspace import Workspace
from bandsweep.kernels import arch
from bandsweep.kernels.arch3d import N_COMPONENTS, PROF_VZ
from test_kernels import CASES, WALLS, small_params

import naive
from conftest import KERNEL_ATOL, KERNEL_RTOL


def cubic(params: Params, **changes) -> Params:
    return params.replace(lattice="cubic", **changes)


def run_with_profile(params, steps, **kw):
    state = initial_state(params)
    prof = np.zeros((n_profiles(params), params.ny))
    series, diverged = advance(state, params, steps, prof=prof, **kw)
    return state, prof, series, diverged


@pytest.mark.parametrize(("model", "penalty", "transport", "walls"), CASES)
def test_planar_one_cell_thick_is_the_square_lattice_bit_for_bit(model, penalty, transport, walls):
    square = small_params(model, penalty, transport, walls)
    s2, prof2, series2, _ = run_with_profile(square, 100)
    s3, prof3, series3, _ = run_with_profile(cubic(square, nz=1, components="planar"), 100)
    np.testing.assert_array_equal(s3.force[:4, :, 0], s2.force)
    np.testing.assert_array_equal(s3.force[4:], 0.0)
    np.testing.assert_array_equal(s3.psi[:, 0], s2.psi)
    np.testing.assert_array_equal(s3.rate[:2, :, 0], s2.rate)
    np.testing.assert_array_equal(prof3[: arch.N_PROF], prof2)
    np.testing.assert_array_equal(prof3[PROF_VZ], 0.0)
    np.testing.assert_array_equal(series3, series2)


def test_planar_planes_are_square_lattices_on_their_own_noise():
    # the kernel, plane by plane, against the square kernel's reference fed with each plane's
    # slice of the row's draws (the planes share nothing when planar)
    square = small_params("complete", "gradient", "log1p", "both")
    params = cubic(square, nz=3, components="planar")
    s3, *_ = run_with_profile(params, 80)
    for k in range(3):
        force, psi, _, _ = naive.run(
            square, 80, noise=lambda p, t, k=k: naive.kernel_noise_cubic(params, t)[:, :, k]
        )
        np.testing.assert_array_equal(s3.psi[:, k], psi)
        np.testing.assert_array_equal(s3.force[:4, :, k], force)
    assert not np.array_equal(s3.psi[:, 1], s3.psi[:, 2])


def assert_matches_reference(state, prof, reference):
    """The kernel's state and row profiles equal the reference's to rounding."""
    force, psi, rate, prof_ref = reference
    close = dict(rtol=KERNEL_RTOL, atol=KERNEL_ATOL)
    np.testing.assert_allclose(state.force, force, **close)
    np.testing.assert_allclose(state.psi, psi, **close)
    np.testing.assert_allclose(state.rate, rate, **close)
    np.testing.assert_allclose(prof[: arch.N_PROF], prof_ref, **close)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("walls", list(WALLS))
def test_kernel_matches_reference_cubic(model, walls):
    params = cubic(small_params(model, "gradient", "log1p", walls, nx=6, ny=9), nz=4)
    state, prof, _, diverged = run_with_profile(params, 60)
    force, psi, rate, prof_ref = naive.run_cubic(params, 60)
    assert not diverged
    assert_matches_reference(state, prof, (force, psi, rate, prof_ref))


@pytest.mark.parametrize(("penalty", "transport"), [(p, t) for p in PENALTIES for t in TRANSPORTS])
def test_kernel_matches_reference_cubic_options(penalty, transport):
    params = cubic(small_params("complete", penalty, transport, "both", nx=5, ny=8), nz=3)
    state, prof, _, _ = run_with_profile(params, 60)
    force, psi, rate, prof_ref = naive.run_cubic(params, 60)
    assert_matches_reference(state, prof, (force, psi, rate, prof_ref))


@pytest.mark.parametrize("face_average", ["plane", "isotropic"])
@pytest.mark.parametrize("model", MODELS)
def test_kernel_matches_reference_face_averages(model, face_average):
    # the readings of docs/model.md that couple the lines across z: "plane" (every face's line
    # spans its plane, departure 12) and "isotropic" (every face's line along its component's
    # own direction, its opposite term the mean of the component's other three faces,
    # departure 13); the reference writes each from that text, and each differs from the others
    params = cubic(small_params(model, "gradient", "log1p", "both", nx=5, ny=8), nz=4)
    params = params.replace(face_average=face_average)
    state, prof, _, diverged = run_with_profile(params, 60)
    force, psi, rate, prof_ref = naive.run_cubic(params, 60)
    assert not diverged
    assert_matches_reference(state, prof, (force, psi, rate, prof_ref))
    for other in {"line", "plane", "isotropic"} - {face_average}:
        assert not np.allclose(
            run_with_profile(params.replace(face_average=other), 60)[0].force, state.force
        )


def test_the_z_velocity_profile_sums_each_steps_vz():
    params = cubic(small_params("complete", "gradient", "log1p", "both"), nz=3)
    _, prof, *_ = run_with_profile(params, 30)
    stepped = initial_state(params)
    expected = np.zeros(params.ny)
    for _ in range(30):
        advance(stepped, params, 1)
        expected += stepped.rate[2].sum(axis=(1, 2))
    np.testing.assert_allclose(prof[PROF_VZ], expected, rtol=1e-13, atol=1e-15)
    assert np.abs(expected).max() > 0


@pytest.mark.parametrize("model", ["complete", "simple"])
def test_mass_bounds_and_walls_are_kept(model):
    params = cubic(
        small_params(model, "gradient", "log1p", "bottom-static", sigma=0.3, sigma_psi=0.3),
        nz=4,
    )
    state = initial_state(params)
    mass = state.psi.sum()
    walls = state.force[:, [0, -1]].copy(), state.psi[[0, -1]].copy()
    workspace = Workspace.for_state(state, params)
    series, diverged = advance(state, params, 300, workspace=workspace)
    assert not diverged
    assert abs(state.psi.sum() - mass) < 1e-11
    np.testing.assert_allclose(series[arch.SERIES_MASS], mass, rtol=0, atol=1e-11)
    assert state.psi.min() >= 0.0 and state.psi.max() <= 1.0
    np.testing.assert_array_equal(state.force[:, [0, -1]], walls[0])
    np.testing.assert_array_equal(state.psi[[0, -1]], walls[1])
    # mass really moved along z, and the z components are alive
    assert np.abs(workspace.flux[2]).max() > 0 and np.abs(state.force[N_COMPONENTS - 1]).max() > 0


def test_a_state_uniform_in_z_stays_uniform_without_noise():
    # with no noise every plane computes the same numbers: z couples nothing that is uniform
    params = cubic(small_params("complete", "gradient", "log1p", "both", sigma=0.0), nz=3)
    params = params.replace(sigma_psi=0.0)
    state = initial_state(params)
    rng = np.random.default_rng(5)
    state.psi[1:-1] = (0.3 + 0.4 * rng.random((params.ny - 2, 1, params.nx))).repeat(3, axis=1)
    advance(state, params, 100)
    for k in (1, 2):
        np.testing.assert_array_equal(state.psi[:, k], state.psi[:, 0])
        np.testing.assert_array_equal(state.force[:, :, k], state.force[:, :, 0])
    assert state.psi[1:-1].std() > 0


def test_the_extra_components_take_part():
    base = cubic(small_params("complete", "gradient", "log1p", "both"), nz=3)
    full, *_ = run_with_profile(base, 50)
    planar, *_ = run_with_profile(base.replace(components="planar"), 50)
    assert not np.array_equal(full.rate[0], planar.rate[0])
    np.testing.assert_array_equal(planar.rate[2], 0.0)


@pytest.mark.parametrize("model", MODELS)
def test_row_parallel_cubic_kernel_is_bit_identical(model):
    params = cubic(small_params(model, "gradient", "log1p", "both", nx=9, ny=11), nz=5)
    serial, prof_s, *_ = run_with_profile(params, 40)
    threaded, prof_t, *_ = run_with_profile(params, 40, threads=2, force_parallel=True)
    np.testing.assert_array_equal(threaded.force, serial.force)
    np.testing.assert_array_equal(threaded.psi, serial.psi)
    np.testing.assert_array_equal(prof_t, prof_s)


def test_chunked_cubic_advance_equals_one_call():
    params = cubic(small_params("complete", "gradient", "log1p", "both"), nz=3)
    whole = initial_state(params)
    advance(whole, params, 41)
    parts = initial_state(params)
    for n in (1, 17, 23):
        advance(parts, params, n)
    np.testing.assert_array_equal(parts.force, whole.force)
    np.testing.assert_array_equal(parts.psi, whole.psi)


def test_cubic_results_are_reproducible_and_seeded():
    params = Params(lattice="cubic", nx=6, ny=8, nz=3, steps=200, warmup=100, seed=9)
    a, b = simulate(params), simulate(params)
    for name in a.fields:
        np.testing.assert_array_equal(a.fields[name], b.fields[name])
    np.testing.assert_array_equal(a.rate_profile, b.rate_profile)
    c = simulate(params.replace(seed=10))
    assert not np.array_equal(a.fields["psi"], c.fields["psi"])


def test_cubic_result_shapes():
    r = simulate(Params(lattice="cubic", nx=6, ny=8, nz=3, steps=40, warmup=20))
    assert r.ok and r.rate_profile.shape == (8,) and r.block_rate.shape[1] == 8
    assert r.fields["psi"].shape == (8, 3, 6)
    assert {"force_xp", "force_zl", "vx", "vy", "vz"} <= set(r.fields)
    # profiles are means over both wall directions: the wall rows move at the wall speed
    assert r.rate_profile[-1] == pytest.approx(r.wall_speed)
    assert r.vz_profile.shape == (8,) and r.vz_profile[0] == r.vz_profile[-1] == 0.0
    assert r.metrics["vz_mean"] == pytest.approx(np.mean(r.vz_profile[1:-1]) / r.wall_speed)
    assert np.isnan(simulate(Params(nx=6, ny=8, steps=40, warmup=20)).metrics["vz_mean"])
    assert {"drift_z", "half_z", "trend_z", "stationary"} <= set(r.metrics)  # not shadowed


# -- the band -------------------------------------------------------------------------------------
NY = 16
HALF_ROW = 0.5 / (NY - 1)


def test_simple_cubic_band_sits_where_the_square_one_does():
    # the x forces of the top and bottom faces form the square lattice's chain in every plane
    # (docs/model.md), so the analytical lattice centre of tests/test_physics.py holds, with its
    # tolerance of half a row
    from test_physics import discrete_center

    params = Params(
        lattice="cubic", model="simple", nx=16, ny=NY, nz=4, steps=8000, warmup=4000,
        F1=2.0, F2=1.0,
    )  # fmt: skip
    r = simulate(params)
    assert abs(r.metrics["zero_crossing"] - discrete_center(2.0, 1.0)) < HALF_ROW


@pytest.mark.parametrize("seed", [0, 1])
def test_complete_cubic_band_sits_in_the_middle_for_equal_walls(seed):
    # symmetry puts the centre at 0.5; the seed-to-seed sd measured at this size is 0.0067
    # (6 seeds; 0.0057 with nz = 4), so two thirds of half a row (0.022) is 3.3 of them
    params = Params(lattice="cubic", nx=16, ny=NY, nz=8, steps=8000, warmup=4000, seed=seed)
    r = simulate(params)
    assert r.ok and r.metrics["fit_r2"] > 0.95
    assert abs(r.metrics["band_center"] - 0.5) < HALF_ROW * 2 / 3


@pytest.mark.parametrize("kappa", [0.5, 3.0])
@pytest.mark.parametrize("components", ["all", "planar"])
def test_kernel_matches_reference_cubic_with_kappa(components, kappa):
    # a few steps from a developed state: see test_kernels.KAPPA_STEPS
    from test_kernels import KAPPA_STEPS, compare_from_developed

    base = small_params("complete", "gradient", "log1p", "both", nx=6, ny=9, kappa=kappa)
    params = cubic(base, nz=4, components=components)
    state, (force, psi, rate) = compare_from_developed(params, 60, KAPPA_STEPS)
    close = dict(rtol=KERNEL_RTOL, atol=KERNEL_ATOL)
    np.testing.assert_allclose(state.force, force, **close)
    np.testing.assert_allclose(state.psi, psi, **close)
    np.testing.assert_allclose(state.rate, rate, **close)
    unit, _ = compare_from_developed(params.replace(kappa=1.0), 60, KAPPA_STEPS)
    assert np.abs(unit.force - state.force).max() > 1e-3

"""The NumPy reference of the cubic lattice (tests/naive.py, docs/model.md "The cubic lattice").

Checked against the square lattice's reference (the strict extension: planar planes are square
lattices bit for bit), for its invariants (mass, bounds, glued rows), for its symmetries (planes
stay equal when nothing tells them apart; exchanging x and z maps the z terms onto the x terms)
and for the extra components having an effect at all.
"""

import itertools

import numpy as np
import pytest

from bandsweep.engine.params import MODELS, PENALTIES, TRANSPORTS, Params
from bandsweep.kernels.rng import (
    NDRAW_CUBIC,
    TERM_PSI_X,
    TERM_PSI_Y,
    TERM_PSI_Z,
    TERM_XB,
    TERM_XF,
    TERM_XM,
    TERM_XP,
    TERM_YB,
    TERM_YF,
    TERM_YM,
    TERM_YP,
    TERM_ZD,
    TERM_ZL,
    TERM_ZR,
    TERM_ZU,
)

import naive
from naive import XB, XF, XM, XP, YB, YF, YM, YP, ZD, ZL, ZR, ZU

WALLS = {"both": (1.0, 0.7), "bottom-static": (1.0, 0.0), "top-static": (0.0, 1.3)}
CASES = list(itertools.product(MODELS, PENALTIES, TRANSPORTS, WALLS))
STEPS = 60


def small_params(model="complete", penalty="gradient", transport="log1p", walls="both", **kw):
    """tests/test_kernels.py's small lattice, cubic (planar and one cell thick unless told)."""
    F1, F2 = WALLS[walls]
    defaults = dict(
        lattice="cubic", nx=7, ny=9, nz=1, components="planar", steps=200, warmup=100,
        model=model, penalty=penalty, transport=transport, F1=F1, F2=F2, F0=0.3, sigma=0.05,
        sigma_psi=0.05, epsilon=0.01, seed=11,
    )  # fmt: skip
    return Params(**{**defaults, **kw})


def square(params):
    """The same parameters on the square lattice."""
    return params.replace(lattice="square", nz=None, components="all")


@pytest.mark.parametrize(("model", "penalty", "transport", "walls"), CASES)
def test_planar_one_cell_thick_is_the_square_lattice_bit_for_bit(model, penalty, transport, walls):
    params = small_params(model, penalty, transport, walls)
    force, psi, rate, prof = naive.run_cubic(params, STEPS)
    force2, psi2, rate2, prof2 = naive.run(square(params), STEPS)
    np.testing.assert_array_equal(force[:4, :, 0], force2)
    np.testing.assert_array_equal(psi[:, 0], psi2)
    np.testing.assert_array_equal(rate[:2, :, 0], rate2)
    np.testing.assert_array_equal(prof, prof2)
    # planar: the extra components and the z transport stay off
    assert not force[4:].any()
    assert not rate[2].any()


@pytest.mark.parametrize("model", MODELS)
def test_planar_planes_are_independent_square_lattices(model):
    params = small_params(model, nz=3)
    force, psi, rate, prof = naive.run_cubic(params, STEPS)
    # every plane k is the square lattice fed with that plane's draws
    prof_sum = np.zeros_like(prof)
    for k in range(params.nz):

        def plane_noise(p, t, k=k):
            return naive.kernel_noise_cubic(params, t)[:, :, k, :]

        fk, pk, rk, prof_k = naive.run(square(params), STEPS, noise=plane_noise)
        np.testing.assert_array_equal(force[:4, :, k], fk)
        np.testing.assert_array_equal(psi[:, k], pk)
        np.testing.assert_array_equal(rate[:2, :, k], rk)
        prof_sum += prof_k
    # the profile sums over the planes (in another order of summation)
    np.testing.assert_allclose(prof, prof_sum, rtol=1e-12, atol=1e-12)
    assert not force[4:].any() and not rate[2].any()


@pytest.mark.parametrize(("model", "walls"), list(itertools.product(MODELS, WALLS)))
def test_invariants_with_all_components_and_large_noise(model, walls):
    params = small_params(
        model, walls=walls, nx=5, ny=8, nz=4, components="all", sigma=0.3, sigma_psi=0.3
    )
    c = naive.Coefficients.from_params(params)
    force, psi, rate = naive.initial_state_cubic(params)
    glued = force[:, [0, -1]].copy(), psi[[0, -1]].copy(), rate[:, [0, -1]].copy()
    mass = psi.sum()
    limited = 0
    for t in range(200):
        force, psi, _ = naive.step_cubic(force, psi, rate, c, naive.kernel_noise_cubic(params, t))
        assert abs(psi.sum() - mass) < 1e-12
        assert psi.min() >= 0.0 and psi.max() <= 1.0
        limited += np.count_nonzero(psi[1:-1] == 0.0) + np.count_nonzero(psi[1:-1] == 1.0)
        if model != "complete-literal":
            assert np.isfinite(force).all()
    np.testing.assert_array_equal(force[:, [0, -1]], glued[0])
    np.testing.assert_array_equal(psi[[0, -1]], glued[1])
    np.testing.assert_array_equal(rate[:, [0, -1]], glued[2])
    assert limited > 0  # the noise is large enough to drive cells to empty or full
    assert np.abs(rate[2, 1:-1]).min() > 0  # z transport is on


@pytest.mark.parametrize("model", MODELS)
def test_planes_stay_equal_without_noise(model):
    # psi varies across the gap and along x but not along z: nothing tells the planes apart
    # (c1 and c2 set for every preset, so that the simple one has a density term too)
    params = small_params(model, nx=6, ny=8, nz=3, components="all", c1=0.03, c2=0.1)
    c = naive.Coefficients.from_params(params)
    force, psi, rate = naive.initial_state_cubic(params)
    i, j = np.meshgrid(np.arange(params.ny), np.arange(params.nx), indexing="ij")
    psi[1:-1] = (0.5 + 0.3 * np.sin(1.3 * i + 2.1 * j) * np.cos(0.7 * j))[1:-1, None, :]
    start = psi.copy()
    zero = np.zeros((NDRAW_CUBIC, params.ny, params.nz, params.nx))
    for _ in range(40):
        force, psi, realised = naive.step_cubic(force, psi, rate, c, zero)
        for k in range(1, params.nz):
            np.testing.assert_array_equal(force[:, :, k], force[:, :, 0])
            np.testing.assert_array_equal(psi[:, k], psi[:, 0])
            np.testing.assert_array_equal(rate[:, :, k], rate[:, :, 0])
            np.testing.assert_array_equal(realised[:, k], realised[:, 0])
    assert not np.array_equal(psi, start)
    assert np.abs(force[XF, 1:-1]).max() > 0  # the x density term reaches the front faces
    assert not rate[2].any()  # and nothing moves along z


def test_extra_components_change_the_resultant():
    planar = small_params(nz=3)
    full = small_params(nz=3, components="all")
    _, _, _, prof_planar = naive.run_cubic(planar, STEPS)
    force, _, rate, prof_full = naive.run_cubic(full, STEPS)
    interior = slice(1, -1)
    assert np.abs(force[4:, interior]).min() > 0
    assert np.abs(rate[2, interior]).min() > 0
    # F_Rx (and with it vx) differs in every interior row; the glued rows are the walls
    diff = np.abs(prof_full[4] - prof_planar[4])
    assert (diff[interior] > 1e-6).all()
    np.testing.assert_array_equal(prof_full[4, [0, -1]], prof_planar[4, [0, -1]])
    assert (np.abs(prof_full[0] - prof_planar[0])[interior] > 1e-9).all()


# Exchanging x and z (j <-> k): the map of components and noise terms under which the cubic
# update is symmetric when the walls carry no force (the walls drive x only).
SWAP = {XP: ZU, XM: ZD, XF: ZR, XB: ZL, YP: YF, YM: YB}
SWAP.update({v: k for k, v in SWAP.items()})
SWAP_TERMS = {
    TERM_XP: TERM_ZU, TERM_XM: TERM_ZD, TERM_XF: TERM_ZR, TERM_XB: TERM_ZL,
    TERM_YP: TERM_YF, TERM_YM: TERM_YB, TERM_PSI_X: TERM_PSI_Z, TERM_PSI_Y: TERM_PSI_Y,
}  # fmt: skip
SWAP_TERMS.update({v: k for k, v in SWAP_TERMS.items()})


def swap_xz(a, mapping):
    """a[c, i, k, j] -> b[mapping[c], i, j, k]."""
    b = np.empty_like(a.swapaxes(-1, -2))
    for src, dst in mapping.items():
        b[dst] = a[src].swapaxes(-1, -2)
    return b


@pytest.mark.parametrize(("model", "penalty"), list(itertools.product(MODELS, PENALTIES)))
def test_exchanging_x_and_z_maps_the_z_terms_onto_the_x_terms(model, penalty):
    # the z force terms, z penalty and z fluxes are checked against the x ones: an error of
    # direction or neighbour in either would break the symmetry
    params = small_params(model, penalty, nx=4, nz=4, components="all", epsilon=1.0)
    c = naive.Coefficients.from_params(params)
    rng = np.random.default_rng(3)
    force, psi, rate = naive.initial_state_cubic(params)
    # walls at rest and without force (Params insists on a driven wall; the update does not)
    force[:, [0, -1]] = 0.0
    rate[:, [0, -1]] = 0.0
    psi[1:-1] = rng.uniform(0.2, 0.8, psi[1:-1].shape)
    sw_force, sw_psi, sw_rate = force.copy(), psi.swapaxes(-1, -2).copy(), rate.copy()
    vxz = {0: 2, 1: 1, 2: 0}
    for _ in range(15):
        noise = rng.standard_normal((NDRAW_CUBIC, params.ny, params.nz, params.nx))
        force, psi, _ = naive.step_cubic(force, psi, rate, c, noise)
        sw_force, sw_psi, _ = naive.step_cubic(
            sw_force, sw_psi, sw_rate, c, swap_xz(noise, SWAP_TERMS)
        )
    # the fluxes are summed in another order (x, y, z against z, y, x): rounding differs, and
    # the density feedback amplifies it (up to 1e-12 after 15 steps with epsilon = 1,
    # printed penalty); an error in a z term would show at the size of the noise, 1e-2
    np.testing.assert_allclose(swap_xz(force, SWAP), sw_force, rtol=0, atol=1e-10)
    np.testing.assert_allclose(psi.swapaxes(-1, -2), sw_psi, rtol=0, atol=1e-10)
    np.testing.assert_allclose(swap_xz(rate, vxz), sw_rate, rtol=0, atol=1e-10)
    assert np.abs(rate[:, 1:-1]).min() > 0

"""The Numba kernels against the plain NumPy reference, for every preset and option."""

import itertools

import numpy as np
import pytest

from bandsweep.kernels import arch
from bandsweep.params import MODELS, PENALTIES, TRANSPORTS, Params
from bandsweep.simulate import advance, initial_state

import naive
from conftest import KERNEL_ATOL, KERNEL_RTOL

WALLS = {"both": (1.0, 0.7), "bottom-static": (1.0, 0.0), "top-static": (0.0, 1.3)}
CASES = list(itertools.product(MODELS, PENALTIES, TRANSPORTS, WALLS))


def small_params(model, penalty, transport, walls, **kw):
    F1, F2 = WALLS[walls]
    defaults = dict(
        nx=7, ny=9, steps=200, warmup=100, model=model, penalty=penalty, transport=transport,
        F1=F1, F2=F2, F0=0.3, sigma=0.05, sigma_psi=0.05, epsilon=0.01, seed=11,
    )  # fmt: skip
    return Params(**{**defaults, **kw})


def assert_close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=KERNEL_RTOL, atol=KERNEL_ATOL)


@pytest.mark.parametrize(("model", "penalty", "transport", "walls"), CASES)
def test_kernel_matches_reference_over_100_steps(model, penalty, transport, walls):
    params = small_params(model, penalty, transport, walls)
    state = initial_state(params)
    prof = np.zeros((arch.N_PROF, params.ny))
    _, diverged = advance(state, params, 100, prof=prof)
    force, psi, rate, prof_ref = naive.run(params, 100)
    assert not diverged
    assert_close(state.force, force)
    assert_close(state.psi, psi)
    assert_close(state.rate, rate)
    assert_close(prof, prof_ref)


def test_reference_sees_the_noise_the_kernel_draws():
    # with sigma != 0 a wrong noise layout would break the comparison above; check the layout
    # directly too: one step of noise moves the forces by sigma * eta exactly (simple model,
    # zero initial interior forces, far from the walls)
    params = small_params("simple", "gradient", "log1p", "both", ny=12, F1=1e-300, F2=1e-300)
    state = initial_state(params)
    advance(state, params, 1)
    eta = naive.kernel_noise(params, 0)
    inner = slice(2, -2)
    np.testing.assert_array_equal(state.force[:, inner], params.sigma * eta[:4, inner])


def test_chunked_advance_equals_one_call():
    params = small_params("complete", "gradient", "log1p", "both")
    whole = initial_state(params)
    advance(whole, params, 90)
    parts = initial_state(params)
    for n in (1, 30, 59):
        advance(parts, params, n)
    assert parts.step == whole.step == 90
    np.testing.assert_array_equal(parts.force, whole.force)
    np.testing.assert_array_equal(parts.psi, whole.psi)


@pytest.mark.parametrize("model", MODELS)
def test_row_parallel_kernel_is_bit_identical(model):
    params = small_params(model, "gradient", "log1p", "both", nx=13, ny=17)
    serial = initial_state(params)
    advance(serial, params, 60)
    threaded = initial_state(params)
    advance(threaded, params, 60, threads=2, force_parallel=True)
    np.testing.assert_array_equal(threaded.force, serial.force)
    np.testing.assert_array_equal(threaded.psi, serial.psi)
    np.testing.assert_array_equal(threaded.rate, serial.rate)


def test_glued_wall_rows_never_change():
    params = small_params("complete", "gradient", "log1p", "bottom-static")
    state = initial_state(params)
    before = state.force[:, [0, -1]].copy(), state.psi[[0, -1]].copy()
    advance(state, params, 50)
    np.testing.assert_array_equal(state.force[:, [0, -1]], before[0])
    np.testing.assert_array_equal(state.psi[[0, -1]], before[1])

"""The Numba kernels against the plain NumPy reference, for every preset and option."""

import itertools

import numpy as np
import pytest

from bandsweep.engine.params import MODELS, PENALTIES, TRANSPORTS, Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.stepper import advance
from bandsweep.kernels import arch
from bandsweep.kernels.step import Sample
from bandsweep.measures.agglomeration import EpisodeCounter
from bandsweep.simulation.observers import Periodic

import naive
from conftest import KERNEL_ATOL, KERNEL_RTOL, NO_JIT, reference_only, steps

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
    _, diverged = advance(state, params, steps(100), prof=prof)
    force, psi, rate, prof_ref = naive.run(params, steps(100))
    assert not diverged
    assert_close(state.force, force)
    assert_close(state.psi, psi)
    assert_close(state.rate, rate)
    assert_close(prof, prof_ref)


def test_reference_sees_the_noise_the_kernel_draws():
    # with sigma != 0 a wrong noise layout would break the comparison above; check the layout
    # directly too: one step of noise moves the forces by sigma * eta exactly (simple model,
    # zero initial interior forces, far from the walls)
    # the weakest wall forces Params admits (MIN_WALL_FORCE): after one step they reach only
    # the rows next to the walls, which the comparison leaves out
    params = small_params("simple", "gradient", "log1p", "both", ny=12, F1=1e-12, F2=1e-12)
    state = initial_state(params)
    advance(state, params, 1)
    eta = naive.kernel_noise(params, 0)
    inner = slice(2, -2)
    np.testing.assert_array_equal(state.force[:, inner], params.sigma * eta[:4, inner])


def test_chunked_advance_equals_one_call():
    params = small_params("complete", "gradient", "log1p", "both")
    whole = initial_state(params)
    advance(whole, params, steps(90))
    parts = initial_state(params)
    for n in (1, steps(30), steps(90) - 1 - steps(30)):
        advance(parts, params, n)
    assert parts.step == whole.step == steps(90)
    np.testing.assert_array_equal(parts.force, whole.force)
    np.testing.assert_array_equal(parts.psi, whole.psi)


@pytest.mark.parametrize("threads", [1, 2])
def test_the_kernel_samples_agglomerations_as_a_loop_stopped_at_each_sample_would(threads):
    # a level of 0.5 (the initial psi) puts about half the cells above it: many episodes
    params = small_params("complete", "gradient", "log1p", "both", warmup=7)
    every, level, n = 3, 0.5, steps(100)
    cells = (params.ny - 2) * params.nx
    in_kernel, stopped = EpisodeCounter(cells, every), EpisodeCounter(cells, every)
    state = initial_state(params)
    trigger = Periodic(every, phase=params.warmup)
    for chunk in (n // 3, n - n // 3):  # two calls, the histograms grown between them
        room = in_kernel.kernel_state(trigger.count(state.step, state.step + chunk))
        sample = Sample(every, params.warmup, level, *room)
        advance(state, params, chunk, sample=sample, threads=threads, force_parallel=True)
    reference = initial_state(params)
    while reference.step < n:
        advance(reference, params, min(n, trigger.next_after(reference.step)) - reference.step)
        if trigger(reference.step):
            stopped.add(reference.psi[1:-1] > level)
    np.testing.assert_array_equal(state.psi, reference.psi)
    assert stopped.samples == in_kernel.samples == (n - params.warmup) // every
    assert stopped.above_total == in_kernel.above_total > 0
    np.testing.assert_array_equal(in_kernel.run, stopped.run)
    np.testing.assert_array_equal(in_kernel.from_start, stopped.from_start)
    for name in ("complete", "censored"):
        mine, theirs = getattr(in_kernel, name), getattr(stopped, name)
        assert np.trim_zeros(mine, "b").tolist() == np.trim_zeros(theirs, "b").tolist()
    assert stopped.metrics() == in_kernel.metrics()
    assert in_kernel.metrics()["agglomeration_episodes"] > cells


@pytest.mark.parametrize("model", MODELS)
def test_row_parallel_kernel_is_bit_identical(model):
    params = small_params(model, "gradient", "log1p", "both", nx=13, ny=17)
    serial = initial_state(params)
    advance(serial, params, steps(60))
    threaded = initial_state(params)
    advance(threaded, params, steps(60), threads=2, force_parallel=True)
    np.testing.assert_array_equal(threaded.force, serial.force)
    np.testing.assert_array_equal(threaded.psi, serial.psi)
    np.testing.assert_array_equal(threaded.rate, serial.rate)


def test_glued_wall_rows_never_change():
    params = small_params("complete", "gradient", "log1p", "bottom-static")
    state = initial_state(params)
    before = state.force[:, [0, -1]].copy(), state.psi[[0, -1]].copy()
    advance(state, params, steps(50))
    np.testing.assert_array_equal(state.force[:, [0, -1]], before[0])
    np.testing.assert_array_equal(state.psi[[0, -1]], before[1])


# -- kappa, the constant in the penalty's exponential ---------------------------------------------
KAPPAS = (0.5, 3.0)
#: For kappa != 1 kernel and reference take e^(kappa |d|) from different exp implementations
#: (the reference NumPy's), whose last bits differ; at epsilon = 0.01 the density feedback
#: amplifies that about tenfold per step (measured from the initial state: 1e-13 after 10
#: steps, O(1) after 40). So they are compared over a few steps, from a developed state where
#: the density differences, and with them kappa, matter.
KAPPA_DEVELOP, KAPPA_STEPS = steps(100), 5


def compare_from_developed(params, develop, steps):
    """The kernel advanced ``develop`` steps, then ``steps`` more by the kernel and by the
    reference from that state; returns (kernel state, reference (force, psi, rate))."""
    state = initial_state(params)
    advance(state, params, develop)
    force, psi, rate = state.force.copy(), state.psi.copy(), state.rate.copy()
    advance(state, params, steps)
    c = naive.Coefficients.from_params(params)
    for t in range(develop, develop + steps):
        if params.cubic:
            noise = naive.kernel_noise_cubic(params, t)
            planar = params.components == "planar"
            force, psi, _ = naive.step_cubic(force, psi, rate, c, noise, planar)
        else:
            force, psi, _ = naive.step(force, psi, rate, c, naive.kernel_noise(params, t))
    return state, (force, psi, rate)


@pytest.mark.parametrize("penalty", PENALTIES)
@pytest.mark.parametrize("kappa", KAPPAS)
def test_kernel_matches_reference_with_kappa(kappa, penalty):
    params = small_params("complete", penalty, "log1p", "both", kappa=kappa)
    state, (force, psi, rate) = compare_from_developed(params, KAPPA_DEVELOP, KAPPA_STEPS)
    assert_close(state.force, force)
    assert_close(state.psi, psi)
    assert_close(state.rate, rate)
    if not NO_JIT:  # a fifth of the development leaves smaller density differences
        assert state.psi[1:-1].std() > 0.1  # differences of 0.1 and more: e^kappa|d| bites
    # and kappa is seen: the same steps with kappa = 1 end elsewhere
    unit, _ = compare_from_developed(params.replace(kappa=1.0), KAPPA_DEVELOP, KAPPA_STEPS)
    assert np.abs(unit.force - state.force).max() > 1e-3


@reference_only
@pytest.mark.parametrize("kappa", [*KAPPAS, 1.0])
def test_reference_penalty_factor_is_printed_with_kappa(kappa):
    # eqs 7-10: d / (|d| + epsilon) e^(kappa |d|); kappa = 1 through the kernels' exp_unit
    params = small_params("complete", "gradient", "log1p", "both", kappa=kappa, epsilon=0.3)
    c = naive.Coefficients.from_params(params)
    d = np.linspace(-1.0, 1.0, 41)
    expected = d / (np.abs(d) + 0.3) * np.exp(kappa * np.abs(d))
    np.testing.assert_allclose(naive.s_exp(d, c), expected, rtol=1e-15, atol=0)
    if kappa == 1.0:
        exact = d / (np.abs(d) + 0.3) * naive.exp_unit_ufunc(np.abs(d))
        np.testing.assert_array_equal(naive.s_exp(d, c), exact)


@pytest.mark.parametrize("runs", [2, 3])
@pytest.mark.parametrize(("model", "penalty"), [("complete", "gradient"), ("simple", "printed")])
def test_a_batch_advances_each_run_as_it_would_alone(runs, model, penalty):
    # the runs interleaved: each cell's neighbours its own run's, each run's noise its own
    # stream, each run's sums its own (bit for bit: every array of each run, every step)
    from bandsweep.engine.lines import Batch

    params = [small_params(model, penalty, "log1p", "both", seed=s) for s in range(3, 3 + runs)]
    batch = Batch.of(params)
    alone = [initial_state(p) for p in params]
    every, n = 3, steps(100)
    counters = [EpisodeCounter((p.ny - 2) * p.nx, every) for p in params]
    rooms = [c.kernel_state(n) for c in counters]
    stacked = [np.concatenate(parts) for parts in zip(*rooms, strict=True)]
    prof = np.zeros((runs, arch.N_PROF, params[0].ny))
    sample = Sample(every, 0, 0.5, *stacked)
    series, diverged = batch.advance(n, prof=prof, sample=sample)
    assert not diverged and batch.state.step == n and series.shape == (runs, arch.N_SERIES, n)
    for b, (p, state, counter) in enumerate(zip(params, alone, counters, strict=True)):
        one = np.zeros((arch.N_PROF, p.ny))
        room = counter.kernel_state(n)
        run_series, _ = advance(state, p, n, prof=one, sample=Sample(every, 0, 0.5, *room))
        view = batch.run_state(b)
        for name in ("force", "psi", "rate", "engaged"):
            np.testing.assert_array_equal(getattr(view, name), getattr(state, name))
        np.testing.assert_array_equal(prof[b], one)
        np.testing.assert_array_equal(series[b], run_series)
        for mine, its in zip(stacked, room, strict=True):
            np.testing.assert_array_equal(mine[b], its[0])


def test_a_batch_stops_where_a_run_blows_up():
    from bandsweep.engine.lines import Batch

    params = [small_params("complete", "gradient", "log1p", "both", seed=s, sigma=50.0)
              for s in (1, 2, 3)]  # fmt: skip
    batch = Batch.of(params)
    series, diverged = batch.advance(steps(100))
    first = min(advance(initial_state(p), p, steps(100))[0].shape[1] for p in params)
    assert diverged and batch.state.step == first == series.shape[2] < steps(100)

"""Throughput of the fused kernels against a vectorised NumPy implementation of the model.

Figures: cell updates per second (``extra_info["cell_updates_per_s"]``); the targets are in
docs/performance.md. Each round starts from a lattice that has been advanced past its
transient, so that the timed steps see a developed, noisy state.
"""

import platform

import numpy as np
import pytest
from numba import njit

from bandsweep._config import JIT_OPTIONS
from bandsweep.cli.bench import compare_targets, noise_draws, numba_target
from bandsweep.engine import stepper as sim
from bandsweep.engine.params import Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.workspace import Workspace
from bandsweep.kernels import rng

import naive

SIZES = {32: 1200, 64: 300, 256: 20, 512: 5}
SPINUP = 200


def developed_state(params, spinup=SPINUP):
    state = initial_state(params)
    sim.advance(state, params, spinup)
    return state


def timed_advance(params, state):
    """``advance`` on a workspace made once, as a run does: the timed steps allocate nothing."""
    workspace = Workspace.for_state(state, params)
    return lambda steps, **kw: sim.advance(state, params, steps, workspace=workspace, **kw)


def record(benchmark, cells, steps):
    benchmark.extra_info["cells"] = cells
    benchmark.extra_info["steps"] = steps
    benchmark.extra_info["cell_updates_per_s"] = cells * steps / benchmark.stats.stats.min


@pytest.mark.parametrize("model", ["complete", "simple"])
@pytest.mark.parametrize("n", list(SIZES))
def test_kernel(benchmark, n, model):
    benchmark.group = f"kernel-{model}"
    params = Params(nx=n, ny=n, model=model, steps=10, warmup=1)
    state = developed_state(params, spinup=min(SPINUP, SIZES[n]))
    steps = SIZES[n]
    benchmark.pedantic(timed_advance(params, state), args=(steps,), rounds=5, warmup_rounds=1)
    record(benchmark, n * n, steps)


def numpy_step_noise(params, generator):
    # a NumPy user draws the six normals per cell with the fastest generator NumPy offers
    return lambda p, t: generator.standard_normal((6, params.ny, params.nx))


@pytest.fixture
def numpy_math():
    """The reference with NumPy's own exp and log (as a user without Numba would write it)."""
    saved = naive.log, naive.exp_unit_ufunc
    naive.log, naive.exp_unit_ufunc = np.log, np.exp
    yield
    naive.log, naive.exp_unit_ufunc = saved


@pytest.mark.parametrize("n", [64, 512])
def test_numpy_reference(benchmark, n, numpy_math):
    benchmark.group = "numpy-vs-kernel"
    params = Params(nx=n, ny=n, steps=10, warmup=1)
    state = developed_state(params, spinup=20)
    c = naive.Coefficients.from_params(params)
    noise = numpy_step_noise(params, np.random.default_rng(0))
    steps = max(2, SIZES[n] // 10)

    def run():
        force, psi = state.force.copy(), state.psi.copy()
        rate = state.rate.copy()
        for t in range(steps):
            force, psi, _ = naive.step(force, psi, rate, c, noise(params, t))

    benchmark.pedantic(run, rounds=3, warmup_rounds=1)
    record(benchmark, n * n, steps)


# The cubic lattice (docs/model.md, "The cubic lattice"): n x n x n cells, all twelve face
# components, the complete preset. NumPy steps per round; the kernel's ``test_kernel_cubic``
# (group ``numpy-vs-kernel-cubic``, same ``cubic_params``) is to be paired with these by
# benchmarks/report.py.
CUBIC_SIZES = {32: 30, 64: 10}
CUBIC_SPINUP = 20


def cubic_params(n):
    return Params(lattice="cubic", nx=n, ny=n, nz=n, steps=10, warmup=1)


def numpy_step_noise_cubic(params, generator):
    # 15 normals per cell: 12 face components and 3 transport directions
    shape = (naive.NDRAW_CUBIC, params.ny, params.nz, params.nx)
    return lambda p, t: generator.standard_normal(shape)


def developed_state_cubic(params, c, spinup=CUBIC_SPINUP):
    """The NumPy reference's own spin-up (independent of the cubic kernel)."""
    force, psi, rate = naive.initial_state_cubic(params)
    noise = numpy_step_noise_cubic(params, np.random.default_rng(1))
    for t in range(spinup):
        force, psi, _ = naive.step_cubic(force, psi, rate, c, noise(params, t))
    return force, psi, rate


@pytest.mark.parametrize("n", list(CUBIC_SIZES))
def test_numpy_reference_cubic(benchmark, n, numpy_math):
    benchmark.group = "numpy-vs-kernel-cubic"
    params = cubic_params(n)
    c = naive.Coefficients.from_params(params)
    state = developed_state_cubic(params, c)
    noise = numpy_step_noise_cubic(params, np.random.default_rng(0))
    steps = CUBIC_SIZES[n]

    def run():
        force, psi, rate = (a.copy() for a in state)
        for t in range(steps):
            force, psi, _ = naive.step_cubic(force, psi, rate, c, noise(params, t))

    benchmark.pedantic(run, rounds=3, warmup_rounds=1)
    record(benchmark, n**3, steps)


KERNEL_CUBIC_STEPS = {32: 300, 64: 40}


@pytest.mark.parametrize("n", list(CUBIC_SIZES))
def test_kernel_cubic(benchmark, n):
    """The cubic kernel on one core, on the NumPy benchmark's lattice (``cubic_params``)."""
    benchmark.group = "numpy-vs-kernel-cubic"
    params = cubic_params(n)
    state = developed_state(params, spinup=CUBIC_SPINUP * 10)
    steps = KERNEL_CUBIC_STEPS[n]
    benchmark.pedantic(timed_advance(params, state), args=(steps,), rounds=5, warmup_rounds=1)
    record(benchmark, n**3, steps)


@pytest.mark.parametrize("n", [64, 512])
def test_kernel_same_model(benchmark, n):
    benchmark.group = "numpy-vs-kernel"
    params = Params(nx=n, ny=n, steps=10, warmup=1)
    state = developed_state(params, spinup=20)
    steps = max(2, SIZES[n] // 10) * 10
    benchmark.pedantic(timed_advance(params, state), args=(steps,), rounds=3, warmup_rounds=1)
    record(benchmark, n * n, steps)


@pytest.mark.parametrize("threads", [1, 2])
def test_row_parallel_1024(benchmark, threads):
    benchmark.group = "threads-1024"
    params = Params(nx=1024, ny=1024, steps=10, warmup=1)
    state = developed_state(params, spinup=2)
    steps = 4
    benchmark.pedantic(
        timed_advance(params, state), args=(steps,), kwargs={"threads": threads}, rounds=3,
        warmup_rounds=1,
    )  # fmt: skip
    record(benchmark, 1024 * 1024, steps)


def test_noise_generator(benchmark):
    """ns per draw of the kernel's generator, as ``bandsweep bench`` times it (64 x 64)."""
    benchmark.group = "noise"
    draw, per_step = noise_draws()
    steps = 200
    benchmark.pedantic(draw, args=(steps,), rounds=5, warmup_rounds=1)
    record_noise(benchmark, per_step * steps)


@njit(**JIT_OPTIONS)
def _fill_rows(key, steps, ny, bits, row):
    for step in range(steps):
        for i in range(ny):
            rng.fill_row_noise(rng.row_key(key, step, i), bits, row)


def test_noise_rows(benchmark):
    """The same draws as the kernel makes them: ``fill_row_noise`` row by row, no copy."""
    benchmark.group = "noise"
    nx = ny = 64
    bits, row = np.empty(rng.NDRAW * nx, dtype=np.uint64), np.empty(rng.NDRAW * nx)
    key, steps = rng.seed_key(1), 200
    _fill_rows(key, 1, ny, bits, row)  # compile (or load) outside the timing
    benchmark.pedantic(_fill_rows, args=(key, steps, ny, bits, row), rounds=5, warmup_rounds=1)
    record_noise(benchmark, row.size * ny * steps)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 targets only")
def test_noise_generator_targets(benchmark):
    """``test_noise_generator``'s figure in fresh processes compiled for the host's target and
    for haswell (AVX2, AVX-512 off), alternating twice (``bandsweep.cli.bench.compare_targets``;
    the first run compiles the haswell build into its own cache, about 15 s)."""
    benchmark.group = "noise-targets"
    found = benchmark.pedantic(
        compare_targets, kwargs={"noise_steps": 200, "kernel_steps": 0}, rounds=1
    )
    for name, side in (("host", found.default), ("haswell", found.avx2)):
        benchmark.extra_info[f"{name}_cpu_name"] = side["target"]["cpu_name"]
        benchmark.extra_info[f"{name}_ns_per_draw"] = side["noise_ns"]
    benchmark.extra_info["host_over_haswell"] = found.noise_ratio


def record_noise(benchmark, draws):
    benchmark.extra_info["draws"] = draws
    benchmark.extra_info["ns_per_draw"] = benchmark.stats.stats.min / draws * 1e9
    benchmark.extra_info["cpu_name"] = numba_target()["cpu_name"]

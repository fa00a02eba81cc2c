"""Advance a run's State by n steps: choose the serial or row-parallel kernel and call it."""

from __future__ import annotations

import contextlib

import numpy as np

from bandsweep.engine.boundaries import boundary_data
from bandsweep.engine.coefficients import force_limit, kernel_inputs
from bandsweep.engine.params import Params
from bandsweep.engine.state import State, n_profiles
from bandsweep.engine.workspace import Workspace, flat_rows
from bandsweep.kernels import arch, step
from bandsweep.kernels.rng import seed_key

#: Lattices with at least this many cells (square or cubic) run the row-parallel kernel when
#: threads > 1.
PARALLEL_MIN_CELLS = 256 * 256
#: The ``field`` of a step that records none.
NO_FIELD = np.zeros((2, 0, 0))


def no_sample(runs: int = 1) -> step.Sample:
    """The agglomeration sample of a call that takes none (``step.Sample``), for one run or
    a batch of ``runs``."""
    return step.Sample(
        0, 0, 0.0, np.zeros((runs, 0), dtype=np.int64), np.zeros((runs, 0), dtype=bool),
        np.zeros((runs, 0), dtype=np.int64), np.zeros((runs, 0), dtype=np.int64),
        np.zeros((runs, 2), dtype=np.int64),
    )  # fmt: skip


#: The agglomeration sample of a call of one run that takes none.
NO_SAMPLE = no_sample()


def advance(
    state: State,
    params: Params,
    n_steps: int,
    *,
    prof: np.ndarray | None = None,
    field: np.ndarray | None = None,
    threads: int = 1,
    force_parallel: bool = False,
    workspace: Workspace | None = None,
    sample: step.Sample = NO_SAMPLE,
) -> tuple[np.ndarray, bool]:
    """Advance ``state`` in place by ``n_steps``; returns (series, diverged).

    ``prof`` (shape (n_profiles(params), ny)), when given, accumulates row sums of the steps,
    and ``field`` (shape (2, ny, nz)), when given with ``prof``, the x flux and mass of every
    line along x (the velocity field vx(y, z)).
    ``workspace`` holds the kernels' scratch buffers (made for this call when not given; a
    run passes its own so that chunks of steps allocate nothing). Results do not depend on it,
    nor on ``threads``. ``sample`` is the agglomeration sampling the kernel does on the way
    (``observers.AgglomerationSampler.in_kernel``; none by default).
    """
    workspace = Workspace.for_state(state, params) if workspace is None else workspace
    accumulate = prof is not None
    if prof is None:
        prof = np.zeros((n_profiles(params), params.ny))
    series = np.empty((1, arch.N_SERIES, n_steps))  # the kernel writes every step it does
    use_parallel = threads > 1 and (force_parallel or params.cells >= PARALLEL_MIN_CELLS)
    if use_parallel:
        import numba

        # numba.config sets its settings with globals()[name] = value: mypy cannot see them
        workspace.scratch_rows(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    cubic = params.cubic
    flat = flat_rows if cubic else (lambda a: a)
    lattice = step.Lattice(
        flat(state.force), flat(state.psi), flat(state.rate), flat(state.engaged)
    )
    scratch, bounds, model = _kernel_args(workspace, params)
    field = NO_FIELD if field is None else field
    record = step.Record(prof[None], series, accumulate, field)  # the kernel's: a row per run
    run = (lattice, scratch, bounds, model, record, sample, state.step, n_steps)
    if use_parallel:
        with _numba_threads(threads):
            done, diverged = step.DRIVERS[cubic, True](*run)
    else:  # no context manager: a run makes a call every ten steps
        done, diverged = step.DRIVERS[cubic, False](*run)
    state.step += done
    return series[0, :, :done], diverged


def _kernel_args(workspace: Workspace, params: Params) -> tuple:
    """Scratch, boundaries and model of the kernels, packed once per run and workspace: a run
    calls ``advance`` every few steps, and packing them anew would double the call's cost."""
    key = (params, workspace.noise.shape[0])
    if workspace.packed is None or workspace.packed[0] != key:
        coef, flags = kernel_inputs(params)
        planar = (not params.cubic) or params.components == "planar"
        keys = np.array([seed_key(params.seed)])
        model = step.Model(coef, flags, keys, force_limit(params), params.nx, planar)
        bounds = step.Boundary(*boundary_data(params).rows)
        workspace.packed = (key, (workspace.scratch(params.cubic), bounds, model))
    return workspace.packed[1]


@contextlib.contextmanager
def _numba_threads(threads: int | None):
    """Run the row-parallel kernel on ``threads`` threads (at most Numba's pool size)."""
    if threads is None:
        yield
        return
    import numba

    before = numba.get_num_threads()
    # numba.config sets its settings with globals()[name] = value: mypy cannot see them
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        numba.set_num_threads(before)

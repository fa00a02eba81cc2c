"""Run one simulation: :func:`simulate`, its time loop in chunks and blocks, and ``warm_up``."""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from bandsweep import agglomeration, limits, metrics
from bandsweep.observers import AgglomerationSampler, Snapshots, fire, next_stop
from bandsweep.params import Params
from bandsweep.result import Result, build_result
from bandsweep.state import initial_state, n_profiles
from bandsweep.stepper import advance
from bandsweep.workspace import Workspace

#: Time blocks of the averaging window (bootstrap errors, stationarity check).
MAX_BLOCKS = 20
#: Steps per kernel call during warm-up: a compromise between progress updates and overhead.
WARMUP_CHUNK = 2000


def _block_sizes(n: int, n_blocks: int) -> list[int]:
    base, rest = divmod(n, n_blocks)
    return [base + (1 if b < rest else 0) for b in range(n_blocks)]


def simulate(
    params: Params | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
    snapshot_steps: Iterable[int] = (),
    **overrides: Any,
) -> Result:
    """Run the arch model with ``params`` and measure its shear band.

    Parameters
    ----------
    params
        The run's parameters; ``None`` means the defaults. Keyword ``overrides`` replace
        fields (``simulate(sigma=0.02)``).
    progress
        Called as ``progress(steps_done, steps_total)`` after each chunk of steps.
    threads
        Numba threads for one large lattice (>= 256 x 256 cells); results are bit-identical
        for any value.
    snapshot_steps
        Steps (0 = the initial state, at most ``steps``) at which to record the ``vx``,
        ``vy`` and ``psi`` fields, in ``result.extra["snapshots"]`` as ``{step: {"vx": ...,
        "vy": ..., "psi": ...}}`` (lattice order; on the cubic lattice the middle plane
        k = nz // 2). Recording changes no other result.

    Returns
    -------
    Result
        Profiles averaged along the walls and over the steps after ``warmup``, in
        ``MAX_BLOCKS`` time blocks; final fields; per-step series; metrics; ``status`` is
        ``"ok"`` or ``"diverged"`` (forces blew up; profiles and metrics are then NaN).
    """
    params = Params() if params is None else params
    if overrides:
        params = params.replace(**overrides)
    limits.check_threads(threads)
    snapshot_steps = checked_snapshot_steps(snapshot_steps, params.steps)
    t0 = time.perf_counter()
    state = initial_state(params)
    workspace = Workspace.for_state(state, params)
    series_chunks: list[np.ndarray] = []
    diverged = False
    sampler, snapshots = AgglomerationSampler(params), Snapshots(snapshot_steps)
    observers = (sampler, snapshots)
    fire(observers, state)

    def run(n: int, prof: np.ndarray | None = None, field: np.ndarray | None = None) -> bool:
        # stop wherever an observer fires: chunked advance is bit-identical to one call
        end, div = state.step + n, False
        while state.step < end and not div:
            stop = next_stop(observers, state.step, end)
            chunk, div = advance(state, params, stop - state.step, prof=prof, field=field,
                                 threads=threads, workspace=workspace)  # fmt: skip
            series_chunks.append(chunk)
            fire(observers, state)
        if progress is not None:
            progress(state.step, params.steps)
        return div

    for n in _block_sizes(params.warmup, max(1, -(-params.warmup // WARMUP_CHUNK))):
        if n and not diverged:
            diverged = run(n)
    n_blocks = min(MAX_BLOCKS, params.averaging_steps)
    sizes = _block_sizes(params.averaging_steps, n_blocks)
    block_prof = np.full((n_blocks, n_profiles(params), params.ny), np.nan)
    # the split-bottom cell's velocity field vx(y, z): x flux and mass of each line, per block
    nz = params.row_cells // params.nx
    block_field = np.full((n_blocks, 2, params.ny, nz), np.nan)
    for b, n in enumerate(sizes):
        if diverged:
            break
        prof = np.zeros((n_profiles(params), params.ny))
        field = np.zeros((2, params.ny, nz)) if params.split_bottom else None
        diverged = run(n, prof, field)
        block_prof[b] = prof / (n * params.row_cells)
        if field is not None:
            block_field[b] = field / (n * params.nx)
    result = build_result(params, state, block_prof, sizes, series_chunks, diverged, t0,
                          block_field if params.split_bottom else None)  # fmt: skip
    lifetimes = agglomeration.undefined_metrics() if diverged else sampler.episodes.metrics()
    from bandsweep import split_bottom  # pandas: only when a run ends, not at import

    split, zones = split_bottom.run_split_metrics(result)
    result.metrics = metrics.merged(result.metrics, lifetimes, split)
    if zones is not None:
        result.extra["zones"] = zones
    if snapshot_steps:
        result.extra["snapshots"] = snapshots.snapshots
    return result


def checked_snapshot_steps(steps: Iterable[int], total: int) -> list[int]:
    """Sorted distinct snapshot steps, each an integer in [0, total]; ValueError otherwise."""
    if isinstance(steps, str | bytes) or not isinstance(steps, Iterable):
        raise ValueError(f"snapshot_steps={steps!r} must be a list of integer steps")
    checked: set[int] = set()
    for step in steps:
        if isinstance(step, bool) or not isinstance(step, numbers.Integral):
            raise ValueError(f"snapshot step {step!r} must be an integer")
        if not 0 <= step <= total:
            raise ValueError(f"snapshot step {step} must be in [0, steps={total}]")
        checked.add(int(step))
    return sorted(checked)


def warm_up(*, parallel: bool = False, lattice: str = "square") -> Result:
    """Compile (or load from Numba's cache) the kernels of ``lattice`` once, with a tiny run;
    returns it.

    Sweeps call this in the parent before starting workers, so that workers only ever load the
    cache and concurrent compiles cannot race on it, and once in each worker. The tiny run's
    metrics tell a sweep which metric columns its tables have (the same on either lattice).
    """
    shape: dict[str, Any] = {"nx": 4, "ny": 8}
    if lattice == "cubic":
        shape = {**shape, "lattice": "cubic", "nz": 3}
    result = simulate(Params(**shape, steps=3, warmup=1, seed=0))
    if parallel:
        params = Params(**shape, steps=2, warmup=1)
        advance(initial_state(params), params, 1, threads=2, force_parallel=True)
    return result

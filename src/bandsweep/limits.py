"""Size limits checked before anything is allocated: a run's memory and a sweep's run count.

``simulate`` allocates the lattice's arrays and keeps a time series of every step; a sweep file
is expanded into one row per run. Both are estimated first, so that a typo such as
``--steps 1000000000000`` or ``replicates = 1000000000`` is refused in one line instead of
running for ever or filling the memory. ``--max-memory`` and ``--max-runs`` raise the limits.
"""

from __future__ import annotations

import math
import numbers
import os

from bandsweep.params import Params

#: Default limit of one run's estimated memory (bytes); ``--max-memory GB`` raises it.
DEFAULT_MAX_MEMORY = 4 * 10**9
#: Default limit of the runs of one sweep file; ``--max-runs N`` raises it.
DEFAULT_MAX_RUNS = 100_000
#: A sweep with more runs than this shows progress while it is expanded and validated.
EXPAND_PROGRESS_RUNS = 10_000

#: float64 arrays per cell of the lattice state and its workspace (force, spare, psi, rate,
#: flux, limiter, moved, three bonds, psi_next) and of the final fields a Result copies, on
#: each lattice (``state.State``, ``workspace.Workspace``).
_STATE_ARRAYS = {"square": 19, "cubic": 37}
_FIELD_ARRAYS = {"square": 7, "cubic": 16}
_EPISODE_BYTES_PER_CELL = 24  # the agglomeration counters (int64) of each interior cell
#: The per-step time series (3 float64) is kept in chunks and concatenated at the end, with
#: the chunks' own overhead: 64 bytes per step is an upper estimate.
_SERIES_BYTES_PER_STEP = 64
_BASELINE = 50 * 10**6  # profiles, blocks, metrics and the interpreter's own working set


class LimitError(ValueError):
    """A run or a sweep above a size limit (the message says how to raise it)."""


def run_memory(params: Params, snapshots: int = 0) -> int:
    """Estimated peak memory of one run in bytes (``snapshots``: recorded steps)."""
    cells = params.cells
    arrays = _STATE_ARRAYS[params.lattice] + _FIELD_ARRAYS[params.lattice]
    lattice = 8 * arrays * cells + _EPISODE_BYTES_PER_CELL * cells
    series = _SERIES_BYTES_PER_STEP * params.longest
    recorded = snapshots * 3 * 8 * params.ny * params.nx
    return _BASELINE + lattice + series + recorded


def check_run_memory(params: Params, limit: float, snapshots: int = 0, option="--max-memory"):
    """Refuse a run whose estimate is above ``limit`` bytes."""
    need = run_memory(params, snapshots)
    if need > limit:
        raise LimitError(
            f"a run with {_size(params)} and {_length(params)} needs about "
            f"{_gb(need)} of memory, above the limit of {_gb(limit)}: make it smaller, or "
            f"raise the limit with {option} (in GB)"
        )
    return need


def _length(params: Params) -> str:
    return f"max_steps={params.max_steps}" if params.extends else f"steps={params.steps}"


def check_sweep_size(n_runs: int, limit: int) -> None:
    """Refuse a sweep of more than ``limit`` runs before it is expanded."""
    if n_runs > limit:
        raise LimitError(
            f"the sweep has {n_runs} runs, above the limit of {limit}: check replicates and "
            "the grid lists, or raise the limit with --max-runs"
        )


def check_threads(threads: object, option: str = "threads") -> int:
    """``threads`` for one run: an integer from 1 to the size of Numba's thread pool
    (``NUMBA_NUM_THREADS``, by default the machine's CPUs); anything else is refused, not
    clamped."""
    import numba

    pool = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    integral = isinstance(threads, numbers.Integral) and not isinstance(threads, bool)
    if not integral or not 1 <= int(threads) <= pool:  # type: ignore[call-overload]
        given = f"{option} {threads!r}" if option.startswith("-") else f"{option}={threads!r}"
        raise LimitError(
            f"{given} must be an integer from 1 to {pool} (the threads of Numba's pool, "
            "NUMBA_NUM_THREADS)"
        )
    return int(threads)  # type: ignore[call-overload]


def cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _size(params: Params) -> str:
    if params.cubic:
        return f"nx*ny*nz={params.nx}*{params.ny}*{params.nz}"
    return f"nx*ny={params.nx}*{params.ny}"


def _gb(n: float) -> str:
    gb = n / 1e9
    return f"{gb:.3g} GB" if math.isfinite(gb) and gb < 1e6 else f"{gb:.2e} GB"

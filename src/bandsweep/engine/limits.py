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

from bandsweep.engine.params import Params

#: Default limit of one run's estimated memory (bytes); ``--max-memory GB`` raises it.
DEFAULT_MAX_MEMORY = 4 * 10**9
#: Default limit of the runs of one sweep file; ``--max-runs N`` raises it.
DEFAULT_MAX_RUNS = 100_000
#: A sweep with more runs than this shows progress while it is expanded and validated.
EXPAND_PROGRESS_RUNS = 10_000

#: A run on a local worker that has not returned after this many seconds, or
#: ``DEFAULT_RUN_TIMEOUT_FACTOR`` times its expected time if longer, is stopped and recorded as
#: failed (``--run-timeout``, ``--run-timeout-factor``): a hung or SIGSTOPped worker.
DEFAULT_RUN_TIMEOUT = 600.0
DEFAULT_RUN_TIMEOUT_FACTOR = 20.0
#: One thread's time per step and per cell-update (seconds), measured on a shared 2-core
#: machine (an 8 x 8 lattice: 58 us a step; 64 x 64 to 512 x 512: 0.18-0.23 us a cell-update;
#: cubic 16^3 and 32^3: 0.9-1.3 us), rounded up: the expected time of a run, for its timeout.
_STEP_SECONDS = 6e-5
_CELL_STEP_SECONDS = {"square": 2.5e-7, "cubic": 1.5e-6}


def run_seconds(params: Params) -> float:
    """Expected wall time of one run on one thread (seconds), from its cells and steps
    (``max_steps`` for a run extended until converged)."""
    per_step = _STEP_SECONDS + _CELL_STEP_SECONDS[params.lattice] * params.cells
    return params.longest * per_step


#: A run's memory, measured as the peak RSS (``getrusage``) of a process that loaded the
#: kernels and then ran it as a sweep's worker does (``run_task``, and its snapshots table
#: written), on shapes from 8 x 8 to 512 x 512 and 16^3 to 48^3 (tests/test_limits.py checks
#: the estimate against such measurements):
#:
#: - the interpreter, NumPy, Numba, pandas and the loaded kernels: 170 MB held, 289 MB at the
#:   peak of loading them from Numba's cache; a lattice's first run adds 6 MB (square) to
#:   18 MB (cubic) of fixed buffers;
#: - per cell, the state, the workspace and the final fields: 210 B (square), 313 B (cubic);
#: - per step, the time series (3 float64 kept in chunks, concatenated, a step column, and a
#:   second concatenation while an extended run is measured again): 134 B, 149 B extended;
#: - per snapshot, the three fields and, in a sweep, their long-format table (one row per
#:   cell: run_id, step, i, j, y and the fields): 2.9 kB + 263 B a cell (square), 480 B a
#:   cell of the recorded plane (cubic); and 43 MB once for the table and its Parquet write
#:   (8 x 8: 4001 snapshots 114 MB, 20001 snapshots 397 MB).
#:
#: The constants below round these up by about a fifth (the old ones, 50 MB + 64 B a step +
#: 216 B a cell, ran low: 8 x 8 with 10,000,000 steps was estimated at 0.69 GB and peaked at
#: 1.61 GB). A cold Numba cache compiles the kernels first, a transient of about 1.4 GB
#: once, that the estimate leaves out (as it does a loading peak above 330 MB).
_BASELINE = 330 * 10**6
_BYTES_PER_CELL = {"square": 256, "cubic": 384}
_BYTES_PER_STEP = 192
_BYTES_PER_SNAPSHOT = 4096
_SNAPSHOTS_TABLE = 64 * 10**6
_SNAPSHOT_BYTES_PER_CELL = {"square": 320, "cubic": 576}


class LimitError(ValueError):
    """A run or a sweep above a size limit (the message says how to raise it)."""


def run_memory(params: Params, snapshots: int = 0) -> int:
    """Estimated peak memory of one run in bytes (``snapshots``: recorded steps), an upper
    estimate of the measured peak RSS of a process that runs it."""
    lattice = _BYTES_PER_CELL[params.lattice] * params.cells
    series = _BYTES_PER_STEP * params.longest
    plane = params.ny * params.nx  # a snapshot of the cubic lattice is its middle plane
    per_snapshot = _BYTES_PER_SNAPSHOT + _SNAPSHOT_BYTES_PER_CELL[params.lattice] * plane
    recorded = _SNAPSHOTS_TABLE + snapshots * per_snapshot if snapshots else 0
    return _BASELINE + lattice + series + recorded


def batch_memory(params: Params, runs: int) -> int:
    """Estimated peak memory of a batch of ``runs`` runs like ``params`` in one process
    (``engine.lines``): the process's baseline once, each run's arrays and series."""
    return _BASELINE + runs * (run_memory(params) - _BASELINE)


def check_run_memory(
    params: Params,
    limit: float,
    snapshots: int = 0,
    option: str = "--max-memory",
    unit: str = "in GB",
    runs: int = 1,
) -> int:
    """Refuse a run (or a batch of ``runs`` of them) whose estimate is above ``limit`` bytes;
    returns the estimate."""
    need = run_memory(params, snapshots) if runs == 1 else batch_memory(params, runs)
    if need > limit:
        what = f"{_size(params)} and {_length(params)}"
        if snapshots:
            what = f"{_size(params)}, {_length(params)} and {snapshots} snapshots"
        who = "a run" if runs == 1 else f"a batch of {runs} runs"
        raise LimitError(
            f"{who} with {what} needs about "
            f"{_gb(need)} of memory, above the limit of {_gb(limit)}: make it smaller, or "
            f"raise the limit with {option} ({unit})"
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

"""A study's efficiency (issue 19): a sweep of 64 runs of 32 x 32 x 20000 steps against 64 times
the bare kernel of one such run, on 1 worker and on 2.

The issue's targets: on 1 worker the sweep at >= 90 percent of 64 x the single-run kernel time
(``efficiency`` = 64 x bare / wall time), and on 2 workers >= 1.8x the 1-worker rate when the
machine is quiet (``speedup``). The bare kernel is ``bench.run_tax``'s: ``stepper.advance``
of the run's steps in one call from a fresh lattice, the least of its rounds, in the same
process and session as the sweeps. Everything outside it counts against the sweep: the
observers, the errors and metrics, the worker processes, pickling, and the Parquet store.
Wall-clock time throughout (the sweep's workers are other processes); on a shared machine
read the ratio of one run, not the absolute times.
"""

import tempfile
import time
from pathlib import Path

from bandsweep.cli.bench import TAX_RUN, run_tax
from bandsweep.sweep.runner import run_sweep
from bandsweep.sweep.spec import parse_sweep

RUNS = 64
SWEEP_64 = f"""
name = "bench64"
seed = 11
replicates = {RUNS // 4}

[base]
nx = {TAX_RUN["nx"]}
ny = {TAX_RUN["ny"]}
steps = {TAX_RUN["steps"]}

[grid]
F2_over_F1 = [0.25, 0.5, 0.75, 1.0]
"""
#: Loads the kernels in each loky worker before the timed sweeps (their one-off compile or
#: cache load is the compile benchmark's, not the sweep's).
WARM_UP = SWEEP_64.replace(f"replicates = {RUNS // 4}", "replicates = 1").replace(
    f"steps = {TAX_RUN['steps']}", "steps = 200\nwarmup = 100"
)


def _sweep(text: str, out: Path, jobs: int) -> None:
    outcome = run_sweep(parse_sweep(text, "bench64.toml"), out, jobs=jobs, quiet=True)
    assert outcome.exit_code == 0


def test_sweep_of_64_small_runs(benchmark):
    benchmark.group = "sweep-64"
    bare = run_tax(rounds=3).bare  # wall clock: the sweeps below are timed by it too
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in (1, 2):
            _sweep(WARM_UP, Path(tmp) / f"warm{jobs}", jobs)
            if jobs == 1:
                benchmark.pedantic(_sweep, args=(SWEEP_64, Path(tmp) / "one", 1), rounds=1)
                walls[1] = benchmark.stats.stats.min
            else:
                t0 = time.perf_counter()
                _sweep(SWEEP_64, Path(tmp) / "two", 2)
                walls[2] = time.perf_counter() - t0
    benchmark.extra_info["runs"] = RUNS
    benchmark.extra_info["bare_kernel_s"] = bare
    benchmark.extra_info["wall_1_worker_s"] = walls[1]
    benchmark.extra_info["wall_2_workers_s"] = walls[2]
    benchmark.extra_info["efficiency"] = RUNS * bare / walls[1]
    benchmark.extra_info["speedup"] = walls[1] / walls[2]

"""Wall time of a sweep of 16 runs with 1 and with 2 worker processes.

The same sweep file, the same run table; a fresh output directory per round. One warm-up
round first, so that the loky workers exist and have loaded the kernels (that one-off cost is
in the compile benchmark) and the timed rounds measure the sweep itself.
"""

import tempfile
from pathlib import Path

import pytest

from bandsweep.cli.bench import SWEEP_16
from bandsweep.sweep.runner import run_sweep
from bandsweep.sweep.spec import parse_sweep

SWEEP = SWEEP_16  # shared with bandsweep bench (bandsweep/cli/bench.py)


@pytest.mark.parametrize("jobs", [1, 2])
def test_sweep_wall_time(benchmark, jobs):
    benchmark.group = "sweep-16"
    sweep = parse_sweep(SWEEP, "bench16.toml")
    with tempfile.TemporaryDirectory() as tmp:
        rounds = iter(range(100))

        def fresh_out():
            return (sweep, Path(tmp) / f"round{next(rounds)}"), {"jobs": jobs, "quiet": True}

        outcome = benchmark.pedantic(run_sweep, setup=fresh_out, rounds=2, warmup_rounds=1)
    assert outcome.exit_code == 0
    benchmark.extra_info["runs"] = 16
    benchmark.extra_info["runs_per_s"] = 16 / benchmark.stats.stats.min

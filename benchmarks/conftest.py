"""Benchmark helpers: fresh lattices per round, throughput recorded in extra_info.

Run with ``pytest benchmarks/ --benchmark-only`` (see docs/performance.md). The kernels are
compiled (or loaded from Numba's cache) before any timing starts.
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    from bandsweep.simulation.run import warm_up

    warm_up(parallel=True)

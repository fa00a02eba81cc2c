"""Batches of small runs (issue 19, item 2): the kernel's rate on runs of 32 x 32 advanced
together (``engine.lines.Batch``), against one run of 32 x 32 and one of 256 x 256.

- ``test_batch_rate``: cell updates per second of a batch of ``runs`` 32 x 32 runs (1: the
  single-run kernel, ``advance``);
- ``test_batch_against_one_large_run``: a batch of 16 and one 256 x 256 run, interleaved
  round by round in one process (best of each), and their ratio: the issue's target is a
  batch at or above the large run's per-cell rate.
"""

import time

import numpy as np
import pytest

from bandsweep.cli.bench import (
    developed_batch,
    developed_state,
    lattice_params,
    record,
    timed_advance,
)

#: Steps per round: about 0.1 s of kernel at 32 x 32 x 16 and at 256 x 256.
STEPS = 400
LARGE_STEPS = 100


@pytest.mark.parametrize("runs", [1, 4, 16, 64])
def test_batch_rate(benchmark, runs):
    benchmark.group = "batch"
    if runs == 1:
        params = lattice_params("square", 32)
        step = timed_advance(params, developed_state(params))
    else:
        step = developed_batch(runs)
    steps = max(STEPS * 16 // runs, 20) if runs > 1 else STEPS * 4
    benchmark.pedantic(step, args=(steps,), rounds=5, warmup_rounds=1)
    record(benchmark, runs * 32 * 32, steps)


def test_batch_against_one_large_run(benchmark):
    benchmark.group = "batch"
    batch = developed_batch(16)
    params = lattice_params("square", 256)
    large = timed_advance(params, developed_state(params, spinup=20))
    best_large = [np.inf]

    def after_round(*_):
        t = time.perf_counter()
        large(LARGE_STEPS)
        best_large[0] = min(best_large[0], time.perf_counter() - t)

    benchmark.pedantic(batch, args=(STEPS,), rounds=7, warmup_rounds=1, teardown=after_round)
    record(benchmark, 16 * 32 * 32, STEPS)
    large_rate = 256 * 256 * LARGE_STEPS / best_large[0]
    benchmark.extra_info["large_cell_updates_per_s"] = large_rate
    benchmark.extra_info["batch_over_large"] = (
        benchmark.extra_info["cell_updates_per_s"] / large_rate
    )

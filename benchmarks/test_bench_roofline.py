"""The roofline (issue 19, item 5; the per-run tax, item 3, is ``test_bench_tax.py``).

- ``test_fma_peak``: the FMA peak of one core (``bench.fma_peak_gflops``'s kernel), GFLOP/s;
- ``test_kernel_share_of_peak``: the square kernel at 32, 64 and 256, with its GFLOP/s
  (``kernels/flops.py``'s count) and its share of the peak measured in the same test, after
  each round of the kernel (best of both).
"""

import pytest

from bandsweep.cli.bench import (
    PEAK_CHAINS,
    PEAK_ROUNDS,
    Rate,
    developed_state,
    fma_peak_gflops,
    lattice_params,
    peak_share,
    record,
    timed_advance,
)
from bandsweep.kernels.flops import FMA_DEPTH, flops_per_cell, fma_chains

STEPS = {32: 1200, 64: 300, 256: 20}


def test_fma_peak(benchmark):
    import numpy as np

    benchmark.group = "roofline"
    x = np.linspace(0.5, 1.5, PEAK_CHAINS)
    fma_chains(1, 0.999999, 1e-6, x)
    benchmark.pedantic(fma_chains, args=(PEAK_ROUNDS, 0.999999, 1e-6, x), rounds=5)
    flops = 2 * FMA_DEPTH * PEAK_CHAINS * PEAK_ROUNDS
    benchmark.extra_info["gflops"] = flops / benchmark.stats.stats.min / 1e9


@pytest.mark.parametrize("n", list(STEPS))
def test_kernel_share_of_peak(benchmark, n):
    benchmark.group = "roofline"
    params = lattice_params("square", n)
    step = timed_advance(params, developed_state(params, spinup=min(200, STEPS[n])))
    peaks = [fma_peak_gflops()]
    benchmark.pedantic(step, args=(STEPS[n],), rounds=5, warmup_rounds=1,
                       teardown=lambda *_: peaks.append(fma_peak_gflops(rounds=1)))  # fmt: skip
    record(benchmark, n * n, STEPS[n])
    rate = Rate("square", n, n * n, STEPS[n], benchmark.stats.stats.min)
    benchmark.extra_info["flops_per_cell"] = flops_per_cell()
    benchmark.extra_info["gflops"] = rate.per_second * flops_per_cell() / 1e9
    benchmark.extra_info["peak_gflops"] = max(peaks)
    benchmark.extra_info["share_of_peak"] = peak_share(rate, max(peaks))

"""Throughput of the cubic kernel with boundaries as data: the planar Couette cell and the
split-bottom cell (docs/model.md, "The split-bottom cell"), serial and row-parallel.

Figures: cell updates per second (``extra_info["cell_updates_per_s"]``). Issue 11's target:
the cubic kernel keeps at least 90 percent of its throughput in the planar set-up with the
boundary data (compare ``kernel-cubic-geometry`` here with ``test_kernel_cubic`` of a build
before it, in the same session), and the split-bottom cell runs as fast as the planar one.
"""

import pytest

from bandsweep.engine.params import Params
from test_bench_kernels import developed_state, record, timed_advance

STEPS = 200


def _params(geometry, n=32):
    split = {"geometry": "split-bottom", "strip_width": n // 2} if geometry != "couette" else {}
    return Params(lattice="cubic", nx=n, ny=n, nz=n, steps=10, warmup=1, **split)


@pytest.mark.parametrize("geometry", ["couette", "split-bottom"])
def test_kernel_cubic_geometry(benchmark, geometry):
    benchmark.group = "kernel-cubic-geometry"
    params = _params(geometry)
    state = developed_state(params, spinup=500)
    benchmark.pedantic(timed_advance(params, state), args=(STEPS,), rounds=5, warmup_rounds=1)
    record(benchmark, params.cells, STEPS)


def test_kernel_split_field(benchmark):
    """The split-bottom cell with its velocity field accumulated (the averaging window)."""
    import numpy as np

    from bandsweep.engine.state import n_profiles

    benchmark.group = "kernel-cubic-geometry"
    params = _params("split-bottom")
    state = developed_state(params, spinup=500)
    prof = np.zeros((n_profiles(params), params.ny))
    field = np.zeros((2, params.ny, params.nz))
    run = timed_advance(params, state)
    benchmark.pedantic(run, args=(STEPS,), kwargs={"prof": prof, "field": field}, rounds=5,
                       warmup_rounds=1)  # fmt: skip
    record(benchmark, params.cells, STEPS)


@pytest.mark.parametrize("threads", [1, 2])
def test_split_large_row_parallel(benchmark, threads):
    """A large split-bottom cell, 16 x 64 x 128 (x, height, z): one core against both."""
    benchmark.group = "split-16x64x128"
    params = Params(lattice="cubic", geometry="split-bottom", nx=16, ny=64, nz=128,
                    strip_width=64, steps=10, warmup=1)  # fmt: skip
    state = developed_state(params, spinup=20)
    steps = 20
    benchmark.pedantic(timed_advance(params, state), args=(steps,),
                       kwargs={"threads": threads, "force_parallel": True}, rounds=3,
                       warmup_rounds=1)  # fmt: skip
    record(benchmark, params.cells, steps)

"""The cubic kernel under its three face rules (docs/model.md, departures 12 and 13): the
isotropic rule must keep at least 90 percent of the line rule's throughput (issue 18)."""

from __future__ import annotations

import pytest

from bandsweep import Params
from test_bench_kernels import developed_state, record, timed_advance

STEPS = 300


@pytest.mark.parametrize("face_average", ["line", "plane", "isotropic"])
def test_kernel_cubic_face_average(benchmark, face_average):
    benchmark.group = "cubic-face-average"
    params = Params(lattice="cubic", nx=32, ny=32, nz=32, face_average=face_average, steps=10,
                    warmup=1)  # fmt: skip
    state = developed_state(params, spinup=100)
    benchmark.pedantic(timed_advance(params, state), args=(STEPS,), rounds=5, warmup_rounds=1)
    record(benchmark, 32**3, STEPS)

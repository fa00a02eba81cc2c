"""Golden results: digests of a few tiny runs per lattice, recorded before the kernels were
unified (issue 12), so that a refactor that changes any bit of a result fails here.

The digests are of every profile, block profile, field and series and of the metrics. They
hold on the machines the suite runs on (no fastmath, counter-based noise, the kernels' own exp
and log); a digest that changes without a change of the model is a refactor that changed a
result. Regenerate only when a result is meant to change: ``python tests/test_golden.py``.
"""

import hashlib

import numpy as np
import pytest

from bandsweep import Params, simulate

RUNS = {
    "square-complete": dict(nx=12, ny=10, steps=300, warmup=100, seed=11),
    "square-simple-printed-k3": dict(
        nx=12,
        ny=10,
        steps=300,
        warmup=100,
        model="simple",
        F2=0,
        static_friction="printed",
        static_slip="permanent",
        kappa=3.0,
        seed=12,
    ),
    "square-literal-top-k0.5": dict(
        nx=12,
        ny=10,
        steps=300,
        warmup=100,
        model="complete-literal",
        transport="threshold",
        penalty="printed",
        F1=0,
        kappa=0.5,
        seed=13,
    ),
    "cubic-bottom-permanent": dict(
        lattice="cubic",
        nx=6,
        ny=8,
        nz=4,
        steps=150,
        warmup=50,
        F2=0,
        static_slip="permanent",
        seed=21,
    ),
    "cubic-simple-printed-k3": dict(
        lattice="cubic",
        nx=6,
        ny=8,
        nz=3,
        steps=150,
        warmup=50,
        model="simple",
        F1=0,
        static_friction="printed",
        kappa=3.0,
        seed=22,
    ),
    "cubic-planar-thin": dict(
        lattice="cubic",
        nx=8,
        ny=8,
        nz=2,
        steps=150,
        warmup=50,
        components="planar",
        F2=0,
        seed=23,
    ),
}

DIGESTS = {
    "square-complete": "b7455746cb588192868a45246e7d9082801c6b9b9a05e42c49b1f0d9f609122d",
    "square-simple-printed-k3": "5401ad65a7f1a34bd6a2071e686dd9074ff690b742484ee7e0d8f6dd3c27adc7",
    "square-literal-top-k0.5": "5049a17be1e17cd9029ca6d96343317c9888dc21ba334630d864624a6358cdb6",
    "cubic-bottom-permanent": "22e20a8a98fd14b3aaf60184d2e199dd5d24be70a95d80908a342e8fd7bd5813",
    "cubic-simple-printed-k3": "3c155498c42279c1edfbdd1c25d3f3513af3ce19eb6c4e509720fba196e811a8",
    "cubic-planar-thin": "32e603af4082805844b3ccd8e4c3da06c458c2f840e50f94cca5f6cead933313",
}


def digest(result) -> str:
    h = hashlib.sha256()
    arrays = (
        result.velocity_profile, result.speed_profile, result.density_profile,
        result.flux_profile, result.force_profile, result.block_velocity, result.block_speed,
        result.block_density, *result.fields.values(), *result.series.values(),
    )  # fmt: skip
    if result.vz_profile is not None:
        arrays = (*arrays, result.vz_profile)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted(result.metrics.items())).encode())
    return h.hexdigest()


@pytest.mark.parametrize("name", list(RUNS))
def test_result_is_bit_identical_to_the_recorded_one(name):
    assert digest(simulate(Params(**RUNS[name]))) == DIGESTS[name]


if __name__ == "__main__":
    for name, run in RUNS.items():
        print(f"    {name!r}: {digest(simulate(Params(**run)))!r},")

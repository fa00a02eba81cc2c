"""Golden results: digests of a few tiny runs per lattice, recorded before the kernels were
unified (issue 12), so that a refactor that changes any bit of a result fails here.

The digests are of every profile, block profile, field and series and of the metrics that
existed when they were recorded (:data:`RECORDED_METRICS`): a metric added later is not in
them, so adding one leaves every digest as it was, while a change of a recorded one fails. They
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
    "square-complete": "43627a02a95dcdd9744120858c676122e6d3dfd9b91839a133f387bc18338be9",
    "square-simple-printed-k3": "a782a898a7eecec4967122704afd9d7658ea3097383d945b04c4dc850bd47365",
    "square-literal-top-k0.5": "8e78bae9db561122f1e07a1db9d9c4e2bd7310badb63ac26aa5587436380aab5",
    "cubic-bottom-permanent": "f77ba8b75684f745ae6c058b300b604a3f013b0c5320eb482d4157daa078c9ff",
    "cubic-simple-printed-k3": "a66296ca7062b2a9842ddd4e31a66d4bea91634315d05bfee0b8984186873f1c",
    "cubic-planar-thin": "ffd372726b65ee91207ec545efac1e4b22615b9e38250e2db0126325cc13d221",
}

#: The metrics the digests were recorded with (every metric of the runs at the time); a metric
#: added since is checked by its own tests, not here.
RECORDED_METRICS = (
    "agglomerated_fraction",
    "agglomeration_censored_fraction",
    "agglomeration_episodes",
    "agglomeration_lifetime_max",
    "agglomeration_lifetime_mean",
    "agglomeration_lifetime_p95",
    "agglomeration_longest_censored",
    "agglomeration_time_fraction",
    "band_at_wall",
    "band_at_wall_rate",
    "band_center",
    "band_center_err",
    "band_center_rate",
    "band_near_wall",
    "band_resolved",
    "band_width",
    "band_width_err",
    "band_width_rate",
    "center_moment",
    "density_max",
    "density_mean",
    "density_min",
    "density_spread",
    "drift_z",
    "erf_amplitude",
    "erf_offset",
    "fit_converged",
    "fit_on_bound",
    "fit_r2",
    "fit_r2_rate",
    "fit_rmse",
    "half_z",
    "interior_overshoot",
    "n_boot_converged",
    "stagnant_fraction",
    "stagnant_rows_bottom",
    "stagnant_rows_bottom_rate",
    "stagnant_rows_top",
    "stagnant_rows_top_rate",
    "stationary",
    "trend_z",
    "vz_mean",
    "wall_decay_length",
    "width_10_90",
    "width_10_90_cells",
    "width_10_90_cells_rate",
    "width_10_90_rate",
    "width_moment",
    "zero_crossing",
    "zero_crossing_rate",
    "zero_crossings",
)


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
    recorded = {name: result.metrics[name] for name in RECORDED_METRICS}
    h.update(repr(sorted(recorded.items())).encode())
    return h.hexdigest()


@pytest.mark.parametrize("name", list(RUNS))
def test_result_is_bit_identical_to_the_recorded_one(name):
    assert digest(simulate(Params(**RUNS[name]))) == DIGESTS[name]


if __name__ == "__main__":
    for name, run in RUNS.items():
        print(f"    {name!r}: {digest(simulate(Params(**run)))!r},")

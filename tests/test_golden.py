"""Golden results: digests of a few tiny runs per lattice, so that a refactor that changes any
bit of a result fails here.

Two digests per run:

* :data:`STATE_DIGESTS`, of the final fields and the per-step series: the model's dynamics,
  recorded before the kernels were unified (issue 12) and unchanged since;
* :data:`DIGESTS`, of every profile, block profile, field and series and of the metrics in
  :data:`RECORDED_METRICS`: a metric added later is not in them, so adding one leaves every
  digest as it was, while a change of a recorded one fails. Recorded again when the window
  went from 20 time blocks to 200 and the errors and the convergence check were replaced
  (issue 23): the profiles are then the weighted mean of 200 block means, which rounds
  differently; checked bit for bit against the earlier code run with 200 blocks. Recorded
  again when ``band_width_err`` was withheld (issue 23: the erf width's within-run error
  undercovers its seed scatter 1.4-4x; the number moved to ``band_width_within_err``): every
  other recorded metric, profile, field and series is unchanged (the state digests too).

They hold on the machines the suite runs on (no fastmath, counter-based noise, the kernels'
own exp and log); a digest that changes without a change of the model is a refactor that
changed a result. Regenerate only when a result is meant to change: ``python
tests/test_golden.py``.
"""

import hashlib

import numpy as np
import pytest

from bandsweep import Params, simulate
from bandsweep.measures import metric_specs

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

STATE_DIGESTS = {
    "square-complete": "bc69d2d52c771868be2a53ae9d2647f1b7c3e30e01637738665a5411e936c078",
    "square-simple-printed-k3": "5c4b9c8f944599c333f2c531c2a4c154f16257d30ffc671830f3cf837cfff713",
    "square-literal-top-k0.5": "f2df1609cf8c7f1484fcb7752dae0484ac8e19d259af0fce20ce69db2d3c2a74",
    "cubic-bottom-permanent": "38ebc1d68ff31305c5cc130c4faa233ad2c9e889351ef379f6b09fa82a4cee0f",
    "cubic-simple-printed-k3": "eb1133fccaadcb50169057d78eaf7c5ad90498154682c46727077cec45bc8d1c",
    "cubic-planar-thin": "c2c5dde735beb7ad9b8a39f559a4e7ceb77a4df88a176cb1ba6f007c5e7ff541",
}
DIGESTS = {
    "square-complete": "31b8b9fddd6283fa56c1f480d0831f49e8587c9ec21951d01accf0e00c21efa6",
    "square-simple-printed-k3": "a900d2b05d45be1e5b429927e27276c3d5891798ef8adabd5b5ec4970fb07047",
    "square-literal-top-k0.5": "c2e7ab1b9b0b0f30db85816873caa5601f787390ffc1b1dada1532e33553f037",
    "cubic-bottom-permanent": "3780e4c873039c1252d4f85712988004aa553ff708d4072bb338f451f53d8d84",
    "cubic-simple-printed-k3": "9d53e87515db296ec125be8db2f5c1c6a6264addbcc6f8aeb7eb657410919e80",
    "cubic-planar-thin": "d97b2eaf2ea3b0c0de99b6e44dec803613d6c0f1cb740c0348d79b97fbf91e54",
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


def state_digest(result) -> str:
    """Digest of the final fields and per-step series (the dynamics, not the measures)."""
    h = hashlib.sha256()
    for a in (*result.fields.values(), *result.series.values()):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def digest(result) -> str:
    h = hashlib.sha256()
    arrays = (
        result.rate_profile, result.speed_profile, result.density_profile,
        result.flux_profile, result.force_profile, result.block_rate, result.block_speed,
        result.block_density, *result.fields.values(), *result.series.values(),
    )  # fmt: skip
    if result.vz_profile is not None:
        arrays = (*arrays, result.vz_profile)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    recorded = {name: result.metrics[name] for name in RECORDED_METRICS}
    h.update(repr(sorted(recorded.items())).encode())
    return h.hexdigest()


def test_the_recorded_metrics_are_declared_ones():
    """The list is the digests' history, not a declaration: it only names declared metrics."""
    assert set(RECORDED_METRICS) <= set(metric_specs.SPECS)


@pytest.mark.parametrize("name", list(RUNS))
def test_result_is_bit_identical_to_the_recorded_one(name):
    result = simulate(Params(**RUNS[name]))
    assert state_digest(result) == STATE_DIGESTS[name]
    assert digest(result) == DIGESTS[name]


if __name__ == "__main__":
    results = {name: simulate(Params(**run)) for name, run in RUNS.items()}
    print("STATE_DIGESTS = {")
    for name, result in results.items():
        print(f"    {name!r}: {state_digest(result)!r},")
    print("}\nDIGESTS = {")
    for name, result in results.items():
        print(f"    {name!r}: {digest(result)!r},")
    print("}")

"""simulate_batch: runs that differ only in seed, advanced together, each bit for bit alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

import bandsweep
from bandsweep import Params, simulate, simulate_batch
from bandsweep.engine.lines import batch_key, unbatchable

SMALL = dict(nx=12, ny=10, steps=900, warmup=300)


def assert_same_result(batched, alone):
    """Every array, metric and field of two Results, bit for bit (NaN equal to NaN)."""
    assert batched.status == alone.status and batched.message == alone.message
    assert batched.steps_done == alone.steps_done
    for name, value in vars(alone).items():
        if name in ("runtime", "params", "geometry", "metrics", "extra", "fields", "series"):
            continue
        mine = getattr(batched, name)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(mine, value, err_msg=name)
        elif isinstance(value, dict):
            assert mine.keys() == value.keys(), name
            for key in value:
                np.testing.assert_array_equal(mine[key], value[key], err_msg=f"{name}[{key}]")
        else:
            assert mine == value or (mine is None and value is None), name
    for group in ("fields", "series"):
        mine, its = getattr(batched, group), getattr(alone, group)
        assert mine.keys() == its.keys()
        for key in its:
            np.testing.assert_array_equal(mine[key], its[key], err_msg=f"{group}[{key}]")
    assert batched.metrics.keys() == alone.metrics.keys()
    for key, value in alone.metrics.items():
        mine = batched.metrics[key]
        same = mine == value or (
            isinstance(value, float) and math.isnan(value) and math.isnan(mine)
        )
        assert same, f"metric {key}: {mine!r} batched against {value!r} alone"


@pytest.mark.parametrize(
    "overrides",
    [
        {},  # the complete preset
        {"model": "simple", "F2": 0.5},
        {"penalty": "printed", "transport": "threshold", "F2": 0.0},
    ],
)
def test_each_run_of_a_batch_is_the_run_alone(overrides):
    params = [Params(**SMALL, **overrides, seed=s) for s in (5, 6, 7, 8, 9)]
    batched = simulate_batch(params)
    for p, result in zip(params, batched, strict=True):
        assert result.params == p
        assert_same_result(result, simulate(p))


def test_a_batch_runs_in_any_order_to_the_same_results():
    params = [Params(**SMALL, seed=s) for s in (1, 2, 3)]
    forward = simulate_batch(params)
    backward = simulate_batch(params[::-1])[::-1]
    for a, b in zip(forward, backward, strict=True):
        assert_same_result(a, b)


def test_a_batch_of_diverging_runs_reports_each_as_alone():
    # sigma = 50 blows the forces up within the warm-up, at a step each seed sets: the batch
    # stops at the first, and every run is then simulated alone
    params = [Params(**SMALL, sigma=50.0, seed=s) for s in (1, 2, 3)]
    batched = simulate_batch(params)
    assert [r.status for r in batched] == ["diverged"] * 3
    for p, result in zip(params, batched, strict=True):
        assert_same_result(result, simulate(p))


def test_one_run_is_simulated_alone_and_runtime_is_shared():
    p = Params(**SMALL, seed=4)
    [alone] = simulate_batch([p])
    assert_same_result(alone, simulate(p))
    results = simulate_batch([p, p.replace(seed=5)])
    assert results[0].runtime == results[1].runtime > 0


def test_progress_reports_the_batch_steps():
    seen = []
    runs = [Params(**SMALL, seed=s) for s in (1, 2)]
    simulate_batch(runs, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (SMALL["steps"], SMALL["steps"])
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_what_cannot_batch_is_refused_by_name():
    base = Params(**SMALL)
    with pytest.raises(ValueError, match=r"K=0\.5 against"):
        simulate_batch([base, base.replace(K=0.5, seed=1)])
    with pytest.raises(ValueError, match="lattice='cubic'"):
        simulate_batch([Params(lattice="cubic", nx=4, ny=8, nz=3, steps=20, warmup=10)] * 2)
    with pytest.raises(ValueError, match="max_steps=4000"):
        simulate_batch([base.replace(max_steps=4000)] * 2)
    with pytest.raises(ValueError, match="at least one"):
        simulate_batch([])
    with pytest.raises(TypeError, match="dict"):
        simulate_batch([base, {"seed": 1}])
    with pytest.raises(ValueError, match="max_memory"):
        simulate_batch([base, base.replace(seed=1)], max_memory=1000)
    for bad in ("4e9", math.nan, 0, -1, True):  # as simulate refuses them, for one run or two
        for runs in ([base], [base, base.replace(seed=1)]):
            with pytest.raises(ValueError, match=r"max_memory=.* must be a number of bytes"):
                simulate_batch(runs, max_memory=bad)
    with pytest.raises(ValueError, match="lattice='cubic'"):  # alone too: the same rule
        simulate_batch([Params(lattice="cubic", nx=4, ny=8, nz=3, steps=20, warmup=10)])


def test_batch_key_and_unbatchable():
    base = Params(**SMALL)
    assert batch_key(base) == batch_key(base.replace(seed=99))
    assert batch_key(base) != batch_key(base.replace(c1=0.1))
    assert unbatchable(base) is None
    split = Params(geometry="split-bottom", lattice="cubic", nx=16, ny=12, nz=8)
    assert "lattice='cubic'" in unbatchable(split)
    assert bandsweep.simulate_batch is simulate_batch

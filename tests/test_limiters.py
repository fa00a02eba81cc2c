"""Where the mass limits bind (bandsweep.measures.limiters): the shares a run reports are the
binding masks of the steps it sampled, found here from the model's text (docs/model.md, "4.
Mass transport") rather than from the kernel's factors."""

import math

import numpy as np
import pytest

from bandsweep import simulate
from bandsweep.engine.params import Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.stepper import advance
from bandsweep.engine.workspace import Workspace
from bandsweep.measures import limiters
from bandsweep.measures.coherence import SAMPLE_EVERY

#: k_f = 200 drives the interior into the limiters (docs/model.md: every cell moves all its
#: mass each step), so both masks hold cells of both kinds.
SATURATED = {"nx": 16, "ny": 12, "k_f": 200.0, "seed": 5}


def _positive(x):
    return np.where(x > 0.0, x, 0.0)


def _masks_of_step(params: Params, step: int):
    """Out- and in-limiter masks of step ``step`` (lattice order), from psi before it and the
    rates and limited fluxes of that step, as the text states the limiters: a cell gives at
    most its mass, receives at most its room ``1 - psi``."""
    state = initial_state(params)
    workspace = Workspace.for_state(state, params)
    advance(state, params, step - 1, workspace=workspace)
    psi = state.psi.copy()
    advance(state, params, 1, workspace=workspace)
    vx, vy = state.rate
    out = np.abs(vx) + np.abs(vy) > psi  # every y face of rows 2 .. ny - 3 is open
    fx, fy = workspace.flux[0], workspace.flux[1]
    inflow = (
        _positive(np.roll(fx, 1, axis=1))  # left neighbour moving +x
        + _positive(-np.roll(fx, -1, axis=1))  # right neighbour moving -x
        + _positive(-np.roll(fy, 1, axis=0))  # the row above (i - 1) moving down
        + _positive(np.roll(fy, -1, axis=0))  # the row below (i + 1) moving up
    )
    into = inflow > 1.0 - psi
    return out, into


def test_a_run_reports_the_masks_of_the_step_it_sampled():
    warmup = 100
    params = Params(**SATURATED, warmup=warmup, steps=warmup + SAMPLE_EVERY + 50)
    result = simulate(params)  # one flow sample, at step warmup + SAMPLE_EVERY
    out, into = _masks_of_step(params, warmup + SAMPLE_EVERY)
    reported_out = result.out_limited_profile[::-1]  # ascending y -> lattice order
    reported_in = result.in_limited_profile[::-1]
    assert np.all(np.isnan(reported_out[[0, -1]])) and np.all(np.isnan(reported_in[[0, -1]]))
    np.testing.assert_array_equal(reported_out[2:-2], out[2:-2].mean(axis=1))
    np.testing.assert_array_equal(reported_in[1:-1], into[1:-1].mean(axis=1))
    # the test can fail: both masks hold binding and free cells
    assert 0.0 < out[2:-2].mean() < 1.0 and 0.0 < into[1:-1].mean() < 1.0
    assert result.metrics["out_limited_share"] == pytest.approx(
        np.nanmean(reported_out), rel=1e-12
    )
    assert result.metrics["in_limited_share"] == pytest.approx(np.nanmean(reported_in), rel=1e-12)


def test_the_defaults_bind_rarely_and_k_f_200_everywhere():
    """What the shares say of two known regimes: at the defaults the limiters bind in a few
    percent of the cells (the complete model's density stays near its mean, far from 0 and
    1), at k_f = 200 the out-limiter binds in most (every cell is asked to move more than it
    holds)."""
    defaults = simulate(Params(nx=16, ny=16, warmup=1000, steps=3000, seed=2))
    saturated = simulate(Params(**SATURATED, warmup=1000, steps=3000))
    assert defaults.metrics["out_limited_share"] < 0.2
    assert saturated.metrics["out_limited_share"] > 0.5


def test_no_samples_no_shares():
    """A window shorter than the flow's sampling period has no sample: NaN shares and rows."""
    result = simulate(Params(nx=8, ny=8, warmup=10, steps=SAMPLE_EVERY - 10, seed=1))
    assert math.isnan(result.metrics["out_limited_share"])
    assert math.isnan(result.metrics["in_limited_share"])
    assert np.all(np.isnan(result.out_limited_profile))
    assert set(limiters.METRIC_KEYS) == {"out_limited_share", "in_limited_share"}


def test_cubic_rows_hold_every_line():
    """On the cubic lattice a row's share counts the cells of all its lines."""
    rate = np.zeros((4, 2, 3))
    flux = np.zeros((4, 2, 3))
    limiter = np.ones((4, 2, 3))
    rate[1] = 1.0
    flux[1] = 1.0
    flux[1, 0, :2] = 0.5  # two of the row's six cells out-limited
    limiter[2, 1, 0] = 0.25  # one of the next row's in-limited
    out, into = limiters.bound_shares(rate, flux, limiter)
    np.testing.assert_array_equal(out, [2 / 6, 0.0])
    np.testing.assert_array_equal(into, [0.0, 1 / 6])

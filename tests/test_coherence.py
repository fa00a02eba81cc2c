"""The chatter and row coherence of a run (bandsweep.measures.coherence) and the band criterion
that uses them: the sampling steps, the two shares on hand-made rates, and real runs either side of
the chatter (issue 18: epsilon = 1e-3 against the defaults)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bandsweep import Params, simulate
from bandsweep.measures.bands import BAND_MAX_REVERSAL, BAND_MIN_COHERENCE, has_band
from bandsweep.measures.coherence import FlowCounter
from bandsweep.simulation.observers import Pairs, Periodic


@pytest.mark.parametrize(("period", "phase"), [(2, 0), (5, 3), (500, 10000)])
def test_pairs_fire_at_a_sample_and_the_step_before(period, phase):
    pairs = Pairs(period, phase)
    end = phase + 4 * period + 3
    fired = [s for s in range(end) if pairs(s)]
    samples = range(1, end // period + 2)
    expected = sorted({phase + k * period + d for k in samples for d in (-1, 0)})
    assert fired == [s for s in expected if s < end]
    # next_after agrees with the trigger, from every step, and first() marks the step before
    for s in range(end - 1):
        assert pairs.next_after(s) == next(t for t in range(s + 1, end + 2 * period) if pairs(t))
    samples = Periodic(period, phase)
    assert [s for s in fired if pairs.first(s)] == [s for s in fired if samples(s + 1)]


def test_pairs_refuse_a_period_without_room_for_two_steps():
    with pytest.raises(ValueError, match="period=1"):
        Pairs(1)


def test_periodic_is_the_pairs_second_step():
    pairs, periodic = Pairs(7, 2), Periodic(7, 2)
    assert [s for s in range(60) if pairs(s) and not pairs.first(s)] == [
        s for s in range(60) if periodic(s)
    ]


def _lattice(rows):
    """Rates in lattice order with a glued row above and below (the counter skips them)."""
    rows = np.asarray(rows, dtype=float)
    glued = np.full((1, rows.shape[1]), 9.0)
    return np.vstack([glued, rows, glued])


def test_flow_counter_shares_on_hand_made_rates():
    flow = FlowCounter()
    before = _lattice([[1.0, 1.0, -1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    now = _lattice([[1.0, -1.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    flow.look_before(before)
    flow.add(now)
    m = flow.metrics()
    # reversed: cells (0,1) and (0,2); the held cell (0,3) and the resting row reverse nothing
    assert m["reversal_share"] == pytest.approx(2 / 8)
    # row 0 moves forward (mean 0.75): cells 0, 2, 3 with it; row 1 at rest: all coherent
    assert m["row_coherence"] == pytest.approx(7 / 8)
    # a second sample, all coherent and none reversed: the means over the two samples
    calm = _lattice([[1.0, 1.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    flow.look_before(calm)
    flow.add(calm)
    m = flow.metrics()
    assert m["reversal_share"] == pytest.approx(1 / 8)
    assert m["row_coherence"] == pytest.approx((7 / 8 + 1.0) / 2)


def test_motion_below_the_noise_neither_reverses_nor_goes_against_its_row():
    # a resting row whose cells' rates are transport noise (|vx| <= 0.03), and a moving row
    # with one cell slower than the noise that flips and points backwards
    flow = FlowCounter(noise=0.03)
    before = _lattice([[0.02, -0.01, 0.03, -0.02], [0.5, 0.4, 0.02, 0.6]])
    now = _lattice([[-0.02, 0.01, -0.03, 0.02], [0.5, -0.4, -0.01, 0.6]])
    flow.look_before(before)
    flow.add(now)
    m = flow.metrics()
    assert m["reversal_share"] == pytest.approx(1 / 8)  # only the moving (0.4 -> -0.4) cell
    assert m["row_coherence"] == pytest.approx(7 / 8)  # only that cell goes against its row


def test_flow_counter_on_the_cubic_lattice_takes_a_row_as_its_plane():
    flow = FlowCounter()
    vx = np.ones((4, 2, 3))  # (ny, nz, nx)
    vx[1, 1, 2] = -1.0
    flow.look_before(vx)
    flow.add(vx)
    assert flow.metrics()["row_coherence"] == pytest.approx(11 / 12)


def test_flow_counter_needs_the_step_before_and_says_nan_without_samples():
    flow = FlowCounter()
    assert all(math.isnan(v) for v in flow.metrics().values())
    with pytest.raises(RuntimeError, match="step before"):
        flow.add(np.zeros((4, 3)))


def test_runs_either_side_of_the_chatter():
    """16 x 16, 4000 steps: the defaults move as rows, epsilon = 1e-3 with F2 = 0 chatters
    (measured: reversal 0.0011 and coherence 0.997 against 0.147 and 0.789; at 32 x 32 and
    20000 steps 0.002 / 0.998 against 0.209 / 0.678). The two must fall either side of the
    band criterion's bounds (0.05 and 0.9), which each clears by at least 0.05."""
    base = dict(nx=16, ny=16, steps=4000, warmup=2000, seed=7)
    calm = simulate(Params(**base)).metrics
    chatter = simulate(Params(**base, epsilon=1e-3, F2=0.0)).metrics
    assert calm["reversal_share"] < BAND_MAX_REVERSAL < chatter["reversal_share"]
    assert calm["row_coherence"] > BAND_MIN_COHERENCE > chatter["row_coherence"]


def _row(**kw):
    row = dict(status="ok", fit_converged=True, fit_on_bound=False, fit_r2=0.999,
               width_10_90=0.1, reversal_share=0.01, row_coherence=0.99)  # fmt: skip
    return row | kw


def test_the_band_criterion_rejects_a_mixture_that_an_erf_fits():
    runs = pd.DataFrame(
        [
            _row(),
            _row(reversal_share=0.26, row_coherence=0.65),  # the mixture, R^2 0.999
            _row(reversal_share=0.01, row_coherence=0.8),
            _row(reversal_share=0.2, row_coherence=0.95),
            _row(reversal_share=math.nan, row_coherence=math.nan),  # not measured: no verdict
        ]
    )
    assert has_band(runs).tolist() == [True, False, False, False, True]
    # a table written before the shares were measured is judged without them
    old = runs.drop(columns=["reversal_share", "row_coherence"])
    assert has_band(old).tolist() == [True] * 5

"""The tables of ``benchmarks/error_coverage.py`` that docs/model.md quotes (issue 23): the
confusion table, the verdict at other limits and the coverage of the runs that make a claim,
on small hand-made tables whose counts are known."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

_PATH = Path(__file__).parents[1] / "benchmarks" / "error_coverage.py"


@pytest.fixture(scope="module")
def ec():
    spec = importlib.util.spec_from_file_location("error_coverage", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _convergence_rows(rng) -> pd.DataFrame:
    """Runs of 1000 steps far from where the runs four times longer end up (not converged),
    runs of 4000 steps where the 16000-step ones end up (converged); ``drift_z`` is the seed."""
    rows = []
    for steps, centre in ((1000, 0.30), (4000, 0.35), (16000, 0.35)):
        for seed in range(8):
            value = centre + 0.001 * rng.standard_normal()
            rows.append(
                dict(F2=0.5, steps=steps, seed=seed, band_center=value, band_position=value,
                     width_10_90_cells=10.0, drift_z=float(seed), symmetry_z=math.nan)
            )  # fmt: skip
    table = pd.DataFrame(rows)
    table["stationary"] = table["drift_z"] < 3.0
    return table


def test_threshold_table_at_three_is_the_verdict(ec):
    rows = _convergence_rows(np.random.default_rng(1))
    labelled = ec.labelled(rows)
    # only the 1000- and 4000-step runs have runs four times longer beside them
    assert sorted(set(labelled["steps"])) == [1000, 4000]
    assert labelled["converged"].tolist() == [False] * 8 + [True] * 8
    table = ec.threshold_table(rows, limits=(3.0, 5.0))
    # limit 3: seeds 3-7 of each length flagged
    assert "3.00 drift                     5/8    ( 62%)          5/8    ( 62%)" in table
    # limit 5: seeds 5-7
    assert "5.00 drift                     3/8    ( 38%)          3/8    ( 38%)" in table
    confusion = ec.confusion_table(rows)
    assert "converged runs flagged 5/8 (62%); not-converged runs caught 5/8 (62%)" in confusion


def test_symmetry_flags_at_the_limit(ec):
    rows = _convergence_rows(np.random.default_rng(2))
    rows["symmetry_z"] = 0.0
    rows.loc[(rows["steps"] == 4000) & (rows["seed"] == 0), "symmetry_z"] = 4.0
    table = ec.threshold_table(rows, limits=(3.0,))
    assert "3.00 drift and symmetry        6/8    ( 75%)          5/8    ( 62%)" in table


def test_batches_group_a_points_seeds(ec):
    points = [dict(nx=8, F2=f, seed=s) for f in (0.5, 1.0) for s in range(6)]
    batches = ec._batches(points)
    assert [len(b) for b in batches] == [4, 2, 4, 2]
    for batch in batches:
        assert len({(p["nx"], p["F2"]) for p in batch}) == 1
    assert [len(b) for b in ec._batches(points, workers=2)] == [3, 3, 3, 3]  # a share each
    # the sweep's rule: an extended run decides its own length, so it runs alone
    extended = [dict(nx=8, steps=400, warmup=200, max_steps=800, seed=s) for s in range(3)]
    assert [len(b) for b in ec._batches(extended)] == [1, 1, 1]


def test_coverage_reads_the_runs_that_make_a_claim(ec):
    rng = np.random.default_rng(3)
    n = 40
    values = 0.5 + 0.01 * rng.standard_normal(n)
    errors = np.full(n, 0.01)
    stationary = np.ones(n, dtype=bool)
    # four runs held far off, flagged: all seeds scatter wider than the claims do
    values[:4] = 0.56
    stationary[:4] = False
    rows = pd.DataFrame(
        dict(nx=8, ny=8, F2=1.0, steps=1000, steps_done=1000, stationary=stationary,
             band_center=values, band_center_err=errors, band_width=np.nan,
             band_width_err=np.nan, width_10_90_cells=np.nan, width_10_90_cells_err=np.nan,
             band_position=np.nan, band_position_err=np.nan)
    )  # fmt: skip
    line = ec.coverage_table(rows, ["nx", "ny", "F2", "steps"]).splitlines()[1]
    fields = line.split()
    claims = values[stationary]
    all_ratio, claim_ratio = float(fields[-8]), float(fields[-3])
    assert all_ratio == pytest.approx(values.std(ddof=1) / 0.01, abs=0.01)
    assert int(fields[-4]) == 36
    assert claim_ratio == pytest.approx(claims.std(ddof=1) / 0.01, abs=0.01)
    assert all_ratio > 1.5 > claim_ratio


def test_coverage_reads_the_within_run_error_of_a_withheld_measure(ec):
    # rows stored before the withholding state the 10-90 width's error; newer ones withhold it
    # (NaN) and keep the number as *_within_err: every seed counts, with its own number
    n = 8
    rows = pd.DataFrame(
        dict(nx=8, ny=8, F2=1.0, steps=1000, steps_done=1000, stationary=True,
             band_center=np.nan, band_center_err=np.nan, band_width=np.nan,
             band_width_err=np.nan, band_position=np.nan, band_position_err=np.nan,
             width_10_90_cells=10.0 + 0.1 * np.arange(n),
             width_10_90_cells_err=[0.1] * 3 + [np.nan] * 5,
             width_10_90_cells_within_err=[np.nan] * 3 + [0.1] * 5)
    )  # fmt: skip
    (line,) = ec.coverage_table(rows, ["nx", "ny", "F2", "steps"]).splitlines()[1:]
    assert "width_10_90_cells (within)" in line
    fields = line.split()
    assert int(fields[-5]) == 0 and int(fields[-4]) == n  # no seed without an error; all claim
    assert float(fields[-8]) == pytest.approx(np.arange(n).std(ddof=1), abs=0.01)

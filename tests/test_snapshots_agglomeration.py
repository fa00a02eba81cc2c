"""Snapshots (sweep key, simulate option, Parquet table) and agglomeration episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

import bandsweep
from bandsweep.engine.params import Params
from bandsweep.measures.agglomeration import EpisodeCounter
from bandsweep.simulation.observers import Periodic
from bandsweep.simulation.run import simulate
from bandsweep.sweep import spec
from bandsweep.sweep.runner import run_sweep

SMALL = Params(nx=8, ny=8, steps=300, warmup=100, seed=3)

SWEEP = """
seed = 4
replicates = 2
snapshots = [0, 1, 50, 300]
[base]
nx = 8
ny = 8
steps = 300
warmup = 100
"""


# -- the episode counter, on hand-made sequences --------------------------------------------
def counted(samples, every=10):
    counter = EpisodeCounter(len(samples[0]), every)
    for sample in samples:
        counter.add(sample)
    return counter.metrics()


def test_episodes_lengths_and_censoring():
    # cell 0: alive from the first sample (left-censored, 2 samples), then one of 3 samples;
    # cell 1: one episode of 1 sample, then one still alive at the end (right-censored);
    # cell 2: never above the level
    seq = [
        [1, 0, 0],
        [1, 1, 0],
        [0, 0, 0],
        [1, 0, 0],
        [1, 1, 0],
        [1, 1, 0],
        [0, 1, 0],
    ]
    m = counted(np.array(seq, dtype=bool))
    assert m["agglomeration_episodes"] == 4
    assert m["agglomeration_censored_fraction"] == pytest.approx(2 / 4)
    # the complete episodes: cell 0's 3 samples, cell 1's first 1 sample
    assert m["agglomeration_lifetime_mean"] == pytest.approx(20.0)
    assert m["agglomeration_lifetime_max"] == 30.0
    assert m["agglomeration_longest_censored"] == 30.0  # cell 1's last episode, still alive
    assert m["agglomeration_time_fraction"] == pytest.approx(9 / 21)


def test_no_episodes_gives_nan_lifetimes():
    m = counted(np.zeros((5, 4), dtype=bool))
    assert m["agglomeration_episodes"] == 0
    assert m["agglomeration_time_fraction"] == 0.0
    assert math.isnan(m["agglomeration_lifetime_mean"])
    assert math.isnan(m["agglomeration_censored_fraction"])


def test_an_episode_spanning_the_whole_window_is_censored_not_a_lifetime():
    m = counted(np.ones((6, 2), dtype=bool), every=5)
    assert m["agglomeration_episodes"] == 2
    assert m["agglomeration_censored_fraction"] == 1.0
    assert math.isnan(m["agglomeration_lifetime_mean"])
    assert m["agglomeration_longest_censored"] == 30.0


@pytest.mark.parametrize(("period", "phase"), [(10, 0), (10, 100), (3, 7), (1, 5)])
def test_a_periodic_trigger_counts_the_steps_it_fires_at(period, phase):
    trigger = Periodic(period, phase)
    for after in range(0, 130, 7):
        for upto in range(after, 140, 11):
            fires = sum(trigger(t) for t in range(after + 1, upto + 1))
            assert trigger.count(after, upto) == fires


# -- simulate ---------------------------------------------------------------------------------
def test_snapshots_change_nothing_else():
    plain = simulate(SMALL)
    snapped = simulate(SMALL, snapshot_steps=[300, 0, 7, 150])
    np.testing.assert_array_equal(plain.rate_profile, snapped.rate_profile)
    np.testing.assert_array_equal(plain.fields["psi"], snapped.fields["psi"])
    assert plain.metrics.keys() == snapped.metrics.keys()
    for key, value in plain.metrics.items():
        assert value == snapped.metrics[key] or (value != value and snapped.metrics[key] != value)
    shots = snapped.extra["snapshots"]
    assert sorted(shots) == [0, 7, 150, 300]
    np.testing.assert_array_equal(shots[300]["psi"], plain.fields["psi"])
    np.testing.assert_array_equal(shots[300]["vx"], plain.fields["vx"])
    assert np.all(shots[0]["psi"] == 0.5)
    assert "snapshots" not in plain.extra


def test_agglomeration_metrics_are_reported():
    m = simulate(SMALL).metrics
    assert m["agglomeration_episodes"] >= 0
    assert 0.0 <= m["agglomeration_time_fraction"] <= 1.0


@pytest.mark.parametrize("steps", [[-1], [301], [1.5], ["10"], "10"])
def test_simulate_rejects_bad_snapshot_steps(steps):
    with pytest.raises(ValueError, match="snapshot"):
        simulate(SMALL, snapshot_steps=steps)


# -- sweep files and the store -----------------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("snapshots = 10", "must be a non-empty list"),
        ("snapshots = []", "must be a non-empty list"),
        ("snapshots = [0, -5]", "-5 must be an integer step >= 0"),
        ("snapshots = [0, 2.5]", "2.5 must be an integer step"),
        ("snapshots = [true]", "True must be an integer step"),
        ("snapshots = [3, 3]", "repeats a step"),
    ],
)
def test_bad_snapshots_key_is_reported(line, message, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(f"seed = 1\n{line}\n[base]\nsteps = 100\nwarmup = 10\n")
    with pytest.raises(spec.SweepError, match=message) as info:
        spec.load_sweep(path)
    assert str(path) in str(info.value)


def test_snapshot_after_the_run_end_is_reported_and_nothing_written(tmp_path):
    path = tmp_path / "late.toml"
    path.write_text("seed = 1\nsnapshots = [0, 500]\n[base]\nsteps = 100\nwarmup = 10\n")
    out = tmp_path / "out"
    with pytest.raises(spec.SweepError, match="step 500 is after the end of a run"):
        run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    assert not out.exists()


def test_snapshots_round_trip_through_parquet(tmp_path):
    path = tmp_path / "snap.toml"
    path.write_text(SWEEP)
    out = tmp_path / "out"
    run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    runs = bandsweep.load(out)
    shots = bandsweep.load_snapshots(out)
    assert set(shots["run_id"]) == set(runs["run_id"])
    assert sorted(shots["step"].unique()) == [0, 1, 50, 300]
    assert len(shots) == len(runs) * 4 * 8 * 8
    run = runs.iloc[0]
    direct = simulate(Params(nx=8, ny=8, steps=300, warmup=100, seed=int(run["seed"])),
                      snapshot_steps=[50])  # fmt: skip
    mine = shots[(shots["run_id"] == run["run_id"]) & (shots["step"] == 50)]
    np.testing.assert_array_equal(mine["psi"].to_numpy().reshape(8, 8),
                                  direct.extra["snapshots"][50]["psi"])  # fmt: skip
    np.testing.assert_array_equal(mine["vx"].to_numpy().reshape(8, 8),
                                  direct.extra["snapshots"][50]["vx"])  # fmt: skip
    np.testing.assert_allclose(mine["y"].to_numpy()[::8], 1 - np.arange(8) / 7)


def test_sweep_without_snapshots_writes_no_snapshot_table(tmp_path):
    path = tmp_path / "plain.toml"
    path.write_text(SWEEP.replace("snapshots = [0, 1, 50, 300]\n", ""))
    out = tmp_path / "out"
    run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    assert not (out / "snapshots").exists()
    assert bandsweep.load_snapshots(out).empty

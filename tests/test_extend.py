"""Runs that go on until they have converged (``max_steps``, docs/model.md "Errors and
convergence"): they stop where the check says, deterministically, and a run that has
converged at ``steps`` is the fixed-length run bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bandsweep import Params, simulate
from bandsweep.simulation.run import MAX_BLOCKS

#: A small lattice whose 500-step window has not converged at 1000 steps (measured: stationary
#: False, drift_z 3.5), so that an extended run must go on.
SHORT = dict(nx=8, ny=12, steps=1000, warmup=500, F2=0.5, seed=3)


def test_a_run_that_has_not_converged_goes_on_until_it_has():
    fixed = simulate(Params(**SHORT))
    assert fixed.metrics["stationary"] is False
    run = simulate(Params(**SHORT, max_steps=64000, err_target=0.003))
    m = run.metrics
    assert SHORT["steps"] < run.steps_done < 64000
    assert m["stationary"] is True
    assert m["band_center_err"] <= 0.003
    # the window is long against the band's correlation time (run.MIN_WINDOW_TAUS)
    assert run.steps_done - m["window_start"] >= 10 * m["band_tau"]
    # the window is what is left after the transient the check dropped, up to the end
    assert SHORT["warmup"] <= m["window_start"] < run.steps_done
    assert len(run.block_rate) <= MAX_BLOCKS
    assert len(run.series["step"]) == run.steps_done


def test_an_extended_run_stops_at_max_steps():
    run = simulate(Params(**SHORT, max_steps=1500, err_target=1e-6))  # a target out of reach
    assert run.steps_done == 1500
    assert math.isfinite(run.metrics["band_position"])


def test_an_extended_run_is_deterministic():
    a = simulate(Params(**SHORT, max_steps=64000, err_target=0.003))
    b = simulate(Params(**SHORT, max_steps=64000, err_target=0.003))
    assert a.steps_done == b.steps_done
    np.testing.assert_array_equal(a.block_rate, b.block_rate)
    np.testing.assert_array_equal(a.fields["psi"], b.fields["psi"])
    assert a.metrics.keys() == b.metrics.keys()
    for key, value in a.metrics.items():
        other = b.metrics[key]
        assert value == other or (value != value and other != other), key  # NaN == NaN


def test_one_passing_check_is_not_enough():
    # converged at its 6000 steps (measured), the run still goes on once: a single pass can be
    # a fluke of a window too short to see the band's slow motion; the extension is the same
    # run continued, step for step
    params = dict(nx=8, ny=12, steps=6000, warmup=3000, F2=0.5, seed=3)
    fixed = simulate(Params(**params))
    assert fixed.metrics["stationary"] is True and fixed.metrics["band_center_err"] < 0.05
    extended = simulate(Params(**params, max_steps=60000, err_target=0.05))
    assert extended.steps_done >= 9000
    for name in ("mean_speed", "psi_spread", "total_mass"):
        np.testing.assert_array_equal(extended.series[name][:6000], fixed.series[name])


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        (dict(max_steps=1000), "max_steps"),  # not more than steps
        (dict(max_steps=-1), "max_steps"),
        (dict(err_target=0.01), "err_target"),  # without max_steps
        (dict(max_steps=4000, err_target=0.0), "err_target"),
    ],
)
def test_bad_extension_fields_name_themselves(changes, field):
    from bandsweep import ParamsError

    with pytest.raises(ParamsError) as info:
        Params(**{**SHORT, **changes})
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}=")


def test_the_cli_and_sweep_files_take_max_steps(capsys, tmp_path):
    from bandsweep import cli
    from bandsweep.sweep.spec import expand, parse_sweep

    small = ["--nx", "8", "--ny", "12", "--steps", "1000", "--warmup", "500", "--F2", "0.5"]
    out = tmp_path / "run.parquet"
    code = cli.main(["simulate", *small, "--seed", "3", "--max_steps", "64000",
                     "--err_target", "0.003", "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    import bandsweep

    row = bandsweep.load(out).iloc[0]
    assert 1000 < row["steps_done"] < 64000 and row["window_start"] >= 500
    assert bool(row["stationary"]) is True
    code = cli.main(["simulate", *small, "--max_steps", "900"])  # not more than steps
    assert code == 2 and "max_steps=900" in capsys.readouterr().err
    sweep = parse_sweep(
        "seed = 1\n[base]\nnx = 8\nny = 12\nsteps = 1000\nwarmup = 500\n"
        "max_steps = 8000\n[grid]\nerr_target = [0.01, 0.003]\n",
        "extend.toml",
    )
    assert [run.params.err_target for run in expand(sweep)] == [0.01, 0.003]
    assert {run.params.max_steps for run in expand(sweep)} == {8000}

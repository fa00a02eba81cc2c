"""Adaptive sweeps (issue 21): the ``[adaptive]`` section, its rounds through the ordinary
engine, a resume after kill -9 equal to an uninterrupted run, the same points on 1 and 2
workers, and every bad input reported in one line naming its key, exit 2, nothing written."""

from __future__ import annotations

import multiprocessing
import os
import signal
from pathlib import Path

import pandas as pd
import pytest

from bandsweep import cli
from bandsweep.sweep import adaptive, runner, store
from bandsweep.sweep.schema import TIMING_COLUMNS
from bandsweep.sweep.spec import SweepError, expand, load_sweep, parse_sweep
from bandsweep.sweep.summarize import summary_table
from bandsweep.sweep.task import run_task

pytest.importorskip("adaptive")

#: A run costs a fraction of a second; 3 rounds of 3, 3 and 2 points.
ONE_D = """\
seed = 5
[base]
nx = 4
ny = 8
steps = 40
warmup = 20
F1 = 1.0
[adaptive]
F2_over_F1 = [0.0, 1.0]
target = "band_center"
goal = { runs = 8 }
batch = 3
"""
#: Two maps (a grid of two c1), each of 2 x 2 replicated points of (c2, K).
TWO_D = """\
seed = 7
replicates = 2
[base]
nx = 4
ny = 8
steps = 40
warmup = 20
[grid]
c1 = [0.0, 0.1]
[adaptive]
c2 = [0.01, 1.0]
K = [0.05, 0.2]
log = ["c2"]
target = "has_band"
goal = { runs = 12 }
batch = 4
"""
TIMING = list(TIMING_COLUMNS)


def write(tmp_path: Path, text: str, name: str = "a") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def tables(out: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    runs = store.load(out).drop(columns=TIMING).reset_index(drop=True)
    return runs, store.load_profiles(out)


@pytest.fixture(scope="module")
def one_d_reference(tmp_path_factory) -> Path:
    path = write(tmp_path_factory.mktemp("file"), ONE_D)
    out = tmp_path_factory.mktemp("ref") / "out"
    outcome = runner.run_sweep(load_sweep(path), out, jobs=1, quiet=True)
    assert outcome.counts == {"ok": 8} and outcome.exit_code == 0
    return out


# -- the section ----------------------------------------------------------------------------------
def test_the_section_is_read_into_the_sweep():
    sweep = parse_sweep(TWO_D, "two.toml")
    spec = sweep.adaptive
    assert spec is not None and spec.keys == ("c2", "K")
    assert [d.log for d in spec.dimensions] == [True, False]
    assert (spec.target, spec.goal_runs, spec.goal_loss, spec.batch) == ("has_band", 12, None, 4)
    assert parse_sweep(ONE_D, "one.toml").ratio_keys == ("F2_over_F1",)


def test_an_adaptive_sweep_has_no_run_table_before_it_runs():
    with pytest.raises(SweepError, match=r"\[adaptive\] sweep has no run table"):
        expand(parse_sweep(ONE_D, "one.toml"))


BAD = [
    ('target = "no_such_metric"', "target = 'no_such_metric' is neither"),
    ('target = "band_at_wall"', "target = 'band_at_wall' is neither"),  # a string metric
    ("c1 = [-1.0, 0.5]", r"c1 = \[-1.0, 0.5\] is outside c1's range \[0, 1000\]"),
    ("K = [0.0, 0.5]", r"K = \[0.0, 0.5\] is outside K's range"),
    ("sigma_psi = [0.1, 2.0]", r"sigma_psi = \[0.1, 2.0\] is outside sigma_psi's range"),
    ("nx = [4.0, 8.0]", "nx is an int parameter: an adaptive dimension is a float field"),
    ('model = ["simple", "complete"]', "model is a str parameter"),
    ("c1 = [0.5, 0.1]", r"c1 = \[0.5, 0.1\] must be two finite numbers \[low, high\]"),
    ("c1 = [0.1]", r"c1 = \[0.1\] must be two finite numbers"),
    ("c1 = 0.1", "c1 = 0.1 must be two finite numbers"),
    ("sigmaa = [0.0, 0.1]", "unknown parameter 'sigmaa' .did you mean 'sigma'"),
    ("c1 = [0.0, 0.1]\nc2 = [0.0, 1.0]\nK = [0.05, 0.2]", "has 4 dimensions .*at most 3"),
    ("goal = { steps = 100 }", r"goal = \{'steps': 100\} must be \{ runs = N \} or"),
    ("goal = 200", "goal = 200 must be"),
    ("goal = { runs = 0 }", r"goal = \{'runs': 0\}: runs must be an integer >= 1"),
    ("goal = { loss = -1.0 }", r"goal = \{'loss': -1.0\}: loss must be a number > 0"),
    ('log = ["c1"]', r"log = \['c1'\]: 'c1' is not a dimension"),
    ("batch = 0", "batch = 0 must be an integer from 1"),
    ('missing = "none"', "missing = 'none' must be a finite number"),
]


def _replaced(line: str) -> str:
    """ONE_D with ``line`` in its [adaptive] section (replacing the key it sets, if any)."""
    keys = {part.split("=")[0].strip() for part in line.splitlines()}
    kept = [x for x in ONE_D.splitlines() if x.split("=")[0].strip() not in keys]
    return "\n".join([*kept, line, ""])


@pytest.mark.parametrize(("line", "message"), BAD)
def test_bad_input_is_an_error_naming_the_key(line, message):
    with pytest.raises(SweepError, match=r"one\.toml: \[adaptive\] " + message):
        parse_sweep(_replaced(line), "one.toml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (ONE_D.replace("target", "#"), "target is missing"),
        (ONE_D.replace("goal", "#"), "goal = None must be"),
        (ONE_D.replace("[base]", "[base]\nF2 = 0.5"), "F2_over_F1 sets F2, which .base. F2"),
        (ONE_D.replace("[adaptive]", "[grid]\nF2_over_F1 = [0.5]\n[adaptive]"), "also sets"),
        (ONE_D.replace("F2_over_F1 = [0.0, 1.0]\n", ""), "has no dimension"),
        ("adaptive = 3\n" + ONE_D.split("[adaptive]")[0], "adaptive = 3 must be a table"),
    ],
)
def test_more_bad_sections(text, message):
    with pytest.raises(SweepError, match=message):
        parse_sweep(text, "one.toml")


def test_without_the_package_the_error_names_the_extra(monkeypatch):
    real = adaptive.importlib.util.find_spec
    monkeypatch.setattr(
        adaptive.importlib.util,
        "find_spec",
        lambda name: None if name == "adaptive" else real(name),
    )
    with pytest.raises(SweepError, match=r"pip install 'bandsweep\[adaptive\]'"):
        parse_sweep(ONE_D, "one.toml")


@pytest.mark.parametrize(
    "line",
    ['target = "no_such_metric"', "c1 = [-1.0, 0.5]", "nx = [4.0, 8.0]", "goal = { x = 1 }",
     "c1 = [0.0, 0.1]\nc2 = [0.0, 1.0]\nK = [0.05, 0.2]"],
)  # fmt: skip
def test_the_command_says_it_in_one_line_exit_2_nothing_written(capsys, tmp_path, line):
    path = write(tmp_path, _replaced(line))
    out = tmp_path / "results" / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[adaptive]" in err
    assert not (tmp_path / "results").exists()


def test_a_run_params_rejects_at_a_corner_is_refused_before_anything_is_written(tmp_path):
    text = ONE_D.replace("F2_over_F1 = [0.0, 1.0]", "F2_over_F1 = [0.0, 2000.0]")  # F2 <= 1000
    out = tmp_path / "out"
    with pytest.raises(SweepError, match=r"\[adaptive\] F2_over_F1 = 2000.0 \(so F2=2000.0\)"):
        runner.run_sweep(parse_sweep(text, "one.toml"), out, jobs=1, quiet=True)
    assert not out.exists()


# -- the same engine underneath -------------------------------------------------------------------
def test_the_tables_are_those_of_any_sweep(one_d_reference):
    runs, profiles = tables(one_d_reference)
    assert len(runs) == 8 and set(runs["status"]) == {"ok"}
    assert runs["F2_over_F1"].between(0.0, 1.0).all() and runs["F2_over_F1"].nunique() == 8
    assert {0.0, 1.0} <= set(runs["F2_over_F1"])  # a 1-D learner starts at its bounds
    assert (runs["F2"] == runs["F2_over_F1"] * runs["F1"]).all()
    assert len(profiles) == 8 * 8
    plain = pd.read_parquet(one_d_reference / "runs")
    assert sorted(plain["run_id"]) == sorted(runs["run_id"])
    table = summary_table(store.load(one_d_reference))
    assert len(table) == 8 and "band_center_mean" in table


def test_load_dataset_and_duckdb_read_it_like_any_sweep(one_d_reference):
    pytest.importorskip("xarray")
    duckdb = pytest.importorskip("duckdb")
    import bandsweep

    ds = bandsweep.load_dataset(one_d_reference)
    assert ds.sizes["run"] == 8 and "F2_over_F1" in ds.coords
    query = f"select count(*) from '{one_d_reference}/runs/*.parquet'"
    assert duckdb.sql(query).fetchall() == [(8,)]


def test_run_ids_and_seeds_are_the_ordinary_ones(one_d_reference, tmp_path):
    sweep = load_sweep(write(tmp_path, ONE_D))
    base = {key: (value, "[base]") for key, value in sweep.base.items()}
    for row in store.load(one_d_reference).itertuples():
        (run,) = adaptive.runs_at(sweep, base, {"F2_over_F1": row.F2_over_F1})
        assert (run.run_id, run.seed) == (row.run_id, row.seed)


def test_a_finished_sweep_rerun_does_nothing(one_d_reference, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(one_d_reference, out)
    parts = sorted(p.name for p in (out / "runs").iterdir())
    manifest = (out / "manifest.json").read_text()
    outcome = runner.run_sweep(load_sweep(write(tmp_path, ONE_D)), out, jobs=1, quiet=True)
    assert sum(outcome.counts.values()) == 0 and outcome.skipped == outcome.total == 8
    assert sorted(p.name for p in (out / "runs").iterdir()) == parts
    assert (out / "manifest.json").read_text() == manifest


def test_a_directory_of_another_root_seed_is_refused(one_d_reference, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(one_d_reference, out)
    other = load_sweep(write(tmp_path, ONE_D.replace("seed = 5", "seed = 6")))
    with pytest.raises(store.StoreError, match=r"root seed.*: use another --out$"):
        runner.run_sweep(other, out, jobs=1, quiet=True)


# -- resumable and deterministic ------------------------------------------------------------------
class KillAfter:
    """The real task, but this process SIGKILLs itself when the ``n``-th run starts."""

    def __init__(self, n: int) -> None:
        self.n, self.calls = n, 0

    def __call__(self, run_id, params, snapshot_steps=()):
        self.calls += 1
        if self.calls == self.n:
            os.kill(os.getpid(), signal.SIGKILL)
        return run_task(run_id, params, snapshot_steps)


@pytest.mark.parametrize("kill_at", [2, 5])  # in the first round; in the second
def test_resume_after_kill_9_equals_an_uninterrupted_run(one_d_reference, tmp_path, kill_at):
    path = write(tmp_path, ONE_D)
    out = tmp_path / "out"

    def child() -> None:
        runner.run_sweep(load_sweep(path), out, jobs=1, quiet=True, task=KillAfter(kill_at),
                         flush_every=1)  # fmt: skip
        os._exit(0)

    process = multiprocessing.get_context("fork").Process(target=child)
    process.start()
    process.join(300)
    assert process.exitcode == -signal.SIGKILL
    before = len(store.load(out))
    assert before == kill_at - 1  # each completed run was saved, the killed one was not
    outcome = runner.run_sweep(load_sweep(path), out, jobs=1, quiet=True)
    assert outcome.skipped == before and sum(outcome.counts.values()) == 8 - before
    for ours, reference in zip(tables(out), tables(one_d_reference), strict=True):
        pd.testing.assert_frame_equal(ours, reference)


@pytest.fixture(scope="module")
def two_d(tmp_path_factory) -> Path:
    path = write(tmp_path_factory.mktemp("file"), TWO_D, "two-d")
    out = tmp_path_factory.mktemp("two-d") / "jobs1"
    outcome = runner.run_sweep(load_sweep(path), out, jobs=1, quiet=True)
    assert sum(outcome.counts.values()) == 2 * 12 and outcome.exit_code == 0
    return out


def test_one_and_two_workers_choose_the_same_points(two_d, tmp_path):
    out = tmp_path / "jobs2"
    outcome = runner.run_sweep(load_sweep(write(tmp_path, TWO_D)), out, jobs=2, quiet=True)
    assert sum(outcome.counts.values()) == 2 * 12 and outcome.exit_code == 0
    one, two = tables(two_d)[0], tables(out)[0]
    pd.testing.assert_frame_equal(one, two)
    assert one.groupby("c1").size().to_dict() == {0.0: 12, 0.1: 12}
    assert one["c2"].between(0.01, 1.0).all() and one["K"].between(0.05, 0.2).all()


def test_dask_chooses_the_points_loky_and_the_serial_path_choose(one_d_reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        outcome = runner.run_sweep(
            load_sweep(write(tmp_path, ONE_D)), tmp_path / "out",
            scheduler=cluster.scheduler_address, quiet=True,
        )  # fmt: skip
    assert outcome.counts == {"ok": 8}
    for ours, reference in zip(tables(tmp_path / "out"), tables(one_d_reference), strict=True):
        pd.testing.assert_frame_equal(ours, reference)


def test_progress_shows_the_runs_against_the_goal_and_the_loss(tmp_path):
    import io

    stream = io.StringIO()
    text = ONE_D.replace("goal = { runs = 8 }", "goal = { runs = 4 }")
    runner.run_sweep(parse_sweep(text, "p.toml"), tmp_path / "out", jobs=1, stream=stream)
    lines = [x for x in stream.getvalue().splitlines() if "adaptive round" in x]
    assert lines[0].startswith("bandsweep: adaptive round 1: 3/4 runs, loss ")
    assert lines[-1].startswith("bandsweep: adaptive round 2: 4/4 runs, loss ")


def test_a_loss_goal_ends_the_map(tmp_path):
    text = ONE_D.replace("goal = { runs = 8 }", "goal = { loss = 1e9, runs = 30 }")
    outcome = runner.run_sweep(parse_sweep(text, "l.toml"), tmp_path / "out", jobs=1, quiet=True)
    assert sum(outcome.counts.values()) == 3  # the first round's loss is below the goal


# -- seen as it goes ------------------------------------------------------------------------------
def test_summarize_draws_a_1d_sweep_as_a_curve(capsys, one_d_reference, tmp_path):
    plots = tmp_path / "plots"
    assert cli.main(["summarize", str(one_d_reference), "--out", str(plots)]) == 0
    assert [p.name for p in plots.iterdir()] == ["adaptive_band_center.png"]
    assert "adaptive_band_center.png" in capsys.readouterr().out


def test_summarize_and_figures_draw_a_2d_sweep_as_a_map(capsys, two_d, tmp_path):
    assert cli.main(["summarize", str(two_d), "--out", str(tmp_path / "plots")]) == 0
    assert [p.name for p in (tmp_path / "plots").iterdir()] == ["adaptive_has_band.png"]
    assert cli.main(["figures", str(two_d), "--out", str(tmp_path / "figures")]) == 0
    assert "two-d-adaptive.png" in {p.name for p in (tmp_path / "figures").iterdir()}


def test_the_point_table_is_what_the_learners_were_told(two_d):
    from bandsweep.sweep.adaptive_plots import point_table

    spec = parse_sweep(TWO_D, "two-d.toml").adaptive
    table = point_table(store.load(two_d), spec)
    assert len(table) == 2 * 6 and set(table["n_runs"]) == {2}
    assert table["value"].isin([0.0, 0.5, 1.0]).all()


def _learned_points(text: str, rounds: int, shuffle: bool) -> list[tuple[float, ...]]:
    """The points the learners ask over ``rounds`` rounds, told a synthetic field of their
    runs' parameters (no simulation); ``shuffle``: their values arrive in another order."""
    import random

    sweep = parse_sweep(text, "nd.toml")
    maps = adaptive.maps_of(sweep)
    asked = []
    for _ in range(rounds):
        round_ = adaptive._ask_round(sweep, maps)
        runs = round_.runs
        if shuffle:
            random.Random(len(asked)).shuffle(runs)
        values = {r.run_id: float(r.params.c2 > 0.3 * r.params.K / 0.1) for r in runs}
        adaptive._tell_round(sweep.adaptive, round_, values)
        asked += [(maps.index(m), *p) for m, pts in round_.asked for p, _ in pts]
    return asked


def test_three_dimensions_learn_the_same_points_whatever_order_results_arrive_in():
    text = TWO_D.replace("K = [0.05, 0.2]", "K = [0.05, 0.2]\nsigma = [0.005, 0.02]")
    first = _learned_points(text, rounds=4, shuffle=False)
    assert len(first) == 2 * 6 and len(set(first)) == len(first)  # 6 points in each map
    assert first == _learned_points(text, rounds=4, shuffle=True)

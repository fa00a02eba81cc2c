"""How a sweep hands its runs to workers: jobs of one run or of a batch (``sweep.task``), and
what a worker death or a time limit does to a batch (``sweep.local``)."""

from __future__ import annotations

import math
from concurrent.futures.process import BrokenProcessPool

import pytest

from bandsweep.engine.params import Params
from bandsweep.sweep import local, task
from bandsweep.sweep.task import jobs_of, run_job, run_task


def tasks_of(params: list[Params], snapshots=()):
    return [(f"r{k}", p.to_dict(), tuple(snapshots)) for k, p in enumerate(params)]


SMALL = dict(nx=8, ny=8, steps=60, warmup=30)


def test_runs_that_differ_only_in_seed_share_a_job():
    grid = [Params(**SMALL, F2=f2, seed=s) for f2 in (0.0, 0.5) for s in range(5)]
    jobs = jobs_of(tasks_of(grid), batch=16, workers=1)
    assert [[run_id for run_id, _, _ in job] for job in jobs] == [
        ["r0", "r1", "r2", "r3", "r4"], ["r5", "r6", "r7", "r8", "r9"],
    ]  # fmt: skip
    # at most batch a job, and at least one job per worker where there are runs enough
    assert [len(job) for job in jobs_of(tasks_of(grid), batch=2, workers=1)] == [2, 2, 1] * 2
    assert [len(job) for job in jobs_of(tasks_of(grid), batch=16, workers=2)] == [3, 2] * 2
    assert all(len(job) == 1 for job in jobs_of(tasks_of(grid), batch=1))


def test_what_cannot_batch_runs_alone():
    wide = [Params(**{**SMALL, "nx": 65}, seed=s) for s in range(3)]
    cubic = [Params(**SMALL, lattice="cubic", nz=3, seed=s) for s in range(3)]
    extended = [Params(**SMALL, max_steps=240, seed=s) for s in range(3)]
    for params in (wide, cubic, extended):
        assert [len(job) for job in jobs_of(tasks_of(params))] == [1, 1, 1]
    snapshots = tasks_of([Params(**SMALL, seed=s) for s in range(3)], snapshots=(10,))
    assert [len(job) for job in jobs_of(snapshots)] == [1, 1, 1]


def test_a_batch_job_gives_each_run_its_record_alone():
    job = tuple(tasks_of([Params(**SMALL, seed=s) for s in (3, 4, 5)]))
    together = run_job(job)
    alone = [run_task(*args) for args in job]
    for mine, its in zip(together, alone, strict=True):
        assert mine["run_id"] == its["run_id"] and mine["status"] == its["status"] == "ok"
        assert mine["metrics"].keys() == its["metrics"].keys()
        for key, value in its["metrics"].items():
            nan = isinstance(value, float) and math.isnan(value)
            assert mine["metrics"][key] == value or (nan and math.isnan(mine["metrics"][key]))


def test_a_batch_that_raises_is_run_again_run_by_run(monkeypatch):
    def broken(params, **kw):
        raise RuntimeError("the batch kernel broke")

    monkeypatch.setattr(task, "simulate_batch", broken)
    job = tuple(tasks_of([Params(**SMALL, seed=s) for s in (1, 2)]))
    records = run_job(job)
    assert [r["run_id"] for r in records] == ["r0", "r1"]
    assert [r["status"] for r in records] == ["ok", "ok"]


def test_a_worker_death_in_a_batch_isolates_the_run_that_caused_it():
    jobs = [(("a", {}, ()), ("b", {}, ()), ("c", {}, ())), (("d", {}, ()),)]
    submissions = []

    def submit(part):
        submissions.append([[run_id for run_id, _, _ in job] for job in part])
        for job in part:
            if any(run_id == "b" for run_id, _, _ in job):
                raise BrokenProcessPool("worker died")  # "b" kills every worker it is on
            for run_id, _, _ in job:
                yield {"run_id": run_id, "status": "ok"}

    records = list(local.surviving_worker_deaths(jobs, submit))
    assert sorted(r["run_id"] for r in records if r["status"] == "ok") == ["a", "c", "d"]
    [dead] = [r for r in records if r["status"] == "failed"]
    assert dead["run_id"] == "b" and "worker process died" in dead["error"]
    assert submissions[0] == [["a", "b", "c"], ["d"]]  # then halves, then the batch's runs


def test_a_batch_past_its_time_limit_is_run_again_run_by_run():
    # "a" hangs: its batch times out, then "a" alone; "b", its batch-mate, completes
    jobs = [(("a", {}, ()), ("b", {}, ())), (("c", {}, ()),)]
    submissions = []

    def submit(part):
        submissions.append([[run_id for run_id, _, _ in job] for job in part])
        for job in part:
            if job[0][0] == "a":
                raise local.RunTimedOut("a", f"timed out: {len(job)} runs", 12.0)
            for run_id, _, _ in job:
                yield {"run_id": run_id, "status": "ok"}

    records = list(local.surviving_worker_deaths(jobs, submit))
    by_run = {r["run_id"]: r for r in records}
    assert by_run["a"]["status"] == "failed" and by_run["a"]["error"] == "timed out: 1 runs"
    assert by_run["b"]["status"] == by_run["c"]["status"] == "ok" and len(records) == 3
    assert submissions == [[["a", "b"], ["c"]], [["c"], ["a"], ["b"]], [["b"]]]


def test_the_batch_option_is_checked():
    from bandsweep.sweep.runner import SweepOptions

    with pytest.raises(ValueError, match="batch=0 must be an integer >= 1"):
        SweepOptions(batch=0)


def test_a_batch_counts_its_runs_memory_once_with_the_process_baseline():
    from bandsweep.engine import limits

    p = Params(**SMALL)
    one = limits.run_memory(p)
    assert limits.batch_memory(p, 1) == one
    per_run = limits.batch_memory(p, 2) - one  # the arrays and series, not the interpreter
    assert 0 < per_run < one and limits.batch_memory(p, 4) == one + 3 * per_run
    with pytest.raises(limits.LimitError, match="a batch of 4 runs with"):
        limits.check_run_memory(p, limits.batch_memory(p, 4) - 1, runs=4)
    assert limits.check_run_memory(p, limits.batch_memory(p, 4), runs=4) > one


# -- faults in batches, on real workers: only the run at fault fails -------------------------
BATCHED = """\
seed = 3
replicates = 3
[base]
nx = 8
ny = 8
steps = 200
warmup = 100
[grid]
F2_over_F1 = [0.0, 1.0]
"""


def faulty_sweep(tmp_path, fault: str, **options):
    from bandsweep.sweep import runner
    from bandsweep.sweep.spec import expand, load_sweep

    from faulty import FaultyTask

    path = tmp_path / "batched.toml"
    path.write_text(BATCHED)
    sweep = load_sweep(path)
    victim = expand(sweep)[1].run_id  # a replicate of the first grid point: in a batch of 3
    outcome = runner.run_sweep(
        sweep, tmp_path / "out", quiet=True, task=FaultyTask({victim: fault}), **options
    )
    return outcome, victim


@pytest.mark.parametrize("fault", ["exit", "stop"])
def test_a_run_that_kills_or_hangs_its_loky_worker_in_a_batch_fails_alone(tmp_path, fault):
    # the batch is run again run by run: its other runs complete, the run at fault is
    # recorded with a run's own reason and limit
    outcome, victim = faulty_sweep(
        tmp_path, fault, jobs=2, run_timeout=3.0, run_timeout_factor=1e-6
    )
    assert outcome.counts == {"ok": 5, "failed": 1} and list(outcome.errors) == [victim]
    expected = "timed out: no result after" if fault == "stop" else "worker process died"
    assert outcome.errors[victim].startswith(expected)
    if fault == "stop":
        assert "above its limit of 3 s" in outcome.errors[victim]


@pytest.mark.slow
def test_a_run_that_kills_its_dask_worker_in_a_batch_fails_alone(tmp_path):
    distributed = pytest.importorskip("distributed")
    import dask

    config = dask.config.set({"distributed.scheduler.allowed-failures": 0})
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    with config, cluster:
        outcome, victim = faulty_sweep(tmp_path, "exit", scheduler=cluster.scheduler_address)
    assert outcome.counts == {"ok": 5, "failed": 1} and list(outcome.errors) == [victim]
    assert "KilledWorker" in outcome.errors[victim]


def test_a_batch_job_waits_for_its_runs_together_at_least_the_floor():
    # not a floor per run: 16 small runs wait 600 s, as one does
    timeout = local.RunTimeout(factor=20.0, floor=600.0)
    assert timeout.job_seconds([Params(**SMALL)] * 16) == timeout.seconds(Params(**SMALL)) == 600
    long = local.RunTimeout(factor=1e4, floor=600.0)
    big = Params(nx=32, ny=32, steps=20000)
    assert long.seconds(big) > 600
    assert long.job_seconds([big] * 4) == pytest.approx(4 * long.seconds(big))

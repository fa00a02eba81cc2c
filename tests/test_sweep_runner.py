"""Executing sweeps: backends agree bit for bit, interruptions lose nothing, failures are kept."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from bandsweep.sweep import runner, store
from bandsweep.sweep.manifest import write_manifest
from bandsweep.sweep.parts import provenance_of
from bandsweep.sweep.schema import TIMING_COLUMNS
from bandsweep.sweep.spec import expand, load_sweep

from faulty import FaultyTask

# Six runs on tiny lattices; the F2/F1 ratio moves the band, so the runs really differ.
TINY = """\
seed = 11
replicates = 2
[base]
nx = 8
ny = 8
steps = 80
warmup = 40
F1 = 1.0
[grid]
F2_over_F1 = [0.0, 0.5, 1.0]
"""
N_RUNS = 6


def comparable(frame: pd.DataFrame) -> pd.DataFrame:
    """A runs table without the columns that differ between identical runs (timing)."""
    return frame.drop(columns=list(TIMING_COLUMNS))


def assert_same_tables(out: Path, reference: Path) -> None:
    pd.testing.assert_frame_equal(
        comparable(store.load(out)), comparable(store.load(reference)), check_exact=True
    )
    pd.testing.assert_frame_equal(
        store.load_profiles(out), store.load_profiles(reference), check_exact=True
    )


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sweeps") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def reference(tiny_file, tmp_path_factory) -> Path:
    """The tiny sweep run serially, uninterrupted, every run alone (``batch=1``): what every
    other path, batched by default, must reproduce."""
    out = tmp_path_factory.mktemp("reference") / "out"
    outcome = runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True, batch=1)
    assert outcome.counts == {"ok": N_RUNS} and outcome.exit_code == 0
    return out


def test_serial_reference_is_complete(reference):
    runs = store.load(reference)
    assert len(runs) == N_RUNS and (runs["status"] == "ok").all()
    # a centre is a measurement or missing for a stated reason (a band at a wall, a fit bound)
    explained = runs["fit_on_bound"].astype(bool) | (runs["band_at_wall"] != "")
    assert (runs["band_center"].notna() | explained).all()
    assert runs.loc[runs["F2_over_F1"] > 0, "band_center"].notna().all()
    assert len(store.load_profiles(reference)) == N_RUNS * 8


def test_serial_batches_give_the_tables_of_runs_alone(tiny_file, reference, tmp_path):
    # the replicates of each grid point advance as one batch of two
    outcome = runner.run_sweep(load_sweep(tiny_file), tmp_path / "out", jobs=1, quiet=True)
    assert outcome.counts == {"ok": N_RUNS}
    assert_same_tables(tmp_path / "out", reference)


def test_two_workers_give_identical_tables(tiny_file, reference, tmp_path):
    outcome = runner.run_sweep(load_sweep(tiny_file), tmp_path / "out", jobs=2, quiet=True)
    assert outcome.counts == {"ok": N_RUNS}
    assert_same_tables(tmp_path / "out", reference)


def test_dask_gives_the_local_tables(tiny_file, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    # threads in this process: quick to start, and the task function is the one loky runs
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        outcome = runner.run_sweep(
            load_sweep(tiny_file), tmp_path / "out", scheduler=cluster.scheduler_address,
            quiet=True,
        )  # fmt: skip
    assert outcome.counts == {"ok": N_RUNS}
    assert_same_tables(tmp_path / "out", reference)
    assert store.read_manifest(tmp_path / "out")["sessions"][0]["scheduler"].startswith("inproc")


def test_an_unreachable_or_empty_scheduler_is_refused():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0")
    with cluster, pytest.raises(runner.SchedulerError, match="no Dask worker"):
        runner.connect(cluster.scheduler_address, wait=1.0)
    with pytest.raises(runner.SchedulerError, match="cannot reach"):
        runner.connect("tcp://127.0.0.1:9", wait=1.0)


def test_sigkill_then_resume_gives_the_uninterrupted_tables(tiny_file, reference, tmp_path):
    out = tmp_path / "out"
    # serial: only the parent ever writes parts, so the worker count does not matter here
    command = [sys.executable, "-m", "bandsweep", "sweep", str(tiny_file), "--out", str(out),
               "--jobs", "1", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(
        command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    try:
        while not store.part_files(out / "runs"):
            assert proc.poll() is None, f"sweep ended before writing a part: {proc.stderr.read()}"
            assert time.monotonic() < deadline, "no part written within 120 s"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and any child, at once
        proc.wait()
        proc.stderr.close()
    for path in store.part_files(out / "runs"):  # every visible part is a whole file
        pq.read_table(path)
    assert len(store.load(out)) < N_RUNS, "killed too late to test a resume"
    outcome = runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True)
    assert outcome.skipped >= 1 and outcome.skipped + outcome.counts["ok"] == N_RUNS
    assert_same_tables(out, reference)
    assert not any(p.name.startswith(".tmp-") for p in (out / "runs").iterdir())
    sessions = store.read_manifest(out)["sessions"]
    assert [s["status"] for s in sessions] == ["running", "completed"]  # the kill left "running"


FAULTY = """\
seed = 3
[base]
nx = 8
ny = 8
steps = 200
warmup = 100
model = "complete-literal"
[grid]
c1 = [0.0, 0.01, 0.02, 0.03, 2.0]  # c1 = 2 makes the printed equations diverge in ~100 steps
"""


def test_failures_are_recorded_and_the_rest_completes(tmp_path):
    path = tmp_path / "faulty.toml"
    path.write_text(FAULTY)
    sweep = load_sweep(path)
    runs = expand(sweep)
    raising, dying = runs[0].run_id, runs[2].run_id
    # one task raises, another kills its worker process
    faulty = FaultyTask({raising: "raise", dying: "exit"})
    outcome = runner.run_sweep(sweep, tmp_path / "out", jobs=2, quiet=True, task=faulty)
    assert outcome.counts == {"ok": 2, "diverged": 1, "failed": 2}
    assert outcome.exit_code == 1
    assert len(store.load(tmp_path / "out")) == 3  # the runs table: ok and diverged runs
    table = store.load(tmp_path / "out", failed=True).set_index("run_id")
    assert table.loc[raising, "status"] == "failed"
    assert "RuntimeError: injected test fault" in table.loc[raising, "error"]
    assert (
        table.loc[dying, "status"] == "failed"
        and "worker process died" in table.loc[dying, "error"]
    )
    diverged = table[table.c1 == 2.0].iloc[0]
    assert diverged["status"] == "diverged" and diverged["steps_done"] < 200
    assert "exceeded" in diverged["error"]
    assert pd.isna(table.loc[raising, "band_center"])

    again = runner.run_sweep(sweep, tmp_path / "out", jobs=1, quiet=True)
    assert again.skipped == 3 and again.counts == {"ok": 2}  # only the failed runs ran again
    assert (store.load(tmp_path / "out", failed=True)["status"] != "failed").all()
    assert set(store.load_failures(tmp_path / "out")["run_id"]) == {raising, dying}


@pytest.mark.slow
def test_a_task_that_kills_dask_workers_is_recorded_as_failed(tmp_path):
    distributed = pytest.importorskip("distributed")
    import dask

    path = tmp_path / "faulty.toml"
    path.write_text(FAULTY)
    sweep = load_sweep(path)
    dying = expand(sweep)[2].run_id
    # real worker processes (the fault only kills a process other than this one); the
    # scheduler gives up on a task after its first worker death
    config = dask.config.set({"distributed.scheduler.allowed-failures": 0})
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    with config, cluster:
        outcome = runner.run_sweep(
            sweep, tmp_path / "out", scheduler=cluster.scheduler_address, quiet=True,
            task=FaultyTask({dying: "exit"}),
        )  # fmt: skip
    assert outcome.counts == {"ok": 3, "diverged": 1, "failed": 1}
    assert "KilledWorker" in outcome.errors[dying]


def test_rerun_skips_done_runs_and_force_replaces_the_parts(tiny_file, reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    old_parts = {p.name for p in store.part_files(out / "runs")}
    again = runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True)
    assert again.skipped == N_RUNS and not again.counts
    forced = runner.run_sweep(
        load_sweep(tiny_file), out, jobs=1, quiet=True, force=True, flush_every=2
    )
    assert forced.counts == {"ok": N_RUNS} and forced.skipped == 0
    new_parts = {p.name for p in store.part_files(out / "runs")}
    assert len(new_parts) == 3 and not new_parts & old_parts
    assert {p.name for p in store.part_files(out / "profiles")} == new_parts
    assert_same_tables(out, reference)
    manifest = store.read_manifest(out)
    assert len(manifest["sessions"]) == 3 and manifest["superseded_parts"] == []


def test_an_interrupted_force_is_carried_on_by_the_next_run(tiny_file, reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    manifest = store.read_manifest(out)  # as a --force killed before any run completed
    manifest["superseded_parts"] = [p.name for p in store.part_files(out / "runs")]
    write_manifest(out, manifest)
    outcome = runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True)
    assert outcome.counts == {"ok": N_RUNS}
    assert not set(manifest["superseded_parts"]) & {p.name for p in store.part_files(out / "runs")}
    assert_same_tables(out, reference)


def test_another_root_seed_is_refused_before_anything_runs(tiny_file, reference, tmp_path):
    other = tmp_path / "tiny.toml"
    other.write_text(TINY.replace("seed = 11", "seed = 12"))
    before = sorted(p.name for p in (reference / "runs").iterdir())
    with pytest.raises(store.StoreError, match="another root seed"):
        runner.run_sweep(load_sweep(other), reference, jobs=1, quiet=True)
    assert sorted(p.name for p in (reference / "runs").iterdir()) == before


def test_manifest_and_part_metadata_hold_the_provenance(tiny_file, reference):
    manifest = store.read_manifest(reference)
    (session,) = manifest["sessions"]
    assert manifest["sweep_files"] == {session["sweep_sha256"]: TINY}  # the text, once
    assert "sweep_text" not in session and session["status"] == "completed"
    assert session["root_seed"] == 11 and session["counts"]["ok"] == N_RUNS
    recorded = {"bandsweep", "numpy", "numba", "scipy", "emcee", "git_commit"}
    assert set(session["versions"]) >= recorded
    assert session["started_at"] <= session["ended_at"]
    part = store.part_files(reference / "runs")[0]
    meta = provenance_of(part)
    assert meta["sweep_sha256"] == session["sweep_sha256"] and "sweep_text" not in meta
    json.dumps(meta)


def test_plain_pandas_reads_the_tables(reference):
    runs = pd.read_parquet(reference / "runs")
    assert len(runs) == N_RUNS and {"run_id", "F2_over_F1", "band_center"} <= set(runs.columns)
    assert len(pd.read_parquet(reference / "profiles")) == N_RUNS * 8


def test_progress_lines_without_a_terminal_and_quiet():
    stream = io.StringIO()
    progress = runner.Progress(20, stream=stream)
    for _ in range(20):
        progress.update("ok")
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("bandsweep: 20/20 runs (20 ok)")
    assert "eta" in lines[0] and "runs/s" in lines[0]
    quiet = io.StringIO()
    progress = runner.Progress(20, stream=quiet, quiet=True)
    progress.update("ok")
    assert quiet.getvalue() == ""


def test_chunk_size_bounds():
    assert runner.chunk_size(1) == 1 and runner.chunk_size(6) == 1
    assert runner.chunk_size(200) == 10 and runner.chunk_size(10**6) == runner.MAX_CHUNK_RUNS

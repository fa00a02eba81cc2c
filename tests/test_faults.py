"""Faults a careless user finds (issue 14) and one row per run for every reader (issue 13).

The fault matrix kills a sweep (SIGKILL from a replaced ``write.checkpoint``, see
``tests/faulty.py``) at each point of a chunk write, truncates a part, flips a bit, fills
the disk and fails a ``--force`` rerun, on a tiny sweep. After each fault, the resumed
directory's tables, read by ``bandsweep.load`` and by ``pd.read_parquet``, equal those of an
uninterrupted run; a fault that cannot be undone is reported in one line with its runs.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from bandsweep import cli
from bandsweep.sweep import chunks, local, parts, runner, store, write
from bandsweep.sweep.manifest import write_manifest
from bandsweep.sweep.parts import DAMAGE_ERRORS, METADATA_KEY, locked, read_part, write_part
from bandsweep.sweep.resume import reconcile
from bandsweep.sweep.schema import TIMING_COLUMNS
from bandsweep.sweep.spec import expand, load_sweep
from bandsweep.sweep.write import write_chunk

from faulty import STOP, FaultyTask, NewerTask, chunk_writes, kill_at

TINY = """\
seed = 5
[base]
nx = 4
ny = 8
steps = 40
warmup = 20
F1 = 1.0
[grid]
F2_over_F1 = [0.0, 1.0]
"""
N_RUNS = 2  # a run costs a fraction of a second
NY = 8


def sweep_file(tmp_path_factory, name: str, text: str) -> Path:
    path = tmp_path_factory.mktemp(name) / f"{name}.toml"
    path.write_text(text)
    return path


def reference_run(path: Path, tmp_path_factory, name: str, n_runs: int, **options) -> Path:
    """An uninterrupted sweep of ``path``: the tables every faulty one must end up equal to."""
    out = tmp_path_factory.mktemp(name) / "out"
    outcome = runner.run_sweep(load_sweep(path), out, jobs=1, quiet=True, **options)
    assert outcome.counts == {"ok": n_runs}
    return out


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory) -> Path:
    return sweep_file(tmp_path_factory, "tiny", TINY)


@pytest.fixture(scope="module")
def reference(tiny_file, tmp_path_factory) -> Path:
    return reference_run(tiny_file, tmp_path_factory, "reference", N_RUNS)


def copy_of(reference: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    return out


def plain(out: Path, table: str) -> pd.DataFrame:
    """A table as pandas reads the directory (the read docs/sweeps.md shows)."""
    frame = pd.read_parquet(out / table)
    keys = ["run_id", "row"] if table == "profiles" else ["run_id"]
    frame = frame.drop(columns=[c for c in TIMING_COLUMNS if c in frame])
    return frame.sort_values(keys).reset_index(drop=True)


def assert_like_reference(out: Path, reference: Path) -> None:
    """The visible tables equal the uninterrupted run's, for load and for pd.read_parquet."""
    timing = list(TIMING_COLUMNS)
    pd.testing.assert_frame_equal(
        store.load(out).drop(columns=timing), store.load(reference).drop(columns=timing)
    )
    pd.testing.assert_frame_equal(store.load_profiles(out), store.load_profiles(reference))
    for table in ("runs", "profiles"):
        frame = plain(out, table)
        pd.testing.assert_frame_equal(frame, plain(reference, table), check_exact=True)
    assert len(plain(out, "runs")) == N_RUNS and len(plain(out, "profiles")) == N_RUNS * NY


def resume(tiny_file: Path, out: Path, **options):
    return runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True, **options)


def sweep_command(tiny_file: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "bandsweep", "sweep", str(tiny_file), "--out", str(out),
            "--quiet", *extra]  # fmt: skip


def killed_at(point: str, tiny_file: Path, out: Path, force: bool = False) -> int:
    """Run the sweep in a forked child (kernels already loaded: fast) that SIGKILLs itself at
    ``point`` of its first chunk write; returns the child's exit code."""

    def child() -> None:
        write.checkpoint = kill_at(point)  # this forked child's own module
        runner.run_sweep(load_sweep(tiny_file), out, jobs=1, quiet=True, force=force)
        os._exit(0)

    process = multiprocessing.get_context("fork").Process(target=child)
    process.start()
    process.join(120)
    return process.exitcode


needs_fork = pytest.mark.skipif(
    "fork" not in multiprocessing.get_all_start_methods(), reason="needs fork"
)


# -- the fault matrix -----------------------------------------------------------------------------
@needs_fork
@pytest.mark.parametrize("point", write.CHUNK_POINTS)
def test_kill_9_at_each_point_of_a_chunk_write_of_a_force(tiny_file, reference, tmp_path, point):
    out = copy_of(reference, tmp_path)
    assert killed_at(point, tiny_file, out, force=True) == -signal.SIGKILL
    outcome = resume(tiny_file, out)  # no --force: the manifest and the parts carry it on
    assert outcome.counts["ok"] >= N_RUNS - 1 and outcome.counts["failed"] == 0
    assert_like_reference(out, reference)
    forced_at = store.read_manifest(out)["sessions"][1]["started_at"]
    assert (store.load(out)["completed_at"] >= pd.Timestamp(forced_at)).all()  # all redone


@needs_fork
def test_kill_9_between_profiles_and_runs_leaves_no_row_for_pandas(tiny_file, reference, tmp_path):
    # issue 13: profiles parts left without a runs part were read by pd.read_parquet
    out = tmp_path / "out"
    for _ in range(3):  # every kill leaves an orphan profiles part; each resume removes it
        assert killed_at("profiles-renamed", tiny_file, out) == -signal.SIGKILL
        assert len(store.part_files(out / "profiles")) == len(store.part_files(out / "runs")) + 1
    resume(tiny_file, out)
    profiles = pd.read_parquet(out / "profiles")
    assert len(profiles) == N_RUNS * NY and not profiles.duplicated(["run_id", "row"]).any()
    assert_like_reference(out, reference)


def first_part(out: Path, table: str = "runs") -> Path:
    return store.part_files(out / table)[0]


def test_a_truncated_part_is_named_quarantined_and_recomputed(
    tiny_file, reference, tmp_path, capsys
):
    out = copy_of(reference, tmp_path)
    part = first_part(out)
    (held,) = pq.read_table(part)["run_id"].to_pylist()
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    with pytest.warns(store.StoreWarning, match=f"damaged.*1 runs: {held}"):
        assert held not in set(store.load(out)["run_id"])  # load: no traceback, the run named
    stream = _Stream()
    outcome = resume(tiny_file, out, stream=stream)
    (line,) = [line for line in stream.lines if "damaged" in line]
    assert held in line and "quarantine/" in line and "recomputed" in line
    assert outcome.counts == {"ok": 1} and outcome.skipped == N_RUNS - 1
    assert (out / "quarantine" / "runs" / part.name).exists()  # kept aside, not deleted
    assert (out / "quarantine" / "profiles" / part.name).exists()
    assert_like_reference(out, reference)


@pytest.mark.parametrize("table", ["runs", "profiles"])
def test_a_bit_flip_in_a_value_is_caught_by_the_page_checksums(
    tiny_file, reference, tmp_path, table
):
    out = copy_of(reference, tmp_path)
    part = first_part(out, table)
    column = "band_center" if table == "runs" else "rate"
    meta = pq.ParquetFile(part).metadata.row_group(0)
    (chunk,) = [
        meta.column(i) for i in range(meta.num_columns) if meta.column(i).path_in_schema == column
    ]
    data = bytearray(part.read_bytes())
    data[chunk.data_page_offset + chunk.total_compressed_size - 2] ^= 0x10  # inside the values
    part.write_bytes(bytes(data))
    with pytest.raises(DAMAGE_ERRORS):  # never a silently different value
        read_part(part)
    stream = _Stream()
    outcome = resume(tiny_file, out, stream=stream)
    assert outcome.counts == {"ok": 1} and any("damaged" in line for line in stream.lines)
    assert_like_reference(out, reference)


def test_a_full_disk_mid_sweep_is_one_line_the_session_ends_and_resume_completes(
    tiny_file, reference, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "out"
    # the second chunk write fails
    monkeypatch.setattr(chunks, "write_chunk", chunk_writes(write_chunk, nospace=2))
    code = cli.main(["sweep", str(tiny_file), "--out", str(out), "--jobs", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "No space left on device" in err and "can be resumed" in err
    (session,) = store.read_manifest(out)["sessions"]
    assert session["status"] == "failed" and "No space" in session["error"]
    runs = {p.name for p in store.part_files(out / "runs")}
    assert len(runs) == 1 and {p.name for p in store.part_files(out / "profiles")} == runs
    assert not [p for p in (out / "profiles").iterdir() if p.name.startswith(".")]
    monkeypatch.undo()
    assert resume(tiny_file, out).skipped == 1
    assert_like_reference(out, reference)


def test_a_failure_of_the_last_flush_is_reported_too(tiny_file, tmp_path, monkeypatch):
    monkeypatch.setattr(chunks, "write_chunk", chunk_writes(write_chunk, nospace=1))
    with pytest.raises(runner.WriteError, match=f"{N_RUNS} completed runs were not saved"):
        resume(tiny_file, tmp_path / "out", flush_every=100)  # one write: the final flush
    assert store.read_manifest(tmp_path / "out")["sessions"][0]["status"] == "failed"


def test_an_immutable_runs_directory_is_one_line_and_leaves_no_orphan(tiny_file, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    if subprocess.run(["chattr", "+i", str(out / "runs")], capture_output=True).returncode:
        pytest.skip("chattr +i is not available here")
    try:
        code = cli.main(["sweep", str(tiny_file), "--out", str(out), "--jobs", "1", "--quiet"])
    finally:
        subprocess.run(["chattr", "-i", str(out / "runs")], check=True)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "Operation not permitted" in err and "can be resumed" in err
    assert store.read_manifest(out)["sessions"][0]["status"] == "failed"
    assert store.part_files(out / "profiles") == []  # the chunk's profiles were taken back
    assert not [p for p in (out / "profiles").iterdir() if p.name.startswith(".tmp-")]


def test_a_failed_force_rerun_never_replaces_a_done_result(
    tiny_file, reference, tmp_path, monkeypatch
):
    out = copy_of(reference, tmp_path)
    victim = expand(load_sweep(tiny_file))[0].run_id
    before = store.load(out).set_index("run_id").loc[victim]
    outcome = resume(tiny_file, out, force=True, task=FaultyTask({victim: "raise"}))
    assert outcome.counts == {"ok": N_RUNS - 1, "failed": 1} and outcome.exit_code == 1
    after = store.load(out).set_index("run_id").loc[victim]
    assert after["status"] == "ok" and after["completed_at"] == before["completed_at"]
    assert after["band_center"] == before["band_center"]
    assert list(store.load_failures(out)["run_id"]) == [victim]
    assert_like_reference(out, reference)
    assert store.read_manifest(out)["force_since"] is not None  # the --force is not finished
    again = resume(tiny_file, out)  # carries the --force on: only the victim is left to redo
    assert again.counts == {"ok": 1} and store.read_manifest(out)["force_since"] is None
    assert (store.load(out)["completed_at"] > before["completed_at"]).all()
    assert_like_reference(out, reference)


class _Stream:
    """A progress stream that keeps its lines (not a terminal)."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._text = ""

    def write(self, text: str) -> None:
        self._text += text
        *done, self._text = self._text.split("\n")
        self.lines += done

    def flush(self) -> None:
        pass


# -- --force and the manifest ---------------------------------------------------------------------
def interrupted_after(n: int):
    """A task for the serial path that raises KeyboardInterrupt at its (n+1)-th run."""
    calls = {"n": 0}

    def counted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > n:
            raise KeyboardInterrupt
        return runner.run_task(*args, **kwargs)

    return counted


def test_an_interrupted_force_resumed_without_its_manifest_recomputes_the_rest(
    tiny_file, reference, tmp_path
):
    out = copy_of(reference, tmp_path)
    with pytest.raises(KeyboardInterrupt):
        resume(tiny_file, out, force=True, flush_every=1, task=interrupted_after(1))
    (out / "manifest.json").unlink()
    outcome = resume(tiny_file, out)
    assert outcome.skipped == 1 and outcome.counts == {"ok": N_RUNS - 1}  # not "all done"
    assert len(store.part_files(out / "runs")) == N_RUNS  # every old part has been replaced
    assert_like_reference(out, reference)


@pytest.mark.parametrize("manifest", ["kept", "lost"])
def test_an_interrupted_force_then_another_sweep_file_deletes_no_done_row(
    tiny_file, reference, tmp_path, manifest
):
    # issue 22, item 2: the other file's session finished the force and dropped the rows of
    # the runs it does not have, done rows the force had not recomputed yet
    out = copy_of(reference, tmp_path)
    with pytest.raises(KeyboardInterrupt):
        resume(tiny_file, out, force=True, flush_every=1, task=interrupted_after(1))
    forced_at = pd.Timestamp(store.read_manifest(out)["force_since"])
    runs = store.load(out)
    (redone,) = runs.loc[runs["completed_at"] >= forced_at, "F2_over_F1"]
    subset = tmp_path / "subset.toml"  # the run the force redid, and only that one
    subset.write_text(TINY.replace("F2_over_F1 = [0.0, 1.0]", f"F2_over_F1 = [{redone}]"))
    if manifest == "lost":
        (out / "manifest.json").unlink()
    stream = _Stream()
    outcome = resume(subset, out, stream=stream)
    assert outcome.skipped == 1 and sum(outcome.counts.values()) == 0
    assert_like_reference(out, reference)  # both runs, the one not yet redone too
    assert any("--force" in line and "leaves it to that file" in line for line in stream.lines)
    again = resume(tiny_file, out)  # the file that started the force finishes it
    assert again.counts == {"ok": 1} and store.read_manifest(out)["force_since"] is None
    assert (store.load(out)["completed_at"] >= forced_at).all()
    assert_like_reference(out, reference)


FUTURE = "2999-01-01T00:00:00.000000+00:00"


def _force_in_the_future_of_a_part(out: Path) -> None:
    import json

    part = first_part(out)
    table = pq.read_table(part)
    provenance = json.loads(table.schema.metadata[METADATA_KEY])
    provenance["force_since"] = FUTURE
    metadata = {**table.schema.metadata, METADATA_KEY: json.dumps(provenance).encode()}
    write_part(table.replace_schema_metadata(metadata), part)


def _force_in_the_future_of_the_manifest(out: Path) -> None:
    manifest = store.read_manifest(out)
    manifest["force_since"] = FUTURE
    write_manifest(out, manifest)


@pytest.mark.parametrize(
    "damage", [_force_in_the_future_of_a_part, _force_in_the_future_of_the_manifest]
)
def test_a_force_since_in_the_future_finishes(tiny_file, reference, tmp_path, damage):
    # issue 22, item 13: every session recomputed everything and the force never finished
    out = copy_of(reference, tmp_path)
    damage(out)
    stream = _Stream()
    outcome = resume(tiny_file, out, stream=stream)
    assert any("in the future" in line and FUTURE[:10] in line for line in stream.lines)
    assert outcome.counts == {"ok": N_RUNS}  # the force taken as starting now: done once
    assert store.read_manifest(out)["force_since"] is None
    again = resume(tiny_file, out)
    assert again.skipped == N_RUNS and sum(again.counts.values()) == 0
    assert_like_reference(out, reference)


@pytest.mark.parametrize("reader", ["load", "load_profiles"])
def test_a_reader_during_a_force_sees_every_run(
    tiny_file, reference, tmp_path, monkeypatch, reader
):
    # issue 22, item 4: loads during a --force returned fewer rows, some with a false
    # "damaged" warning: the parts a reader had listed were rewritten or deleted before it
    # read them, their runs now in parts it had not listed
    import warnings

    out = copy_of(reference, tmp_path)
    listed = parts.part_files
    forced: list[Path] = []

    def listed_then_forced(directory: Path) -> list[Path]:
        files = listed(directory)
        if not forced:  # the whole --force runs between the reader's listing and its reads
            forced.append(directory)
            resume(tiny_file, out, force=True, flush_every=1)
        return files

    monkeypatch.setattr(parts, "part_files", listed_then_forced)
    with warnings.catch_warnings():
        warnings.simplefilter("error", store.StoreWarning)
        frame = getattr(store, reader)(out)
    monkeypatch.undo()
    names = [{p.name for p in _parts(d, "runs")} for d in (out, reference)]
    assert forced and names[0].isdisjoint(names[1])  # every part was rewritten or replaced
    expected = getattr(store, reader)(reference)
    timing = [c for c in TIMING_COLUMNS if c in frame]
    pd.testing.assert_frame_equal(frame.drop(columns=timing), expected.drop(columns=timing))


# -- flushing on a timer --------------------------------------------------------------------------
def test_a_done_result_is_written_on_the_timer_without_waiting_for_the_next(
    tiny_file, reference, tmp_path
):
    out = tmp_path / "out"
    seen: list[int] = []

    def second_waits_for_the_first_part(*args, **kwargs):
        if seen:  # the second run starts only once the first one is on disk
            deadline = time.monotonic() + 60
            while not store.part_files(out / "runs"):
                assert time.monotonic() < deadline, "the first result was not written"
                time.sleep(0.02)
        seen.append(1)
        return runner.run_task(*args, **kwargs)

    resume(
        tiny_file, out, flush_every=100, flush_seconds=0.2, task=second_waits_for_the_first_part
    )
    assert len(seen) == N_RUNS
    assert_like_reference(out, reference)


# -- workers, signals and the lock ----------------------------------------------------------------
def children_of(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rpartition(")")[2].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # ~15 s: two loky workers start and load the kernels
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_local_workers_end_with_their_parent_on_kill_9(tmp_path):
    out, longer = tmp_path / "out", tmp_path / "longer.toml"
    longer.write_text(TINY.replace("seed = 5", "seed = 5\nreplicates = 8"))  # 16 runs
    proc = subprocess.Popen(
        sweep_command(longer, out, "--jobs", "2"),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while len(workers) < 2 or len(store.part_files(out / "runs")) < 2:  # both are working
        assert proc.poll() is None, f"ended before the kill: {proc.stderr.read().decode()}"
        assert time.monotonic() < deadline, "no worker within 120 s"
        workers = [p for p in children_of(proc.pid) if "loky" in _cmdline(p)]
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(60)
    proc.stderr.close()
    deadline = time.monotonic() + 30
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    survivors = [p for p in workers if alive(p)]
    for pid in survivors:  # do not leave them behind if the test fails
        os.kill(pid, signal.SIGKILL)
    assert not survivors, f"workers {survivors} outlived their parent"


def session_of(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[3])
    except (OSError, ValueError, IndexError):
        return None


def in_session(sid: int) -> list[int]:
    """Live processes of session ``sid`` (a sweep started in a new session, and what it
    started: workers and loky's resource tracker, whoever their parent is now)."""
    pids = [int(e.name) for e in Path("/proc").iterdir() if e.name.isdigit()]
    return [pid for pid in pids if pid != sid and session_of(pid) == sid and alive(pid)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_workers_orphaned_while_they_start_exit_with_their_resource_tracker(tmp_path):
    # issue 22, item 11: a worker whose parent was killed before its initializer ran returned
    # without watching and lived on (with loky's resource tracker) for the idle timeout
    out, longer = tmp_path / "out", tmp_path / "longer.toml"
    longer.write_text(TINY.replace("seed = 5", "seed = 5\nreplicates = 8"))
    proc = subprocess.Popen(
        sweep_command(longer, out, "--jobs", "2"),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    try:
        while not any("loky" in _cmdline(p) and "resource_tracker" not in _cmdline(p)
                      for p in children_of(proc.pid)):  # fmt: skip
            assert proc.poll() is None, f"ended before the kill: {proc.stderr.read().decode()}"
            assert time.monotonic() < deadline, "no worker within 120 s"
            time.sleep(0.01)
    finally:  # a worker is starting: its initializer has not run yet (or the test failed)
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(60)
    proc.stderr.close()
    # a worker exits when its start-up reaches the initializer (its imports: seconds, more on
    # a loaded machine); orphans used to live for loky's idle timeout, 300 s
    deadline = time.monotonic() + 60
    while in_session(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    survivors = {pid: _cmdline(pid) for pid in in_session(proc.pid)}
    for pid in survivors:  # do not leave them behind if the test fails
        os.kill(pid, signal.SIGKILL)
    assert not survivors, f"processes outlived their parent: {survivors}"
    shm = Path("/dev/shm")  # the trackers, gone last, removed the semaphores of the session
    ours = (f"loky-{proc.pid}-", f"folder_{proc.pid}_")  # semaphores, joblib's memmap folders
    leaked = (
        [e.name for e in shm.iterdir() if any(o in e.name for o in ours)] if shm.is_dir() else []
    )
    assert not leaked


@needs_fork
def test_sigterm_saves_the_completed_runs_and_ends_the_session(tiny_file, reference, tmp_path):
    out, log = tmp_path / "out", tmp_path / "stderr.txt"

    def child() -> None:  # the command, SIGTERMed by the hook once its first chunk is written
        with open(log, "w") as fh:
            os.dup2(fh.fileno(), 2)
            sys.stderr = os.fdopen(2, "w", closefd=False)
            chunks.write_chunk = chunk_writes(write_chunk, term_after=1)  # this child's
            code = cli.main(["sweep", str(tiny_file), "--out", str(out), "--jobs", "1", "--quiet"])
            sys.stderr.flush()
        os._exit(code)

    process = multiprocessing.get_context("fork").Process(target=child)
    process.start()
    process.join(120)
    err = log.read_text()
    assert process.exitcode == 128 + signal.SIGTERM, err
    assert "terminated" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "again to resume" in err
    (session,) = store.read_manifest(out)["sessions"]
    assert session["status"] == "interrupted" and session["ended_at"]
    assert resume(tiny_file, out).skipped == 1
    assert_like_reference(out, reference)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return ""


@pytest.mark.slow  # ~15 s: two loky workers start and load the kernels
def test_a_stopped_worker_times_its_run_out_and_the_sweep_goes_on(
    tiny_file, reference, tmp_path, monkeypatch
):
    # issue 22, item 12: a SIGSTOPped worker made the sweep wait for ever, in silence
    monkeypatch.setattr(local, "WAIT_NOTE_SECONDS", 0.5)
    victim = expand(load_sweep(tiny_file))[0].run_id
    out, stream = tmp_path / "out", _Stream()
    t0 = time.monotonic()
    outcome = runner.run_sweep(
        load_sweep(tiny_file), out, jobs=2, stream=stream, run_timeout=3.0,
        run_timeout_factor=1.0, task=FaultyTask({victim: STOP}),
    )  # fmt: skip
    assert time.monotonic() - t0 < 120
    assert outcome.counts == {"ok": N_RUNS - 1, "failed": 1}
    assert outcome.errors[victim].startswith("timed out: no result after 3 s")
    assert any("waiting: 1 runs running" in line and victim in line for line in stream.lines)
    failures = store.load_failures(out)
    assert list(failures["run_id"]) == [victim] and "timed out" in failures["error"].iloc[0]
    again = resume(tiny_file, out)  # the next session recomputes it
    assert again.counts == {"ok": 1}
    assert_like_reference(out, reference)


def test_a_run_is_timed_out_from_when_its_worker_starts_it(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(local.time, "monotonic", lambda: clock[0])
    flight = local.InFlight(n_jobs=2, limits={"a": 10.0, "b": 10.0, "c": 10.0})
    for run_id in "abc":
        flight.dispatched(run_id)
    clock[0] += 20  # the workers start: no run has started
    assert flight.overdue() is None
    flight.announced("a")
    flight.announced("b")
    clock[0] += 5
    flight.finished("b")
    flight.announced("c")  # behind "a" and "b": its clock starts now
    clock[0] += 6
    assert flight.overdue() == ("a", 11.0) and flight.running() == [("a", 11.0), ("c", 6.0)]
    flight.finished("a")
    assert flight.overdue() is None
    clock[0] += local.WORKER_START_SECONDS + 10  # "c" never said it started: timed out too
    flight.started.clear()
    assert flight.overdue() is not None


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"run_timeout": 0}, "run_timeout=0 must be"),
        ({"run_timeout": float("nan")}, "run_timeout=nan must be"),
        ({"run_timeout_factor": -1.0}, "run_timeout_factor=-1.0 must be"),
        ({"run_timeout": "10"}, "run_timeout='10' must be"),
    ],
)
def test_a_bad_run_timeout_is_refused(tiny_file, tmp_path, options, message):
    with pytest.raises(ValueError, match=message):
        runner.run_sweep(load_sweep(tiny_file), tmp_path / "out", **options)
    assert not (tmp_path / "out").exists()


def test_a_deleted_lock_file_does_not_let_a_second_sweep_in(tmp_path):
    with locked(tmp_path):
        (tmp_path / ".lock").unlink(missing_ok=True)  # what the probe did: no file to fake
        with pytest.raises(store.StoreError, match="in use"), locked(tmp_path):
            pass
    with locked(tmp_path):  # released at the end of the session
        pass


def test_a_dask_sweep_whose_workers_died_says_so_and_times_out(tiny_file, tmp_path):
    distributed = pytest.importorskip("distributed")
    runs = expand(load_sweep(tiny_file))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        stream = _Stream()
        records = runner.execute(runs, client=client, worker_timeout=1.0, stream=stream)
        first = next(records)
        assert first["status"] == "ok"
        cluster.scale(0)
        deadline = time.monotonic() + 60
        while client.nthreads() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(runner.SchedulerError, match=r"no Dask worker .* saved"):
            for _ in records:
                pass
    assert any("no Dask worker is connected" in line for line in stream.lines)


# -- bandsweep's parts and nobody else's ----------------------------------------------------------
def test_foreign_parquet_with_run_id_and_status_is_not_a_run(reference, tmp_path):
    out = copy_of(reference, tmp_path)
    foreign = pd.DataFrame({"run_id": ["x"], "status": ["ok"], "band_center": [9.0]})
    foreign.to_parquet(out / "runs" / "zz-theirs.parquet")
    with pytest.warns(store.StoreWarning, match="not a bandsweep part"):
        runs = store.load(out)
    assert len(runs) == N_RUNS and "x" not in set(runs["run_id"])
    with pytest.raises(store.StoreError, match="not a bandsweep table"):
        store.load(out / "runs" / "zz-theirs.parquet")


def snapshot_of(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in directory.rglob("*")
            if p.is_file()}  # fmt: skip


@pytest.mark.parametrize("sub", ["profiles", "runs", "quarantine", "failures"])
def test_a_symlinked_table_directory_is_refused_and_never_followed(
    tiny_file, reference, tmp_path, sub
):
    # issue 22, item 7: a resume deleted and moved files in the directory a link pointed to
    out = copy_of(reference, tmp_path)
    victim = tmp_path / "victim"
    if (out / sub).exists():
        shutil.move(out / sub, victim)
    else:
        victim.mkdir()
    (victim / ".tmp-notes").write_text("mine")
    (victim / "mydata.parquet").write_bytes(b"not parquet at all")
    shutil.copy(first_part(reference, "profiles"), victim / "part-0-0.parquet")
    (out / sub).symlink_to(victim, target_is_directory=True)
    before = snapshot_of(victim)
    code = cli.main(sweep_command(tiny_file, out)[3:])
    assert code == 2
    assert snapshot_of(victim) == before
    assert not (out / "quarantine").exists() or sub == "quarantine"


def test_only_bandsweep_temporaries_are_deleted(tiny_file, reference, tmp_path):
    # issue 22, item 7: any .tmp-* file in the sweep directory itself was deleted (--out ~)
    out = copy_of(reference, tmp_path)
    theirs = [out / ".tmp-notes", out / ".tmp-manifest.json-draft", out / "runs" / ".tmp-x"]
    for path in theirs:
        path.write_text("mine")
    ours = [out / ".tmp-manifest.json-0123abcd", out / "profiles" / ".tmp-p.parquet-89abcdef"]
    for path in ours:
        path.write_text("left by a kill")
    resume(tiny_file, out)
    assert all(path.read_text() == "mine" for path in theirs)
    assert not any(path.exists() for path in ours)


# -- partner parts paired by run_id (issue 22, item 1) -------------------------------------------
# TINY's grid, with replicates and snapshots (a partner table more to pair)
PAIRED_SWEEP = "seed = 9\nreplicates = 2\nsnapshots = [0, 40]\n" + TINY.partition("\n")[2]
N_PAIRED = 4


@pytest.fixture(scope="module")
def paired_file(tmp_path_factory) -> Path:
    return sweep_file(tmp_path_factory, "paired", PAIRED_SWEEP)


@pytest.fixture(scope="module")
def paired_reference(paired_file, tmp_path_factory) -> Path:
    # one part per run, so that parts can be renamed, swapped and deleted one run at a time
    out = reference_run(paired_file, tmp_path_factory, "paired-reference", N_PAIRED, flush_every=1)
    assert len(store.part_files(out / "runs")) == N_PAIRED
    return out


def _parts(out: Path, table: str) -> list[Path]:
    return store.part_files(out / table)


def _rename(path: Path, name: str) -> None:
    path.rename(path.with_name(name))


def _swap(a: Path, b: Path) -> None:
    tmp = a.with_name("swap")
    a.rename(tmp)
    b.rename(a)
    tmp.rename(b)


LOW = "part-0000000000000000-000000000000.parquet"
HIGH = "part-ffffffffffffffff-ffffffffffff.parquet"
SHUFFLES = {
    "runs part renamed": lambda out: _rename(_parts(out, "runs")[-1], LOW),
    "runs parts swapped": lambda out: _swap(*_parts(out, "runs")[:2]),
    "profiles part renamed": lambda out: _rename(_parts(out, "profiles")[0], HIGH),
    "profiles parts swapped": lambda out: _swap(*_parts(out, "profiles")[1:3]),
    "snapshots part renamed": lambda out: _rename(_parts(out, "snapshots")[2], LOW),
    "snapshots parts swapped": lambda out: _swap(*_parts(out, "snapshots")[:2]),
    "runs part copied after": lambda out: shutil.copy(_parts(out, "runs")[0], out / "runs" / HIGH),
}
LOSSES = {  # what cannot be paired again: the runs are recomputed
    "profiles part deleted": lambda out: _parts(out, "profiles")[1].unlink(),
    "snapshots part deleted": lambda out: _parts(out, "snapshots")[0].unlink(),
    "snapshots directory deleted": lambda out: shutil.rmtree(out / "snapshots"),
}


def assert_like_paired_reference(out: Path, reference: Path) -> None:
    timing = list(TIMING_COLUMNS)
    pd.testing.assert_frame_equal(
        store.load(out).drop(columns=timing), store.load(reference).drop(columns=timing)
    )
    pd.testing.assert_frame_equal(store.load_profiles(out), store.load_profiles(reference))
    pd.testing.assert_frame_equal(store.load_snapshots(out), store.load_snapshots(reference))
    for table, keys in (("profiles", ["run_id", "row"]), ("snapshots", ["run_id", "step", "i"])):
        frame = pd.read_parquet(out / table)  # as pandas reads the directory
        assert len(frame) == len(pd.read_parquet(reference / table))
        assert not frame.duplicated([*keys, "j"] if table == "snapshots" else keys).any()


@pytest.mark.parametrize("shuffle", sorted(SHUFFLES))
def test_a_renamed_copied_or_swapped_part_loses_nothing(
    paired_file, paired_reference, tmp_path, shuffle
):
    # the session's repair deleted rows that no longer paired up by file name, and the runs
    # stayed done: their profiles and snapshots were lost for good
    out = copy_of(paired_reference, tmp_path)
    SHUFFLES[shuffle](out)
    for reader in (store.load_profiles, store.load_snapshots):  # before any repair, too
        pd.testing.assert_frame_equal(reader(out), reader(paired_reference))
    outcome = resume(paired_file, out)
    assert outcome.skipped == N_PAIRED and sum(outcome.counts.values()) == 0
    assert_like_paired_reference(out, paired_reference)
    for table in ("profiles", "snapshots"):  # paired again by name, for every reader
        assert {p.name for p in _parts(out, table)} == {p.name for p in _parts(out, "runs")}


@pytest.mark.parametrize("loss", sorted(LOSSES))
def test_a_run_whose_profiles_or_snapshots_are_missing_is_recomputed(
    paired_file, paired_reference, tmp_path, loss
):
    out = copy_of(paired_reference, tmp_path)
    LOSSES[loss](out)
    stream = _Stream()
    outcome = resume(paired_file, out, stream=stream)
    assert any("recomputed by this session" in line for line in stream.lines), stream.lines
    assert 1 <= outcome.counts["ok"] < N_PAIRED or loss == "snapshots directory deleted"
    assert outcome.counts["ok"] + outcome.skipped == N_PAIRED
    assert_like_paired_reference(out, paired_reference)
    assert resume(paired_file, out).skipped == N_PAIRED


def test_a_file_in_place_of_profiles_is_refused_and_kept(paired_file, paired_reference, tmp_path):
    out = copy_of(paired_reference, tmp_path)
    shutil.rmtree(out / "profiles")
    (out / "profiles").write_text("mine")
    with pytest.raises(store.StoreError, match="profiles is not a directory"):
        resume(paired_file, out)
    assert (out / "profiles").read_text() == "mine"
    assert len(_parts(out, "runs")) == N_PAIRED


# -- one row per run for every reader (issue 13) -------------------------------------------------
FAULTY = """\
seed = 3
[base]
nx = 4
ny = 8
steps = 200
warmup = 100
model = "complete-literal"
[grid]
c1 = [0.0, 0.01, 2.0]  # c1 = 2 makes the printed equations diverge (in ~100 steps)
"""


def test_results_the_tables_cannot_hold_are_failures_and_the_sweep_goes_on(tmp_path):
    path = tmp_path / "faulty.toml"
    path.write_text(FAULTY)
    sweep = load_sweep(path)
    out = tmp_path / "out"
    outcome = runner.run_sweep(sweep, out, jobs=1, quiet=True, task=NewerTask())
    assert outcome.counts["failed"] == len(expand(sweep))
    failures = store.load(out, failed=True)
    assert failures["error"].str.contains("a_metric_from_the_future").all()
    assert runner.run_sweep(sweep, out, jobs=1, quiet=True).counts.get("failed", 0) == 0


@pytest.fixture(scope="module")
def eventful(tmp_path_factory) -> Path:
    """A directory with a retried failure, a diverged run and a --force rerun."""
    root = tmp_path_factory.mktemp("eventful")
    path = root / "faulty.toml"
    path.write_text(FAULTY)
    sweep = load_sweep(path)
    out = root / "out"
    failing = expand(sweep)[0].run_id
    first = runner.run_sweep(sweep, out, jobs=1, quiet=True, task=FaultyTask({failing: "raise"}))
    assert first.counts == {"ok": 1, "diverged": 1, "failed": 1}
    assert runner.run_sweep(sweep, out, jobs=1, quiet=True).counts == {"ok": 1}  # the retry
    forced = runner.run_sweep(sweep, out, jobs=1, quiet=True, force=True, flush_every=2)
    assert forced.counts == {"ok": 2, "diverged": 1}
    return out


READERS = {
    "pandas": lambda d, t: pd.read_parquet(d / t),
    "pyarrow.dataset": lambda d, t: (
        __import__("pyarrow.dataset")
        .dataset.dataset(d / t, format="parquet")
        .to_table()
        .to_pandas()
    ),
    "duckdb": lambda d, t: (
        __import__("duckdb").sql(f"SELECT * FROM read_parquet('{d / t}/*.parquet')").df()
    ),
    "polars": lambda d, t: __import__("polars").read_parquet(f"{d / t}/*.parquet").to_pandas(),
}


@pytest.mark.parametrize("reader", sorted(READERS))
def test_every_reader_sees_one_row_per_run(eventful, reader):
    pytest.importorskip(reader.split(".")[0])
    runs = READERS[reader](eventful, "runs")
    expected = store.load(eventful)
    assert len(expected) == 3 and set(expected["status"]) == {"ok", "diverged"}
    assert sorted(runs["run_id"]) == sorted(expected["run_id"])  # no failed attempt, no dupe
    assert sorted(runs["status"]) == sorted(expected["status"].astype(str))
    profiles = READERS[reader](eventful, "profiles")
    assert len(profiles) == 3 * NY and not profiles.duplicated(["run_id", "row"]).any()
    failures = READERS[reader](eventful, "failures")
    assert list(failures["status"]) == ["failed"]  # the attempt, in a table of its own


def test_the_documented_reads_are_the_ones_tested():
    doc = (Path(__file__).parents[1] / "docs" / "sweeps.md").read_text()
    for line in (
        'pd.read_parquet("results/quickstart/runs")',
        'ds.dataset("results/quickstart/runs", format="parquet")',
        "read_parquet('results/quickstart/runs/*.parquet')",
        'pl.read_parquet("results/quickstart/runs/*.parquet")',
    ):
        assert line in doc, line


# -- damaged manifests and provenance (issue 22, item 14) -----------------------------------------
MANIFEST_DAMAGES = {  # valid JSON of the wrong shape, and JSON nested too deeply to parse
    "sessions": ('"sessions": [1]', "'sessions'[0] = 1"),
    "versions": ('"sessions": [{"versions": "x"}]', "'sessions'[0].versions"),
    "force_since": ('"sessions": [], "force_since": "garbage"', "'force_since' = \"garbage\""),
    "superseded": ('"sessions": [], "superseded_parts": [1]', "'superseded_parts'"),
    "deep": (None, "nested too deeply"),
}


def _damage_manifest(out: Path, damage: str) -> str:
    body, _ = MANIFEST_DAMAGES[damage]
    text = "[" * 100_000 + "]" * 100_000 if body is None else "{" + body + "}"
    (out / "manifest.json").write_text(text)
    return text


@pytest.mark.parametrize("damage", sorted(MANIFEST_DAMAGES))
def test_a_manifest_of_the_wrong_shape_is_one_line_and_changes_nothing(
    tiny_file, reference, tmp_path, capsys, damage
):
    out = copy_of(reference, tmp_path)
    text = _damage_manifest(out, damage)
    before = snapshot_of(out)
    assert cli.main(["sweep", str(tiny_file), "--out", str(out), "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "manifest.json is damaged" in line and MANIFEST_DAMAGES[damage][1] in line
    assert snapshot_of(out) == before and (out / "manifest.json").read_text() == text


@pytest.mark.parametrize("damage", sorted(MANIFEST_DAMAGES))
def test_claims_read_the_parts_whatever_the_manifest(reference, tmp_path, capsys, damage):
    out = copy_of(reference, tmp_path)
    _damage_manifest(out, damage)
    assert cli.main(["claims", str(out)]) == 0
    captured = capsys.readouterr()
    assert "### Claims" in captured.out
    assert "manifest.json is damaged" in captured.err and "Traceback" not in captured.err


def _provenance(raw: bytes):
    def damage(part: Path) -> None:
        table = pq.read_table(part)
        table = table.replace_schema_metadata({**table.schema.metadata, METADATA_KEY: raw})
        pq.write_table(table, part)

    return damage


def _renamed(column: str):
    def damage(part: Path) -> None:
        table = pq.read_table(part)
        names = [f"{c}_renamed" if c == column else c for c in table.column_names]
        pq.write_table(table.rename_columns(names).replace_schema_metadata(table.schema.metadata),
                       part)  # fmt: skip

    return damage


def _in_footer(part: Path, old: bytes, new: bytes, count: int = -1) -> None:
    """Replace ``old`` by ``new`` (as long) in a part's footer: bytes that no page checksum
    covers (the schema, the column chunks' statistics)."""
    data = part.read_bytes()
    at = len(data) - 8 - struct.unpack("<i", data[-8:-4])[0]
    assert old in data[at:]
    part.write_bytes(data[:at] + data[at:].replace(old, new, count))


def _name_flipped(column: str, new: str):
    def damage(part: Path) -> None:  # a thrift string: its length, then its bytes
        thrift = [bytes([len(name)]) + name.encode() for name in (column, new)]
        _in_footer(part, *thrift, count=1)

    return damage


def _seed_statistics_changed(part: Path) -> None:
    """The seed column's min and max (one row: both its seed) made one less: a filtered read
    skips the row group that holds the seed."""
    (seed,) = pq.read_table(part, columns=["seed"])["seed"].to_pylist()
    _in_footer(part, struct.pack("<Q", seed), struct.pack("<Q", seed - 1))


PART_DAMAGES = {  # (table, damage, what the warning says)
    "flipped bit": ("runs", _provenance(b'{"command"z'), "not valid JSON"),
    # issue 22, item 3: one bit of the footer, which the page checksums do not cover
    "band_center renamed": ("runs", _name_flipped("band_center", "band_centes"), "sha256"),
    "F2 renamed": ("runs", _name_flipped("F2", "F3"), "sha256"),
    "profiles rate renamed": ("profiles", _name_flipped("rate", "ratf"), "sha256"),
    "seed statistics changed": ("runs", _seed_statistics_changed, "sha256"),
    "not an object": ("runs", _provenance(b"[1]"), "not a JSON object"),
    "force_since": ("runs", _provenance(b'{"force_since": "garbage"}'), "force_since"),
    "seed renamed": ("runs", _renamed("seed"), "no 'seed' column"),
    "run_id renamed": ("runs", _renamed("run_id"), "no 'run_id' column"),
    "profiles run_id renamed": ("profiles", _renamed("run_id"), "no 'run_id' column"),
}


@pytest.mark.parametrize("damage", sorted(PART_DAMAGES))
def test_a_part_with_damaged_provenance_or_key_columns_is_set_aside(reference, tmp_path, damage):
    table, spoil, reason = PART_DAMAGES[damage]
    out = copy_of(reference, tmp_path)
    part = first_part(out, table)
    (held,) = set(pq.read_table(part, columns=["run_id"])["run_id"].to_pylist())
    spoil(part)
    with pytest.warns(store.StoreWarning, match=f"damaged.*{reason}"):
        runs = store.load(out) if table == "runs" else store.load_profiles(out)
    assert held not in set(runs["run_id"])  # skipped and named, no traceback
    stream = _Stream()
    index = reconcile(out, stream)
    (line,) = [line for line in stream.lines if "damaged" in line]
    assert reason in line and "quarantine/" in line and held in line
    assert held not in index.done(None)  # recomputed by the session, kept aside meanwhile
    assert (out / "quarantine" / table / part.name).exists()


def _rows_of_seed(out: Path, seed: int) -> int:
    """The rows of a filtered read of the runs table by pyarrow (which skips row groups by
    their statistics)."""
    import pyarrow as pa
    import pyarrow.dataset as ds

    runs = ds.dataset(out / "runs", format="parquet")
    return runs.to_table(filter=ds.field("seed") == pa.scalar(seed, pa.uint64())).num_rows


def test_a_changed_statistic_is_found_by_verify_and_recomputed(
    tiny_file, reference, tmp_path, capsys
):
    # issue 22, item 3: filtered reads dropped the row, and every page checksum passed
    out = copy_of(reference, tmp_path)
    part = first_part(out)
    (seed,) = pq.read_table(part, columns=["seed"])["seed"].to_pylist()
    _seed_statistics_changed(part)
    read_part(part)  # the pages verify ...
    assert _rows_of_seed(out, seed) == 0  # ... and a filtered read drops the row
    assert cli.main(["verify", str(out)]) == 1
    captured = capsys.readouterr()
    (line,) = captured.out.strip().splitlines()  # one line per bad part
    assert line.startswith(f"{part}: damaged") and "sha256" in line and "Traceback" not in line
    stream = _Stream()
    outcome = resume(tiny_file, out, stream=stream)
    assert outcome.counts == {"ok": 1} and any("sha256" in line for line in stream.lines)
    assert (out / "quarantine" / "runs" / part.name).exists()
    assert _rows_of_seed(out, seed) == 1
    assert cli.main(["verify", str(out)]) == 0
    assert f"{2 * N_RUNS} parts of {out} verified" in capsys.readouterr().out
    assert_like_reference(out, reference)


def test_a_directory_without_hashes_loads_verifies_and_gets_them(
    tiny_file, reference, tmp_path, capsys
):
    # an older version's directory has no parts.sha256: it loads and resumes as before
    out = copy_of(reference, tmp_path)
    (out / "parts.sha256").unlink()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", store.StoreWarning)
        assert_like_reference(out, reference)
    assert cli.main(["verify", str(out)]) == 0
    assert "no parts.sha256" in capsys.readouterr().err
    assert resume(tiny_file, out).skipped == N_RUNS
    lines = (out / "parts.sha256").read_text().splitlines()
    assert len(lines) == len(list(out.glob("*/*.parquet")))  # every part's hash, recorded
    assert cli.main(["verify", str(out)]) == 0
    assert "no parts.sha256" not in capsys.readouterr().err


def test_verify_names_a_file_that_is_not_a_part_and_refuses_a_non_results_directory(
    reference, tmp_path, capsys
):
    out = copy_of(reference, tmp_path)
    pd.DataFrame({"run_id": ["x"], "status": ["ok"]}).to_parquet(out / "runs" / "theirs.parquet")
    assert cli.main(["verify", str(out)]) == 1
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert "theirs.parquet: not a bandsweep part" in line
    for where in (tmp_path, tmp_path / "missing", first_part(out)):
        assert cli.main(["verify", str(where)]) == 2
        captured = capsys.readouterr()
        (line,) = captured.err.strip().splitlines()
        assert "is not a sweep directory" in line and "Traceback" not in line


# -- the sweep file's text, once (issue 22, item 9) -----------------------------------------------
def test_the_sweep_files_text_is_stored_once(tiny_file, reference, tmp_path):
    # it was copied into every part and every session: a 2 MB file made 271 MB for 40 runs
    out = copy_of(reference, tmp_path)
    resume(tiny_file, out)  # a second session, of the same file
    line = b"F2_over_F1 = [0.0, 1.0]"
    found = {p.relative_to(out): p.read_bytes().count(line) for p in out.rglob("*") if p.is_file()}
    assert sum(found.values()) == 1 and found[Path("manifest.json")] == 1, found
    manifest = store.read_manifest(out)
    assert list(manifest["sweep_files"].values()) == [TINY]
    assert all(s["sweep_sha256"] in manifest["sweep_files"] for s in manifest["sessions"])


def test_an_older_parts_sweep_text_still_says_it_recorded_snapshots(paired_reference, tmp_path):
    # parts written before the text was kept once carry it instead of snapshot_steps
    import json

    out = copy_of(paired_reference, tmp_path)
    for part in _parts(out, "runs"):
        table = pq.read_table(part)
        provenance = json.loads(table.schema.metadata[METADATA_KEY])
        del provenance["snapshot_steps"]
        provenance["sweep_text"] = PAIRED_SWEEP
        metadata = {**table.schema.metadata, METADATA_KEY: json.dumps(provenance).encode()}
        write_part(table.replace_schema_metadata(metadata), part)
    shutil.rmtree(out / "snapshots")
    index = reconcile(out, _Stream())
    assert len(index.incomplete) == N_PAIRED  # no snapshots: every run is recomputed

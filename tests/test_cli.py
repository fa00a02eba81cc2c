"""The ``bandsweep`` command line: options from Params, one-line errors, outputs, exit codes."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

import bandsweep
from bandsweep import cli
from bandsweep.engine.params import field_names

SMALL = ["--nx", "8", "--ny", "8", "--steps", "60", "--warmup", "30"]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_help_lists_every_params_field_with_defaults_and_examples(capsys):
    code, out, _ = run(capsys, "simulate", "--help")
    assert code == 0
    for name in field_names():
        assert f"--{name}" in out
    assert "{complete,complete-literal,simple}" in out and "(default: 20000)" in out
    assert "examples:" in out
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "bandsweep sweep sweeps/quickstart.toml" in out


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--nx", "x"], "invalid int value: 'x'"),
        (["--ny", "4"], "ny=4 must be at least 8"),  # a Params ValueError
        (["--sigma", "-1"], "sigma=-1.0 must be >= 0"),
        (["--model", "compete"], "invalid choice: 'compete'"),
        (["--sigmaa", "0.1"], "unrecognized arguments: --sigmaa"),
        (["--steps", "10", "--warmup", "10"], "warmup=10 must be smaller than steps=10"),
        (["--lattice", "hexagonal"], "invalid choice: 'hexagonal'"),
        (["--nz", "4"], "nz=4 applies only to lattice='cubic'"),
        (["--lattice", "cubic", "--nz", "2"], "nz=2 must be at least 3"),
        # values that passed validation and then crashed, or gave absurd "ok" runs
        (["--K", "0"], "K=0.0 must be >= 1e-06"),
        (["--K", "-0"], "K=-0.0 must be >= 1e-06"),
        (["--k_f", "1e-320"], "k_f=1e-320 must be >= 0.001"),
        (["--sigma_psi", "1e308"], "sigma_psi=1e+308 must be <= 1"),
        (["--K", "1e308"], "K=1e+308 must be <= 10"),
        (["--alpha", "1e308"], "alpha=1e+308 must be <= 1000"),
        (["--F1", "1e308"], "F1=1e+308 must be <= 1000"),
        # issue 22, item 14: the wall's rate rounded to 0 and the run failed after it had run
        (["--F1", "1e-20", "--F2", "0"], "F1=1e-20 must be 0 or at least 1e-12"),
        (["--F2", "1e-13"], "F2=1e-13 must be 0 or at least 1e-12"),
        # sizes: refused before anything is allocated
        (["--nx", "8192", "--ny", "8192"], "needs about 17.5 GB of memory"),
        (["--lattice", "cubic", "--nx", "406", "--ny", "406", "--nz", "406"], "--max-memory"),
        (["--steps", "1000000000000"], "steps=1000000000000 needs about"),
        (["--steps", "1000000000000", "--warmup", "999999999999"], "above the limit of 4 GB"),
        (["--out", ""], "an empty path"),
    ],
)
def test_simulate_bad_option_is_one_line_exit_2_and_writes_nothing(
    capsys, tmp_path, argv, expected
):
    out, plot = tmp_path / "run.parquet", tmp_path / "run.png"
    code, stdout, err = run(capsys, "simulate", *argv, "--out", str(out), "--plot", str(plot))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("bandsweep: error: ")
    assert expected in err and "Traceback" not in err and stdout == ""
    assert list(tmp_path.iterdir()) == []


def test_simulate_cubic_writes_the_run_its_plot_and_its_slices(capsys, tmp_path):
    out, plot = tmp_path / "run.parquet", tmp_path / "run.png"
    argv = [*SMALL, "--lattice", "cubic", "--nz", "3", "--out", str(out), "--plot", str(plot)]
    code, stdout, _ = run(capsys, "simulate", *argv)
    assert code == 0 and "8 x 8 x 3 cubic cells" in stdout
    runs = bandsweep.load(out)
    assert (runs.loc[0, "lattice"], runs.loc[0, "nz"], runs.loc[0, "components"]) == (
        "cubic", 3, "all",
    )  # fmt: skip
    assert len(bandsweep.load_profiles(out)) == 8
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "run.parquet", "run.png", "run.profiles.parquet", "run.slices.png",
    ]  # fmt: skip


def test_simulate_prints_a_summary_and_writes_a_sweep_shaped_row(capsys, tmp_path):
    out = tmp_path / "run.parquet"
    code, stdout, _ = run(capsys, "simulate", *SMALL, "--F2", "0.5", "--out", str(out))
    assert code == 0
    assert "status          ok" in stdout and "band centre" in stdout and "runtime" in stdout
    runs = bandsweep.load(out)
    assert len(runs) == 1 and runs.loc[0, "F2"] == 0.5 and runs.loc[0, "status"] == "ok"
    assert {"run_id", "replicate", "seed", "band_center", "completed_at"} <= set(runs.columns)
    profiles = bandsweep.load_profiles(out)
    assert len(profiles) == 8 and list(profiles.columns) == [
        "run_id", "row", "y", "rate", "speed", "density", "flux", "force", "out_limited",
        "in_limited",
    ]  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.parquet", "run.profiles.parquet"]


SWEEP_OK = "seed = 1\n[base]\nnx = 8\nny = 8\nsteps = 60\nwarmup = 30\n"
BAD_SWEEPS = {
    "unknown key": (SWEEP_OK + "[grid]\nsigmaa = [0.1]\n", ["sigmaa", "'sigma'"]),
    "wrong type": (SWEEP_OK + '[grid]\nk_f = ["20"]\n', ["[grid] k_f", "'20'"]),
    "out of range": (SWEEP_OK + "[grid]\nsigma = [0.01, -2.0]\n", ["[grid] sigma", "-2.0"]),
    "empty grid list": (SWEEP_OK + "[grid]\nc1 = []\n", ["[grid] c1", "empty"]),
    "lattice too small": (SWEEP_OK.replace("ny = 8", "ny = 6"), ["[base] ny", "6", "at least 8"]),
    "malformed": (SWEEP_OK + "[grid\n", ["malformed TOML", "line"]),
    "seed in base": (SWEEP_OK + "seed = 4\n", ["[base] seed"]),
}


@pytest.mark.parametrize("case", sorted(BAD_SWEEPS))
def test_bad_sweep_file_exit_2_names_file_key_value_and_writes_nothing(capsys, tmp_path, case):
    text, expected = BAD_SWEEPS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "results"
    code, _, err = run(capsys, "sweep", str(path), "--out", str(out), "--quiet")
    assert code == 2
    assert err.startswith(f"bandsweep: error: {path}: ")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for part in expected:
        assert part in err, f"{part!r} not in {err!r}"
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_missing_sweep_file_and_bad_jobs(capsys, tmp_path):
    code, _, err = run(capsys, "sweep", str(tmp_path / "none.toml"))
    assert code == 2 and "cannot read the sweep file" in err
    code, _, err = run(capsys, "sweep", str(tmp_path / "none.toml"), "--jobs", "0")
    assert code == 2 and "--jobs" in err and len(err.strip().splitlines()) == 1


def test_sweep_default_out_dir_summary_line_and_summarize(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mini.toml").write_text(SWEEP_OK + "[grid]\nF2 = [0.5, 1.0]\n")
    code, stdout, _ = run(capsys, "sweep", "mini.toml", "--jobs", "1", "--quiet")
    assert code == 0
    assert "2 runs (2 ok, 0 diverged, 0 failed)" in stdout and "wall time" in stdout
    assert (tmp_path / "results" / "mini" / "manifest.json").exists()
    code, stdout, _ = run(capsys, "summarize", "results/mini", "--out", "figs")
    assert (
        code == 0 and "band_center" in stdout and (tmp_path / "figs" / "band_vs_F2.png").exists()
    )


def test_summarize_of_a_non_sweep_directory(capsys, tmp_path):
    code, _, err = run(capsys, "summarize", str(tmp_path))
    assert code == 2 and "not a sweep directory" in err


def test_keyboard_interrupt_exits_130_and_says_how_to_resume(capsys, tmp_path, monkeypatch):
    from bandsweep.sweep import runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_sweep", interrupted)
    (tmp_path / "s.toml").write_text(SWEEP_OK)
    code, _, err = run(capsys, "sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"))
    assert code == 130 and "saved" in err and "again to resume" in err


def test_python_dash_m_bandsweep():
    done = subprocess.run(
        [sys.executable, "-m", "bandsweep", "--version"], capture_output=True, text=True
    )
    assert done.returncode == 0 and done.stdout.startswith("bandsweep ")


def test_simulate_shows_progress_lines_off_a_terminal_and_quiet_silences_them(capsys, monkeypatch):
    long_run = ["--nx", "8", "--ny", "8", "--steps", "6000", "--warmup", "4500"]
    code, _, err = run(capsys, "simulate", *long_run)
    # a line per tenth of the steps reached: the warm-up comes in chunks of 1500 here
    assert code == 0 and "bandsweep: 1500/6000 steps," in err and "steps/s" in err
    assert "eta" in err.splitlines()[0] and err.splitlines()[-1].startswith("bandsweep: 6000/6000")
    code, _, err = run(capsys, "simulate", *long_run, "--quiet")
    assert code == 0 and err == ""


# -- outputs that cannot be written are refused before the run (issue 14, items 7 and 11) -------
@pytest.fixture
def read_only(tmp_path):
    """A directory nobody may write in, root included (chattr +i), else skip."""
    path = tmp_path / "ro"
    path.mkdir()
    made = subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0
    if not made:
        path.chmod(0o500)
        if os.access(path, os.W_OK):
            pytest.skip("cannot make a directory read-only here (root without chattr)")
    yield path
    if made:
        subprocess.run(["chattr", "-i", str(path)], check=True)
    path.chmod(0o700)


def one_line_error(code: int, err: str, *expected: str) -> None:
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("bandsweep: error: "), err
    assert "Traceback" not in err
    for part in expected:
        assert part in err, f"{part!r} not in {err!r}"


def test_simulate_out_is_checked_before_the_run(capsys, tmp_path, read_only):
    directory = tmp_path / "existing"
    directory.mkdir()
    code, stdout, err = run(capsys, "simulate", *SMALL, "--out", str(directory))
    one_line_error(code, err, "is a directory")
    assert stdout == "" and not (tmp_path / "existing.profiles").exists()  # no stray file
    code, stdout, err = run(capsys, "simulate", *SMALL, "--out", str(read_only / "r.parquet"))
    one_line_error(code, err, "cannot write in")
    assert stdout == ""  # refused before the run, not after it


@pytest.mark.parametrize("given", [".", "/", "./"])
@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_simulate_refuses_a_directory_without_a_file_name(capsys, tmp_path, monkeypatch, option,
                                                          given):  # fmt: skip
    # issue 22, item 14: '--out .' and '--out /' gave a traceback (a path with no name)
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "simulate", *SMALL, "--lattice", "cubic", "--nz", "3",
                            option, given)  # fmt: skip
    one_line_error(code, err, f"{option} {given.rstrip('/') or '/'} is a directory")
    assert stdout == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "outputs",
    [
        ["--out", "X.png", "--plot", "X.png"],
        ["--out", "RUN.parquet", "--plot", "RUN.profiles.parquet"],
        ["--out", "RUN.slices.png", "--plot", "RUN.png", "--lattice", "cubic", "--nz", "3"],
        ["--out", "sub/../r.parquet", "--plot", "r.parquet"],
    ],
)
def test_simulate_refuses_two_outputs_in_one_file(capsys, tmp_path, monkeypatch, outputs):
    # issue 22, item 5: one output silently overwrote another
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "simulate", *SMALL, *outputs)
    one_line_error(code, err, "both write", "its own file name")
    assert stdout == "" and sorted(p.name for p in tmp_path.iterdir()) == ["sub"]


@pytest.mark.parametrize("threads", ["0", "-1", "100000"])
def test_simulate_refuses_threads_out_of_range(capsys, tmp_path, threads):
    # issue 22, item 15: they were accepted and clamped
    out = tmp_path / "r.parquet"
    code, stdout, err = run(capsys, "simulate", *SMALL, "--threads", threads, "--out", str(out))
    assert code == 2 and "--threads" in err and threads in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and stdout == "" and list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="threads=100000"):
        bandsweep.simulate(bandsweep.Params(nx=8, ny=8, steps=20, warmup=10), threads=100000)


@pytest.mark.parametrize("params", [{"nx": 8}, "x", 8])
def test_simulate_refuses_what_is_not_params(params):
    # issue 22, item 14: an AttributeError from deep inside the run
    with pytest.raises(
        TypeError, match=f"params must be a Params or None, not {type(params).__name__}"
    ):
        bandsweep.simulate(params)


def test_a_full_disk_at_the_start_of_a_sweep_leaves_no_directory(capsys, tmp_path, monkeypatch):
    # issue 22, item 15: the session failed writing its manifest and left an empty directory
    import errno

    from bandsweep.sweep import runner

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner, "write_manifest", full)
    path, out = write_sweep(tmp_path), tmp_path / "new" / "out"
    code, _, err = run(capsys, "sweep", str(path), "--out", str(out), "--jobs", "1", "--quiet")
    one_line_error(code, err, "No space left on device", "nothing was run")
    assert not (tmp_path / "new").exists()


def test_simulate_never_writes_into_a_non_regular_file(capsys, tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    code, stdout, err = run(capsys, "simulate", *SMALL, "--out", str(fifo))
    one_line_error(code, err, "not a regular file")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and stdout == ""


def write_sweep(tmp_path, text=SWEEP_OK):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_sweep_outputs_that_cannot_be_used_are_one_line(capsys, tmp_path, read_only):
    path = write_sweep(tmp_path)
    for out, expected in [
        (str(path), "is not a directory"),  # an existing file
        ("", "an empty path"),
        (str(read_only), "cannot write in"),
        (str(read_only / "sub"), "cannot write in"),
    ]:
        code, _, err = run(capsys, "sweep", str(path), "--out", out, "--quiet")
        one_line_error(code, err, expected)
    assert list(read_only.iterdir()) == []


@pytest.mark.parametrize(
    ("content", "expected"),
    [("", "damaged"), ("{not json", "damaged"), ("[1, 2]", "not an object"), (None, "damaged")],
)
def test_a_damaged_manifest_is_refused_and_kept(capsys, tmp_path, content, expected):
    path, out = write_sweep(tmp_path), tmp_path / "out"
    out.mkdir()
    manifest = out / "manifest.json"
    if content is None:
        manifest.mkdir()  # a directory where the manifest belongs
    else:
        manifest.write_text(content)
    code, _, err = run(capsys, "sweep", str(path), "--out", str(out), "--jobs", "1", "--quiet")
    one_line_error(code, err, expected, "move it aside")
    assert content is None or manifest.read_text() == content
    assert not (out / "runs").exists()


@pytest.mark.parametrize(
    "address",
    ["foo", "http://host:8786", "inproc://x", "tcp://[::1", "tcp://h:99999", "tcp://h:0"],
)
def test_bad_scheduler_addresses_are_one_line(capsys, tmp_path, address):
    path, out = write_sweep(tmp_path), tmp_path / "out"
    code, _, err = run(capsys, "sweep", str(path), "--out", str(out), "--scheduler", address)
    one_line_error(code, err, address)
    assert not out.exists()


def test_summarize_refuses_foreign_parquet_and_unwritable_plots(capsys, tmp_path, read_only):
    import pandas as pd

    foreign = tmp_path / "foreign"
    (foreign / "runs").mkdir(parents=True)
    pd.DataFrame({"run_id": ["a"], "F2": [1.0]}).to_parquet(foreign / "runs" / "x.parquet")
    code, _, err = run(capsys, "summarize", str(foreign))
    one_line_error(code, err, "no bandsweep part")
    path = write_sweep(tmp_path, SWEEP_OK + "[grid]\nF2 = [0.5, 1.0]\n")
    done = tmp_path / "done"
    assert run(capsys, "sweep", str(path), "--out", str(done), "--jobs", "1", "--quiet")[0] == 0
    code, _, err = run(capsys, "summarize", str(done), "--out", str(read_only / "plots"))
    one_line_error(code, err, "cannot write in", "--out")


def test_sweep_size_limits_and_expansion_progress(capsys, tmp_path, monkeypatch):
    from bandsweep.engine import limits

    monkeypatch.setattr(limits, "cores", lambda: 2)  # --jobs 2 is never capped here

    huge = write_sweep(tmp_path, SWEEP_OK.replace("seed = 1", "seed = 1\nreplicates = 1000000000"))
    code, _, err = run(capsys, "sweep", str(huge), "--out", str(tmp_path / "o"))
    one_line_error(code, err, "1000000000 runs", "--max-runs")
    big = write_sweep(
        tmp_path,
        SWEEP_OK.replace("nx = 8", "nx = 4096").replace("ny = 8", "ny = 4096")
        + "[grid]\nF2 = [0.5, 1.0]\n",  # two runs of 3.7 GB, at most 2 GB each with 2 jobs
    )
    code, _, err = run(capsys, "sweep", str(big), "--out", str(tmp_path / "o"), "--jobs", "2")
    one_line_error(code, err, "GB of memory", "2 runs at once")
    assert not (tmp_path / "o").exists()
    monkeypatch.setattr(limits, "EXPAND_PROGRESS_RUNS", 3)
    grid = write_sweep(tmp_path, SWEEP_OK + "[grid]\nF2 = [0.1, 0.2, 0.3, 0.4, 0.5]\n")
    argv = ["sweep", str(grid), "--out", str(tmp_path / "g"), "--max-runs", "4"]
    one_line_error(*run(capsys, *argv)[::2], "5 runs, above the limit of 4")
    code, _, err = run(capsys, "sweep", str(grid), "--out", str(tmp_path / "g"), "--jobs", "1")
    assert code == 0 and "5/5 expanded runs" in err


def test_jobs_above_the_cores_are_capped_with_a_note(capsys, tmp_path, monkeypatch):
    from bandsweep.engine import limits
    from bandsweep.sweep import runner

    seen = {}

    def record(sweep, out, **options):
        seen.update(options)
        raise KeyboardInterrupt  # stop there: only the options matter

    monkeypatch.setattr(limits, "cores", lambda: 2)
    monkeypatch.setattr(runner, "run_sweep", record)
    argv = ["sweep", str(write_sweep(tmp_path)), "--jobs", "64", "--out", str(tmp_path / "o")]
    _, _, err = run(capsys, *argv)
    assert seen["jobs"] == 2 and "note: --jobs 64 is more than the 2 cores" in err


def test_simulate_prints_its_result_when_the_disk_is_full(capsys, tmp_path, monkeypatch):
    import errno

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", full)
    argv = ["simulate", *SMALL, "--quiet", "--out", str(tmp_path / "r.parquet")]
    code, stdout, err = run(capsys, *argv)
    one_line_error(code, err, "No space left on device")
    assert "status          ok" in stdout  # the run is not lost with its file
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("option", "value"),
    [("--run-timeout", "0"), ("--run-timeout-factor", "-2"), ("--run-timeout", "nan")],
)
def test_a_bad_run_timeout_option_is_one_line(capsys, tmp_path, option, value):
    path = write_sweep(tmp_path, SWEEP_OK)
    code, _, err = run(capsys, "sweep", str(path), "--out", str(tmp_path / "o"), option, value)
    one_line_error(code, err, option, value)
    assert not (tmp_path / "o").exists()

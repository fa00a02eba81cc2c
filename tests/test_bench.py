"""bandsweep bench: it runs and reports what it measured (no assertion on a time's size: the
machine may be busy; the report's numbers are held to the measurements behind them)."""

import platform

import pytest

from bandsweep import cli
from bandsweep.cli import bench, bench_report

TINY = """
seed = 2
replicates = 2
[base]
nx = 8
ny = 8
steps = 20
warmup = 10
[grid]
F2_over_F1 = [0.5, 1.0]
"""
X86 = platform.machine() in ("x86_64", "AMD64")


@pytest.fixture
def tiny_sweep(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def test_bench_quick_with_a_sweep_file(tiny_sweep, capsys, monkeypatch):
    reports = []
    original = bench_report.format_report

    def format_report(report):
        reports.append(report)
        return original(report)

    monkeypatch.setattr(bench_report, "format_report", format_report)
    code = cli.main(["bench", "--quick", "--sweep", str(tiny_sweep), "--jobs", "2"])
    out, err = capsys.readouterr()
    assert code == 0
    (report,) = reports
    # one table row per measured lattice, its rate and its time per cell, as measured
    # ... and one of a batch of runs, which the estimate does not read
    alone = [r for r in report.rates if r.runs == 1]
    assert [(r.lattice, r.n, r.steps) for r in alone] == list(bench_report.QUICK_SIZES)
    [batch] = [r for r in report.rates if r.runs > 1]
    assert (batch.runs, batch.n, batch.steps) == bench_report.QUICK_BATCH
    assert batch.size == f"{batch.runs} x {batch.n}^2" and batch.label == "batch"
    for r in report.rates:
        cells = r.runs * r.n ** (3 if r.lattice == "cubic" else 2)
        assert r.per_second > 0 and r.cells == cells
        row = f"{r.label:8s}{r.size:>10s}{r.per_second / 1e6:20.1f}{1e9 / r.per_second:14.1f}"
        assert row in out
    assert f"noise generator (64 x 64) {report.noise_ns:.2f} ns per draw" in out
    # the sweep's estimate: 4 runs of 8 x 8 x 20 steps at the rate measured for 64 cells
    e = report.estimate
    assert e.runs == 4 and e.cell_updates == 4 * 64 * 20 and e.per_run_overhead == 0.0
    rate_64 = bench_report.rate_for(report.rates, "square", 64)
    assert e.serial == pytest.approx(4 * 64 * 20 / rate_64)
    ideal = 2 if bench.os.cpu_count() >= 2 else 1  # --quick measures no speed-up
    assert e.wall == pytest.approx(max(e.serial / ideal, e.serial / 4))
    duration = bench_report._duration
    assert f"estimated wall time: {duration(e.serial)} on 1 worker, {duration(e.wall)} on 2" in out
    assert "bandsweep bench: kernel" in err  # progress on stderr
    assert "Numba target" in out and "vector features" in out
    assert "M cell updates/s" in out and "square" in out and "cubic" in out
    assert "of peak" in out and "FMA peak" in out and "GFLOP/s on one core" in out
    assert "a cell update is 226 flops square, 460 cubic" in out
    assert "noise generator (64 x 64)" in out and "ns per draw" in out  # no 64 x 64 rate here
    assert "AVX-512 against AVX2: skipped (--quick)" in out
    assert f"sweep {tiny_sweep}: 4 runs" in out and "4 runs of 8 x 8, 20 steps" in out
    assert "estimated wall time" in out and "on 2 workers" in out


def test_bench_rejects_a_bad_sweep_file_before_timing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = 1\n[grid]\nsigmaa = [1.0]\n")
    assert cli.main(["bench", "--quick", "--sweep", str(bad)]) == cli.EXIT_USAGE
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "sigmaa" in err


def test_the_estimate_is_cells_times_steps_over_the_rate(tiny_sweep):
    rates = [bench.Rate("square", 8, 64, 1000, 64 * 1000 / 1e6),  # 1 M cell updates/s
             bench.Rate("square", 16, 256, 1000, 256 * 1000 / 2e6)]  # fmt: skip
    speedup = bench.Speedup(runs=8, serial=8.0, parallel=5.0, startup=1.0)  # 1.6x
    e = bench_report.estimate_sweep(
        tiny_sweep, rates, jobs=2, speedup=speedup, per_run_overhead=0.5
    )
    per_run = 64 * 20 / 1e6 + 0.5
    assert e.runs == 4 and e.cell_updates == 4 * 64 * 20
    assert e.serial == pytest.approx(4 * per_run)
    expected = 4 * per_run / 1.6 if bench.os.cpu_count() >= 2 else 4 * per_run
    assert e.wall == pytest.approx(expected)
    assert e.shapes == [("8 x 8, 20 steps", 4, pytest.approx(per_run))]
    # between measured sizes the rate is interpolated in log(cells); beyond them it is flat
    assert bench_report.rate_for(rates, "square", 128) == pytest.approx(1.5e6)
    assert bench_report.rate_for(rates, "square", 10**6) == pytest.approx(2e6)
    assert bench_report.rate_for(rates, "cubic", 64) == pytest.approx(1e6)  # no cubic figure: any


def test_the_estimate_prices_batched_runs_at_the_batch_rate(tiny_sweep):
    # one worker: the two replicates of each grid point are a batch, at 4 M cell updates/s
    rates = [bench.Rate("square", 8, 64, 1000, 64 * 1000 / 1e6),  # 1 M cell updates/s
             bench.Rate("square", 8, 4 * 64, 1000, 4 * 64 * 1000 / 4e6, runs=4)]  # fmt: skip
    batched = bench_report.estimate_sweep(tiny_sweep, rates, jobs=1)
    assert batched.serial == pytest.approx(4 * 64 * 20 / 4e6)
    alone = bench_report.estimate_sweep(tiny_sweep, rates, jobs=1, batch=1)
    assert alone.serial == pytest.approx(4 * 64 * 20 / 1e6)
    # the single-run rates are what rate_for reads
    assert bench_report.rate_for(rates, "square", 64) == pytest.approx(1e6)


def test_the_avx2_environment_turns_avx512_off():
    env = bench.avx2_environment()
    assert env["NUMBA_CPU_NAME"] == "haswell"
    features = env["NUMBA_CPU_FEATURES"].split(",")
    assert not [f for f in features if f.startswith("+") and "avx512" in f]
    assert env["NUMBA_CACHE_DIR"].endswith("-avx2")  # cached apart from the default builds


@pytest.mark.skipif(not X86, reason="the AVX2 target exists on x86 only")
def test_the_avx2_subprocess_compiles_for_haswell():
    found = bench.measure_in_subprocess(bench.avx2_environment(), noise_steps=2, kernel_steps=0)
    assert found["target"]["cpu_name"] == "haswell"
    assert found["target"]["features_from_env"]
    assert "avx512f" not in found["target"]["vector_features"]
    assert found["noise_ns"] > 0


def test_the_worker_speedup_runs_a_sweep_twice():
    s = bench.sweep_speedup(TINY, jobs=2)
    assert s.runs == 4 and s.serial > 0 and s.parallel > 0 and s.startup >= 0


def test_format_report_with_every_part():
    rates = [bench.Rate("square", 64, 4096, 300, 0.04), bench.Rate("cubic", 32, 32768, 60, 0.2)]
    target = bench.numba_target()
    comparison = bench.TargetComparison(
        {"target": target, "noise_ns": 3.9, "kernel_rate": 21e6},
        {"target": {**target, "cpu_name": "haswell", "vector_isa": "AVX2"}, "noise_ns": 3.3,
         "kernel_rate": 27e6},
    )  # fmt: skip
    report = bench_report.Report(
        target, rates, noise_ns=2.0, speedup=bench.Speedup(8, 4.0, 2.1, 3.0),
        comparison=comparison, per_run_overhead=0.17, seconds=40.0,
    )  # fmt: skip
    text = bench_report.format_report(report)
    # 64 x 64 at 4096 * 300 / 0.04 cell updates/s: 32.6 ns a cell, of which 6 draws are 12 ns
    assert "noise generator (64 x 64) 2.00 ns per draw: 6 draws a cell, 37% of a square" in text
    assert "speed-up 1.90x" in text and "0.17 s per run" in text
    assert "3.90 against   3.30 ns per draw: AVX-512 / AVX2 time 1.18 (AVX2 is faster)" in text
    assert "time 1.29 (AVX2 is faster)" in text and "NUMBA_CPU_NAME=haswell" in text
    same = bench.TargetComparison({**comparison.default, "noise_ns": 3.35}, comparison.avx2)
    assert "(no clear difference)" in bench_report.format_report(
        bench_report.Report(target, rates, comparison=same)
    )
    assert "e+" not in text and "e-" not in text

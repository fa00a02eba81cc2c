"""``bandsweep bench``: run the measurements of :mod:`bandsweep.cli.bench`, estimate a sweep
file's cost from them, and format the report.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bandsweep.cli.bench import (
    AVX2_CPU,
    CLEAR_DIFFERENCE,
    KEY_FEATURES,
    PEAK_ROUNDS,
    SPINUP,
    SWEEP_8,
    Rate,
    Speedup,
    TargetComparison,
    batch_rate,
    compare_targets,
    fma_peak_gflops,
    kernel_rate,
    noise_ns_per_draw,
    numba_target,
    peak_share,
    sweep_speedup,
)
from bandsweep.engine.params import Params
from bandsweep.kernels.flops import flops_per_cell
from bandsweep.kernels.rng import NDRAW
from bandsweep.simulation.run import warm_up
from bandsweep.sweep import expand, load_sweep
from bandsweep.sweep.spec import parse_sweep
from bandsweep.sweep.task import DEFAULT_BATCH, runs_as_jobs


# -- a sweep file's cost --------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepEstimate:
    """The expected cost of a sweep file's runs on this machine."""

    path: str
    runs: int
    cell_updates: int
    serial: float  # seconds, one worker
    wall: float  # seconds on ``jobs`` workers, without their start-up
    jobs: int
    per_run_overhead: float
    shapes: list[tuple[str, int, float]] = field(default_factory=list)  # (shape, runs, s/run)


def rate_for(rates: Sequence[Rate], lattice: str, cells: int) -> float:
    """The measured rate of ``lattice`` interpolated in log(cells) (flat beyond the ends)."""
    alone = [r for r in rates if r.runs == 1]
    points = sorted((r.cells, r.per_second) for r in alone if r.lattice == lattice)
    if not points:
        points = sorted((r.cells, r.per_second) for r in alone)
    xs = np.log([c for c, _ in points])
    return float(np.interp(math.log(cells), xs, [p for _, p in points]))


def shape_of(p: Params) -> str:
    size = f"{p.nx} x {p.ny}" if not p.cubic else f"{p.nx} x {p.ny} x {p.nz} cubic"
    return f"{size}, {p.steps} steps"


def estimate_sweep(
    path: str | Path,
    rates: Sequence[Rate],
    *,
    jobs: int = 2,
    speedup: Speedup | None = None,
    per_run_overhead: float = 0.0,
    batch: int = DEFAULT_BATCH,
) -> SweepEstimate:
    """Wall time of a sweep file's runs from the measured rates.

    Each run costs ``cells x steps / rate`` (the rate of its lattice at its size; for a run the
    sweep batches with others, ``--batch``, at least the measured rate of a batch) plus
    ``per_run_overhead`` (metrics, bootstrap, writing); ``jobs`` workers divide the sum by
    their speed-up: the measured 1 -> 2 one per pair of workers, but never more workers than
    cores or runs; the wall time is at least the longest run. Diverged runs stop early, so
    the estimate is an upper bound for them.
    """
    sweep = load_sweep(path)
    expanded = expand(sweep)
    runs = [run.params for run in expanded]
    workers = max(1, min(jobs, os.cpu_count() or 1, len(runs)))
    jobs_made = runs_as_jobs(expanded, sweep.snapshot_steps, batch, workers)
    batched = {args[0] for job in jobs_made if len(job) > 1 for args in job}
    batch_rates = [r.per_second for r in rates if r.runs > 1]

    def rate(run_id: str, p: Params) -> float:
        alone = rate_for(rates, p.lattice, p.cells)
        return max(alone, *batch_rates) if run_id in batched and batch_rates else alone

    costs = [p.cells * p.steps / rate(run.run_id, p) + per_run_overhead
             for run, p in zip(expanded, runs, strict=True)]  # fmt: skip
    serial = float(sum(costs))
    efficiency = min(1.0, speedup.ratio / 2.0) if speedup else 1.0
    parallel_speedup = 1.0 if workers == 1 else workers * efficiency
    wall = max(serial / parallel_speedup, max(costs, default=0.0))
    by_shape = Counter(shape_of(p) for p in runs)
    cost_of = {shape_of(p): c for p, c in zip(runs, costs, strict=True)}
    shapes = [(shape, n, cost_of[shape]) for shape, n in by_shape.most_common()]
    cell_updates = sum(p.cells * p.steps for p in runs)
    return SweepEstimate(
        str(path), len(runs), cell_updates, serial, wall, jobs, per_run_overhead, shapes
    )


# -- bandsweep bench ------------------------------------------------------------------------------
#: (lattice, n, steps per round) of ``bandsweep bench``: about 2 to 3 M cell updates a round.
FULL_SIZES = (("square", 32, 2000), ("square", 64, 600), ("square", 256, 40),
              ("cubic", 16, 500), ("cubic", 32, 60))  # fmt: skip
QUICK_SIZES = (("square", 16, 200), ("square", 32, 100), ("cubic", 8, 100))
#: The batch timed (runs, n, steps): the sweep's default batch of the paper's lattice.
FULL_BATCH = (16, 32, 150)
QUICK_BATCH = (4, 16, 100)


@dataclass
class Report:
    target: dict[str, Any]
    rates: list[Rate]
    noise_ns: float | None = None  # the noise generator, ns per draw (64 x 64, this process)
    peak_gflops: float | None = None  # the FMA peak of one core (``bench.fma_peak_gflops``)
    speedup: Speedup | None = None
    comparison: TargetComparison | None = None
    comparison_note: str = ""
    per_run_overhead: float = 0.0
    estimate: SweepEstimate | None = None
    seconds: float = 0.0


def run_bench(
    *, quick: bool = False, sweep: str | Path | None = None, jobs: int = 2,
    progress: Callable[[str], None] = lambda message: None,
) -> Report:  # fmt: skip
    """Everything ``bandsweep bench`` measures. ``quick``: small lattices, one round each, no
    worker speed-up and no AVX2 comparison (a few seconds, for tests)."""
    t0 = time.perf_counter()
    progress("loading the kernels")
    warm_up()
    warm_up(lattice="cubic")
    report = Report(numba_target(), [])
    progress("FMA peak")
    peak = fma_peak_gflops(*((2, PEAK_ROUNDS // 10) if quick else ()))
    for lattice, n, steps in QUICK_SIZES if quick else FULL_SIZES:
        progress(f"kernel, {lattice} lattice, n = {n}")
        spinup = 20 if quick else (SPINUP if lattice == "square" else 50)
        report.rates.append(kernel_rate(lattice, n, steps, 2 if quick else 3, spinup))
    runs, n, steps = QUICK_BATCH if quick else FULL_BATCH
    progress(f"kernel, a batch of {runs} runs of {n} x {n}")
    report.rates.append(batch_rate(runs, n, steps, 2 if quick else 3, 20 if quick else SPINUP))
    # measured again after the kernels, best of both: a neighbour's load at one moment
    # would otherwise move every share
    report.peak_gflops = max(peak, fma_peak_gflops(*((2, PEAK_ROUNDS // 10) if quick else ())))
    progress("noise generator")
    report.noise_ns = noise_ns_per_draw(*((20, 2) if quick else (200, 3)))
    if not quick:
        progress("a sweep of 8 runs with 1 and 2 workers")
        report.speedup = sweep_speedup()
        report.per_run_overhead = _per_run_overhead(report.speedup, report.rates)
        report.comparison, report.comparison_note = _comparison(report.target, progress)
    if sweep is not None:
        report.estimate = estimate_sweep(
            sweep, report.rates, jobs=jobs, speedup=report.speedup,
            per_run_overhead=report.per_run_overhead,
        )  # fmt: skip
    report.seconds = time.perf_counter() - t0
    return report


def _per_run_overhead(speedup: Speedup, rates: Sequence[Rate]) -> float:
    """Seconds a run of the timed sweep spent outside the kernel (metrics, bootstrap, I/O)."""
    base = parse_sweep(SWEEP_8).base
    cells = base["nx"] * base["ny"]
    kernel = cells * base["steps"] / rate_for(rates, "square", cells)
    return max(0.0, speedup.serial / speedup.runs - kernel)


def _comparison(target: dict, progress) -> tuple[TargetComparison | None, str]:
    if target["machine"] not in ("x86_64", "AMD64", "i686", "x86"):
        return None, f"not an x86 host ({target['machine']}): no AVX-512 / AVX2 comparison"
    if "avx512f" not in target["vector_features"]:
        return None, f"Numba targets {target['vector_isa']}, not AVX-512: nothing to compare"
    progress("noise generator and kernel compiled for AVX2 (haswell), in a subprocess")
    return compare_targets(), ""


def format_report(report: Report) -> str:
    """The text ``bandsweep bench`` prints."""
    t = report.target
    source = "NUMBA_CPU_NAME" if t["cpu_name_from_env"] else "the host's, NUMBA_CPU_NAME unset"
    lines = [
        f"CPU           {t['cpu_model']}, {t['cores']} cores ({t['machine']}); load average "
        f"{t['load']} at the start",
        f"Numba target  {t['cpu_name']} ({source}): {t['vector_isa']} "
        f"(numba {t['numba']}, llvmlite {t['llvmlite']})",
        f"              vector features: {_features_text(t['vector_features'])}",
        "",
        "kernel, complete preset, one core",
        f"  {'lattice':8s}{'size':>10s}{'M cell updates/s':>20s}{'ns per cell':>14s}"
        + (f"{'GFLOP/s':>10s}{'of peak':>10s}" if report.peak_gflops else ""),
    ]
    for r in report.rates:
        line = f"  {r.label:8s}{r.size:>10s}{r.per_second / 1e6:20.1f}{1e9 / r.per_second:14.1f}"
        if report.peak_gflops:
            gflops = r.per_second * flops_per_cell(r.lattice) / 1e9
            line += f"{gflops:10.1f}{peak_share(r, report.peak_gflops):10.0%}"
        lines.append(line)
    lines += _roofline_lines(report)
    lines += _noise_lines(report)
    s = report.speedup
    if s is not None:
        lines += [
            "",
            f"sweep of {s.runs} runs (64 x 64, 3000 steps): 1 worker {s.serial:.2f} s, "
            f"2 workers {s.parallel:.2f} s: speed-up {s.ratio:.2f}x",
            f"  outside the kernel {report.per_run_overhead:.2f} s per run (metrics, "
            f"bootstrap, writing); starting 2 workers {s.startup:.1f} s",
        ]
        if s.ratio < 1.5 and (t["cores"] or 1) >= 2:
            lines.append("  (below 1.5x: another process is probably using the second core)")
    lines += _comparison_lines(report)
    if report.estimate is not None:
        lines += ["", *_estimate_lines(report.estimate, report.speedup)]
    lines += ["", f"bench took {report.seconds:.1f} s"]
    return "\n".join(lines)


def _roofline_lines(report: Report) -> list[str]:
    if not report.peak_gflops:
        return []
    peak = report.peak_gflops
    counts = {lattice: flops_per_cell(lattice) for lattice in ("square", "cubic")}
    bounds = ", ".join(f"{lattice} {peak * 1e3 / f:.0f}" for lattice, f in counts.items())
    return [
        f"  FMA peak {peak:.1f} GFLOP/s on one core (vectorised fused multiply-adds, this run)",
        f"  a cell update is {counts['square']} flops square, {counts['cubic']} cubic "
        f"(kernels/flops.py): compute bound {bounds} M cell updates/s",
    ]


def _noise_lines(report: Report) -> list[str]:
    if report.noise_ns is None:
        return []
    line = f"noise generator (64 x 64) {report.noise_ns:.2f} ns per draw"
    square_64 = [r for r in report.rates if r.lattice == "square" and r.n == 64]
    if square_64:
        cell_ns = 1e9 / square_64[0].per_second
        share = NDRAW * report.noise_ns / cell_ns
        line += f": {NDRAW} draws a cell, {share:.0%} of a square cell update at 64 x 64"
    return ["", line]


def _features_text(features: Sequence[str]) -> str:
    named = [f for f in KEY_FEATURES if f in features]
    others = len(features) - len(named)
    return " ".join(named) + (f" (+{others} more)" if others else "") if features else "none"


def _comparison_lines(report: Report) -> list[str]:
    c = report.comparison
    if c is None:
        note = report.comparison_note or "skipped (--quick)"
        return ["", f"AVX-512 against AVX2: {note}"]
    d, a = c.default["target"], c.avx2["target"]
    lines = [
        "",
        f"AVX-512 against AVX2 ({d['cpu_name']} against {a['cpu_name']} with AVX-512 off; "
        "fresh processes, best of 2 each)",
        f"  noise generator   {c.default['noise_ns']:6.2f} against {c.avx2['noise_ns']:6.2f} "
        f"ns per draw: AVX-512 / AVX2 time {c.noise_ratio:.2f} ({_verdict(c.noise_ratio)})",
    ]
    if c.kernel_ratio is not None:
        lines.append(
            f"  kernel 64 x 64    {c.default['kernel_rate'] / 1e6:6.1f} against "
            f"{c.avx2['kernel_rate'] / 1e6:6.1f} M cell updates/s: AVX-512 / AVX2 time "
            f"{c.kernel_ratio:.2f} ({_verdict(c.kernel_ratio)})"
        )
        if c.kernel_ratio > 1.0 + CLEAR_DIFFERENCE:
            lines.append(
                f"  faster here: NUMBA_CPU_NAME={AVX2_CPU} with NUMBA_CPU_FEATURES as "
                "bandsweep.cli.bench.avx2_environment() sets them"
            )
    return lines


def _verdict(time_ratio: float) -> str:
    if time_ratio > 1.0 + CLEAR_DIFFERENCE:
        return "AVX2 is faster"
    if time_ratio < 1.0 - CLEAR_DIFFERENCE:
        return "AVX-512 is faster"
    return "no clear difference"


def _estimate_lines(e: SweepEstimate, speedup: Speedup | None) -> list[str]:
    lines = [f"sweep {e.path}: {e.runs} runs, {e.cell_updates / 1e6:.1f} M cell updates"]
    for shape, n, seconds in e.shapes:
        lines.append(f"  {n:5d} runs of {shape}: {_duration(seconds)} each")
    if speedup is None:
        how = "2-worker speed-up assumed ideal (not measured with --quick)"
        start = "a few seconds"
    else:
        how = f"the measured 1 -> 2 speed-up, {speedup.ratio:.2f}x"
        start = _duration(speedup.startup)
    lines.append(
        f"  estimated wall time: {_duration(e.serial)} on 1 worker, {_duration(e.wall)} on "
        f"{e.jobs} workers ({how}), plus {start} to start the workers"
    )
    return lines


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"

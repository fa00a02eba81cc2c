"""How fast bandsweep runs on this machine, and what a sweep file will cost.

The measurements behind ``bandsweep bench`` and the pytest-benchmark suite (``benchmarks/``,
which imports the helpers below): the kernel's cell-update rate on both lattices, a sweep's
1 -> 2 worker speed-up, the noise generator's time per draw, and the CPU name and features
Numba compiles for. On some x86 hosts AVX-512 code runs slower than AVX2 code, so the noise
generator and the square kernel are timed again in a subprocess compiled for ``haswell``
(AVX2, with every AVX-512 feature turned off).

Timings are the minimum over rounds (the least disturbed figure on a shared machine), with
compilation kept out: the kernels are warmed up (or loaded from Numba's cache) first.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bandsweep.params import Params

# -- shared with benchmarks/ ----------------------------------------------------------------------
#: Steps per round of the square kernel benchmarks (``benchmarks/test_bench_kernels.py``).
SIZES = {32: 1200, 64: 300, 256: 20, 512: 5}
#: Steps that advance a fresh lattice past its initial transient before timing.
SPINUP = 200
#: The 16-run sweep of ``benchmarks/test_bench_sweep.py`` (about 1.6 s a run).
SWEEP_16 = """
name = "bench16"
seed = 7
replicates = 4

[base]
model = "complete"
nx = 64
ny = 64
steps = 12000
warmup = 6000

[grid]
F2_over_F1 = [0.25, 0.5, 0.75, 1.0]
"""
#: The sweep ``bandsweep bench`` times with 1 and 2 workers: 8 runs of about 0.4 s.
SWEEP_8 = """
name = "bench8"
seed = 7
replicates = 2

[base]
model = "complete"
nx = 64
ny = 64
steps = 3000
warmup = 1500

[grid]
F2_over_F1 = [0.25, 0.5, 0.75, 1.0]
"""


def developed_state(params: Params, spinup: int = SPINUP):
    """A fresh lattice advanced by ``spinup`` steps: the timed steps see a developed state."""
    from bandsweep.state import initial_state
    from bandsweep.stepper import advance

    state = initial_state(params)
    advance(state, params, spinup)
    return state


def timed_advance(params: Params, state):
    """``advance`` on a workspace made once, as a run does: the timed steps allocate nothing."""
    from bandsweep.stepper import advance
    from bandsweep.workspace import Workspace

    workspace = Workspace.for_state(state, params)
    return lambda steps, **kw: advance(state, params, steps, workspace=workspace, **kw)


def record(benchmark, cells: int, steps: int) -> None:
    """Cell updates per second of a pytest-benchmark run, in its ``extra_info``."""
    benchmark.extra_info["cells"] = cells
    benchmark.extra_info["steps"] = steps
    benchmark.extra_info["cell_updates_per_s"] = cells * steps / benchmark.stats.stats.min


def noise_draws(nx: int = 64, ny: int = 64, seed: int = 1) -> tuple[Callable[[int], None], int]:
    """(``draw(steps)``, draws per step): the normals the square kernel draws in ``steps``
    steps of an ny x nx lattice, from its generator (``kernels.rng.fill_step_noise``: per row,
    the vectorised hash and ziggurat of ``fill_row_noise``, then a copy into the output)."""
    from bandsweep.kernels import rng

    key = rng.seed_key(seed)
    out = np.empty((rng.NDRAW, ny, nx))

    def draw(steps: int) -> None:
        for step in range(steps):
            rng.fill_step_noise(key, step, out)

    draw(1)  # compile (or load) outside the timing
    return draw, out.size


def best_time(function: Callable[[], Any], rounds: int) -> float:
    """The minimum wall time of ``rounds`` calls."""
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - t0)
    return best


# -- measurements ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rate:
    """Cell updates per second of one lattice (complete preset, one core)."""

    lattice: str
    n: int  # cells per side: n x n, or n x n x n
    cells: int
    steps: int
    seconds: float  # best round

    @property
    def per_second(self) -> float:
        return self.cells * self.steps / self.seconds

    @property
    def size(self) -> str:
        return f"{self.n} x {self.n}" if self.lattice == "square" else f"{self.n}^3"


def lattice_params(lattice: str, n: int) -> Params:
    if lattice == "cubic":
        return Params(lattice="cubic", nx=n, ny=n, nz=n, steps=10, warmup=1)
    return Params(nx=n, ny=n, steps=10, warmup=1)


def kernel_rate(lattice: str, n: int, steps: int, rounds: int = 3, spinup: int = SPINUP) -> Rate:
    """The kernel's rate on an n x n (x n) lattice: the best of ``rounds`` of ``steps`` steps."""
    params = lattice_params(lattice, n)
    step = timed_advance(params, developed_state(params, spinup))
    seconds = best_time(lambda: step(steps), rounds)
    return Rate(lattice, n, params.cells, steps, seconds)


@dataclass(frozen=True)
class Speedup:
    runs: int
    serial: float  # wall time, 1 worker
    parallel: float  # wall time, 2 workers
    startup: float  # starting the 2 workers and loading the kernels (first round's extra)

    @property
    def ratio(self) -> float:
        return self.serial / self.parallel


def sweep_speedup(text: str = SWEEP_8, jobs: int = 2) -> Speedup:
    """Wall time of one sweep with 1 and with ``jobs`` workers, into fresh directories.

    A first round with ``jobs`` workers starts them (loky keeps them for the next call); its
    extra time over the timed round is the start-up cost of a sweep's workers.
    """
    from bandsweep.sweep import expand, run_sweep
    from bandsweep.sweep.spec import parse_sweep

    sweep = parse_sweep(text, "bench.toml")
    with tempfile.TemporaryDirectory(prefix="bandsweep-bench-") as tmp:

        def run(name: str, n_jobs: int) -> float:
            t0 = time.perf_counter()
            outcome = run_sweep(sweep, Path(tmp) / name, jobs=n_jobs, quiet=True)
            if outcome.exit_code != 0:
                raise RuntimeError(f"the benchmark sweep failed: {outcome.summary()}")
            return time.perf_counter() - t0

        first = run("start", jobs)
        parallel = run("parallel", jobs)
        serial = run("serial", 1)
    return Speedup(len(expand(sweep)), serial, parallel, max(0.0, first - parallel))


def noise_ns_per_draw(steps: int = 200, rounds: int = 3) -> float:
    """Nanoseconds per draw of the kernel's noise generator (64 x 64 lattice), in this process."""
    draw, per_step = noise_draws()
    return best_time(lambda: draw(steps), rounds) / (steps * per_step) * 1e9


# -- what Numba compiles for ----------------------------------------------------------------------
#: Feature prefixes that make AVX-512 code (switched off for the AVX2 comparison).
AVX512_PREFIXES = ("avx512", "avx10", "evex512", "amx")
AVX2_CPU = "haswell"
CLEAR_DIFFERENCE = 0.05  # a time ratio within 5% of 1 is noise on a shared machine
VECTOR_PREFIXES = ("sse", "avx", "fma", "neon", "sve")
#: The vector features ``bandsweep bench`` names (the others are counted).
KEY_FEATURES = ("sse4.2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl",
                "neon", "sve")  # fmt: skip
CPU_OVERRIDES = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")


def host_features() -> list[str]:
    """LLVM's feature list of this host, ``+name`` for present, ``-name`` for absent."""
    import llvmlite.binding as ll

    return [f for f in ll.get_host_cpu_features().flatten().split(",") if f]


def numba_target() -> dict[str, Any]:
    """The CPU name and features Numba compiles for, as Numba decides them: ``NUMBA_CPU_NAME``
    and ``NUMBA_CPU_FEATURES`` if set, else the host's (``llvmlite.binding``)."""
    import llvmlite
    import llvmlite.binding as ll
    import numba
    from numba.core import config

    # set at run time from the environment, so not visible to a type checker
    cpu_name, cpu_features = (
        getattr(config, "CPU_NAME", None),
        getattr(config, "CPU_FEATURES", None),
    )
    features = cpu_features or ",".join(host_features())
    enabled = [f[1:] for f in features.split(",") if f.startswith("+")]
    return {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "host_cpu_name": ll.get_host_cpu_name(),
        "cpu_name": cpu_name or ll.get_host_cpu_name(),
        "cpu_name_from_env": cpu_name is not None,
        "features_from_env": cpu_features is not None,
        "vector_isa": vector_isa(enabled),
        "vector_features": [f for f in enabled if f.startswith(VECTOR_PREFIXES)],
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "machine": platform.machine(),
        "load": _load_average(),
    }


def _load_average() -> str:
    """The 1-minute load average: other processes on the cores make every figure lower."""
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except (AttributeError, OSError):
        return "unknown"


def vector_isa(enabled: Sequence[str]) -> str:
    """The widest vector instruction set among the enabled features."""
    have = set(enabled)
    for name, feature in (("AVX-512", "avx512f"), ("AVX2", "avx2"), ("AVX", "avx"),
                          ("SSE4.2", "sse4.2"), ("NEON", "neon"), ("SVE", "sve")):  # fmt: skip
        if feature in have:
            return name
    return "scalar or baseline SIMD"


def cpu_model() -> str:
    """The processor's marketing name (``/proc/cpuinfo`` on Linux), else ``platform``'s."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware")):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def avx2_environment() -> dict[str, str]:
    """Environment of a process whose Numba code is AVX2, not AVX-512: ``NUMBA_CPU_NAME``
    ``haswell`` and the host's features with the AVX-512 ones off (Numba would otherwise pass
    the host's features, AVX-512 included, with the haswell name). Its kernels are cached
    apart (:func:`avx2_cache_dir`)."""
    features = [f"-{f[1:]}" if f[1:].startswith(AVX512_PREFIXES) else f for f in host_features()]
    return {
        "NUMBA_CPU_NAME": AVX2_CPU,
        "NUMBA_CPU_FEATURES": ",".join(features),
        "NUMBA_CACHE_DIR": str(avx2_cache_dir()),
    }


def avx2_cache_dir() -> Path:
    """Where the AVX2 builds are cached, apart from the default ones: ``$NUMBA_CACHE_DIR-avx2``
    if that is set, else ``~/.cache/bandsweep/numba-avx2`` (``$XDG_CACHE_HOME`` if set), else
    a directory in the temporary directory."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if cache:
        return Path(f"{cache.rstrip('/')}-avx2")
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    candidates = (base / "bandsweep", Path(tempfile.gettempdir()) / "bandsweep")
    for path in (where / "numba-avx2" for where in candidates):
        try:
            path.mkdir(parents=True, exist_ok=True)
            return path
        except OSError:
            continue
    return Path(tempfile.mkdtemp(prefix="bandsweep-numba-avx2-"))


_CHILD = """
import json, sys
from bandsweep import bench
print(json.dumps(bench.child_measurements(int(sys.argv[1]), int(sys.argv[2]))))
"""


def child_measurements(noise_steps: int, kernel_steps: int) -> dict[str, Any]:
    """What a subprocess of :func:`compare_targets` measures: its Numba target, the noise
    generator's ns per draw and (if ``kernel_steps``) the square kernel's rate at 64 x 64."""
    out = {"target": numba_target(), "noise_ns": noise_ns_per_draw(noise_steps)}
    if kernel_steps:
        out["kernel_rate"] = kernel_rate("square", 64, kernel_steps, spinup=20).per_second
    return out


def measure_in_subprocess(env: dict[str, str], noise_steps: int, kernel_steps: int) -> dict:
    """:func:`child_measurements` in a fresh Python: this environment without Numba's CPU
    overrides (so, the host's target), plus ``env``."""
    base = {k: v for k, v in os.environ.items() if k not in CPU_OVERRIDES}
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(noise_steps), str(kernel_steps)],
        capture_output=True, text=True, env={**base, **env}, timeout=600,
    )  # fmt: skip
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"benchmark subprocess failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


@dataclass(frozen=True)
class TargetComparison:
    """The same measurements with the default target and compiled for AVX2 (haswell)."""

    default: dict[str, Any]
    avx2: dict[str, Any]

    @property
    def noise_ratio(self) -> float:
        """Time per draw of the default code over the AVX2 code (> 1: AVX2 is faster)."""
        return self.default["noise_ns"] / self.avx2["noise_ns"]

    @property
    def kernel_ratio(self) -> float | None:
        """Kernel time of the default code over the AVX2 code, i.e. the AVX2 rate over the
        default rate (> 1: AVX2 is faster)."""
        if "kernel_rate" not in self.default:
            return None
        return self.avx2["kernel_rate"] / self.default["kernel_rate"]


def compare_targets(
    noise_steps: int = 200, kernel_steps: int = 300, repeats: int = 2
) -> TargetComparison:
    """Time the noise generator (and the square kernel) in fresh processes with the host's
    target and with :func:`avx2_environment`, alternating ``repeats`` times (A B A B: a
    neighbour's load hits both alike), and keep each one's best figures."""
    runs: dict[str, list[dict]] = {"default": [], "avx2": []}
    for _ in range(repeats):
        runs["default"].append(measure_in_subprocess({}, noise_steps, kernel_steps))
        runs["avx2"].append(measure_in_subprocess(avx2_environment(), noise_steps, kernel_steps))
    best = {}
    for name, results in runs.items():
        best[name] = {**results[0], "noise_ns": min(r["noise_ns"] for r in results)}
        if kernel_steps:
            best[name]["kernel_rate"] = max(r["kernel_rate"] for r in results)
    return TargetComparison(best["default"], best["avx2"])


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
    points = sorted((r.cells, r.per_second) for r in rates if r.lattice == lattice)
    if not points:
        points = sorted((r.cells, r.per_second) for r in rates)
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
) -> SweepEstimate:
    """Wall time of a sweep file's runs from the measured rates.

    Each run costs ``cells x steps / rate`` (the rate of its lattice at its size) plus
    ``per_run_overhead`` (metrics, bootstrap, writing); ``jobs`` workers divide the sum by
    their speed-up: the measured 1 -> 2 one per pair of workers, but never more workers than
    cores or runs; the wall time is at least the longest run. Diverged runs stop early, so
    the estimate is an upper bound for them.
    """
    from bandsweep.sweep import expand, load_sweep

    runs = [run.params for run in expand(load_sweep(path))]
    costs = [p.cells * p.steps / rate_for(rates, p.lattice, p.cells) + per_run_overhead
             for p in runs]  # fmt: skip
    serial = float(sum(costs))
    workers = max(1, min(jobs, os.cpu_count() or 1, len(runs)))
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


@dataclass
class Report:
    target: dict[str, Any]
    rates: list[Rate]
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
    from bandsweep.run import warm_up

    t0 = time.perf_counter()
    progress("loading the kernels")
    warm_up()
    warm_up(lattice="cubic")
    report = Report(numba_target(), [])
    for lattice, n, steps in QUICK_SIZES if quick else FULL_SIZES:
        progress(f"kernel, {lattice} lattice, n = {n}")
        spinup = 20 if quick else (SPINUP if lattice == "square" else 50)
        report.rates.append(kernel_rate(lattice, n, steps, 2 if quick else 3, spinup))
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
    from bandsweep.sweep.spec import parse_sweep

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
        f"  {'lattice':8s}{'size':>10s}{'M cell updates/s':>20s}{'ns per cell':>14s}",
    ]
    for r in report.rates:
        lines.append(f"  {r.lattice:8s}{r.size:>10s}{r.per_second / 1e6:20.1f}"
                     f"{1e9 / r.per_second:14.1f}")  # fmt: skip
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
                "bandsweep.bench.avx2_environment() sets them"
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

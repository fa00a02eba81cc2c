"""How fast bandsweep runs on this machine: the measurements behind ``bandsweep bench``.

They serve :mod:`bandsweep.cli.bench_report` (a sweep file's cost, the report) and the
pytest-benchmark suite (``benchmarks/``, which imports the helpers below): the kernel's
cell-update rate on both lattices and its share of the core's FMA peak (the roofline), a
sweep's 1 -> 2 worker speed-up, the time a run spends outside the kernel, the noise
generator's time per draw, and the CPU name and features Numba compiles for. On some x86
hosts AVX-512 code runs slower than AVX2 code, so the noise generator and the square kernel
are timed again in a subprocess compiled for ``haswell`` (AVX2, with every AVX-512 feature
turned off).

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bandsweep.engine.lines import Batch
from bandsweep.engine.params import Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.stepper import advance
from bandsweep.engine.workspace import Workspace
from bandsweep.kernels import rng
from bandsweep.kernels import step as kernel_step
from bandsweep.kernels.flops import FMA_DEPTH, flops_per_cell, fma_chains
from bandsweep.measures.bands import fit_erf_of
from bandsweep.simulation import run
from bandsweep.sweep import expand, run_sweep
from bandsweep.sweep.spec import parse_sweep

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
    state = initial_state(params)
    advance(state, params, spinup)
    return state


def timed_advance(params: Params, state):
    """``advance`` on a workspace made once, as a run does: the timed steps allocate nothing."""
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
    runs: int = 1  # > 1: a batch of that many n x n runs (``engine.lines``)

    @property
    def per_second(self) -> float:
        return self.cells * self.steps / self.seconds

    @property
    def size(self) -> str:
        if self.runs > 1:
            return f"{self.runs} x {self.n}^2"
        return f"{self.n} x {self.n}" if self.lattice == "square" else f"{self.n}^3"

    @property
    def label(self) -> str:
        """The lattice, or ``batch`` for a batch of square runs."""
        return "batch" if self.runs > 1 else self.lattice


def lattice_params(lattice: str, n: int) -> Params:
    if lattice == "cubic":
        return Params(lattice="cubic", nx=n, ny=n, nz=n, steps=10, warmup=1)
    return Params(nx=n, ny=n, steps=10, warmup=1)


def developed_batch(runs: int, n: int = 32, spinup: int = SPINUP) -> Callable[[int], Any]:
    """``advance(steps)`` of a batch of ``runs`` n x n runs (seeds 1 .. runs, complete
    preset) advanced by ``spinup`` steps: the timed steps see a developed state."""
    params = lattice_params("square", n)
    batch = Batch.of([params.replace(seed=s) for s in range(1, runs + 1)])
    batch.advance(spinup)
    return lambda steps: batch.advance(steps)


def batch_rate(runs: int, n: int, steps: int, rounds: int = 3, spinup: int = SPINUP) -> Rate:
    """The batch kernel's rate on ``runs`` runs of n x n: the best of ``rounds``."""
    step = developed_batch(runs, n, spinup)
    seconds = best_time(lambda: step(steps), rounds)
    return Rate("square", n, runs * n * n, steps, seconds, runs)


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
    extra time over the timed round is the start-up cost of a sweep's workers. Every run
    alone (``batch=1``): the figures price runs alone, as the sweep estimate does.
    """
    sweep = parse_sweep(text, "bench.toml")
    with tempfile.TemporaryDirectory(prefix="bandsweep-bench-") as tmp:

        def run(name: str, n_jobs: int) -> float:
            t0 = time.perf_counter()
            outcome = run_sweep(sweep, Path(tmp) / name, jobs=n_jobs, quiet=True, batch=1)
            if outcome.exit_code != 0:
                raise RuntimeError(f"the benchmark sweep failed: {outcome.summary()}")
            return time.perf_counter() - t0

        first = run("start", jobs)
        parallel = run("parallel", jobs)
        serial = run("serial", 1)
    return Speedup(len(expand(sweep)), serial, parallel, max(0.0, first - parallel))


#: The run whose time outside the kernel :func:`run_tax` measures: the paper's lattice, the
#: default 20000 steps (10000 of warm-up).
TAX_RUN: dict[str, Any] = {"nx": 32, "ny": 32, "steps": 20000, "seed": 3}


@dataclass(frozen=True)
class RunTax:
    """Where the time of one ``simulate`` goes (seconds of its best round)."""

    total: float
    kernel: float  # inside the kernel calls, less their dispatch (agglomeration samples too)
    calls: int  # kernel calls
    dispatch: float  # the calls' dispatch: calls x the time of a call of 0 steps
    observers: float  # snapshots (``observers.fire``; agglomeration samples are in the kernel)
    result: float  # the Result: profiles, errors, convergence, metrics (``build_result``)
    bare: float = math.nan  # the kernel alone: the run's steps in one call, no samples

    @property
    def outside(self) -> float:
        return self.total - self.kernel

    @property
    def share(self) -> float:
        """The share of the run spent outside the kernel calls."""
        return self.outside / self.total

    @property
    def tax(self) -> float:
        """The run's time beyond advancing its lattice: all but :attr:`bare`."""
        return self.total - self.bare

    @property
    def tax_share(self) -> float:
        """The share of the run that is not the bare kernel (issue 19's "per-run tax")."""
        return self.tax / self.total

    @property
    def sampling(self) -> float:
        """Inside the kernel calls beyond the bare steps: the agglomeration samples, each
        call's setup, and the difference of two timings (noise)."""
        return self.kernel - self.bare


def run_tax(
    params: Params | None = None, rounds: int = 3, clock: Callable[[], float] = time.perf_counter
) -> RunTax:
    """Time ``simulate(params)`` (default :data:`TAX_RUN`) and, in the same rounds, its kernel
    calls, observers and result building, by timing wrappers around them, then the bare
    kernel: ``stepper.advance`` of the run's steps in one call from the initial state. The
    best round (the least total) is kept, and the least bare time. A kernel call's dispatch
    (the time of a call of 0 steps, measured before) counts as outside the kernel."""
    params = Params(**TAX_RUN) if params is None else params
    spent: dict[str, float] = {}
    originals = dict(kernel_step.DRIVERS), run.fire, run.build_result

    def timed(name: str, function: Callable) -> Callable:
        def call(*args, **kwargs):
            t0 = clock()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + clock() - t0
                spent[f"{name} calls"] = spent.get(f"{name} calls", 0) + 1

        return call

    def bare() -> float:
        state = initial_state(params)
        workspace = Workspace.for_state(state, params)
        t0 = clock()
        advance(state, params, params.max_steps if params.extends else params.steps,
                workspace=workspace)  # fmt: skip
        return clock() - t0

    kernel_step.DRIVERS.update({k: timed("kernel", d) for k, d in originals[0].items()})
    run.fire, run.build_result = timed("observers", run.fire), timed("result", run.build_result)
    try:
        state = initial_state(params)
        advance(state, params, 0)
        spent.clear()
        for _ in range(1000):
            advance(state, params, 0)
        empty_call = spent["kernel"] / spent["kernel calls"]
        best: RunTax | None = None
        least_bare = math.inf
        for _ in range(rounds):
            spent.clear()
            fit_erf_of.cache_clear()  # the same run again: its fits are kept from the last
            t0 = clock()
            run.simulate(params)
            total = clock() - t0
            calls = int(spent["kernel calls"])
            found = RunTax(total, spent["kernel"] - calls * empty_call, calls, calls * empty_call,
                           spent.get("observers", 0.0), spent["result"])  # fmt: skip
            best = found if best is None or found.total < best.total else best
            least_bare = min(least_bare, bare())
    finally:
        kernel_step.DRIVERS.update(originals[0])
        run.fire, run.build_result = originals[1], originals[2]
    assert best is not None
    return replace(best, bare=least_bare)


#: Elements of the FMA peak's array: independent chains (1 KiB, in the L1 cache), and the rounds
#: of one timing (2 FMA_DEPTH x 128 x 500000 = 1 GFLOP, about 30 ms on one core).
PEAK_CHAINS = 128
PEAK_ROUNDS = 500_000


def fma_peak_gflops(rounds: int = 5, n: int = PEAK_ROUNDS) -> float:
    """The FMA peak of one core in GFLOP/s: the best of ``rounds`` timings of
    ``kernels.flops.fma_chains`` (vectorised independent chains of fused multiply-adds)."""
    x = np.linspace(0.5, 1.5, PEAK_CHAINS)
    fma_chains(1, 0.999999, 1e-6, x)  # compile (or load) outside the timing
    seconds = best_time(lambda: fma_chains(n, 0.999999, 1e-6, x), rounds)
    return 2 * FMA_DEPTH * PEAK_CHAINS * n / seconds / 1e9


def peak_share(rate: Rate, peak_gflops: float, model: str = "complete") -> float:
    """The kernel's share of the compute bound: its flops per second over the FMA peak."""
    return rate.per_second * flops_per_cell(rate.lattice, model) / (peak_gflops * 1e9)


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
from bandsweep.cli import bench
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

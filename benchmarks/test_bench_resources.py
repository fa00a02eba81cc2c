"""Compile time (cold and warm Numba cache) and memory of a 512 x 512 run.

Both run in fresh subprocesses, so that nothing this process has compiled or allocated counts.
"""

import json
import os
import subprocess
import sys
import tempfile

import pytest

COMPILE = """
import json, time
t0 = time.perf_counter()
from bandsweep.simulation.run import warm_up
t1 = time.perf_counter()
warm_up(parallel=True)
print(json.dumps({"import_s": t1 - t0, "compile_s": time.perf_counter() - t1}))
"""

MEMORY = """
import json, tracemalloc
from bandsweep import Params, simulate
from bandsweep.simulation.run import warm_up

def status(key):  # kB figures of /proc/self/status, in bytes
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024

warm_up()
baseline_rss = status("VmRSS")
with open("/proc/self/clear_refs", "w") as fh:  # reset the peak (VmHWM) to the current RSS
    fh.write("5")
tracemalloc.start()
params = Params(nx=512, ny=512, steps=40, warmup=20)
simulate(params)
_, peak = tracemalloc.get_traced_memory()
print(json.dumps({
    "cells": params.nx * params.ny,
    "traced_peak_bytes": peak,
    "peak_rss_bytes": status("VmHWM"),
    "baseline_rss_bytes": baseline_rss,
}))
"""


def run_python(code, env=None):
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        env={**os.environ, **(env or {})},
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("cache", ["cold", "warm"])
def test_compile(benchmark, cache):
    benchmark.group = "compile"
    with tempfile.TemporaryDirectory() as cache_dir:
        env = {"NUMBA_CACHE_DIR": cache_dir}
        if cache == "warm":
            run_python(COMPILE, env)  # fill the cache once
        info = {}

        def fresh_dir():
            if cache == "cold":
                for name in os.listdir(cache_dir):
                    subprocess.run(["rm", "-rf", os.path.join(cache_dir, name)], check=True)

        def once():
            info.update(run_python(COMPILE, env))

        benchmark.pedantic(once, setup=fresh_dir, rounds=2 if cache == "cold" else 3)
        benchmark.extra_info.update(info)


def test_memory_512(benchmark):
    benchmark.group = "memory"
    info = {}
    benchmark.pedantic(lambda: info.update(run_python(MEMORY)), rounds=1)
    info["bytes_per_cell"] = info["traced_peak_bytes"] / info["cells"]
    info["rss_bytes_per_cell"] = (info["peak_rss_bytes"] - info["baseline_rss_bytes"]) / info[
        "cells"
    ]
    benchmark.extra_info.update(info)


def test_avx512_against_avx2(benchmark):
    """The noise generator and the 64 x 64 kernel in fresh processes, compiled for the host
    and for haswell (AVX2), as ``bandsweep bench`` reports them (bandsweep/cli/bench.py)."""
    from bandsweep.cli import bench

    benchmark.group = "cpu-target"
    if "avx512f" not in bench.numba_target()["vector_features"]:
        pytest.skip("Numba does not target AVX-512 here")
    found = {}
    benchmark.pedantic(lambda: found.update(c=bench.compare_targets()), rounds=1)
    c = found["c"]
    benchmark.extra_info.update(
        noise_ns_default=c.default["noise_ns"], noise_ns_avx2=c.avx2["noise_ns"],
        kernel_rate_default=c.default["kernel_rate"], kernel_rate_avx2=c.avx2["kernel_rate"],
        cpu_name=c.default["target"]["cpu_name"],
    )  # fmt: skip

"""The memory estimate against measured peaks, and ``simulate``'s own memory check (issue 22,
item 10: the estimate ran low, 0.69 GB for a run that peaked at 1.61 GB, and ``simulate``
from Python checked nothing)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bandsweep.engine import limits
from bandsweep.engine.params import Params
from bandsweep.simulation.run import simulate

#: Shapes measured in one process that loads the kernels once and forks a child per shape:
#: a child's peak RSS starts from the parent's current RSS, so the child's peak is that of the
#: run in a process that has loaded the kernels. (Loading them is a transient of its own,
#: left out: about 0.3 GB from Numba's cache, seen at 0.54 GB, about 1.4 GB when it compiles.)
#: Small runs (seconds each), chosen so that each cost of the estimate shows above the noise:
#: the baseline, the series of many steps, many snapshots (written as a sweep writes them),
#: a large lattice, a cubic one.
SHAPES = {
    "baseline": ({"nx": 8, "ny": 8, "steps": 2000, "warmup": 1000}, 0),
    "steps": ({"nx": 8, "ny": 8, "steps": 150_000, "warmup": 1000}, 0),
    "snapshots": ({"nx": 8, "ny": 8, "steps": 4000, "warmup": 1000}, 4001),
    "cells": ({"nx": 256, "ny": 256, "steps": 40, "warmup": 20}, 0),
    "cubic": ({"lattice": "cubic", "nx": 24, "ny": 24, "nz": 24, "steps": 40, "warmup": 20}, 41),
}

MEASURE = textwrap.dedent(
    """
    import json, os, resource, sys
    import pyarrow.parquet as pq
    from bandsweep.engine.params import Params
    from bandsweep.simulation.run import warm_up
    from bandsweep.sweep import write
    from bandsweep.sweep.task import run_task

    shapes, out = json.loads(sys.argv[1]), sys.argv[2]
    for lattice in sorted({fields.get("lattice", "square") for fields, _ in shapes.values()}):
        warm_up(lattice=lattice)
    start_up = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps(["start-up", "ok", start_up]), flush=True)
    for name, (fields, snapshots) in shapes.items():
        read, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # a run as a sweep's worker runs it, and its snapshots table written
            os.close(read)
            record = run_task(name, Params(**fields, seed=1).to_dict(), list(range(snapshots)))
            if snapshots:
                pq.write_table(write.snapshots_table([record]), os.path.join(out, name))
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            os.write(write_end, json.dumps([name, record["status"], peak]).encode())
            os._exit(0)
        os.close(write_end)
        os.waitpid(pid, 0)
        print(os.read(read, 1000).decode(), flush=True)
    """
)


@pytest.fixture(scope="module")
def measured(tmp_path_factory) -> dict[str, int]:
    """Each shape's peak RSS in a process with the kernels loaded (``bandsweep simulate``, a
    sweep's worker), and ``start-up``: the peak of loading them."""
    if not hasattr(os, "fork"):
        pytest.skip("needs fork")
    out = tmp_path_factory.mktemp("memory")
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, json.dumps(SHAPES), str(out)],
        capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    peaks = {}
    for line in done.stdout.splitlines():
        name, status, peak = json.loads(line)
        assert status == "ok", name
        peaks[name] = peak
    return peaks


def estimate(name: str) -> int:
    fields, snapshots = SHAPES[name]
    return limits.run_memory(Params(**fields), snapshots)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_the_memory_estimate_is_above_the_measured_peak(measured, name):
    assert estimate(name) >= measured[name], (estimate(name), measured[name])
    assert estimate(name) <= 2.5 * measured[name]  # an estimate, not a bound of no use


@pytest.mark.parametrize("name", ["steps", "snapshots", "cells"])
def test_each_cost_of_the_estimate_covers_what_it_measures(measured, name):
    # the growth over the baseline run: the cost per step, per snapshot, per cell
    more = measured[name] - measured["baseline"]
    assert estimate(name) - estimate("baseline") >= more > 0, (name, more)


def test_simulate_checks_its_memory_and_a_limit_lifts_it():
    params = Params(nx=8, ny=8, steps=40, warmup=20, seed=1)
    with pytest.raises(
        limits.LimitError, match=r"nx\*ny=8\*8 and steps=40 needs about .* max_memory="
    ):
        simulate(params, max_memory=1e6)
    with pytest.raises(limits.LimitError, match=r"steps=10000000000 needs about 1\.92e"):
        simulate(params, steps=10_000_000_000)  # refused at once, before any allocation
    need = limits.run_memory(params, 41)
    with pytest.raises(limits.LimitError, match="and 41 snapshots needs"):
        simulate(params, snapshot_steps=range(41), max_memory=need - 1)
    assert simulate(params, snapshot_steps=range(41), max_memory=need).ok
    assert simulate(params, max_memory=None).ok


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "4GB", True])
def test_a_bad_max_memory_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=f"max_memory={bad!r} must be"):
        simulate(Params(nx=8, ny=8, steps=40, warmup=20), max_memory=bad)


def test_the_documented_memory_error_is_the_one_given():
    doc = (Path(__file__).parents[1] / "docs" / "sweeps.md").read_text()
    try:
        limits.check_run_memory(Params(nx=8192, ny=8192), limits.DEFAULT_MAX_MEMORY)
    except limits.LimitError as exc:
        assert f"bandsweep: error: {exc}" in doc
    else:
        raise AssertionError("8192 x 8192 is within the default limit")

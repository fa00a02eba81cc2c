"""Run several runs of one lattice and model together: :func:`simulate_batch`.

The runs of a batch advance in one kernel call per chunk of steps (``engine.lines``), and each
run's Result is built as :func:`~bandsweep.simulation.run.simulate` builds it, from its own
window, series and samplers: bit for bit the Result of the run alone, but its ``runtime``
(the batch's, shared equally).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from bandsweep.engine import limits
from bandsweep.engine.lines import Batch, unbatchable
from bandsweep.engine.params import Params
from bandsweep.engine.state import n_profiles
from bandsweep.kernels.step import Sample
from bandsweep.measures import agglomeration
from bandsweep.simulation.geometry import geometry_of
from bandsweep.simulation.observers import AgglomerationSampler, FlowSampler, fire, next_stop
from bandsweep.simulation.result import Result, build_result
from bandsweep.simulation.run import (
    Window,
    checked_limit,
    finish,
    simulate,
    warmup_chunks,
    window_blocks,
)


def simulate_batch(
    params: Sequence[Params],
    *,
    progress: Callable[[int, int], None] | None = None,
    max_memory: float | None = limits.DEFAULT_MAX_MEMORY,
) -> list[Result]:
    """Run ``params``, runs that differ only in their seed, as one batch.

    Each Result is bit for bit that of ``simulate(p)`` (its arrays, metrics and status), its
    ``runtime`` the batch's divided among the runs. A run that blows up stops the batch's
    kernel: every run of the batch is then simulated alone, so a diverged run reports what it
    would alone and leaves the others' results untouched (near an instability a batch can
    then cost up to twice its runs alone).

    Parameters
    ----------
    params
        The runs (``engine.lines.unbatchable`` says which cannot batch: a lattice other than
        the square one, which also rules out the split-bottom cell, or an extended run).
    progress
        Called as ``progress(steps_done, steps_total)`` after each chunk (the steps of every
        run of the batch); after a run blew up, once per chunk of each run simulated alone,
        from its start.
    max_memory
        Refuse the batch, before anything is allocated, if its estimated memory
        (``limits.batch_memory``) is above this many bytes; ``None``: no limit.

    Raises
    ------
    TypeError
        An element of ``params`` is not a Params.
    ValueError
        No runs, a run that cannot batch, runs that differ in more than their seed, or a
        batch above ``max_memory``.
    """
    params = list(params)
    if not params:
        raise ValueError("simulate_batch needs at least one Params")
    for p in params:
        if not isinstance(p, Params):
            raise TypeError(f"params must be Params, not {type(p).__name__} {p!r:.40}")
        reason = unbatchable(p)
        if reason is not None:
            raise ValueError(f"run seed={p.seed} cannot join a batch: {reason}")
    limit = None if max_memory is None else checked_limit(max_memory)
    if len(params) == 1:
        return [simulate(params[0], progress=progress, max_memory=limit)]
    first = params[0]
    if limit is not None:
        limits.check_run_memory(first, limit, 0, "max_memory=", "in bytes, or None for no limit",
                                runs=len(params))  # fmt: skip
    t0 = time.perf_counter()
    batch = Batch.of(params)
    results = _run(batch, progress)
    if results is None:  # a run blew up: each alone, so that each reports what it would
        return [simulate(p, progress=progress, max_memory=limit) for p in params]
    share = (time.perf_counter() - t0) / len(params)
    for result in results:
        result.runtime = share
    return results


def _run(batch: Batch, progress: Callable[[int, int], None] | None) -> list[Result] | None:
    """The time loop of :func:`simulate` for every run of ``batch`` at once; None if a run
    blew up."""
    params = batch.params
    first = params[0]
    geometry = geometry_of(first)
    t0 = time.perf_counter()
    views = [batch.run_state(b) for b in range(batch.runs)]
    samplers = [AgglomerationSampler(p) for p in params]
    sample = _stacked_episodes(samplers, samplers[0].trigger.count(0, first.steps))
    flows = [FlowSampler(p, batch.run_workspace(b)) for b, p in enumerate(params)]
    series_chunks: list[list[np.ndarray]] = [[] for _ in params]

    def observe() -> None:
        for view, flow in zip(views, flows, strict=True):
            view.step = batch.state.step
            fire((flow,), view)

    def run(n: int, prof: np.ndarray | None = None) -> bool:
        end = batch.state.step + n
        while batch.state.step < end:
            n_steps = next_stop(flows[:1], batch.state.step, end) - batch.state.step
            chunk, diverged = batch.advance(n_steps, prof=prof, sample=sample)
            if diverged:
                return True
            for b in range(batch.runs):
                series_chunks[b].append(chunk[b])
            observe()
        if progress is not None:
            progress(batch.state.step, first.steps)
        return False

    observe()
    for n in warmup_chunks(first):
        if n and run(n):
            return None
    windows = [Window(p, geometry) for p in params]
    for n in window_blocks(first):
        prof = np.zeros((batch.runs, n_profiles(first), first.ny))
        if run(n, prof):
            return None
        for b, window in enumerate(windows):
            window.add(n, prof[b], None)
    results = []
    for b, p in enumerate(params):
        views[b].step = batch.state.step
        result = build_result(p, views[b], windows[b], series_chunks[b], False, t0)
        finish(result, geometry, samplers[b], flows[b], False)
        results.append(result)
    return results


def _stacked_episodes(samplers: list[AgglomerationSampler], samples: int) -> Sample:
    """The kernel's agglomeration sample for every run of a batch: each run's episode state
    one row of stacked arrays, with room for all ``samples`` of the window, and each run's
    counter reading its row (so its metrics are its own)."""
    counters = [s.episodes for s in samplers]
    rooms = [c.kernel_state(samples) for c in counters]
    stacked = [np.concatenate(parts) for parts in zip(*rooms, strict=True)]
    for b, c in enumerate(counters):
        c.run, c.from_start, c.complete, c.censored, c.totals = (a[b] for a in stacked)
    t = samplers[0].trigger
    return Sample(t.period, t.phase, agglomeration.LEVEL, *stacked)

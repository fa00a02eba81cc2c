"""Observers of a run, each fired by a trigger at given steps (snapshots), and the agglomeration
sampler, whose trigger the step kernel fires itself.

A trigger is a boolean function of the time step that also says when it fires next (so that
the time loop can stop there: chunked stepping is bit-identical to one call). The time loop
only asks each observer's trigger "now?" after every chunk of steps, and calls ``observe``;
a new measurement is a new observer, not an edit of the loop (HOOMD-blue's writers and
analyzers with their triggers).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from typing import Protocol

import numpy as np

from bandsweep.engine.params import Params
from bandsweep.engine.state import State
from bandsweep.engine.workspace import Workspace
from bandsweep.kernels.step import Sample
from bandsweep.measures import agglomeration, coherence, limiters


class Trigger(Protocol):
    def __call__(self, step: int) -> bool: ...

    def next_after(self, step: int) -> int | None:
        """The first step after ``step`` at which the trigger fires (None: never again)."""


class Observer(Protocol):
    trigger: Trigger

    def observe(self, state: State) -> None: ...


class Periodic:
    """Fires at the steps ``phase + k period`` for k >= 1 (after ``phase``, not at it)."""

    def __init__(self, period: int, phase: int = 0) -> None:
        self.period, self.phase = period, phase

    def __call__(self, step: int) -> bool:
        return step > self.phase and (step - self.phase) % self.period == 0

    def next_after(self, step: int) -> int:
        return self.phase + self.period * (max(step - self.phase, 0) // self.period + 1)

    def count(self, after: int, upto: int) -> int:
        """How many times it fires at the steps ``after + 1`` to ``upto``."""
        return max(upto - self.phase, 0) // self.period - max(after - self.phase, 0) // self.period


class On:
    """Fires at each of the given steps."""

    def __init__(self, steps: Iterable[int]) -> None:
        self.steps = sorted(set(steps))

    def __call__(self, step: int) -> bool:
        k = bisect.bisect_left(self.steps, step)
        return k < len(self.steps) and self.steps[k] == step

    def next_after(self, step: int) -> int | None:
        k = bisect.bisect_right(self.steps, step)
        return self.steps[k] if k < len(self.steps) else None


class Pairs:
    """Fires at the steps ``phase + k period - 1`` and ``phase + k period`` for k >= 1: a
    sample and the step before it (``period`` >= 2)."""

    def __init__(self, period: int, phase: int = 0) -> None:
        if period < 2:
            raise ValueError(f"period={period} must be at least 2")
        self.period, self.phase = period, phase

    def first(self, step: int) -> bool:
        """Whether ``step`` is the first of a pair (the step before a sample)."""
        return step > self.phase and (step + 1 - self.phase) % self.period == 0

    def __call__(self, step: int) -> bool:
        return step > self.phase and (step - self.phase) % self.period in (0, self.period - 1)

    def next_after(self, step: int) -> int:
        # the two interleaved periodic triggers: the samples, and the steps before them
        samples = Periodic(self.period, self.phase).next_after(step)
        before = Periodic(self.period, self.phase - 1).next_after(step)
        return min(samples, before)


def fire(observers: Iterable[Observer], state: State) -> None:
    """Let every observer whose trigger fires at ``state.step`` observe the state."""
    for observer in observers:
        if observer.trigger(state.step):
            observer.observe(state)


def next_stop(observers: Iterable[Observer], step: int, end: int) -> int:
    """The step to advance to from ``step``: ``end``, or an earlier step an observer wants."""
    stops = (observer.trigger.next_after(step) for observer in observers)
    return min([end, *(s for s in stops if s is not None)])


class AgglomerationSampler:
    """Samples which interior cells hold an agglomeration (psi above ``agglomeration.LEVEL``)
    every ``agglomeration.SAMPLE_EVERY`` steps of the averaging window, for the lifetimes of
    the episodes (``agglomeration.EpisodeCounter``).

    Not an observer of the time loop: the step kernel takes the samples inside its call, at
    the steps of :attr:`trigger` (:meth:`in_kernel`), so that the loop is not stopped every
    ten steps for them (a call and its Python cost more than the sample). :meth:`observe`
    takes the sample of a given state, the one the kernel takes at that step.
    """

    def __init__(self, params: Params) -> None:
        every = agglomeration.SAMPLE_EVERY
        self.trigger = Periodic(every, phase=params.warmup)
        self.episodes = agglomeration.EpisodeCounter((params.ny - 2) * params.row_cells, every)

    def in_kernel(self, step: int, n_steps: int) -> Sample:
        """What the kernel needs to take the samples of steps ``step + 1`` to ``step +
        n_steps`` (``kernels.step.Sample``)."""
        t = self.trigger
        room = self.episodes.kernel_state(t.count(step, step + n_steps))
        return Sample(t.period, t.phase, agglomeration.LEVEL, *room)

    def observe(self, state: State) -> None:
        self.episodes.add(state.psi[1:-1] > agglomeration.LEVEL)


class FlowSampler:
    """Samples the interior cells' x rates every ``coherence.SAMPLE_EVERY`` steps of the
    averaging window, each time at the step before too, for the chatter and the row coherence
    of the flow (``coherence.FlowCounter``); at the second step of each pair, where the mass
    limits bound (``limiters.LimiterCounter``), from the kernels' ``workspace``, which holds
    that step's out-limited fluxes and in-limiter factors."""

    def __init__(self, params: Params, workspace: Workspace) -> None:
        self.pairs = Pairs(coherence.SAMPLE_EVERY, phase=params.warmup)
        self.trigger: Trigger = self.pairs
        self.flow = coherence.FlowCounter(coherence.NOISE_SIGMAS * params.sigma_psi)
        self.limits = limiters.LimiterCounter(params.ny)
        self.workspace = workspace

    def observe(self, state: State) -> None:
        vx = state.rate[0]
        if self.pairs.first(state.step):
            self.flow.look_before(vx)
        else:
            self.flow.add(vx)
            self.limits.add(vx, self.workspace.flux[0], self.workspace.limiter)


class Snapshots:
    """Records the ``vx``, ``vy`` and ``psi`` fields at the given steps, ``{step: {"vx": ...,
    "vy": ..., "psi": ...}}`` (lattice order; on the cubic lattice the middle plane
    k = nz // 2, the one ``plot_snapshot`` shows)."""

    def __init__(self, steps: Iterable[int]) -> None:
        self.trigger: Trigger = On(steps)
        self.snapshots: dict[int, dict[str, np.ndarray]] = {}

    def observe(self, state: State) -> None:
        if state.step in self.snapshots:
            return
        vx, vy, psi = state.rate[0], state.rate[1], state.psi
        if psi.ndim == 3:
            k = psi.shape[1] // 2
            vx, vy, psi = vx[:, k], vy[:, k], psi[:, k]
        self.snapshots[state.step] = {"vx": vx.copy(), "vy": vy.copy(), "psi": psi.copy()}

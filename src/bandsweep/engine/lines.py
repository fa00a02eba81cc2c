"""Runs interleaved: a batch of square runs of one lattice and model, advanced together.

A batch interleaves its runs' lattices along x: every array of the batch is that of a lattice
``runs`` times wider, cell j of run b at column ``j runs + b`` of each row. The kernel
(``kernels.step.advance_batch``) takes a cell's neighbours ``runs`` columns away, so each run
is periodic in x on its own, each run's noise is its own stream and each run's sums its own.
So run b advances bit for bit as it would alone, and the kernel's vector loops run across the
runs, over rows ``runs`` times longer, which is what a small lattice's loops need
(docs/performance.md, "Batches").

Runs batch together when they differ in nothing but their seed (:func:`batch_key`) and run
on the square lattice without an extension (:func:`unbatchable`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from bandsweep.engine.boundaries import boundary_data
from bandsweep.engine.coefficients import force_limit, kernel_inputs
from bandsweep.engine.layout import staggered
from bandsweep.engine.params import Params
from bandsweep.engine.state import State, initial_state
from bandsweep.engine.stepper import NO_FIELD, no_sample
from bandsweep.engine.workspace import Workspace
from bandsweep.kernels import arch, step
from bandsweep.kernels.rng import seed_key


def batch_key(params: Params) -> Params:
    """What runs must share to run in one batch: everything but the seed."""
    return params.replace(seed=0)


def unbatchable(params: Params) -> str | None:
    """Why a run cannot join a batch (None: it can). The kernel's batch is of square lattices
    (so of the Couette cell: the split-bottom cell, whose line fields a batch does not record,
    is cubic); an extended run decides its own length."""
    if params.lattice != "square":
        return f"lattice={params.lattice!r} (a batch is of square lattices)"
    if params.extends:
        return f"max_steps={params.max_steps} (an extended run decides its own length)"
    return None


@dataclass
class Batch:
    """The state of a batch of runs (``kernels.step`` layout, lattice order), its work
    buffers and its kernel arguments; :meth:`run_state` is run b's view of it."""

    params: list[Params]
    state: State  # every array (..., ny, nx runs), the runs interleaved
    workspace: Workspace
    bounds: step.Boundary
    model: step.Model

    @classmethod
    def of(cls, params: list[Params]) -> Batch:
        """A batch of ``params`` at their initial state; ValueError if one cannot join it
        (:func:`unbatchable`) or differs from the first in more than its seed."""
        first = params[0]
        for p in params:
            reason = unbatchable(p)
            if reason is not None:
                raise ValueError(f"run seed={p.seed} cannot join a batch: {reason}")
            if batch_key(p) != batch_key(first):
                field = next(
                    f.name for f in fields(Params)
                    if f.name != "seed" and getattr(p, f.name) != getattr(first, f.name)
                )  # fmt: skip
                raise ValueError(
                    f"runs of a batch differ only in seed: {field}={getattr(p, field)!r} "
                    f"against {getattr(first, field)!r}"
                )
        runs = [initial_state(p) for p in params]

        def joined(name: str, slot: int) -> np.ndarray:  # in initial_state's slot
            return _interleaved([getattr(s, name) for s in runs], slot)

        state = State(
            joined("force", 0), joined("psi", 2), joined("rate", 3), joined("engaged", 13)
        )
        workspace = Workspace.for_state(state, first.replace(nx=first.nx * len(params)))
        workspace.row_stats = staggered((len(params), *workspace.row_stats.shape[1:]), 15)
        resting, closed, free = boundary_data(first).rows
        bounds = step.Boundary(np.repeat(resting, len(params), axis=-1), closed, free)
        coef, flags = kernel_inputs(first)
        keys = np.array([seed_key(p.seed) for p in params])
        model = step.Model(coef, flags, keys, force_limit(first), first.nx, True)
        return cls(list(params), state, workspace, bounds, model)

    @property
    def runs(self) -> int:
        return len(self.params)

    def columns(self, b: int) -> slice:
        """Run b's columns of the batch's arrays."""
        return slice(b, None, self.runs)

    def run_state(self, b: int) -> State:
        """Run b's state: views of its columns (its step the batch's at the time)."""
        cols = self.columns(b)
        s = self.state
        return State(s.force[..., cols], s.psi[..., cols], s.rate[..., cols],
                     s.engaged[..., cols], s.step)  # fmt: skip

    def run_workspace(self, b: int) -> Workspace:
        """Run b's view of the work buffers the observers read (the fluxes and the in-limiter
        of the latest step); the per-thread scratch rows are the batch's."""
        cols = self.columns(b)
        w = self.workspace
        lattice = {"spare", "flux", "limiter", "moved", "bond_x", "bond_y", "bond_z", "psi_next"}
        return Workspace(**{
            f.name: getattr(w, f.name)[..., cols] if f.name in lattice else getattr(w, f.name)
            for f in fields(Workspace) if f.name != "packed"
        })  # fmt: skip

    def advance(
        self, n_steps: int, *, prof: np.ndarray | None = None, sample: step.Sample | None = None
    ) -> tuple[np.ndarray, bool]:
        """Advance every run by ``n_steps``; returns the series (runs, N_SERIES, steps done)
        and whether a run blew up (the call then stopped at that step, for all of them).
        ``prof`` (runs, profiles, ny), when given, accumulates each run's row sums; ``sample``
        has one row per run (``kernels.step.Sample``; None: no samples)."""
        sample = no_sample(self.runs) if sample is None else sample
        accumulate = prof is not None
        if prof is None:
            prof = np.zeros((self.runs, arch.N_PROF, self.params[0].ny))
        series = np.empty((self.runs, arch.N_SERIES, n_steps))
        s = self.state
        lattice = step.Lattice(s.force, s.psi, s.rate, s.engaged)
        scratch = self.workspace.scratch(False)
        record = step.Record(prof, series, accumulate, NO_FIELD)  # a batch records no field
        done, diverged = step.advance_batch(
            lattice, scratch, self.bounds, self.model, record, sample, s.step, n_steps
        )
        s.step += done
        return series[:, :, :done], diverged


def _interleaved(arrays: list[np.ndarray], slot: int) -> np.ndarray:
    """The runs' arrays interleaved along their last axis (element j of run b at j runs + b),
    in a staggered slot."""
    joined = np.stack(arrays, axis=-1)
    out = staggered((*joined.shape[:-2], joined.shape[-2] * joined.shape[-1]), slot,
                    joined.dtype)  # fmt: skip
    out[...] = joined.reshape(out.shape)
    return out

"""The scratch buffers of the step kernels, kept apart from the run's State and reused."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bandsweep.engine.layout import staggered
from bandsweep.engine.params import Params
from bandsweep.engine.state import State, lattice_shape
from bandsweep.kernels import arch, arch3d
from bandsweep.kernels.rng import NDRAW, NDRAW_CUBIC
from bandsweep.kernels.step import Scratch


@dataclass
class Workspace:
    """Work buffers of the kernels that advance one State (``kernels.step.Scratch``).

    Shapes are given for the square lattice; on the cubic one every (ny, nx) is (ny, nz, nx).
    Their content is free between kernel calls except where the glued rows are read: ``spare``
    (the next forces) holds the wall forces there, ``flux`` 0 and ``limiter`` 1.
    """

    spare: np.ndarray  # like State.force
    flux: np.ndarray  # (directions, ny, nx): out-limited face fluxes
    limiter: np.ndarray  # (ny, nx)
    moved: np.ndarray  # (ny, nx): realised x flux
    bond_x: np.ndarray  # (ny, nx): penalty factor of the bond to the right neighbour
    bond_y: np.ndarray  # (ny, nx): ... and to the neighbour above
    bond_z: np.ndarray  # (ny, nx): ... and to the one in front (k+1; unused on the square one)
    psi_next: np.ndarray  # (ny, nx): the new psi of a row
    noise: np.ndarray  # (rows, NDRAW * row cells): one scratch row per thread
    bits: np.ndarray  # (rows, NDRAW * row cells) uint64
    work: np.ndarray  # (rows, 2 * directions * row cells)
    row_stats: np.ndarray  # (groups, ny, N_ROW_STATS): one group per run (1; a batch's runs)
    #: the kernels' arguments packed for one Params (``stepper``), with their key
    packed: tuple | None = field(default=None, repr=False, compare=False)

    @classmethod
    def for_state(cls, state: State, params: Params) -> Workspace:
        """Buffers for advancing ``state`` (whose glued rows ``spare`` copies)."""
        cells = lattice_shape(params)
        row = params.row_cells
        n_draw = (NDRAW_CUBIC if params.cubic else NDRAW) * row
        n_work = (arch3d.WORK_PER_CELL if params.cubic else 4) * row
        stats = arch3d.N_ROW_STATS_CUBIC if params.cubic else arch.N_ROW_STATS
        return cls(
            spare=_copy(state.force, 1),
            flux=staggered(state.rate.shape, 4),
            limiter=staggered(cells, 5, fill=1.0),
            moved=staggered(cells, 6),
            bond_x=staggered(cells, 7),
            bond_y=staggered(cells, 8),
            bond_z=staggered(cells, 9),
            psi_next=staggered(cells, 10),
            noise=staggered((1, n_draw), 11),
            bits=staggered((1, n_draw), 12, np.uint64),
            work=staggered((1, n_work), 14),
            row_stats=staggered((1, params.ny, stats), 15),
        )

    def scratch_rows(self, rows: int) -> None:
        """Make sure the noise scratch has ``rows`` rows (1 serial, one per Numba thread)."""
        if self.noise.shape[0] < rows:
            self.noise = staggered((rows, self.noise.shape[1]), 11)
            self.bits = staggered((rows, self.bits.shape[1]), 12, np.uint64)
            self.work = staggered((rows, self.work.shape[1]), 14)

    def scratch(self, cubic: bool) -> Scratch:
        """The buffers as the kernels take them: on the cubic lattice each row flat."""
        a = [getattr(self, name) for name in Scratch._fields]
        return Scratch(*(flat_rows(x) if cubic and x.ndim >= 3 else x for x in a[:-4]), *a[-4:])


def _copy(a: np.ndarray, slot: int) -> np.ndarray:
    """A copy of ``a`` in its own slot (:mod:`bandsweep.engine.layout`)."""
    b = staggered(a.shape, slot, a.dtype)
    b[...] = a
    return b


def flat_rows(a: np.ndarray) -> np.ndarray:
    """A view of a cubic lattice's array with its (nz, nx) axes merged into one flat row."""
    return a.reshape((*a.shape[:-2], a.shape[-2] * a.shape[-1]))

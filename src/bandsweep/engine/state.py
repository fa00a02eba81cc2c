"""The state of one run (forces, mass, rates, engaged static friction, step) and its start.

The scratch buffers of the kernels that advance it are not state: they live in
:class:`bandsweep.engine.workspace.Workspace`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from bandsweep.engine.boundaries import boundary_data
from bandsweep.engine.coefficients import wall_velocity
from bandsweep.engine.layout import staggered
from bandsweep.engine.params import Params
from bandsweep.kernels import arch, arch3d


@dataclass
class State:
    """The lattice state of one run (lattice order: row 0 at the top).

    Shapes are given for the square lattice; on the cubic one every (ny, nx) is (ny, nz, nx),
    ``force`` has the 12 face components of ``arch3d``, ``rate`` 3 directions.
    """

    force: np.ndarray  # (4, ny, nx): x+, x-, y+, y-
    psi: np.ndarray  # (ny, nx)
    rate: np.ndarray  # (2, ny, nx): signed x and y transport rates
    engaged: np.ndarray  # (N_ENGAGED, nx) uint8: cells static friction is still engaged on
    step: int = 0


def lattice_shape(params: Params) -> tuple[int, ...]:
    """Cells of the lattice: (ny, nx), or (ny, nz, nx) on the cubic one."""
    return (params.ny, cast(int, params.nz), params.nx) if params.cubic else (params.ny, params.nx)


def initial_state(params: Params) -> State:
    """Uniform half-full lattice, zero interior forces, walls glued (sections 4a and 5).

    The glued rows carry their wall forces on their two x faces, zero on every other component,
    on either lattice; each cell's force is its geometry's (``boundaries.boundary_data``).
    Where row 0 is the empty space above a free surface (the split-bottom cell), it has no
    mass and no force.
    """
    cells = lattice_shape(params)
    components = arch3d.N_COMPONENTS if params.cubic else 4
    directions = 3 if params.cubic else 2
    force = staggered((components, *cells), 0)
    rate = staggered((directions, *cells), 3)
    psi = staggered(cells, 2, fill=0.5)
    walls = boundary_data(params)
    _glue(params, force, rate, params.ny - 1, walls.bottom.reshape(cells[1:]))
    if walls.top is None:
        psi[0] = 0.0
    else:
        _glue(params, force, rate, 0, walls.top.reshape(cells[1:]))
    return State(
        force=force,
        psi=psi,
        rate=rate,
        engaged=staggered((arch.N_ENGAGED, *cells[1:]), 13, np.uint8, 1),
    )


def _glue(params: Params, force: np.ndarray, rate: np.ndarray, row: int, wall: np.ndarray) -> None:
    """Glue lattice row ``row`` to a wall: the x force ``wall`` of each of its cells on both
    x faces, and the transport rate of that force."""
    force[arch.XP : arch.XM + 1, row] = wall
    # each distinct wall force once: the rate of a glued cell depends only on its force
    for f in np.unique(wall):
        rate[0, row][wall == f] = wall_velocity(params, float(f))


def n_profiles(params: Params) -> int:
    """Profiles the kernels accumulate: velocity, speed, density, flux, force (and vz)."""
    return arch3d.N_PROF_CUBIC if params.cubic else arch.N_PROF


def row_positions(ny: int) -> np.ndarray:
    """y of each row centre, ascending: 0 at the bottom (F2) wall row, 1 at the top (F1) row."""
    return np.linspace(0.0, 1.0, ny)

"""The state of one run (forces, mass, rates, static friction hold, step) and its initial value.

The scratch buffers of the kernels that advance it are not state: they live in
:class:`bandsweep.workspace.Workspace`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from bandsweep.coefficients import wall_velocity
from bandsweep.kernels import arch, arch3d
from bandsweep.params import Params


@dataclass
class State:
    """The lattice state of one run (lattice order: row 0 at the top).

    Shapes are given for the square lattice; on the cubic one every (ny, nx) is (ny, nz, nx),
    ``force`` has the 12 face components of ``arch3d``, ``rate`` 3 directions.
    """

    force: np.ndarray  # (4, ny, nx): x+, x-, y+, y-
    psi: np.ndarray  # (ny, nx)
    rate: np.ndarray  # (2, ny, nx): signed x and y transport rates
    stuck: np.ndarray  # (N_STUCK, nx) uint8: cells still held by static friction
    step: int = 0


def lattice_shape(params: Params) -> tuple[int, ...]:
    """Cells of the lattice: (ny, nx), or (ny, nz, nx) on the cubic one."""
    return (params.ny, cast(int, params.nz), params.nx) if params.cubic else (params.ny, params.nx)


def initial_state(params: Params) -> State:
    """Uniform half-full lattice, zero interior forces, walls glued (sections 4a and 5).

    The glued rows carry the wall force on their two x faces (top and bottom), zero on every
    other component, on either lattice.
    """
    ny = params.ny
    cells = lattice_shape(params)
    components = arch3d.N_COMPONENTS if params.cubic else 4
    directions = 3 if params.cubic else 2
    force = np.zeros((components, *cells))
    force[arch.XP : arch.XM + 1, 0] = params.F1
    force[arch.XP : arch.XM + 1, ny - 1] = -params.F2
    rate = np.zeros((directions, *cells))
    rate[0, 0] = wall_velocity(params, params.F1)
    rate[0, ny - 1] = wall_velocity(params, -params.F2)
    return State(
        force=force,
        psi=np.full(cells, 0.5),
        rate=rate,
        stuck=np.ones((arch.N_STUCK, *cells[1:]), dtype=np.uint8),
    )


def n_profiles(params: Params) -> int:
    """Profiles the kernels accumulate: velocity, speed, density, flux, force (and vz)."""
    return arch3d.N_PROF_CUBIC if params.cubic else arch.N_PROF


def row_positions(ny: int) -> np.ndarray:
    """y of each row centre, ascending: 0 at the bottom (F2) wall row, 1 at the top (F1) row."""
    return np.linspace(0.0, 1.0, ny)

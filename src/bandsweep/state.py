"""The state of one run (forces, mass, rates, engaged static friction, step) and its start.

The scratch buffers of the kernels that advance it are not state: they live in
:class:`bandsweep.workspace.Workspace`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from bandsweep._layout import staggered
from bandsweep.coefficients import bottom_force, wall_velocity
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
    engaged: np.ndarray  # (N_ENGAGED, nx) uint8: cells static friction is still engaged on
    step: int = 0


def lattice_shape(params: Params) -> tuple[int, ...]:
    """Cells of the lattice: (ny, nx), or (ny, nz, nx) on the cubic one."""
    return (params.ny, cast(int, params.nz), params.nx) if params.cubic else (params.ny, params.nx)


def initial_state(params: Params) -> State:
    """Uniform half-full lattice, zero interior forces, walls glued (sections 4a and 5).

    The glued rows carry the wall force on their two x faces (top and bottom), zero on every
    other component, on either lattice; the bottom row's force is per cell
    (``coefficients.bottom_force``). In the split-bottom cell row 0 is the empty space above
    the free surface: no mass, no force.
    """
    ny = params.ny
    cells = lattice_shape(params)
    components = arch3d.N_COMPONENTS if params.cubic else 4
    directions = 3 if params.cubic else 2
    force = staggered((components, *cells), 0)
    rate = staggered((directions, *cells), 3)
    psi = staggered(cells, 2, fill=0.5)
    bottom = bottom_force(params).reshape(cells[1:])
    force[arch.XP : arch.XM + 1, ny - 1] = bottom
    # each distinct wall force once: the rate of a glued cell depends only on its force
    for f in np.unique(bottom):
        rate[0, ny - 1][bottom == f] = wall_velocity(params, float(f))
    if params.split_bottom:
        psi[0] = 0.0
    else:
        force[arch.XP : arch.XM + 1, 0] = params.F1
        rate[0, 0] = wall_velocity(params, params.F1)
    return State(
        force=force,
        psi=psi,
        rate=rate,
        engaged=staggered((arch.N_ENGAGED, *cells[1:]), 13, np.uint8, 1),
    )


def n_profiles(params: Params) -> int:
    """Profiles the kernels accumulate: velocity, speed, density, flux, force (and vz)."""
    return arch3d.N_PROF_CUBIC if params.cubic else arch.N_PROF


def row_positions(ny: int) -> np.ndarray:
    """y of each row centre, ascending: 0 at the bottom (F2) wall row, 1 at the top (F1) row."""
    return np.linspace(0.0, 1.0, ny)

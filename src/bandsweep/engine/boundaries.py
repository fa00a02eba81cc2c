"""The boundaries of each geometry as data: the glued rows' forces and the rows the kernels read.

One builder per geometry (:data:`BUILDERS`, keyed by ``Params.geometry``) makes a
:class:`BoundaryData`: the x force on each cell of the two glued rows (row 0 at the top, row
ny - 1 at the bottom; docs/model.md, sections 4a and 5, and "The split-bottom cell") and the
``resting``, ``closed`` and ``free`` rows of ``kernels.step.Boundary`` that follow from them.
The engine (:mod:`bandsweep.engine.state`, :mod:`bandsweep.engine.stepper`) selects the builder by
the run's parameters alone, so that ``initial_state(params)`` and ``advance(state, params, n)``
stay what a run is; the geometry units of :mod:`bandsweep.simulation.geometry` name the builder
they run on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from bandsweep.engine.params import Params
from bandsweep.kernels import arch


@dataclass(frozen=True)
class BoundaryData:
    """The boundaries of one run.

    ``top`` and ``bottom``: the x force on each cell of row 0 and of row ny - 1, (nz, nx)
    (square lattice: (1, nx)); ``top`` is None where row 0 is the empty space above a free
    surface (no mass, no force). ``resting`` ((2, ny, cells of a row)), ``closed`` and
    ``free`` ((2, ny)), uint8, rows as in ``arch``: ``kernels.step.Boundary``.
    """

    top: np.ndarray | None
    bottom: np.ndarray
    resting: np.ndarray
    closed: np.ndarray
    free: np.ndarray

    @property
    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(resting, closed, free)``, the fields of ``kernels.step.Boundary`` in order."""
        return self.resting, self.closed, self.free


def _row_force(params: Params, force: float) -> np.ndarray:
    """A glued row whose every cell carries the x force ``force``, (nz, nx)."""
    return np.full((params.row_cells // params.nx, params.nx), force)


def _glued(params: Params, top: np.ndarray | None, bottom: np.ndarray) -> BoundaryData:
    """The boundaries of glued rows with forces ``top`` and ``bottom``.

    Rows 0 and ny - 1 are glued: no mass crosses into them (the walls are impermeable).
    Static friction acts on every cell next to a glued cell with zero force (a resting wall:
    from above on row 1, from below on row ny - 2). Where row 0 is the empty space above a
    free surface (``top`` None) the face above row 1 is free: no force from it, and nothing
    holds row 1 from above.
    """
    ny = params.ny
    resting = np.zeros((2, ny, params.row_cells), dtype=np.uint8)
    closed = np.zeros((2, ny), dtype=np.uint8)
    free = np.zeros((2, ny), dtype=np.uint8)
    closed[arch.CLOSED_ABOVE, 1] = 1
    closed[arch.CLOSED_BELOW, ny - 2] = 1
    if top is None:
        free[arch.FREE_ABOVE, 1] = 1
    else:
        resting[arch.RESTING_ABOVE, 1] = top.ravel() == 0
    resting[arch.RESTING_BELOW, ny - 2] = bottom.ravel() == 0
    return BoundaryData(top, bottom, resting, closed, free)


def couette(params: Params) -> BoundaryData:
    """Planar Couette flow: the top wall row driven by +F1, the bottom one by -F2 (eqs 1, 6)."""
    return _glued(
        params, _row_force(params, params.F1), _row_force(params, -cast(float, params.F2))
    )


def split_bottom(params: Params) -> BoundaryData:
    """The linear split-bottom cell: row 0 the empty space above the free surface; the bottom
    row driven by -F2, and by +F1 on the moving strip (``Params.strip``)."""
    bottom = _row_force(params, -cast(float, params.F2))
    bottom[params.strip.start : params.strip.stop] = params.F1
    return _glued(params, None, bottom)


#: The boundary builder of each geometry, by ``Params.geometry``.
BUILDERS: dict[str, Callable[[Params], BoundaryData]] = {
    "couette": couette,
    "split-bottom": split_bottom,
}


def boundary_data(params: Params) -> BoundaryData:
    """The boundaries of a run with ``params``, by its geometry's builder."""
    return BUILDERS[params.geometry](params)

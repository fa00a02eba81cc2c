"""The square lattice's state layout, and the index constants every kernel and caller reads.

State layout (see ``docs/model.md``):

- ``force[e, i, j]`` with ``e`` in ``XP, XM, YP, YM``: the x-directed forces on the upper (x+) and
  lower (x-) horizontal edges and the y-directed forces on the right (y+) and left (y-) vertical
  edges of cell (i, j). Row ``i = 0`` is glued to the top wall (F1, +x), row ``ny - 1`` to the
  bottom wall (F2, -x); both stay fixed. ``j`` is periodic. +y points up, toward row ``i - 1``.
- ``psi[i, j]``: grain mass in units of the cell capacity (0 <= psi <= 1).

The step itself (eqs 2-11) is the same code on both lattices: the per-cell physics in
:mod:`bandsweep.kernels.cell`, the passes over a row in :mod:`bandsweep.kernels.rows`, the time
loop in :mod:`bandsweep.kernels.step`. The square lattice is a planar lattice one line (nz = 1)
thick; the cubic lattice's extra components are in :mod:`bandsweep.kernels.arch3d`.
"""

from __future__ import annotations

XP, XM, YP, YM = 0, 1, 2, 3

# Indices into the coefficient vector ``coef`` (float64) and the switch vector ``flags`` (int64).
A_LINE, A_OPP, A_TOUCH, A_SELF, C1, C2, EPS, K, KF, SIGMA, SIGMA_PSI, F0, KAPPA = range(13)
N_COEF = 13
# Flags 2 and 3 were the static walls' (F1 == 0, F2 == 0), which no kernel read: a boundary's
# ``resting`` arrays carry them. The slots stay free rather than renumber the others, which a
# kernel loaded from Numba's cache holds as compiled constants (it does not see them change).
PENALTY_GRADIENT, TRANSPORT_THRESHOLD = 0, 1
# Static friction's three words, one meaning each: "hold" is the rule of static_friction =
# "hold" (the wall face cancels the drive; the name is the parameter's value, part of sweep
# files and run ids, and is kept), against "printed"; ``resting`` (below) is where static
# friction acts, the cells next to a wall with zero force; ``engaged`` is whether it acts on a
# cell now (|drive| < F0 and, with static_slip = "permanent", at every step so far).
STATIC_HOLD, STATIC_PERMANENT, FACE_PLANE, FACE_ISOTROPIC = 4, 5, 6, 7
N_FLAGS = 8

# Rows of ``engaged`` (uint8, one entry per cell of a row): 1 while static friction is still
# engaged on a cell next to a wall with zero force (its drive has stayed below F0 at every
# step), for the x force (and the z force, cubic) at the top row 1 and the bottom row ny-2.
# Only read with static_slip = "permanent": a cell once released stays released.
ENGAGED_X_TOP, ENGAGED_X_BOTTOM, ENGAGED_Z_TOP, ENGAGED_Z_BOTTOM = range(4)
N_ENGAGED = 4

# Per-row sums written by the passes and reduced serially (fixed order: bit-identical results
# with any number of threads). The cubic lattice adds ROW_VZ (``arch3d``).
ROW_V, ROW_SPEED, ROW_PSI, ROW_PSI2, ROW_FLUX, ROW_FORCE = range(6)
N_ROW_STATS = 6

# Accumulated profiles ``prof[k, i]`` and per-step series ``series[k, s]``.
PROF_V, PROF_SPEED, PROF_PSI, PROF_FLUX, PROF_FORCE = range(5)
N_PROF = 5
SERIES_SPEED, SERIES_PSI_SPREAD, SERIES_MASS = range(3)
N_SERIES = 3

# Boundaries as data (``kernels.step.Boundary``), so that a geometry is a set of arrays and not
# a branch in the cell physics:
# - ``resting`` (uint8, (2, ny, cells of a row)): 1 where the face below (RESTING_BELOW) or
#   above (RESTING_ABOVE) a cell of row i is a resting wall, one with zero force: static
#   friction acts on that cell;
# - ``closed`` (uint8, (2, ny)): 1 where no mass crosses the face above (CLOSED_ABOVE) or below
#   (CLOSED_BELOW) row i;
# - ``free`` (uint8, (2, ny)): 1 where the face above (FREE_ABOVE) or below (FREE_BELOW) row i
#   is a free surface: nothing beyond it exerts a force (no friction with the empty row, no
#   penalty bond to it). A free surface is also closed.
RESTING_BELOW, RESTING_ABOVE = 0, 1
CLOSED_ABOVE, CLOSED_BELOW = 0, 1
FREE_ABOVE, FREE_BELOW = 0, 1

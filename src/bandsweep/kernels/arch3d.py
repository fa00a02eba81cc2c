"""The cubic lattice's state layout: its twelve face components and its extra row sum.

The square lattice's layout (``bandsweep.kernels.arch``) generalised to cells (i, k, j), with
the second wall direction z along k (periodic, like j):

- ``force[c, i, k, j]``: twelve face components, the square lattice's four first (``XP, XM`` x on
  the top and bottom faces, ``YP, YM`` y on the right and left faces), then x and y on the
  front (+z) and back faces (``XF, XB, YF, YB``) and z on the top, bottom, right and left faces
  (``ZU, ZD, ZR, ZL``). Each is updated by the generalized equation of eqs 2-5 / 7-10 with its
  along-line neighbours along its own direction, the opposite face of the same cell and the
  touching face of the neighbour (table in docs/model.md; code in ``kernels/cell.py``).
- ``psi[i, k, j]``, rates and fluxes ``[d, i, k, j]`` for d = x, y, z.

The kernels see each row i as one flat line of ``nz nx`` cells (``kernels/rows.py``), and
``planar`` switches the eight extra components and the z transport off: a planar lattice one
cell thick is the square lattice, bit for bit.
"""

from __future__ import annotations

from bandsweep.kernels.arch import N_PROF, N_ROW_STATS

XF, XB, YF, YB, ZU, ZD, ZR, ZL = range(4, 12)
N_COMPONENTS = 12
COMPONENT_NAMES = ("xp", "xm", "yp", "ym", "xf", "xb", "yf", "yb", "zu", "zd", "zr", "zl")
#: Scratch per thread, per cell of a row (nz nx): logarithm work (3 arguments, 3 results).
WORK_PER_CELL = 6
#: The cubic lattice adds one row sum and one profile to the square lattice's: the z velocity
#: (nothing drives it; its mean measures a sideways drift, docs/model.md).
ROW_VZ = N_ROW_STATS
N_ROW_STATS_CUBIC = N_ROW_STATS + 1
PROF_VZ = N_PROF
N_PROF_CUBIC = N_PROF + 1

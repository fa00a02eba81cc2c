"""The roofline's two figures: the flops of one cell update, and a kernel that reaches the peak.

``FLOPS_PER_CELL`` is the one place the operation count of a cell update lives. It counts the
double-precision adds, subtracts, multiplies and divides of one interior cell and step, per
row pass of ``kernels/step.py`` (``rows.py``, with the ``cell.py`` and ``mathfn.py`` functions
they inline), as the vectorised kernel executes them: both sides of a per-cell select are
computed (``p / out if out > p else 1.0`` is a divide in every cell), a dead branch of a
constant is not (the square lattice's ``in_plane`` sum). fastmath is off, so no multiply and
add is fused: each is one flop. Not counted: compares, selects, ``abs``, ``copysign`` and sign
flips (bit operations), the noise generator (integer hashing, 6 or 15 draws a cell: its time
is in ``bandsweep bench``), the per-row reductions and the glued rows.

``tests/test_flops.py`` recounts them by running the kernels' Python with every ``+ - * /``
counted (``tests/flopcount.py``) and fails when the kernel's arithmetic and this table differ.

Square lattice, ``complete`` preset (kappa = 1: the vectorised ``exp_unit``), per cell:

- ``bond_row`` 56: two penalty bonds (x, y), each the difference, kappa |d|, ``exp_unit``
  (23: fdlibm's reduction and its degree-5 polynomial), |d| + eps, the quotient, the product;
- ``force_row`` 73: four face forces of 15 each (six weights, six sums, the friction's
  difference and half), the x and y penalty terms (3 each), four line sums, the blow-up sum;
- ``rate_row`` 77: two resultants and transport arguments, two ``log_ge1`` (30 each), two
  rates with their noise, the out-limiter (a sum and a divide), the two fluxes, the force sum;
- ``limiter_row`` 5: the inflow (three sums), the room and the in-limiter's divide;
- ``psi_row`` 15: the inflow again, its limited gain, two outflows, the new psi, and the row
  sums (velocity, speed, psi, psi squared, flux).

``simple`` has no density penalty (c2 = 0: no bond pass; the penalty terms of the forces are
still computed, as zeros). ``transport = "threshold"`` saves 2 flops (its argument has no
``1 +``), and kappa > 1 takes the library ``exp`` (not counted; the bond pass is then 10).
"""

from __future__ import annotations

from numba import njit

from bandsweep._config import PEAK_JIT_OPTIONS

#: Flops of each row pass per interior cell and step, by (lattice, model) with the model's
#: default options (module docstring). ``complete-literal`` differs from ``complete`` only in
#: its weights.
FLOPS_PER_CELL: dict[tuple[str, str], dict[str, int]] = {
    ("square", "complete"): {"bond_row": 56, "force_row": 73, "rate_row": 77,
                             "limiter_row": 5, "psi_row": 15},
    ("square", "complete-literal"): {"bond_row": 56, "force_row": 73, "rate_row": 77,
                                     "limiter_row": 5, "psi_row": 15},
    ("square", "simple"): {"bond_row": 0, "force_row": 73, "rate_row": 77, "limiter_row": 5,
                           "psi_row": 15},
    # twelve face components, three bonds, logarithms and rates
    ("cubic", "complete"): {"bond_row": 84, "force_row": 228, "rate_row": 121,
                            "limiter_row": 7, "psi_row": 20},
}  # fmt: skip


def flops_per_cell(lattice: str = "square", model: str = "complete") -> int:
    """Flops of one cell update (:data:`FLOPS_PER_CELL`, summed over the passes)."""
    return sum(FLOPS_PER_CELL[lattice, model].values())


#: Fused multiply-adds in flight: one chain per element of ``fma_chains``'s array, 8 deep.
FMA_DEPTH = 8


@njit(**PEAK_JIT_OPTIONS)
def fma_chains(n, a, b, x):
    """``n`` rounds of ``FMA_DEPTH`` dependent x := a x + b on every element of ``x``
    (2 ``FMA_DEPTH`` n x.size flops): the loop over the elements vectorises, and its
    iterations are independent chains, enough of them (x.size = 128) to cover the FMA's
    latency on every port. |a| < 1 keeps x finite and away from subnormals."""
    for _ in range(n):
        for k in range(x.size):
            v = x[k]
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            x[k] = v

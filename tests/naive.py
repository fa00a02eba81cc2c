"""Plain NumPy reference of the arch model, written from the paper and docs/model.md alone.

Slow and obvious on purpose: whole-array expressions with ``np.roll`` for the periodic axes,
each equation written as the paper prints it, over named neighbours. It is an oracle for the
Numba kernels, so it imports nothing from bandsweep that it is meant to check: its weights
(eqs 2-5, 7-10), initial state (section 5), wall velocity ("Walls" in docs/model.md) and
static friction (end of section 4b) are its own. What it does import is the noise generator
(``bandsweep.kernels.rng``), so that the tests can feed it exactly the draws the kernel makes,
and the exp / log functions (``bandsweep.kernels.mathfn``), which agreement to 1e-12 needs
(the complete model amplifies a last-bit difference; docs/model.md, "Numerics"). The benchmarks
feed it ``numpy.random.Generator`` draws and NumPy's exp and log, as a user without Numba would.

The parameters are duck-typed: any object with the fields of docs/model.md's table (``model``,
``alpha``, ``beta``, ``c1``, ... ``static_friction``, ``static_slip``, ``kappa``) will do; the
three newest fields default to their documented defaults when absent.

Lattice order: row 0 is glued to the top wall, row ny-1 to the bottom wall, +y points up.

The second half is the cubic lattice (docs/model.md, "The cubic lattice"), written from that
section: arrays ``[component, i, k, j]``, periodic in j (last axis) and k, the square lattice's
terms computed exactly as above (the same functions wherever they apply) and the extra terms
added after them, so that a planar lattice one cell thick is the square lattice bit for bit.

The last part is the split-bottom cell (docs/model.md, "The split-bottom cell"): the cubic
update with a free surface on top (row 0 empty) and a bottom split into a moving strip and a
part at rest, static friction acting cell by cell on the row above the part at rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bandsweep.kernels.mathfn import exp_unit_ufunc, log_ge1_array
from bandsweep.kernels.rng import (
    NDRAW,
    NDRAW_CUBIC,
    TERM_PSI_X,
    TERM_PSI_Y,
    TERM_PSI_Z,
    TERM_XB,
    TERM_XF,
    TERM_XM,
    TERM_XP,
    TERM_YB,
    TERM_YF,
    TERM_YM,
    TERM_YP,
    TERM_ZD,
    TERM_ZL,
    TERM_ZR,
    TERM_ZU,
    fill_step_noise,
    fill_step_noise_cubic,
    seed_key,
)

INTERIOR = slice(1, -1)

#: Presets and readings (docs/model.md, "Parameters").
MODELS = ("complete", "complete-literal", "simple")
STATIC_FRICTIONS = ("hold", "printed")
STATIC_SLIPS = ("reversible", "permanent")

# The kernels compute exp and log with bandsweep's vectorisable versions (within 1 ulp of
# NumPy's). The complete model amplifies a last-bit difference (the penalty's slope is
# c2/epsilon), so the reference calls the very same functions to stay within 1e-12.
log = log_ge1_array


def left(a):
    """a[i, j-1] (periodic along the walls)."""
    return np.roll(a, 1, axis=-1)


def right(a):
    """a[i, j+1]."""
    return np.roll(a, -1, axis=-1)


def above(a):
    """a[i-1, j] for the interior rows."""
    return a[:-2]


def below(a):
    """a[i+1, j] for the interior rows."""
    return a[2:]


@dataclass
class Coefficients:
    """The inputs of the equations, read off a parameter object (duck typing)."""

    model: str
    alpha: float
    beta: float
    c1: float
    c2: float
    epsilon: float
    kappa: float
    K: float
    k_f: float
    sigma: float
    sigma_psi: float
    F0: float
    gradient: bool
    threshold: bool
    static_top: bool  # F1 == 0: static friction in row 1
    static_bottom: bool  # F2 == 0: static friction in row ny-2
    hold: bool  # static_friction == "hold" (else "printed")
    permanent: bool  # static_slip == "permanent" (else "reversible")

    @classmethod
    def from_params(cls, p) -> Coefficients:
        reading = getattr(p, "static_friction", "hold")
        slip = getattr(p, "static_slip", "reversible")
        for name, value, allowed in (
            ("model", p.model, MODELS),
            ("static_friction", reading, STATIC_FRICTIONS),
            ("static_slip", slip, STATIC_SLIPS),
        ):
            if value not in allowed:
                raise ValueError(f"{name}={value!r}: the reference knows {allowed}")
        return cls(
            p.model, p.alpha, p.beta, p.c1, p.c2, p.epsilon, getattr(p, "kappa", 1.0), p.K,
            p.k_f, p.sigma, p.sigma_psi, p.F0, p.penalty == "gradient",
            p.transport == "threshold", p.F1 == 0, p.F2 == 0, reading == "hold",
            slip == "permanent",
        )  # fmt: skip


# -- eqs 2-5 and 7-10, term by term -------------------------------------------------------------
# Every edge force S is updated from its two neighbours along the same straight line L1, L2,
# the force on the opposite wall of the same cell O, the force T on the touching edge of the
# adjacent cell (the kinetic friction partner) and itself (docs/model.md, table of neighbours).
#
# Each average is the paper's fraction with its denominator distributed over the terms, which
# are summed in a fixed order: (L1 + L2) first, then O, then S. The kernels sum in that order
# too, and they must: the complete model amplifies a last-bit difference (as for exp and log,
# "Numerics"): with the stabilised eq 7 written as printed, (alpha (L1 + S + L2)/3 + beta O) /
# (alpha + beta), kernel and reference end up 0.1 to 400 apart after 100 steps on the small
# lattice of tests/test_kernels.py (epsilon = 0.01), instead of 0 (the simple model's printed
# sum / 5, without the density feedback, stayed within 1.4e-12).
# tests/test_reference_weights.py checks these forms against the fractions as printed.


def simple_average(line1, line2, opposite, touching, itself):
    """Eqs 2-5 (simple model): the plain average of five forces. Eq 2, for F^{x+}_{i,j}:
    (F^{x+}_{i,j+1} + F^{x+}_{i,j-1} + F^{x-}_{i,j} + F^{x-}_{i-1,j} + F^{x+}_{i,j}) / 5, with
    the second term F^{x+} (docs/model.md, departure 1; the print has F^{x-}_{i,j-1})."""
    fifth = 1.0 / 5.0
    return fifth * (line1 + line2) + fifth * opposite + fifth * touching + fifth * itself


def literal_average(c: Coefficients, line1, line2, opposite):
    """Eqs 7-10 as printed: {alpha [(L1 + L2)/2] + beta O} / (alpha + beta). Eq 7, for
    F^{x+}_{i,j}: alpha [(F^{x+}_{i,j+1} + F^{x+}_{i,j-1})/2] + beta F^{x-}_{i,j}, over
    alpha + beta."""
    total = c.alpha + c.beta
    return c.alpha / (2.0 * total) * (line1 + line2) + c.beta / total * opposite


def stabilised_average(c: Coefficients, line1, line2, opposite, itself):
    """Eqs 7-10 stabilised (docs/model.md, departure 2): the edge itself joins its line,
    {alpha [(L1 + S + L2)/3] + beta O} / (alpha + beta)."""
    total = c.alpha + c.beta
    third = c.alpha / (3.0 * total)
    return third * (line1 + line2) + c.beta / total * opposite + third * itself


def friction(c: Coefficients, touching, itself):
    """Eqs 7-10, c1 term: c1 [theta(T - S) - 1/2], theta(0) = 1/2 (docs/model.md, departure 3)."""
    return c.c1 * (np.heaviside(touching - itself, 0.5) - 0.5)


def new_force(c: Coefficients, line1, line2, opposite, touching, itself, pen, eta, rub=None):
    """S(t + tau) of eqs 2-5 / 7-10: the preset's average, the c1 friction, the c2 term ``pen``
    (``penalty_*``) and the noise sigma eta. (c1 = c2 = 0 for ``simple`` unless set.) ``rub``:
    where the c1 term acts (False: the touching face is the empty space above a free surface,
    nothing to rub against; the split-bottom cell); everywhere when None."""
    if c.model == "simple":
        average = simple_average(line1, line2, opposite, touching, itself)
    elif c.model == "complete-literal":
        average = literal_average(c, line1, line2, opposite)
    else:
        average = stabilised_average(c, line1, line2, opposite, itself)
    rubbing = friction(c, touching, itself)
    if rub is not None:
        rubbing = np.where(rub, rubbing, 0.0)
    return average + rubbing + pen + c.sigma * eta


def s_exp(d, c: Coefficients):
    """One neighbour's factor of the c2 term of eqs 7-10, d / (|d| + epsilon) e^(kappa |d|):
    kappa is the paper's "arbitrary constant in the argument of the exponential"."""
    a = np.abs(d)
    grow = exp_unit_ufunc(a) if c.kappa == 1.0 else np.exp(c.kappa * a)
    return d / (a + c.epsilon) * grow


def penalty(d_plus, d_minus, c: Coefficients):
    """c2 {s(d+) + s(d-)} as printed in eqs 7-10, or c2 {s(d-) - s(d+)} (``gradient``,
    docs/model.md departure 4); d+- = psi[neighbour on the +- side] - psi."""
    if c.gradient:
        return c.c2 * (s_exp(d_minus, c) - s_exp(d_plus, c))
    return c.c2 * (s_exp(d_plus, c) + s_exp(d_minus, c))


def penalty_x(psi, c: Coefficients):
    """c2 term of eqs 7-8 for the interior rows (d+- = psi_{i,j+-1} - psi_{i,j})."""
    p = psi[INTERIOR]
    return penalty(right(p) - p, left(p) - p, c)


def penalty_y(psi, c: Coefficients):
    """c2 term of eqs 9-10 (neighbours across the gap; + is up, toward row i-1)."""
    p = psi[INTERIOR]
    return penalty(above(psi) - p, below(psi) - p, c)


def force_update(force, psi, c: Coefficients, noise, slip=None):
    """F(t) -> F(t + tau) for the interior rows (eqs 2-5 / 7-10), then static friction; the
    glued wall rows are copied. ``slip``: the cells static friction is engaged on, carried
    between steps when ``static_slip = "permanent"`` (``static_friction``)."""
    xp, xm, yp, ym = force
    n = noise[:, INTERIOR]
    I = INTERIOR
    px, py = penalty_x(psi, c), penalty_y(psi, c)
    new = force.copy()
    # eq 2 / 7, F^{x+}_{i,j}: line F^{x+}_{i,j+1}, F^{x+}_{i,j-1}; opposite F^{x-}_{i,j};
    # touching F^{x-}_{i-1,j} (the lower edge of the cell above)
    new[0, I] = new_force(c, right(xp[I]), left(xp[I]), xm[I], above(xm), xp[I], px, n[TERM_XP])
    # eq 3 / 8, F^{x-}_{i,j}: line F^{x-}_{i,j+1}, F^{x-}_{i,j-1}; opposite F^{x+}_{i,j};
    # touching F^{x+}_{i+1,j}
    new[1, I] = new_force(c, right(xm[I]), left(xm[I]), xp[I], below(xp), xm[I], px, n[TERM_XM])
    # eq 4 / 9, F^{y+}_{i,j} (right edge): line F^{y+}_{i-1,j}, F^{y+}_{i+1,j}; opposite
    # F^{y-}_{i,j}; touching F^{y-}_{i,j+1}
    new[2, I] = new_force(c, above(yp), below(yp), ym[I], right(ym[I]), yp[I], py, n[TERM_YP])
    # eq 5 / 10, F^{y-}_{i,j} (left edge): line F^{y-}_{i-1,j}, F^{y-}_{i+1,j}; opposite
    # F^{y+}_{i,j}; touching F^{y+}_{i,j-1}
    new[3, I] = new_force(c, above(ym), below(ym), yp[I], left(yp[I]), ym[I], py, n[TERM_YM])
    static_friction(new, c, slip)
    return new


# -- static friction (end of section 4b; docs/model.md, "Static friction") ----------------------
# Next to a wall whose force is exactly zero (F2 = 0: row ny-2; F1 = 0: row 1), after the
# update and before the transport rates, on the new forces. The wall-side force is "forced to
# be exactly equal to the force on the opposite border until this force reaches a threshold
# F0", which "forces a condition of no transportation of grains laterally":
#   printed: wall side := opposite side (the sentence as printed; F_R = 2 x opposite);
#   hold:    wall side := -(the rest of the cell's force along that direction), so that the
#            resultant F_R is zero (the stated purpose).
# static_slip = "reversible": checked at every step; "permanent": a cell starts engaged and is
# released for good at the first step its condition fails (|force| >= F0).


def _engaged(c: Coefficients, slip, key, condition):
    """Where the rule acts this step: the condition itself, or (permanent) the cells whose
    condition has been true at every step so far (``slip[key]``, updated in place)."""
    if not c.permanent:
        return condition
    if slip is None:
        raise ValueError("static_slip='permanent' needs the slip state carried between steps")
    if key not in slip:
        slip[key] = np.ones(condition.shape, dtype=bool)
    slip[key] &= condition
    return slip[key].copy()


def static_friction(new, c: Coefficients, slip=None):
    """Square lattice: bottom (row ny-2) printed x- := x+, hold x- := -x+ where |x+| < F0; top
    (row 1) printed x+ := x-, hold x+ := -x- where |x-| < F0. In place."""
    if c.static_bottom:
        i = new.shape[1] - 2
        xp = new[0, i]
        engages = _engaged(c, slip, ("bottom", "x"), np.abs(xp) < c.F0)
        new[1, i] = np.where(engages, -xp if c.hold else xp, new[1, i])
    if c.static_top:
        xm = new[1, 1]
        engages = _engaged(c, slip, ("top", "x"), np.abs(xm) < c.F0)
        new[0, 1] = np.where(engages, -xm if c.hold else xm, new[0, 1])


def transport_rate(f, c: Coefficients):
    """eq 6/11: sign(F) K ln(1 + k_f |F|); or eq 1: K ln(k_f |F|) above f0 = 1/k_f."""
    a = np.abs(f)
    if c.threshold:
        r = np.where(c.k_f * a > 1.0, c.K * log(np.maximum(c.k_f * a, 1.0)), 0.0)
    else:
        r = c.K * log(1.0 + c.k_f * a)
    return np.where(f >= 0, r, -r)


def wall_velocity(c: Coefficients, wall_force: float) -> float:
    """docs/model.md, "Walls": the transport rate of a glued row whose two x edges both carry
    the wall force, F_R = 2 F: sign(F) K ln(1 + 2 k_f |F|) (or the threshold law)."""
    return float(transport_rate(np.array([2.0 * wall_force]), c)[0])


def initial_state(p):
    """(force, psi, rate) at t = 0 (sections 4a and 5, docs/model.md "Lattice, walls and
    units"): psi = 0.5 everywhere, interior forces 0, the glued rows carry +F1 on both x edges
    (top, row 0) and -F2 (bottom, row ny-1), their y edges 0, and move at the wall velocity."""
    c = Coefficients.from_params(p)
    force = np.zeros((4, p.ny, p.nx))
    force[[0, 1], 0] = p.F1
    force[[0, 1], p.ny - 1] = -p.F2
    psi = np.full((p.ny, p.nx), 0.5)
    rate = np.zeros((2, p.ny, p.nx))
    rate[0, 0] = wall_velocity(c, p.F1)
    rate[0, p.ny - 1] = wall_velocity(c, -p.F2)
    return force, psi, rate


def psi_update(force, psi, rate, c: Coefficients, noise):
    """Mass transport with conservative, limited face fluxes. Returns (psi, realised x flux)."""
    I = INTERIOR
    ny = psi.shape[0]
    vx = transport_rate(force[0, I] + force[1, I], c) + c.sigma_psi * noise[TERM_PSI_X, I]
    vy = transport_rate(force[2, I] + force[3, I], c) + c.sigma_psi * noise[TERM_PSI_Y, I]
    rate[0, I], rate[1, I] = vx, vy
    # walls are impermeable: no y flux into the glued rows
    rows = np.arange(1, ny - 1)[:, None]
    qy = np.where(((vy > 0) & (rows == 1)) | ((vy < 0) & (rows == ny - 2)), 0.0, vy)
    p = psi[I]
    out = np.abs(vx) + np.abs(qy)
    scale = np.where(out > p, p / np.where(out > 0, out, 1.0), 1.0)
    fx = np.zeros_like(psi)
    fy = np.zeros_like(psi)
    fx[I], fy[I] = vx * scale, qy * scale
    inflow = (
        np.maximum(left(fx[I]), 0)
        + np.maximum(-right(fx[I]), 0)
        + np.maximum(-above(fy), 0)
        + np.maximum(below(fy), 0)
    )
    room = 1.0 - p
    lim = np.ones_like(psi)
    lim[I] = np.where(inflow > room, room / np.where(inflow > 0, inflow, 1.0), 1.0)
    out_x = np.abs(fx[I]) * np.where(fx[I] > 0, right(lim[I]), left(lim[I]))
    out_y = np.abs(fy[I]) * np.where(fy[I] > 0, above(lim), below(lim))
    new = psi.copy()
    new[I] = np.clip(p - out_x - out_y + inflow * lim[I], 0.0, 1.0)
    realised = np.zeros_like(psi)
    realised[I] = np.where(fx[I] > 0, out_x, -out_x)
    # the glued rows move rigidly at their rate, at most their mass per step (docs/model.md)
    for row in (0, -1):
        realised[row] = np.sign(rate[0, row]) * np.minimum(np.abs(rate[0, row]), psi[row])
    return new, realised


def step(force, psi, rate, c: Coefficients, noise, slip=None):
    """One time step: forces (eqs 2-5 / 7-10) and static friction, then mass (eq 6 / 11)."""
    force = force_update(force, psi, c, noise, slip)
    psi, realised = psi_update(force, psi, rate, c, noise)
    return force, psi, realised


def kernel_noise(params, step_index: int) -> np.ndarray:
    """The draws the Numba kernel makes at ``step_index``."""
    out = np.empty((NDRAW, params.ny, params.nx))
    fill_step_noise(seed_key(params.seed), step_index, out)
    return out


def run(params, n_steps: int, noise=kernel_noise, slip=None):
    """Run ``n_steps`` from the initial state; returns the final state and the row sums of
    velocity, speed, psi, realised flux and resultant x force accumulated over all steps.
    ``slip`` (an empty dict) receives the permanent-slip masks, for inspection."""
    force, psi, rate = initial_state(params)
    c = Coefficients.from_params(params)
    slip = {} if slip is None else slip
    prof = np.zeros((5, params.ny))
    for t in range(n_steps):
        force, psi, realised = step(force, psi, rate, c, noise(params, t), slip)
        resultant = force[0] + force[1]
        prof += [
            rate[0].sum(1),
            np.abs(rate[0]).sum(1),
            psi.sum(1),
            realised.sum(1),
            resultant.sum(1),
        ]
    return force, psi, rate, prof


# ---------------------------------------------------------------------------------------------
# The cubic lattice (docs/model.md, "The cubic lattice"): cells (i, k, j), arrays
# [component, i, k, j]. The square-lattice helpers above (left, right, above, below, new_force,
# penalty_x, penalty_y, transport_rate) act on the i and j axes of such arrays unchanged; front
# and back add the k axis.

#: The twelve face components, in the docs' index order (the four of 2D first).
XP, XM, YP, YM, XF, XB, YF, YB, ZU, ZD, ZR, ZL = range(12)
N_COMPONENTS_CUBIC = 12
#: Noise term of each component (``bandsweep.kernels.rng``: the 2D six first, then the rest).
COMPONENT_TERM = (
    TERM_XP, TERM_XM, TERM_YP, TERM_YM, TERM_XF, TERM_XB,
    TERM_YF, TERM_YB, TERM_ZU, TERM_ZD, TERM_ZR, TERM_ZL,
)  # fmt: skip


def back(a):
    """a[i, k-1, j] (periodic along z)."""
    return np.roll(a, 1, axis=-2)


def front(a):
    """a[i, k+1, j] (the front face points toward k+1)."""
    return np.roll(a, -1, axis=-2)


def penalty_z(psi, c: Coefficients):
    """c2 term of the z components ("The cubic lattice", *penalty*): as ``penalty_x`` with the
    neighbours along z, d+ toward k+1 and d- toward k-1."""
    p = psi[INTERIOR]
    return penalty(front(p) - p, back(p) - p, c)


def initial_state_cubic(params):
    """(force, psi, rate) at t = 0 ("The cubic lattice", *Walls*; sections 4a and 5).

    Interior forces 0 and psi 0.5; the glued rows carry XP = XM = F1 (top) and -F2 (bottom),
    their other ten components 0, and the 2D wall velocity as vx (vy = vz = 0). The
    split-bottom cell has its own (``initial_state_split``).
    """
    if is_split_bottom(params):
        return initial_state_split(params)
    c = Coefficients.from_params(params)
    ny, nz, nx = params.ny, params.nz, params.nx
    force = np.zeros((N_COMPONENTS_CUBIC, ny, nz, nx))
    force[[XP, XM], 0] = params.F1
    force[[XP, XM], ny - 1] = -params.F2
    psi = np.full((ny, nz, nx), 0.5)
    rate = np.zeros((3, ny, nz, nx))
    rate[0, 0] = wall_velocity(c, params.F1)
    rate[0, ny - 1] = wall_velocity(c, -params.F2)
    return force, psi, rate


def plane_pair(a, before, after):
    """The along-line terms of a component whose line and touching face stay in its row (x on
    the front and back faces, z on the right and left ones): the mean of the face's four
    in-plane neighbours stands for the pair, (L1 + L2 + L3 + L4) / 2, given as two terms, half
    the pair along the component's own direction and half the pair across the gap."""
    I = INTERIOR
    return 0.5 * (before(a[I]) + after(a[I])), 0.5 * (above(a) + below(a))


def force_update_cubic(
    force,
    psi,
    c: Coefficients,
    noise,
    planar: bool = False,
    slip=None,
    resting=None,
    face_plane: bool = False,
    face_iso: bool = False,
):
    """F(t) -> F(t + tau) on the cubic lattice ("The cubic lattice", *The update*, table).

    Every component follows eqs 2-5 / 7-10 (``new_force``): along-line neighbours along the
    component's own direction, the opposite face of the same cell, the touching face of the
    neighbour sharing the face; c2 term of the component's direction. The square lattice's four
    come first, computed exactly as in ``force_update``. ``planar``: the other eight stay as
    they are (0). Then static friction (``static_friction_cubic``), every k.

    ``resting`` (the split-bottom cell, (nz, nx) bool from ``resting_cells``): row 0 is the
    empty space above a free surface, so row 1's XP and ZU get no c1 term and its y penalty
    only its bond below; static friction acts from below on the ``resting`` cells of row ny-2
    only (``static_friction_split``).

    ``face_plane`` (face_average = "plane"): every component's line is the mean of the four
    in-plane neighbours of its face standing for the pair, (L1 + L2 + L3 + L4) / 2: half the
    pair along its own direction and half the pair along the face's other in-plane direction
    (XP, XM: k; YP, YM: k; YF, YB: j; ZU, ZD: j; the others already span their plane).

    ``face_iso`` (face_average = "isotropic", departure 13): every face's line is its own pair
    along the component's direction, XF, XB, ZR, ZL included, and every face's opposite term
    is the mean of the cell's other three faces of its component, (O + (Q1 + Q2)) / 3.
    """
    I = INTERIOR
    n = noise[:, I]
    surface = resting is not None
    px, py = penalty_x(psi, c), (penalty_y_surface if surface else penalty_y)(psi, c)
    rub = None
    if surface:
        rub = np.ones((psi.shape[0] - 2, 1, 1), dtype=bool)
        rub[0] = False  # row 1's top faces touch the empty row
    new = force.copy()
    xp, xm, yp, ym = force[XP], force[XM], force[YP], force[YM]

    def opposite(o, q1, q2):
        """The opposite term of a face: the face ``o`` across the cell, or with ``face_iso``
        the mean of the component's three other faces, (O + (Q1 + Q2)) / 3 (departure 13)."""
        if not face_iso:
            return force[o][I]
        return (force[o][I] + (force[q1][I] + force[q2][I])) / 3.0

    # the square lattice's faces (eqs 2-5 / 7-10), in every plane k
    def line(a, own, across):
        """The two along-line terms of component ``a``: its own pair, or with ``face_plane``
        half of it and half the pair across (each pair a (before, after) of neighbours)."""
        first, second = own[0](a), own[1](a)
        if not face_plane:
            return first, second
        return 0.5 * (first + second), 0.5 * (across[0](a) + across[1](a))

    along_j = (lambda b: right(b[I]), lambda b: left(b[I]))
    along_i = (above, below)
    along_k = (lambda b: front(b[I]), lambda b: back(b[I]))
    new[XP, I] = new_force(
        c, *line(xp, along_j, along_k), opposite(XM, XF, XB), above(xm), xp[I], px, n[TERM_XP],
        rub,
    )  # fmt: skip
    new[XM, I] = new_force(
        c, *line(xm, along_j, along_k), opposite(XP, XF, XB), below(xp), xm[I], px, n[TERM_XM]
    )
    new[YP, I] = new_force(
        c, *line(yp, along_i, along_k), opposite(YM, YF, YB), right(ym[I]), yp[I], py, n[TERM_YP]
    )
    new[YM, I] = new_force(
        c, *line(ym, along_i, along_k), opposite(YP, YF, YB), left(yp[I]), ym[I], py, n[TERM_YM]
    )
    if not planar:
        xf, xb, yf, yb = force[XF], force[XB], force[YF], force[YB]
        zu, zd, zr, zl = force[ZU], force[ZD], force[ZR], force[ZL]
        pz = penalty_z(psi, c)
        # x on the front / back faces: line over the face's plane (j and i); opposite XB / XF;
        # touching XB of (i, k+1, j) / XF of (i, k-1, j)
        # (face_iso: the line along j alone, and the opposite the mean of three)
        xf_line = (right(xf[I]), left(xf[I])) if face_iso else plane_pair(xf, left, right)
        xb_line = (right(xb[I]), left(xb[I])) if face_iso else plane_pair(xb, left, right)
        new[XF, I] = new_force(
            c, *xf_line, opposite(XB, XP, XM), front(xb[I]), xf[I], px, n[TERM_XF]
        )
        new[XB, I] = new_force(
            c, *xb_line, opposite(XF, XP, XM), back(xf[I]), xb[I], px, n[TERM_XB]
        )
        # y on the front / back faces: line along i; touching YB of (i, k+1, j) / YF of
        # (i, k-1, j)
        new[YF, I] = new_force(
            c, *line(yf, along_i, along_j), opposite(YB, YP, YM), front(yb[I]), yf[I], py,
            n[TERM_YF],
        )  # fmt: skip
        new[YB, I] = new_force(
            c, *line(yb, along_i, along_j), opposite(YF, YP, YM), back(yf[I]), yb[I], py,
            n[TERM_YB],
        )  # fmt: skip
        # z on the top / bottom faces: line along k; touching ZD of (i-1, k, j) / ZU of
        # (i+1, k, j)
        new[ZU, I] = new_force(
            c, *line(zu, along_k, along_j), opposite(ZD, ZR, ZL), above(zd), zu[I], pz,
            n[TERM_ZU], rub,
        )  # fmt: skip
        new[ZD, I] = new_force(
            c, *line(zd, along_k, along_j), opposite(ZU, ZR, ZL), below(zu), zd[I], pz,
            n[TERM_ZD],
        )  # fmt: skip
        # z on the right / left faces: line over the face's plane (k and i); touching ZL of
        # (i, k, j+1) / ZR of (i, k, j-1)
        zr_line = (back(zr[I]), front(zr[I])) if face_iso else plane_pair(zr, back, front)
        zl_line = (back(zl[I]), front(zl[I])) if face_iso else plane_pair(zl, back, front)
        new[ZR, I] = new_force(
            c, *zr_line, opposite(ZL, ZU, ZD), right(zl[I]), zr[I], pz, n[TERM_ZR]
        )
        new[ZL, I] = new_force(
            c, *zl_line, opposite(ZR, ZU, ZD), left(zr[I]), zl[I], pz, n[TERM_ZL]
        )
    if surface:
        static_friction_split(new, c, resting, slip)
    else:
        static_friction_cubic(new, c, planar, slip)
    return new


def static_friction_cubic(new, c: Coefficients, planar: bool = False, slip=None):
    """Static friction on the cubic lattice, in place (see ``static_friction``).

    printed: the square rule on XP / XM. hold: the wall-side face takes minus the rest of the
    cell's force along x, and along z, so that F_Rx (and F_Rz) vanish: bottom (row ny-2)
    D = (XP + XF) + XB, XM := -D where |D| < F0, Dz = (ZU + ZR) + ZL, ZD := -Dz where
    |Dz| < F0; top (row 1) D = (XM + XF) + XB, XP := -D, Dz = (ZD + ZR) + ZL, ZU := -Dz.
    ``planar``: XF = XB = 0, so D = XP (or XM), the square rule; the z faces stay off.
    """
    if not c.hold:
        static_friction(new, c, slip)  # acts on components 0 and 1, XP and XM, every k
        return
    walls = []
    if c.static_bottom:
        # (wall, row, the x face on the wall, the x face opposite, same for z)
        walls.append(("bottom", new.shape[1] - 2, XM, XP, ZD, ZU))
    if c.static_top:
        walls.append(("top", 1, XP, XM, ZU, ZD))
    for wall, i, x_wall, x_opp, z_wall, z_opp in walls:
        d = (new[x_opp, i] + new[XF, i]) + new[XB, i]
        engages = _engaged(c, slip, (wall, "x"), np.abs(d) < c.F0)
        new[x_wall, i] = np.where(engages, -d, new[x_wall, i])
        if not planar:
            dz = (new[z_opp, i] + new[ZR, i]) + new[ZL, i]
            engages = _engaged(c, slip, (wall, "z"), np.abs(dz) < c.F0)
            new[z_wall, i] = np.where(engages, -dz, new[z_wall, i])


def resultant_x(force, face_iso: bool = False):
    """F_Rx = (XP + XM) + (XF + XB) ("The cubic lattice", *Resultants and transport*); with
    ``face_iso`` the mean of the two pair sums, 0.5 ((XP + XM) + (XF + XB)) (departure 13)."""
    total = (force[XP] + force[XM]) + (force[XF] + force[XB])
    return 0.5 * total if face_iso else total


def stress_x(force, face_iso: bool = False):
    """F_Rx of every row for the stress profile: the interior's (``resultant_x``), and the
    glued rows' own 2D resultant XP + XM, which sets their speed (departure 13: the mean of the
    pair sums is the interior's rule)."""
    out = resultant_x(force, face_iso)
    out[[0, -1]] = resultant_x(force)[[0, -1]]
    return out


def resultant_y(force, face_iso: bool = False):
    """F_Ry = (YP + YM) + (YF + YB), halved with ``face_iso``."""
    total = (force[YP] + force[YM]) + (force[YF] + force[YB])
    return 0.5 * total if face_iso else total


def resultant_z(force, face_iso: bool = False):
    """F_Rz = (ZU + ZD) + (ZR + ZL), halved with ``face_iso``."""
    total = (force[ZU] + force[ZD]) + (force[ZR] + force[ZL])
    return 0.5 * total if face_iso else total


def psi_update_cubic(
    force, psi, rate, c: Coefficients, noise, planar: bool = False, face_iso: bool = False
):
    """Mass transport over six faces ("The cubic lattice", *Resultants and transport*; section
    4): rates from F_Rx, F_Ry, F_Rz with the 2D law, then the out- and in-limiters. The z terms
    come after the 2D ones everywhere; ``planar``: vz = 0 (no psi_z draw). Fills ``rate``;
    returns (psi, realised x flux)."""
    I = INTERIOR
    ny = psi.shape[0]
    f = force[:, I]
    vx = transport_rate(resultant_x(f, face_iso), c) + c.sigma_psi * noise[TERM_PSI_X, I]
    vy = transport_rate(resultant_y(f, face_iso), c) + c.sigma_psi * noise[TERM_PSI_Y, I]
    if planar:
        vz = np.zeros_like(vx)
    else:
        vz = transport_rate(resultant_z(f, face_iso), c) + c.sigma_psi * noise[TERM_PSI_Z, I]
    rate[0, I], rate[1, I], rate[2, I] = vx, vy, vz
    # walls are impermeable: no y flux into the glued rows; z is periodic
    rows = np.arange(1, ny - 1)[:, None, None]
    qy = np.where(((vy > 0) & (rows == 1)) | ((vy < 0) & (rows == ny - 2)), 0.0, vy)
    p = psi[I]
    out = np.abs(vx) + np.abs(qy) + np.abs(vz)
    scale = np.where(out > p, p / np.where(out > 0, out, 1.0), 1.0)
    fx = np.zeros_like(psi)
    fy = np.zeros_like(psi)
    fz = np.zeros_like(psi)
    fx[I], fy[I], fz[I] = vx * scale, qy * scale, vz * scale
    inflow = (
        np.maximum(left(fx[I]), 0)
        + np.maximum(-right(fx[I]), 0)
        + np.maximum(-above(fy), 0)
        + np.maximum(below(fy), 0)
        + np.maximum(back(fz[I]), 0)  # from (i, k-1, j) moving +z
        + np.maximum(-front(fz[I]), 0)  # from (i, k+1, j) moving -z
    )
    room = 1.0 - p
    lim = np.ones_like(psi)
    lim[I] = np.where(inflow > room, room / np.where(inflow > 0, inflow, 1.0), 1.0)
    out_x = np.abs(fx[I]) * np.where(fx[I] > 0, right(lim[I]), left(lim[I]))
    out_y = np.abs(fy[I]) * np.where(fy[I] > 0, above(lim), below(lim))
    out_z = np.abs(fz[I]) * np.where(fz[I] > 0, front(lim[I]), back(lim[I]))
    new = psi.copy()
    new[I] = np.clip(p - out_x - out_y - out_z + inflow * lim[I], 0.0, 1.0)
    realised = np.zeros_like(psi)
    realised[I] = np.where(fx[I] > 0, out_x, -out_x)
    # the glued rows move rigidly at their rate, at most their mass per step (docs/model.md)
    for row in (0, -1):
        realised[row] = np.sign(rate[0, row]) * np.minimum(np.abs(rate[0, row]), psi[row])
    return new, realised


def step_cubic(
    force,
    psi,
    rate,
    c: Coefficients,
    noise,
    planar: bool = False,
    slip=None,
    face_plane: bool = False,
    face_iso: bool = False,
):
    """One time step of the cubic lattice: forces, then mass. ``noise[term, i, k, j]`` has the
    layout of ``fill_step_noise_cubic`` (15 terms; 6 suffice when ``planar``)."""
    force = force_update_cubic(
        force, psi, c, noise, planar, slip, face_plane=face_plane, face_iso=face_iso
    )
    psi, realised = psi_update_cubic(force, psi, rate, c, noise, planar, face_iso)
    return force, psi, realised


def kernel_noise_cubic(params, step_index: int) -> np.ndarray:
    """The draws the cubic kernel makes at ``step_index``: 15 terms, 6 when planar."""
    n_terms = NDRAW if params.components == "planar" else NDRAW_CUBIC
    out = np.empty((n_terms, params.ny, params.nz, params.nx))
    fill_step_noise_cubic(seed_key(params.seed), step_index, out)
    return out


def row_sums(a):
    """Sum of a (ny, nz, nx) array over k and j, per row i."""
    return a.reshape(a.shape[0], -1).sum(1)


def profile_sums(force, psi, rate, realised, face_iso: bool = False):
    """One step's row sums over k and j of vx, |vx|, psi, realised x flux and F_Rx."""
    return [
        row_sums(rate[0]),
        row_sums(np.abs(rate[0])),
        row_sums(psi),
        row_sums(realised),
        row_sums(stress_x(force, face_iso)),
    ]


def run_cubic(params, n_steps: int, noise=kernel_noise_cubic, slip=None):
    """As ``run`` on the cubic lattice: the final (force, psi, rate) and ``prof`` (5, ny), the
    row sums over k and j of vx, |vx|, psi, realised x flux and F_Rx over all steps."""
    force, psi, rate = initial_state_cubic(params)
    c = Coefficients.from_params(params)
    planar = params.components == "planar"
    face_plane = params.face_average == "plane"
    face_iso = params.face_average == "isotropic"
    slip = {} if slip is None else slip
    prof = np.zeros((5, params.ny))
    for t in range(n_steps):
        force, psi, realised = step_cubic(
            force, psi, rate, c, noise(params, t), planar, slip, face_plane, face_iso
        )
        prof += profile_sums(force, psi, rate, realised, face_iso)
    return force, psi, rate, prof


# ---------------------------------------------------------------------------------------------
# The split-bottom cell (docs/model.md, "The split-bottom cell"), on the cubic lattice, written
# from that section: row ny-1 is the glued bottom, a strip of ``strip_width`` lines k in the
# middle of z carrying +F1 on its two x faces and the rest -F2; rows ny-2 .. 1 are the grains;
# row 0 is the empty space above the free surface (psi 0, every force 0, never updated).
#
# The free-surface rules, for row 1 (nothing lies above it):
# - no mass crosses its top face (as at a wall: ``psi_update_cubic`` already closes it);
# - the touching face above its x+ (XP) and z-on-top (ZU) faces carries no force and exerts
#   no kinetic friction: the c1 term of those two updates is dropped (the other terms see the
#   empty row's zero force, as they see a wall face with no force);
# - no penalty bond to the empty row: the c2 term of row 1's y direction has only its bond
#   below (the d+ neighbour's term is absent);
# - no static friction from above.
# Static friction acts from below on the cells of row ny-2 above the part of the bottom at
# rest (outside the strip, when F2 = 0), the planar rule of "Static friction" cell by cell.


def split_strip(params) -> slice:
    """The lines k of the moving strip: k0 = (nz - strip_width) // 2 .. k0 + strip_width - 1."""
    k0 = (params.nz - params.strip_width) // 2
    return slice(k0, k0 + params.strip_width)


def is_split_bottom(params) -> bool:
    return getattr(params, "geometry", "couette") == "split-bottom"


def resting_cells(params) -> np.ndarray:
    """(nz, nx) bool: the cells of row ny-2 that static friction holds from below: those above
    a part of the bottom at rest, the rest of the bottom when F2 = 0, the strip when F1 = 0."""
    resting = np.full((params.nz, params.nx), params.F2 == 0)
    resting[split_strip(params)] = params.F1 == 0
    return resting


def initial_state_split(params):
    """(force, psi, rate) at t = 0 of the split-bottom cell ("The split-bottom cell", *Rows*,
    *The bottom*): interior forces 0 and psi 0.5; the bottom row's two x faces carry +F1 on the
    strip and -F2 elsewhere, its other ten components 0, psi 0.5, and it moves at the wall
    velocity of its force, K ln(1 + 2 k_f F1) on the strip and -K ln(1 + 2 k_f F2) elsewhere;
    the empty row 0 has psi 0, no force and no rate."""
    c = Coefficients.from_params(params)
    ny, nz, nx = params.ny, params.nz, params.nx
    strip = split_strip(params)
    force = np.zeros((N_COMPONENTS_CUBIC, ny, nz, nx))
    force[[XP, XM], ny - 1] = -params.F2
    force[XP, ny - 1, strip] = params.F1
    force[XM, ny - 1, strip] = params.F1
    psi = np.full((ny, nz, nx), 0.5)
    psi[0] = 0.0
    rate = np.zeros((3, ny, nz, nx))
    rate[0, ny - 1] = wall_velocity(c, -params.F2)
    rate[0, ny - 1, strip] = wall_velocity(c, params.F1)
    return force, psi, rate


def penalty_y_surface(psi, c: Coefficients):
    """c2 term of the y components with the free surface: row 1 has no bond to the empty row
    above it, so only its bond below (d-) enters; every other row as ``penalty_y``."""
    p = psi[INTERIOR]
    d_plus = above(psi) - p
    d_plus[0] = 0.0  # s(0) = 0: the bond is absent
    return penalty(d_plus, below(psi) - p, c)


def static_friction_split(new, c: Coefficients, resting, slip=None):
    """Static friction from below on the ``resting`` cells of row ny-2 ("Static friction", cell
    by cell): hold XM := -((XP + XF) + XB) where |(XP + XF) + XB| < F0 and ZD := -((ZU + ZR) +
    ZL) where |(ZU + ZR) + ZL| < F0; printed XM := XP where |XP| < F0. Nothing from above. In
    place; ``slip`` carries the permanent-slip masks (every cell of the row, used where
    ``resting``)."""
    if not resting.any():
        return
    i = new.shape[1] - 2
    if not c.hold:
        engages = _engaged(c, slip, ("bottom", "x"), np.abs(new[XP, i]) < c.F0) & resting
        new[XM, i] = np.where(engages, new[XP, i], new[XM, i])
        return
    d = (new[XP, i] + new[XF, i]) + new[XB, i]
    engages = _engaged(c, slip, ("bottom", "x"), np.abs(d) < c.F0) & resting
    new[XM, i] = np.where(engages, -d, new[XM, i])
    dz = (new[ZU, i] + new[ZR, i]) + new[ZL, i]
    engages = _engaged(c, slip, ("bottom", "z"), np.abs(dz) < c.F0) & resting
    new[ZD, i] = np.where(engages, -dz, new[ZD, i])


def step_split(
    force, psi, rate, c: Coefficients, noise, resting, slip=None, face_plane=False,
    face_iso=False,
):  # fmt: skip
    """One time step of the split-bottom cell: forces and static friction, then mass with the
    six-face transport of the cubic lattice (row 1's top face and row ny-2's bottom face are
    closed; the empty row receives nothing and keeps psi 0)."""
    force = force_update_cubic(
        force, psi, c, noise, slip=slip, resting=resting, face_plane=face_plane,
        face_iso=face_iso,
    )  # fmt: skip
    psi, realised = psi_update_cubic(force, psi, rate, c, noise, face_iso=face_iso)
    return force, psi, realised


def run_split(params, n_steps: int, noise=kernel_noise_cubic, slip=None):
    """As ``run_cubic`` for the split-bottom cell; also returns ``field`` (2, ny, nz), the sums
    over j and over the steps of the realised x flux and the mass of every line along x (the
    velocity field vx(h, z) = <flux> / <psi>, "What is measured")."""
    force, psi, rate = initial_state_split(params)
    c = Coefficients.from_params(params)
    resting = resting_cells(params)
    slip = {} if slip is None else slip
    prof = np.zeros((5, params.ny))
    field = np.zeros((2, params.ny, params.nz))
    face_plane = params.face_average == "plane"
    face_iso = params.face_average == "isotropic"
    for t in range(n_steps):
        force, psi, realised = step_split(
            force, psi, rate, c, noise(params, t), resting, slip, face_plane, face_iso
        )
        prof += profile_sums(force, psi, rate, realised, face_iso)
        field += [realised.sum(-1), psi.sum(-1)]
    return force, psi, rate, prof, field

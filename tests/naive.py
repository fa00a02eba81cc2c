"""Plain NumPy reference of the arch model, written from the paper's equations.

Slow and obvious on purpose: whole-array expressions with ``np.roll`` for the periodic axis, one
function per equation. It consumes the noise it is given, so the tests feed it exactly the draws
the Numba kernel makes (``bandsweep.kernels.rng.fill_step_noise``) and the benchmarks feed it
``numpy.random.Generator`` draws, as a user without Numba would.

Lattice order: row 0 is glued to the top wall, row ny-1 to the bottom wall, +y points up.

The second half is the cubic lattice (docs/model.md, "The cubic lattice"), written from that
section: arrays ``[component, i, k, j]``, periodic in j (last axis) and k, the square lattice's
terms computed exactly as above (the same functions wherever they apply) and the extra terms
added after them, so that a planar lattice one cell thick is the square lattice bit for bit.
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
from bandsweep.params import Params
from bandsweep.simulate import force_weights, initial_state, wall_velocity

INTERIOR = slice(1, -1)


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
    a_line: float
    a_opp: float
    a_touch: float
    a_self: float
    c1: float
    c2: float
    epsilon: float
    K: float
    k_f: float
    sigma: float
    sigma_psi: float
    F0: float
    gradient: bool
    threshold: bool
    static_top: bool
    static_bottom: bool

    @classmethod
    def from_params(cls, p: Params) -> Coefficients:
        a_line, a_opp, a_touch, a_self = force_weights(p)
        return cls(
            a_line, a_opp, a_touch, a_self, p.c1, p.c2, p.epsilon, p.K, p.k_f, p.sigma,
            p.sigma_psi, p.F0, p.penalty == "gradient", p.transport == "threshold",
            p.F1 == 0, p.F2 == 0,
        )  # fmt: skip


def heaviside(x):
    return np.heaviside(x, 0.5)


def s_exp(d, eps):
    """One neighbour's penalty factor of eqs 7-10: d / (|d| + eps) * exp(|d|)."""
    return d / (np.abs(d) + eps) * exp_unit_ufunc(np.abs(d))


def penalty_x(psi, c: Coefficients):
    """c2 term of eqs 7-8 for interior rows (neighbours along the walls)."""
    p = psi[INTERIOR]
    d_plus, d_minus = right(p) - p, left(p) - p
    if c.gradient:
        return c.c2 * (s_exp(d_minus, c.epsilon) - s_exp(d_plus, c.epsilon))
    return c.c2 * (s_exp(d_plus, c.epsilon) + s_exp(d_minus, c.epsilon))


def penalty_y(psi, c: Coefficients):
    """c2 term of eqs 9-10 (neighbours across the gap; + is up, toward row i-1)."""
    p = psi[INTERIOR]
    d_plus, d_minus = above(psi) - p, below(psi) - p
    if c.gradient:
        return c.c2 * (s_exp(d_minus, c.epsilon) - s_exp(d_plus, c.epsilon))
    return c.c2 * (s_exp(d_plus, c.epsilon) + s_exp(d_minus, c.epsilon))


def edge(line1, line2, opposite, touching, itself, c: Coefficients, pen, eta):
    """The generalized update of one edge force (eqs 2-5 and 7-10)."""
    return (
        c.a_line * (line1 + line2)
        + c.a_opp * opposite
        + c.a_touch * touching
        + c.a_self * itself
        + c.c1 * (heaviside(touching - itself) - 0.5)
        + pen
        + c.sigma * eta
    )


def force_update(force, psi, c: Coefficients, noise):
    """F(t) -> F(t + tau) for the interior rows; the glued wall rows are copied."""
    xp, xm, yp, ym = force
    n = noise[:, INTERIOR]
    I = INTERIOR
    px, py = penalty_x(psi, c), penalty_y(psi, c)
    new = force.copy()
    # eq 2/7: x+ edge; touches the x- edge of the cell above
    new[0, I] = edge(left(xp[I]), right(xp[I]), xm[I], above(xm), xp[I], c, px, n[0])
    # eq 3/8: x- edge; touches the x+ edge of the cell below
    new[1, I] = edge(left(xm[I]), right(xm[I]), xp[I], below(xp), xm[I], c, px, n[1])
    # eq 4/9: y+ (right) edge; along-line neighbours above and below; touches y- of (i, j+1)
    new[2, I] = edge(above(yp), below(yp), ym[I], right(ym[I]), yp[I], c, py, n[2])
    # eq 5/10: y- (left) edge; touches y+ of (i, j-1)
    new[3, I] = edge(above(ym), below(ym), yp[I], left(yp[I]), ym[I], c, py, n[3])
    _static_friction(new, c)
    return new


def _static_friction(new, c: Coefficients):
    """End of section 4b: next to a wall with zero force, the wall-side force equals the
    opposite one while |F| < F0."""
    if c.static_bottom:
        i = new.shape[1] - 2
        stuck = np.abs(new[0, i]) < c.F0
        new[1, i] = np.where(stuck, new[0, i], new[1, i])
    if c.static_top:
        stuck = np.abs(new[1, 1]) < c.F0
        new[0, 1] = np.where(stuck, new[1, 1], new[0, 1])


def transport_rate(f, c: Coefficients):
    """eq 6/11: sign(F) K ln(1 + k_f |F|); or eq 1: K ln(k_f |F|) above f0 = 1/k_f."""
    a = np.abs(f)
    if c.threshold:
        r = np.where(c.k_f * a > 1.0, c.K * log(np.maximum(c.k_f * a, 1.0)), 0.0)
    else:
        r = c.K * log(1.0 + c.k_f * a)
    return np.where(f >= 0, r, -r)


def psi_update(force, psi, rate, c: Coefficients, noise):
    """Mass transport with conservative, limited face fluxes. Returns (psi, realised x flux)."""
    I = INTERIOR
    ny = psi.shape[0]
    vx = transport_rate(force[0, I] + force[1, I], c) + c.sigma_psi * noise[4, I]
    vy = transport_rate(force[2, I] + force[3, I], c) + c.sigma_psi * noise[5, I]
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
    realised[0], realised[-1] = rate[0, 0], rate[0, -1]
    return new, realised


def step(force, psi, rate, c: Coefficients, noise):
    """One time step: forces (eqs 2-5 / 7-10), then mass (eq 6 / 11)."""
    force = force_update(force, psi, c, noise)
    psi, realised = psi_update(force, psi, rate, c, noise)
    return force, psi, realised


def kernel_noise(params: Params, step_index: int) -> np.ndarray:
    """The draws the Numba kernel makes at ``step_index``."""
    out = np.empty((NDRAW, params.ny, params.nx))
    fill_step_noise(seed_key(params.seed), step_index, out)
    return out


def run(params: Params, n_steps: int, noise=kernel_noise):
    """Run ``n_steps`` from the initial state; returns the final state and the row sums of
    velocity, speed, psi, realised flux and resultant x force accumulated over all steps."""
    state = initial_state(params)
    force, psi, rate = state.force, state.psi, state.rate
    c = Coefficients.from_params(params)
    prof = np.zeros((5, params.ny))
    for t in range(n_steps):
        force, psi, realised = step(force, psi, rate, c, noise(params, t))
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
# [component, i, k, j]. The square-lattice helpers above (left, right, above, below, edge,
# penalty_x, penalty_y, transport_rate, _static_friction) act on the i and j axes of such
# arrays unchanged; front and back add the k axis.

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
    d_plus, d_minus = front(p) - p, back(p) - p
    if c.gradient:
        return c.c2 * (s_exp(d_minus, c.epsilon) - s_exp(d_plus, c.epsilon))
    return c.c2 * (s_exp(d_plus, c.epsilon) + s_exp(d_minus, c.epsilon))


def initial_state_cubic(params: Params):
    """(force, psi, rate) at t = 0 ("The cubic lattice", *Walls*; sections 4a and 5).

    Interior forces 0 and psi 0.5; the glued rows carry XP = XM = F1 (top) and -F2 (bottom),
    their other ten components 0, and the 2D wall velocity as vx (vy = vz = 0).
    """
    ny, nz, nx = params.ny, params.nz, params.nx
    force = np.zeros((N_COMPONENTS_CUBIC, ny, nz, nx))
    force[[XP, XM], 0] = params.F1
    force[[XP, XM], ny - 1] = -params.F2
    psi = np.full((ny, nz, nx), 0.5)
    rate = np.zeros((3, ny, nz, nx))
    rate[0, 0] = wall_velocity(params, params.F1)
    rate[0, ny - 1] = wall_velocity(params, -params.F2)
    return force, psi, rate


def plane_pair(a, before, after):
    """The along-line terms of a component whose line and touching face stay in its row (x on
    the front and back faces, z on the right and left ones): half the pair along its own
    direction and half the pair across the gap, so that a_line (L1 + L2) becomes
    a_line (L1 + L2 + L3 + L4) / 2 over the four in-plane neighbours, as two terms."""
    I = INTERIOR
    return 0.5 * (before(a[I]) + after(a[I])), 0.5 * (above(a) + below(a))


def force_update_cubic(force, psi, c: Coefficients, noise, planar: bool = False):
    """F(t) -> F(t + tau) on the cubic lattice ("The cubic lattice", *The update*, table).

    Every component follows the generalized update of section 1 (``edge``): along-line
    neighbours along the component's own direction, the opposite face of the same cell, the
    touching face of the neighbour sharing the face; c2 term of the component's direction.
    The square lattice's four come first, computed exactly as in ``force_update``. ``planar``:
    the other eight stay as they are (0). Static friction (section 2) on XP/XM, every k.
    """
    I = INTERIOR
    n = noise[:, I]
    px, py = penalty_x(psi, c), penalty_y(psi, c)
    new = force.copy()
    xp, xm, yp, ym = force[XP], force[XM], force[YP], force[YM]
    # the square lattice's edges (eqs 2-5 / 7-10), in every plane k
    new[XP, I] = edge(left(xp[I]), right(xp[I]), xm[I], above(xm), xp[I], c, px, n[TERM_XP])
    new[XM, I] = edge(left(xm[I]), right(xm[I]), xp[I], below(xp), xm[I], c, px, n[TERM_XM])
    new[YP, I] = edge(above(yp), below(yp), ym[I], right(ym[I]), yp[I], c, py, n[TERM_YP])
    new[YM, I] = edge(above(ym), below(ym), yp[I], left(yp[I]), ym[I], c, py, n[TERM_YM])
    if not planar:
        xf, xb, yf, yb = force[XF], force[XB], force[YF], force[YB]
        zu, zd, zr, zl = force[ZU], force[ZD], force[ZR], force[ZL]
        pz = penalty_z(psi, c)
        # x on the front / back faces: along j and i (the face's plane); touch XB of
        # (i, k+1, j) / XF of (i, k-1, j)
        new[XF, I] = edge(
            *plane_pair(xf, left, right), xb[I], front(xb[I]), xf[I], c, px, n[TERM_XF]
        )
        new[XB, I] = edge(
            *plane_pair(xb, left, right), xf[I], back(xf[I]), xb[I], c, px, n[TERM_XB]
        )
        # y on the front / back faces: along i; touch YB of (i, k+1, j) / YF of (i, k-1, j)
        new[YF, I] = edge(above(yf), below(yf), yb[I], front(yb[I]), yf[I], c, py, n[TERM_YF])
        new[YB, I] = edge(above(yb), below(yb), yf[I], back(yf[I]), yb[I], c, py, n[TERM_YB])
        # z on the top / bottom faces: along k; touch ZD of (i-1, k, j) / ZU of (i+1, k, j)
        new[ZU, I] = edge(back(zu[I]), front(zu[I]), zd[I], above(zd), zu[I], c, pz, n[TERM_ZU])
        new[ZD, I] = edge(back(zd[I]), front(zd[I]), zu[I], below(zu), zd[I], c, pz, n[TERM_ZD])
        # z on the right / left faces: along k and i (the face's plane); touch ZL of
        # (i, k, j+1) / ZR of (i, k, j-1)
        new[ZR, I] = edge(
            *plane_pair(zr, back, front), zl[I], right(zl[I]), zr[I], c, pz, n[TERM_ZR]
        )
        new[ZL, I] = edge(
            *plane_pair(zl, back, front), zr[I], left(zr[I]), zl[I], c, pz, n[TERM_ZL]
        )
    _static_friction(new, c)
    return new


def resultant_x(force):
    """F_Rx = (XP + XM) + (XF + XB) ("The cubic lattice", *Resultants and transport*)."""
    return (force[XP] + force[XM]) + (force[XF] + force[XB])


def psi_update_cubic(force, psi, rate, c: Coefficients, noise, planar: bool = False):
    """Mass transport over six faces ("The cubic lattice", *Resultants and transport*; section
    4): rates from F_Rx, F_Ry, F_Rz with the 2D law, then the out- and in-limiters. The z terms
    come after the 2D ones everywhere; ``planar``: vz = 0 (no psi_z draw). Fills ``rate``;
    returns (psi, realised x flux)."""
    I = INTERIOR
    ny = psi.shape[0]
    f = force[:, I]
    vx = transport_rate(resultant_x(f), c) + c.sigma_psi * noise[TERM_PSI_X, I]
    vy = transport_rate((f[YP] + f[YM]) + (f[YF] + f[YB]), c) + c.sigma_psi * noise[TERM_PSI_Y, I]
    if planar:
        vz = np.zeros_like(vx)
    else:
        f_rz = (f[ZU] + f[ZD]) + (f[ZR] + f[ZL])
        vz = transport_rate(f_rz, c) + c.sigma_psi * noise[TERM_PSI_Z, I]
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
    realised[0], realised[-1] = rate[0, 0], rate[0, -1]
    return new, realised


def step_cubic(force, psi, rate, c: Coefficients, noise, planar: bool = False):
    """One time step of the cubic lattice: forces, then mass. ``noise[term, i, k, j]`` has the
    layout of ``fill_step_noise_cubic`` (15 terms; 6 suffice when ``planar``)."""
    force = force_update_cubic(force, psi, c, noise, planar)
    psi, realised = psi_update_cubic(force, psi, rate, c, noise, planar)
    return force, psi, realised


def kernel_noise_cubic(params: Params, step_index: int) -> np.ndarray:
    """The draws the cubic kernel makes at ``step_index``: 15 terms, 6 when planar."""
    n_terms = NDRAW if params.components == "planar" else NDRAW_CUBIC
    out = np.empty((n_terms, params.ny, params.nz, params.nx))
    fill_step_noise_cubic(seed_key(params.seed), step_index, out)
    return out


def row_sums(a):
    """Sum of a (ny, nz, nx) array over k and j, per row i."""
    return a.reshape(a.shape[0], -1).sum(1)


def run_cubic(params: Params, n_steps: int, noise=kernel_noise_cubic):
    """As ``run`` on the cubic lattice: the final (force, psi, rate) and ``prof`` (5, ny), the
    row sums over k and j of vx, |vx|, psi, realised x flux and F_Rx over all steps."""
    force, psi, rate = initial_state_cubic(params)
    c = Coefficients.from_params(params)
    planar = params.components == "planar"
    prof = np.zeros((5, params.ny))
    for t in range(n_steps):
        force, psi, realised = step_cubic(force, psi, rate, c, noise(params, t), planar)
        prof += [
            row_sums(rate[0]),
            row_sums(np.abs(rate[0])),
            row_sums(psi),
            row_sums(realised),
            row_sums(resultant_x(force)),
        ]
    return force, psi, rate, prof

"""Plain NumPy reference of the arch model, written from the paper's equations.

Slow and obvious on purpose: whole-array expressions with ``np.roll`` for the periodic axis, one
function per equation. It consumes the noise it is given, so the tests feed it exactly the draws
the Numba kernel makes (``bandsweep.kernels.rng.fill_step_noise``) and the benchmarks feed it
``numpy.random.Generator`` draws, as a user without Numba would.

Lattice order: row 0 is glued to the top wall, row ny-1 to the bottom wall, +y points up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bandsweep.kernels.mathfn import exp_unit_ufunc, log_ge1_array
from bandsweep.kernels.rng import NDRAW, fill_step_noise, seed_key
from bandsweep.params import Params
from bandsweep.simulate import force_weights, initial_state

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

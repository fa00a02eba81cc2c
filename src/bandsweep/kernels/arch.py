"""The arch model's time step: edge-force update (eqs 2-5, 7-10) and mass transport (eqs 6, 11).

State layout (see ``docs/model.md``):

- ``force[e, i, j]`` with ``e`` in ``XP, XM, YP, YM``: the x-directed forces on the upper (x+) and
  lower (x-) horizontal edges and the y-directed forces on the right (y+) and left (y-) vertical
  edges of cell (i, j). Row ``i = 0`` is glued to the top wall (F1, +x), row ``ny - 1`` to the
  bottom wall (F2, -x); both stay fixed. ``j`` is periodic. +y points up, toward row ``i - 1``.
- ``psi[i, j]``: grain mass in units of the cell capacity (0 <= psi <= 1).

One step, from forces F(t) and mass psi(t):

1. every interior edge force is updated from F(t) and psi(t) (one generalized equation, below);
2. static friction holds the cells next to a wall with zero force (their wall-side force
   cancels the rest of their lateral force while that is below F0: ``static_friction``);
3. each interior cell gets signed transport rates v = sign(F_R) K ln(1 + k_f |F_R|) + eta_psi
   for x and y separately, from the resultant F_R of its new edge forces;
4. the rates become face fluxes to the neighbour they point at, scaled down where a cell would
   give more mass than it has or receive more than it has room for. All fluxes come from the
   state at the start of the step, so the result does not depend on the order of the cells,
   total mass is conserved to rounding and 0 <= psi <= 1 always.

The generalized force update, for an edge with along-line neighbours L1, L2, the opposite edge
O of the same cell, the touching edge T of the neighbouring cell and itself S:

    S' = a_line (L1 + L2) + a_opp O + a_touch T + a_self S
         + c1 [theta(T - S) - 1/2] + c2 P(psi) + sigma eta

The presets choose the weights (``bandsweep.simulate.force_weights``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, njit, prange

from bandsweep._config import JIT_OPTIONS, PARALLEL_JIT_OPTIONS
from bandsweep.kernels.mathfn import exp_unit, log_ge1, log_ge1_array
from bandsweep.kernels.rng import (
    TERM_PSI_X,
    TERM_PSI_Y,
    TERM_XM,
    TERM_XP,
    TERM_YM,
    TERM_YP,
    fill_row_noise,
    row_key,
)

XP, XM, YP, YM = 0, 1, 2, 3

# Indices into the coefficient vector ``coef`` (float64) and the switch vector ``flags`` (int64).
A_LINE, A_OPP, A_TOUCH, A_SELF, C1, C2, EPS, K, KF, SIGMA, SIGMA_PSI, F0, KAPPA = range(13)
N_COEF = 13
(
    PENALTY_GRADIENT, TRANSPORT_THRESHOLD, STATIC_TOP, STATIC_BOTTOM, STATIC_HOLD,
    STATIC_PERMANENT,
) = range(6)  # fmt: skip
N_FLAGS = 6

# Rows of ``stuck`` (uint8, one entry per cell of a row): 1 while a cell next to a wall with zero
# force is still held by static friction, for the x force (and the z force, cubic) at the top
# row 1 and the bottom row ny-2. Only read with static_slip = "permanent".
STUCK_X_TOP, STUCK_X_BOTTOM, STUCK_Z_TOP, STUCK_Z_BOTTOM = range(4)
N_STUCK = 4

# Per-row sums written by the passes and reduced serially (fixed order: bit-identical results
# with any number of threads).
ROW_V, ROW_SPEED, ROW_PSI, ROW_PSI2, ROW_FLUX, ROW_FORCE = range(6)
N_ROW_STATS = 6

# Accumulated profiles ``prof[k, i]`` and per-step series ``series[k, s]``.
PROF_V, PROF_SPEED, PROF_PSI, PROF_FLUX, PROF_FORCE = range(5)
N_PROF = 5
SERIES_SPEED, SERIES_PSI_SPREAD, SERIES_MASS = range(3)
N_SERIES = 3


@njit(inline="always", **JIT_OPTIONS)
def friction(touching, itself):
    """theta(touching - itself) - 1/2 of eqs 7-10, with theta(0) = 1/2 (equal forces exert no
    friction). Written as (sign of the difference) / 2 so that it compiles without a branch:
    the sign is random in the band, and a mispredicted branch costs more than the arithmetic.
    """
    d = touching - itself
    return 0.5 * (np.float64(d > 0.0) - np.float64(d < 0.0))


@njit(inline="always", **JIT_OPTIONS)
def bond_penalty(d, eps, kappa):
    """One neighbour's factor of the c2 term of eqs 7-10, s(d) e^(kappa |d|) with
    s(d) = d/(|d| + eps); kappa is the paper's constant "not shown" in the exponential.

    It is odd in d, so a bond between two cells is evaluated once and used by both. For
    kappa <= 1, kappa |d| <= 1 is in the domain of the vectorisable ``exp_unit`` (and kappa = 1
    multiplies exactly); larger kappa take the library exp (kappa is the same for every cell, so
    LLVM splits the loop on the test and the default path stays vectorised).
    """
    a = kappa * abs(d)
    e = exp_unit(a) if kappa <= 1.0 else math.exp(a)
    return d / (abs(d) + eps) * e


@njit(**JIT_OPTIONS)
def _bond_row(i, psi, eps, kappa, bond_x, bond_y):
    """Penalty factors of the bonds of row ``i``: to the right neighbour and to the one above.

    The c2 term of a cell for one direction, with d_plus / d_minus the differences to the
    neighbour on the + / - side, is (docs/model.md)
        printed  (eqs 7-10):  s(d_plus) e^|d_plus| + s(d_minus) e^|d_minus|
        gradient:             s(d_minus) e^|d_minus| - s(d_plus) e^|d_plus|
    and with the bonds: s(d_plus) e^|d_plus| = bond[this cell], s(d_minus) e^|d_minus| =
    -bond[the - side neighbour], exactly, since d and the factor are odd.
    """
    nx = psi.shape[1]
    for j in range(nx - 1):
        bond_x[i, j] = bond_penalty(psi[i, j + 1] - psi[i, j], eps, kappa)
    bond_x[i, nx - 1] = bond_penalty(psi[i, 0] - psi[i, nx - 1], eps, kappa)
    for j in range(nx):
        bond_y[i, j] = bond_penalty(psi[i - 1, j] - psi[i, j], eps, kappa)


@njit(inline="always", **JIT_OPTIONS)
def transport_argument(f, k_f, threshold):
    """y in the transport rate K ln(y): 1 + k_f |F| (eq 6/11), or max(k_f |F|, 1) for the
    threshold law of eq 1 (no transport below f0 = 1/k_f)."""
    a = k_f * abs(f)
    if threshold:
        return a if a > 1.0 else 1.0
    return 1.0 + a


def signed_rate(f: float, k_scale: float, k_f: float, threshold: bool) -> float:
    """Transport rate sign(F) K ln(y) of one resultant force (Python, for the glued rows)."""
    y = np.array([transport_argument.py_func(f, k_f, threshold)])
    return math.copysign(k_scale * float(log_ge1_array(y)[0]), f)


@njit(inline="always", **JIT_OPTIONS)
def _edge(line_sum, opposite, touching, itself, pen, eta, weights):
    """The generalized update of one edge force (eqs 2-5 and 7-10, module docstring);
    ``weights`` is (a_line, a_opp, a_touch, a_self, c1, sigma)."""
    a_line, a_opp, a_touch, a_self, c1, sigma = weights
    return (
        a_line * line_sum
        + a_opp * opposite
        + a_touch * touching
        + a_self * itself
        + c1 * friction(touching, itself)
        + pen
        + sigma * eta
    )


@njit(inline="always", **JIT_OPTIONS)
def _cell_forces(i, j, jm, jp, force, new, bond_x, bond_y, noise, weights, c2, side, limit):
    """New edge forces of cell (i, j); returns 1 if one of them blew up, else 0.

    The x+ edge touches the x- edge of the cell above (i - 1), the x- edge the x+ edge of the
    cell below; the y+ (right) edge touches the y- edge of (i, j + 1), the y- edge the y+ edge
    of (i, j - 1). Horizontal edges line up along j, vertical edges along i.
    """
    nx = force.shape[2]
    xp = force[XP, i, j]
    xm = force[XM, i, j]
    yp = force[YP, i, j]
    ym = force[YM, i, j]
    # c2 term: printed s(d+) + s(d-), gradient s(d-) - s(d+), where s(d+) = bond of this cell
    # and s(d-) = -bond of the - side neighbour (see _bond_row); side = +1 (printed) or -1
    # (gradient). Both forms are exact rewrites of the naive expressions (IEEE + commutes).
    pen_x = c2 * ((-bond_x[i, jm]) + side * bond_x[i, j])
    pen_y = c2 * ((-bond_y[i + 1, j]) + side * bond_y[i, j])
    line_xp = force[XP, i, jm] + force[XP, i, jp]
    line_xm = force[XM, i, jm] + force[XM, i, jp]
    line_yp = force[YP, i - 1, j] + force[YP, i + 1, j]
    line_ym = force[YM, i - 1, j] + force[YM, i + 1, j]
    eta_xp = noise[TERM_XP * nx + j]
    eta_xm = noise[TERM_XM * nx + j]
    eta_yp = noise[TERM_YP * nx + j]
    eta_ym = noise[TERM_YM * nx + j]
    new_xp = _edge(line_xp, xm, force[XM, i - 1, j], xp, pen_x, eta_xp, weights)
    new_xm = _edge(line_xm, xp, force[XP, i + 1, j], xm, pen_x, eta_xm, weights)
    new_yp = _edge(line_yp, ym, force[YM, i, jp], yp, pen_y, eta_yp, weights)
    new_ym = _edge(line_ym, yp, force[YP, i, jm], ym, pen_y, eta_ym, weights)
    new[XP, i, j] = new_xp
    new[XM, i, j] = new_xm
    new[YP, i, j] = new_yp
    new[YM, i, j] = new_ym
    # bitwise | so that the check compiles without branches; x != x is NaN
    total = new_xp + new_xm + new_yp + new_ym
    blown = (
        (abs(new_xp) > limit)
        | (abs(new_xm) > limit)
        | (abs(new_yp) > limit)
        | (abs(new_ym) > limit)
        | (total != total)
    )
    return np.int64(blown)


@njit(**JIT_OPTIONS)
def _force_row(i, force, new, bond_x, bond_y, noise, coef, flags, force_limit, stuck):
    """Steps 1-2 for interior row ``i``: new edge forces and static friction.

    Returns the number of cells whose forces blew up. The periodic ends j = 0 and nx - 1 are
    done apart so that the loop over the other cells has plain j - 1, j + 1 neighbours and
    vectorises.
    """
    ny, nx = force.shape[1], force.shape[2]
    weights = (coef[A_LINE], coef[A_OPP], coef[A_TOUCH], coef[A_SELF], coef[C1], coef[SIGMA])
    c2 = coef[C2]
    side = -1.0 if flags[PENALTY_GRADIENT] != 0 else 1.0
    lim = force_limit
    bad = _cell_forces(i, 0, nx - 1, 1, force, new, bond_x, bond_y, noise, weights, c2, side, lim)
    for j in range(1, nx - 1):
        bad += _cell_forces(
            i, j, j - 1, j + 1, force, new, bond_x, bond_y, noise, weights, c2, side, lim
        )
    bad += _cell_forces(
        i, nx - 1, nx - 2, 0, force, new, bond_x, bond_y, noise, weights, c2, side, lim
    )
    if flags[STATIC_BOTTOM] != 0 and i == ny - 2:
        static_friction(new[XP, i], new[XM, i], stuck[STUCK_X_BOTTOM], coef, flags)
    if flags[STATIC_TOP] != 0 and i == 1:
        static_friction(new[XM, i], new[XP, i], stuck[STUCK_X_TOP], coef, flags)
    return bad


@njit(**JIT_OPTIONS)
def static_friction(drive, wall, stuck, coef, flags):
    """Static friction next to a wall with zero force (end of section 4b), on one row's cells.

    ``drive`` is the lateral force of each cell without its wall-side face (the opposite face
    x+ at the bottom; on the cubic lattice that plus the front and back faces), ``wall`` the
    wall-side face's force, set here while ``|drive| < F0``:

    - hold (default): ``wall := -drive``, so the resultant is 0 and the cell gets no lateral
      transport from its forces: the paper's stated purpose ("a condition of no transportation
      of grains laterally between cells, simulating the static friction");
    - printed: ``wall := drive``, the equality as printed, which doubles the resultant.

    With static_slip = "permanent" a cell whose drive once reaches F0 is released for good
    (``stuck`` records which cells are still held); "reversible" checks at every step.
    """
    f0 = coef[F0]
    hold = flags[STATIC_HOLD] != 0
    permanent = flags[STATIC_PERMANENT] != 0
    for j in range(drive.shape[0]):
        d = drive[j]
        held = abs(d) < f0
        if permanent:
            held = held and stuck[j] != 0
            stuck[j] = held
        if held:
            wall[j] = -d if hold else d


@njit(**JIT_OPTIONS)
def _rate_row(i, new, psi, rate, flux, noise, work, bits, row_stats, coef, flags):
    """Steps 3-4a for interior row ``i``: transport rates and out-limited face fluxes (and the
    row sum of the resultant x force F_R, the stress profile).

    The rates are sign(F_R) K ln(y) with y = 1 + k_f |F_R| (eq 6/11) or max(k_f |F_R|, 1)
    (eq 1); ``work`` (4 nx floats) and ``bits`` (2 nx words) are scratch for the vectorised
    logarithm. F_R waits in ``rate`` until the rate replaces it.
    """
    ny, nx = psi.shape
    k_scale, k_f, sigma_psi = coef[K], coef[KF], coef[SIGMA_PSI]
    threshold = flags[TRANSPORT_THRESHOLD] != 0
    arg = work[: 2 * nx]
    log_arg = work[2 * nx : 4 * nx]
    for j in range(nx):
        fx = new[XP, i, j] + new[XM, i, j]
        fy = new[YP, i, j] + new[YM, i, j]
        rate[0, i, j] = fx
        rate[1, i, j] = fy
        arg[j] = transport_argument(fx, k_f, threshold)
        arg[nx + j] = transport_argument(fy, k_f, threshold)
    log_ge1(arg, bits[: 2 * nx], log_arg)
    s_force = 0.0
    for j in range(nx):
        s_force += rate[0, i, j]
    row_stats[i, ROW_FORCE] = s_force
    # Glued wall rows take no mass across the gap: the walls are impermeable.
    up_blocked = i == 1
    down_blocked = i == ny - 2
    for j in range(nx):
        vx = math.copysign(k_scale * log_arg[j], rate[0, i, j])
        vx += sigma_psi * noise[TERM_PSI_X * nx + j]
        vy = math.copysign(k_scale * log_arg[nx + j], rate[1, i, j])
        vy += sigma_psi * noise[TERM_PSI_Y * nx + j]
        rate[0, i, j] = vx
        rate[1, i, j] = vy
        qy = 0.0 if (up_blocked and vy > 0.0) or (down_blocked and vy < 0.0) else vy
        # out-limiter: a cell gives at most the mass it holds
        p = psi[i, j]
        out = abs(vx) + abs(qy)
        scale = p / out if out > p else 1.0
        flux[0, i, j] = vx * scale
        flux[1, i, j] = qy * scale


@njit(inline="always", **JIT_OPTIONS)
def _positive(x):
    # a plain select: Numba's max() handles NaN with branches that stop vectorisation
    return x if x > 0.0 else 0.0


@njit(inline="always", **JIT_OPTIONS)
def _inflow(i, j, jm, jp, flux):
    """Out-limited mass flowing into cell (i, j) from its four neighbours."""
    return (
        _positive(flux[0, i, jm])  # left neighbour moving +x
        + _positive(-flux[0, i, jp])  # right neighbour moving -x
        + _positive(-flux[1, i - 1, j])  # cell above moving -y (down)
        + _positive(flux[1, i + 1, j])  # cell below moving +y (up)
    )


@njit(inline="always", **JIT_OPTIONS)
def _limit_cell(i, j, jm, jp, psi, flux, limiter):
    inflow = _inflow(i, j, jm, jp, flux)
    room = 1.0 - psi[i, j]
    limiter[i, j] = room / inflow if inflow > room else 1.0


@njit(**JIT_OPTIONS)
def _limiter_row(i, psi, flux, limiter):
    """Step 4b, the in-limiter: a cell receives at most the room it has left."""
    nx = psi.shape[1]
    _limit_cell(i, 0, nx - 1, 1, psi, flux, limiter)
    for j in range(1, nx - 1):
        _limit_cell(i, j, j - 1, j + 1, psi, flux, limiter)
    _limit_cell(i, nx - 1, nx - 2, 0, psi, flux, limiter)


@njit(inline="always", **JIT_OPTIONS)
def _move_cell(i, j, jm, jp, psi, flux, limiter, moved):
    qx = flux[0, i, j]
    qy = flux[1, i, j]
    # load both neighbours and select, rather than branch on the (random) flux sign
    lim_right, lim_left = limiter[i, jp], limiter[i, jm]
    lim_up, lim_down = limiter[i - 1, j], limiter[i + 1, j]
    out_x = abs(qx) * (lim_right if qx > 0.0 else lim_left)
    out_y = abs(qy) * (lim_up if qy > 0.0 else lim_down)
    gain = _inflow(i, j, jm, jp, flux) * limiter[i, j]
    p = psi[i, j] - out_x - out_y + gain
    # rounding can leave -1e-17 or 1 + 1e-16; the limiters make anything larger impossible
    p = _positive(p)
    psi[i, j] = p if p < 1.0 else 1.0
    moved[i, j] = math.copysign(out_x, qx)


@njit(**JIT_OPTIONS)
def _psi_row(i, psi, rate, flux, limiter, moved, row_stats):
    """Step 4c: apply the limited fluxes to row ``i`` of psi, in place, and sum the row."""
    nx = psi.shape[1]
    _move_cell(i, 0, nx - 1, 1, psi, flux, limiter, moved)
    for j in range(1, nx - 1):
        _move_cell(i, j, j - 1, j + 1, psi, flux, limiter, moved)
    _move_cell(i, nx - 1, nx - 2, 0, psi, flux, limiter, moved)
    s_v = 0.0
    s_speed = 0.0
    s_psi = 0.0
    s_psi2 = 0.0
    s_flux = 0.0
    for j in range(nx):
        v = rate[0, i, j]
        p = psi[i, j]
        s_v += v
        s_speed += abs(v)
        s_psi += p
        s_psi2 += p * p
        s_flux += moved[i, j]
    row_stats[i, ROW_V] = s_v
    row_stats[i, ROW_SPEED] = s_speed
    row_stats[i, ROW_PSI] = s_psi
    row_stats[i, ROW_PSI2] = s_psi2
    row_stats[i, ROW_FLUX] = s_flux


@njit(**JIT_OPTIONS)
def _wall_row_stats(i, force, psi, rate, row_stats):
    nx = psi.shape[1]
    s_force = 0.0
    for j in range(nx):
        s_force += force[XP, i, j] + force[XM, i, j]
    row_stats[i, ROW_FORCE] = s_force
    s_v = 0.0
    s_speed = 0.0
    s_psi = 0.0
    s_psi2 = 0.0
    for j in range(nx):
        v = rate[0, i, j]
        s_v += v
        s_speed += abs(v)
        s_psi += psi[i, j]
        s_psi2 += psi[i, j] * psi[i, j]
    row_stats[i, ROW_V] = s_v
    row_stats[i, ROW_SPEED] = s_speed
    row_stats[i, ROW_PSI] = s_psi
    row_stats[i, ROW_PSI2] = s_psi2
    row_stats[i, ROW_FLUX] = s_v  # a glued row moves rigidly with its wall


@njit(**JIT_OPTIONS)
def _record(s, row_stats, accumulate, prof, series, nx):
    """Reduce the row sums of step ``s`` (serially, in row order)."""
    ny = row_stats.shape[0]
    speed = 0.0
    mass_interior = 0.0
    psi2 = 0.0
    mass = 0.0
    for i in range(ny):
        mass += row_stats[i, ROW_PSI]
        if 0 < i < ny - 1:
            speed += row_stats[i, ROW_SPEED]
            mass_interior += row_stats[i, ROW_PSI]
            psi2 += row_stats[i, ROW_PSI2]
        if accumulate:
            prof[PROF_V, i] += row_stats[i, ROW_V]
            prof[PROF_SPEED, i] += row_stats[i, ROW_SPEED]
            prof[PROF_PSI, i] += row_stats[i, ROW_PSI]
            prof[PROF_FLUX, i] += row_stats[i, ROW_FLUX]
            prof[PROF_FORCE, i] += row_stats[i, ROW_FORCE]
    n = (ny - 2) * nx
    mean = mass_interior / n
    series[SERIES_SPEED, s] = speed / n
    series[SERIES_PSI_SPREAD, s] = np.sqrt(max(psi2 / n - mean * mean, 0.0))
    series[SERIES_MASS, s] = mass


@njit(**JIT_OPTIONS)
def advance(
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, noise, bits, work,
    row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit, stuck,
):  # fmt: skip
    """Advance the lattice by ``n_steps`` steps, serially. See the module docstring.

    ``force`` holds F(step0) on entry and the latest forces on return; ``spare`` is a buffer of
    the same shape whose glued rows hold the wall forces. ``moved``, ``bond_x``, ``bond_y``
    (ny, nx), ``noise``, ``bits`` (rows, NDRAW * nx), ``work`` (rows, 4 nx) and ``row_stats``
    are scratch; only row 0 of ``noise``, ``bits`` and ``work`` is used here. ``prof``
    accumulates row sums when ``accumulate``; ``series[:, s]`` receives per-step means.
    ``stuck`` (N_STUCK, nx) uint8 marks the cells still held by static friction (read and
    written with static_slip = "permanent"). Returns the number of steps done and whether the
    forces blew up (any |F| > ``force_limit`` or not finite), which ends the call early.
    """
    ny, nx = psi.shape
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    cur = force
    nxt = spare
    done = 0
    diverged = False
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in range(1, ny - 1):
                _bond_row(i, psi, coef[EPS], coef[KAPPA], bond_x, bond_y)
            _bond_row(ny - 1, psi, coef[EPS], coef[KAPPA], bond_x, bond_y)
        bad = 0
        for i in range(1, ny - 1):
            fill_row_noise(row_key(key, step, i), bits[0], noise[0])
            bad += _force_row(
                i, cur, nxt, bond_x, bond_y, noise[0], coef, flags, force_limit, stuck
            )
            _rate_row(i, nxt, psi, rate, flux, noise[0], work[0], bits[0], row_stats, coef, flags)
        for i in range(1, ny - 1):
            _limiter_row(i, psi, flux, limiter)
        for i in range(1, ny - 1):
            _psi_row(i, psi, rate, flux, limiter, moved, row_stats)
        _wall_row_stats(0, cur, psi, rate, row_stats)
        _wall_row_stats(ny - 1, cur, psi, rate, row_stats)
        _record(s, row_stats, accumulate, prof, series, nx)
        cur, nxt = nxt, cur
        done = s + 1
        if bad:
            diverged = True
            break
    if done % 2 == 1:
        force[:] = cur
    return done, diverged


@njit(**PARALLEL_JIT_OPTIONS)
def advance_parallel(
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, noise, bits, work,
    row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit, stuck,
):  # fmt: skip
    """:func:`advance` with each pass split over rows on Numba's threads.

    The noise is a function of (seed, step, row, cell), every row writes only its own cells and
    scratch row, and the row sums are reduced in a fixed order, so the result is bit-identical
    to ``advance``. ``noise``, ``bits`` and ``work`` need one row per Numba thread (the
    scratch is private to the thread that works on a lattice row; its content is a function
    of that row alone).
    """
    ny, nx = psi.shape
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    cur = force
    nxt = spare
    done = 0
    diverged = False
    row_bad = np.zeros(ny, dtype=np.int64)
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in prange(1, ny):
                _bond_row(i, psi, coef[EPS], coef[KAPPA], bond_x, bond_y)
        for i in prange(1, ny - 1):
            t = get_thread_id()
            fill_row_noise(row_key(key, step, i), bits[t], noise[t])
            row_bad[i] = _force_row(i, cur, nxt, bond_x, bond_y, noise[t], coef, flags,
                                    force_limit, stuck)  # fmt: skip
            _rate_row(i, nxt, psi, rate, flux, noise[t], work[t], bits[t], row_stats, coef, flags)
        for i in prange(1, ny - 1):
            _limiter_row(i, psi, flux, limiter)
        for i in prange(1, ny - 1):
            _psi_row(i, psi, rate, flux, limiter, moved, row_stats)
        _wall_row_stats(0, cur, psi, rate, row_stats)
        _wall_row_stats(ny - 1, cur, psi, rate, row_stats)
        _record(s, row_stats, accumulate, prof, series, nx)
        cur, nxt = nxt, cur
        done = s + 1
        if row_bad.any():
            diverged = True
            break
    if done % 2 == 1:
        force[:] = cur
    return done, diverged

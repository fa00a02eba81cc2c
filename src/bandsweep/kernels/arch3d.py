"""The arch model's time step on the cubic lattice (docs/model.md, "The cubic lattice").

The square lattice's step (``bandsweep.kernels.arch``, whose docstring states the four stages)
generalised to cells (i, k, j), with the second wall direction z along k (periodic, like j):

- ``force[c, i, k, j]``: twelve face components, the square lattice's four first (``XP, XM`` x on
  the top and bottom faces, ``YP, YM`` y on the right and left faces), then x and y on the
  front (+z) and back faces (``XF, XB, YF, YB``) and z on the top, bottom, right and left faces
  (``ZU, ZD, ZR, ZL``). Each is updated by the generalized equation of eqs 2-5 / 7-10 with its
  along-line neighbours along its own direction, the opposite face of the same cell and the
  touching face of the neighbour (table in docs/model.md).
- ``psi[i, k, j]``, rates and fluxes ``[d, i, k, j]`` for d = x, y, z.

``planar`` switches the eight extra components and the z transport off: every plane k is then
a square lattice, computed with the square lattice's arithmetic in the same order (the extra
terms are added after the square ones, and adding the zeros they are when off is exact), so a
planar lattice one cell thick reproduces ``arch.advance`` bit for bit.

Parallel work is split over rows i (each owns all its (i, k) lines and its row sums), so the
row-parallel kernel is bit-identical to the serial one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, njit, prange

from bandsweep._config import JIT_OPTIONS, PARALLEL_JIT_OPTIONS
from bandsweep.kernels.arch import (
    A_LINE,
    A_OPP,
    A_SELF,
    A_TOUCH,
    C1,
    C2,
    EPS,
    F0,
    KF,
    N_PROF,
    N_ROW_STATS,
    PENALTY_GRADIENT,
    ROW_FLUX,
    ROW_FORCE,
    ROW_PSI,
    ROW_PSI2,
    ROW_SPEED,
    ROW_V,
    SIGMA,
    SIGMA_PSI,
    STATIC_BOTTOM,
    STATIC_TOP,
    TRANSPORT_THRESHOLD,
    XM,
    XP,
    YM,
    YP,
    K,
    _edge,
    _positive,
    _record,
    bond_penalty,
    transport_argument,
)
from bandsweep.kernels.mathfn import log_ge1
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
    fill_row_noise,
    row_key,
)

XF, XB, YF, YB, ZU, ZD, ZR, ZL = range(4, 12)
N_COMPONENTS = 12
COMPONENT_NAMES = ("xp", "xm", "yp", "ym", "xf", "xb", "yf", "yb", "zu", "zd", "zr", "zl")
#: Scratch per thread: noise draws and their bits (NDRAW_CUBIC nx), logarithm work (6 nx).
WORK_PER_NX = 6
#: The cubic lattice adds one row sum and one profile to the square lattice's: the z velocity
#: (nothing drives it; its mean measures a sideways drift, docs/model.md).
ROW_VZ = N_ROW_STATS
N_ROW_STATS_CUBIC = N_ROW_STATS + 1
PROF_VZ = N_PROF
N_PROF_CUBIC = N_PROF + 1


@njit(**JIT_OPTIONS)
def _bond_line(i, k, kp, psi, eps, bond_x, bond_y, bond_z, with_z):
    """Penalty factors of the bonds of line (i, k): to the right neighbour (j+1), to the one
    above (i-1) and to the front one (k+1); see ``arch._bond_row``."""
    nx = psi.shape[2]
    for j in range(nx - 1):
        bond_x[i, k, j] = bond_penalty(psi[i, k, j + 1] - psi[i, k, j], eps)
    bond_x[i, k, nx - 1] = bond_penalty(psi[i, k, 0] - psi[i, k, nx - 1], eps)
    for j in range(nx):
        bond_y[i, k, j] = bond_penalty(psi[i - 1, k, j] - psi[i, k, j], eps)
    if with_z:
        for j in range(nx):
            bond_z[i, k, j] = bond_penalty(psi[i, kp, j] - psi[i, k, j], eps)


@njit(inline="always", **JIT_OPTIONS)
def _blown(a, b, c, d, limit):
    total = a + b + c + d
    return np.int64(
        (abs(a) > limit)
        | (abs(b) > limit)
        | (abs(c) > limit)
        | (abs(d) > limit)
        | (total != total)
    )


@njit(inline="always", **JIT_OPTIONS)
def _square_faces(i, k, j, jm, jp, force, new, bond_x, bond_y, noise, weights, c2, side, limit):
    """XP, XM, YP, YM of cell (i, k, j): ``arch._cell_forces`` in plane k, term for term."""
    nx = force.shape[3]
    xp = force[XP, i, k, j]
    xm = force[XM, i, k, j]
    yp = force[YP, i, k, j]
    ym = force[YM, i, k, j]
    pen_x = c2 * ((-bond_x[i, k, jm]) + side * bond_x[i, k, j])
    pen_y = c2 * ((-bond_y[i + 1, k, j]) + side * bond_y[i, k, j])
    line_xp = force[XP, i, k, jm] + force[XP, i, k, jp]
    line_xm = force[XM, i, k, jm] + force[XM, i, k, jp]
    line_yp = force[YP, i - 1, k, j] + force[YP, i + 1, k, j]
    line_ym = force[YM, i - 1, k, j] + force[YM, i + 1, k, j]
    new_xp = _edge(
        line_xp, xm, force[XM, i - 1, k, j], xp, pen_x, noise[TERM_XP * nx + j], weights
    )
    new_xm = _edge(
        line_xm, xp, force[XP, i + 1, k, j], xm, pen_x, noise[TERM_XM * nx + j], weights
    )
    new_yp = _edge(line_yp, ym, force[YM, i, k, jp], yp, pen_y, noise[TERM_YP * nx + j], weights)
    new_ym = _edge(line_ym, yp, force[YP, i, k, jm], ym, pen_y, noise[TERM_YM * nx + j], weights)
    new[XP, i, k, j] = new_xp
    new[XM, i, k, j] = new_xm
    new[YP, i, k, j] = new_yp
    new[YM, i, k, j] = new_ym
    return _blown(new_xp, new_xm, new_yp, new_ym, limit)


@njit(inline="always", **JIT_OPTIONS)
def _front_back_faces(
    i, k, j, jm, jp, km, kp, force, new, bond_x, bond_y, noise, weights, c2, side, limit
):  # fmt: skip
    """x and y on the front and back faces of cell (i, k, j) (docs/model.md table).

    They touch the back face of the cell in front (k+1) and the front face of the one behind
    (k-1). y runs along i. x would run along j only, but then neither its line nor its
    touching face would leave the row: its row mean would be neutral and random-walk
    (docs/model.md). Its line average is taken over both directions of the face's plane, x and
    y, so that the walls (x force 0 on these faces) hold it.
    """
    nx = force.shape[3]
    pen_x = c2 * ((-bond_x[i, k, jm]) + side * bond_x[i, k, j])
    pen_y = c2 * ((-bond_y[i + 1, k, j]) + side * bond_y[i, k, j])
    xf = force[XF, i, k, j]
    xb = force[XB, i, k, j]
    yf = force[YF, i, k, j]
    yb = force[YB, i, k, j]
    line = 0.5 * (
        (force[XF, i, k, jm] + force[XF, i, k, jp])
        + (force[XF, i - 1, k, j] + force[XF, i + 1, k, j])
    )
    new_xf = _edge(line, xb, force[XB, i, kp, j], xf, pen_x, noise[TERM_XF * nx + j], weights)
    line = 0.5 * (
        (force[XB, i, k, jm] + force[XB, i, k, jp])
        + (force[XB, i - 1, k, j] + force[XB, i + 1, k, j])
    )
    new_xb = _edge(line, xf, force[XF, i, km, j], xb, pen_x, noise[TERM_XB * nx + j], weights)
    line = force[YF, i - 1, k, j] + force[YF, i + 1, k, j]
    new_yf = _edge(line, yb, force[YB, i, kp, j], yf, pen_y, noise[TERM_YF * nx + j], weights)
    line = force[YB, i - 1, k, j] + force[YB, i + 1, k, j]
    new_yb = _edge(line, yf, force[YF, i, km, j], yb, pen_y, noise[TERM_YB * nx + j], weights)
    new[XF, i, k, j] = new_xf
    new[XB, i, k, j] = new_xb
    new[YF, i, k, j] = new_yf
    new[YB, i, k, j] = new_yb
    return _blown(new_xf, new_xb, new_yf, new_yb, limit)


@njit(inline="always", **JIT_OPTIONS)
def _z_faces(i, k, j, jm, jp, km, kp, force, new, bond_z, noise, weights, c2, side, limit):
    """z on the top, bottom, right and left faces of cell (i, k, j) (docs/model.md table).

    On the top and bottom faces its line runs along z (k) and it touches the rows above and
    below. On the right and left faces it touches along x: like x on the front faces, its
    line average spans the face's plane, z and y, so that the walls hold its row mean.
    """
    nx = force.shape[3]
    pen_z = c2 * ((-bond_z[i, km, j]) + side * bond_z[i, k, j])
    zu = force[ZU, i, k, j]
    zd = force[ZD, i, k, j]
    zr = force[ZR, i, k, j]
    zl = force[ZL, i, k, j]
    line = force[ZU, i, km, j] + force[ZU, i, kp, j]
    new_zu = _edge(line, zd, force[ZD, i - 1, k, j], zu, pen_z, noise[TERM_ZU * nx + j], weights)
    line = force[ZD, i, km, j] + force[ZD, i, kp, j]
    new_zd = _edge(line, zu, force[ZU, i + 1, k, j], zd, pen_z, noise[TERM_ZD * nx + j], weights)
    line = 0.5 * (
        (force[ZR, i, km, j] + force[ZR, i, kp, j])
        + (force[ZR, i - 1, k, j] + force[ZR, i + 1, k, j])
    )
    new_zr = _edge(line, zl, force[ZL, i, k, jp], zr, pen_z, noise[TERM_ZR * nx + j], weights)
    line = 0.5 * (
        (force[ZL, i, km, j] + force[ZL, i, kp, j])
        + (force[ZL, i - 1, k, j] + force[ZL, i + 1, k, j])
    )
    new_zl = _edge(line, zr, force[ZR, i, k, jm], zl, pen_z, noise[TERM_ZL * nx + j], weights)
    new[ZU, i, k, j] = new_zu
    new[ZD, i, k, j] = new_zd
    new[ZR, i, k, j] = new_zr
    new[ZL, i, k, j] = new_zl
    return _blown(new_zu, new_zd, new_zr, new_zl, limit)


@njit(**JIT_OPTIONS)
def _force_line(i, k, km, kp, force, new, bond_x, bond_y, bond_z, noise, coef, flags, limit,
                planar):  # fmt: skip
    """Steps 1-2 for line (i, k): new face forces and static friction; returns the number of
    blown-up cells. Periodic ends apart, so that the inner loops vectorise."""
    ny, nx = force.shape[1], force.shape[3]
    weights = (coef[A_LINE], coef[A_OPP], coef[A_TOUCH], coef[A_SELF], coef[C1], coef[SIGMA])
    c2 = coef[C2]
    side = -1.0 if flags[PENALTY_GRADIENT] != 0 else 1.0
    w = weights
    bad = _square_faces(i, k, 0, nx - 1, 1, force, new, bond_x, bond_y, noise, w, c2, side, limit)
    for j in range(1, nx - 1):
        bad += _square_faces(
            i, k, j, j - 1, j + 1, force, new, bond_x, bond_y, noise, w, c2, side, limit
        )
    bad += _square_faces(
        i, k, nx - 1, nx - 2, 0, force, new, bond_x, bond_y, noise, w, c2, side, limit
    )
    if not planar:
        # two loops of four components each: one of eight spills registers and vectorises worse
        f, bx, by, bz = force, bond_x, bond_y, bond_z
        bad += _front_back_faces(i, k, 0, nx - 1, 1, km, kp, f, new, bx, by, noise, w, c2, side,
                                 limit)  # fmt: skip
        for j in range(1, nx - 1):
            bad += _front_back_faces(
                i, k, j, j - 1, j + 1, km, kp, f, new, bx, by, noise, w, c2, side, limit
            )
        bad += _front_back_faces(
            i, k, nx - 1, nx - 2, 0, km, kp, f, new, bx, by, noise, w, c2, side, limit
        )
        bad += _z_faces(i, k, 0, nx - 1, 1, km, kp, f, new, bz, noise, w, c2, side, limit)
        for j in range(1, nx - 1):
            bad += _z_faces(i, k, j, j - 1, j + 1, km, kp, f, new, bz, noise, w, c2, side, limit)
        bad += _z_faces(i, k, nx - 1, nx - 2, 0, km, kp, f, new, bz, noise, w, c2, side, limit)
    f0 = coef[F0]
    if flags[STATIC_BOTTOM] != 0 and i == ny - 2:
        for j in range(nx):
            if abs(new[XP, i, k, j]) < f0:
                new[XM, i, k, j] = new[XP, i, k, j]
    if flags[STATIC_TOP] != 0 and i == 1:
        for j in range(nx):
            if abs(new[XM, i, k, j]) < f0:
                new[XP, i, k, j] = new[XM, i, k, j]
    return bad


@njit(inline="always", **JIT_OPTIONS)
def _out_limited(p, vx, qy, qz):
    """Out-limiter: scale a cell's fluxes so that it gives at most the mass ``p`` it holds."""
    out = abs(vx) + abs(qy) + abs(qz)
    return p / out if out > p else 1.0


@njit(**JIT_OPTIONS)
def _rate_line(i, k, new, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar):
    """Steps 3-4a for line (i, k): rates sign(F_R) K ln(y) for x, y (and z), out-limited
    fluxes, and the line's sum of F_Rx added to its row's (``arch._rate_row``)."""
    ny, nx = psi.shape[0], psi.shape[2]
    k_scale, k_f, sigma_psi = coef[K], coef[KF], coef[SIGMA_PSI]
    threshold = flags[TRANSPORT_THRESHOLD] != 0
    n_dir = 2 if planar else 3
    arg = work[: n_dir * nx]
    log_arg = work[3 * nx : (3 + n_dir) * nx]
    for j in range(nx):
        fx = new[XP, i, k, j] + new[XM, i, k, j]
        fy = new[YP, i, k, j] + new[YM, i, k, j]
        rate[0, i, k, j] = fx
        rate[1, i, k, j] = fy
    if not planar:
        for j in range(nx):
            # the extra faces are added after the square lattice's pair (see module docstring)
            rate[0, i, k, j] += new[XF, i, k, j] + new[XB, i, k, j]
            rate[1, i, k, j] += new[YF, i, k, j] + new[YB, i, k, j]
            fz = (new[ZU, i, k, j] + new[ZD, i, k, j]) + (new[ZR, i, k, j] + new[ZL, i, k, j])
            rate[2, i, k, j] = fz
            arg[2 * nx + j] = transport_argument(fz, k_f, threshold)
    for j in range(nx):
        arg[j] = transport_argument(rate[0, i, k, j], k_f, threshold)
        arg[nx + j] = transport_argument(rate[1, i, k, j], k_f, threshold)
    log_ge1(arg, bits[: n_dir * nx], log_arg)
    s_force = 0.0
    for j in range(nx):
        s_force += rate[0, i, k, j]
    row_stats[i, ROW_FORCE] = s_force if k == 0 else row_stats[i, ROW_FORCE] + s_force
    up_blocked = i == 1
    down_blocked = i == ny - 2
    if not planar:
        for j in range(nx):
            vz = math.copysign(k_scale * log_arg[2 * nx + j], rate[2, i, k, j])
            rate[2, i, k, j] = vz + sigma_psi * noise[TERM_PSI_Z * nx + j]
    for j in range(nx):
        vx = math.copysign(k_scale * log_arg[j], rate[0, i, k, j])
        vx += sigma_psi * noise[TERM_PSI_X * nx + j]
        vy = math.copysign(k_scale * log_arg[nx + j], rate[1, i, k, j])
        vy += sigma_psi * noise[TERM_PSI_Y * nx + j]
        rate[0, i, k, j] = vx
        rate[1, i, k, j] = vy
        qy = 0.0 if (up_blocked and vy > 0.0) or (down_blocked and vy < 0.0) else vy
        # planar: rate[2] stays 0, and the z flux with it (adding 0 to |vx| + |qy| is exact)
        vz = rate[2, i, k, j]
        scale = _out_limited(psi[i, k, j], vx, qy, vz)
        flux[0, i, k, j] = vx * scale
        flux[1, i, k, j] = qy * scale
        flux[2, i, k, j] = vz * scale


@njit(inline="always", **JIT_OPTIONS)
def _inflow(i, k, j, jm, jp, km, kp, flux):
    """Out-limited mass flowing into cell (i, k, j) from its six neighbours."""
    return (
        _positive(flux[0, i, k, jm])  # left neighbour moving +x
        + _positive(-flux[0, i, k, jp])  # right neighbour moving -x
        + _positive(-flux[1, i - 1, k, j])  # cell above moving down
        + _positive(flux[1, i + 1, k, j])  # cell below moving up
        + _positive(flux[2, i, km, j])  # cell behind moving +z
        + _positive(-flux[2, i, kp, j])  # cell in front moving -z
    )


@njit(inline="always", **JIT_OPTIONS)
def _limit_cell(i, k, j, jm, jp, km, kp, psi, flux, limiter):
    inflow = _inflow(i, k, j, jm, jp, km, kp, flux)
    room = 1.0 - psi[i, k, j]
    limiter[i, k, j] = room / inflow if inflow > room else 1.0


@njit(**JIT_OPTIONS)
def _limiter_line(i, k, km, kp, psi, flux, limiter):
    """Step 4b, the in-limiter: a cell receives at most the room it has left."""
    nx = psi.shape[2]
    _limit_cell(i, k, 0, nx - 1, 1, km, kp, psi, flux, limiter)
    for j in range(1, nx - 1):
        _limit_cell(i, k, j, j - 1, j + 1, km, kp, psi, flux, limiter)
    _limit_cell(i, k, nx - 1, nx - 2, 0, km, kp, psi, flux, limiter)


@njit(inline="always", **JIT_OPTIONS)
def _move_cell(i, k, j, jm, jp, km, kp, psi, flux, limiter, moved):
    qx = flux[0, i, k, j]
    qy = flux[1, i, k, j]
    qz = flux[2, i, k, j]
    # load both neighbours and select, rather than branch on the (random) flux sign: a
    # conditional load keeps LLVM from vectorising the loop
    lim_right, lim_left = limiter[i, k, jp], limiter[i, k, jm]
    lim_up, lim_down = limiter[i - 1, k, j], limiter[i + 1, k, j]
    lim_front, lim_back = limiter[i, kp, j], limiter[i, km, j]
    out_x = abs(qx) * (lim_right if qx > 0.0 else lim_left)
    out_y = abs(qy) * (lim_up if qy > 0.0 else lim_down)
    out_z = abs(qz) * (lim_front if qz > 0.0 else lim_back)
    gain = _inflow(i, k, j, jm, jp, km, kp, flux) * limiter[i, k, j]
    p = psi[i, k, j] - out_x - out_y - out_z + gain
    p = _positive(p)
    psi[i, k, j] = p if p < 1.0 else 1.0
    moved[i, k, j] = math.copysign(out_x, qx)


@njit(**JIT_OPTIONS)
def _move_line(i, k, km, kp, psi, flux, limiter, moved):
    # its own function, so that LLVM sees one flat loop over j (it then vectorises it)
    nx = psi.shape[2]
    _move_cell(i, k, 0, nx - 1, 1, km, kp, psi, flux, limiter, moved)
    for j in range(1, nx - 1):
        _move_cell(i, k, j, j - 1, j + 1, km, kp, psi, flux, limiter, moved)
    _move_cell(i, k, nx - 1, nx - 2, 0, km, kp, psi, flux, limiter, moved)


@njit(**JIT_OPTIONS)
def _psi_row(i, psi, rate, flux, limiter, moved, row_stats):
    """Step 4c for row i (every line k): apply the limited fluxes and sum the row."""
    nz, nx = psi.shape[1], psi.shape[2]
    for k in range(nz):
        km = k - 1 if k > 0 else nz - 1
        kp = k + 1 if k < nz - 1 else 0
        _move_line(i, k, km, kp, psi, flux, limiter, moved)
    for k in range(nz):
        s_v = 0.0
        s_speed = 0.0
        s_psi = 0.0
        s_psi2 = 0.0
        s_flux = 0.0
        s_vz = 0.0
        for j in range(nx):
            v = rate[0, i, k, j]
            p = psi[i, k, j]
            s_v += v
            s_speed += abs(v)
            s_psi += p
            s_psi2 += p * p
            s_flux += moved[i, k, j]
            s_vz += rate[2, i, k, j]
        _add_line_sums(row_stats, i, k, s_v, s_speed, s_psi, s_psi2, s_flux)
        row_stats[i, ROW_VZ] = s_vz if k == 0 else row_stats[i, ROW_VZ] + s_vz


@njit(inline="always", **JIT_OPTIONS)
def _add_line_sums(row_stats, i, k, s_v, s_speed, s_psi, s_psi2, s_flux):
    # a row's sums are its lines' sums added in k order (line 0 alone is the square lattice's)
    if k == 0:
        row_stats[i, ROW_V] = s_v
        row_stats[i, ROW_SPEED] = s_speed
        row_stats[i, ROW_PSI] = s_psi
        row_stats[i, ROW_PSI2] = s_psi2
        row_stats[i, ROW_FLUX] = s_flux
    else:
        row_stats[i, ROW_V] += s_v
        row_stats[i, ROW_SPEED] += s_speed
        row_stats[i, ROW_PSI] += s_psi
        row_stats[i, ROW_PSI2] += s_psi2
        row_stats[i, ROW_FLUX] += s_flux


@njit(**JIT_OPTIONS)
def _wall_row_stats(i, force, psi, rate, row_stats):
    nz, nx = psi.shape[1], psi.shape[2]
    for k in range(nz):
        s_force = 0.0
        for j in range(nx):
            s_force += force[XP, i, k, j] + force[XM, i, k, j]
        row_stats[i, ROW_FORCE] = s_force if k == 0 else row_stats[i, ROW_FORCE] + s_force
        s_v = 0.0
        s_speed = 0.0
        s_psi = 0.0
        s_psi2 = 0.0
        for j in range(nx):
            v = rate[0, i, k, j]
            s_v += v
            s_speed += abs(v)
            s_psi += psi[i, k, j]
            s_psi2 += psi[i, k, j] * psi[i, k, j]
        # a glued row moves rigidly with its wall: its realised flux is its velocity
        _add_line_sums(row_stats, i, k, s_v, s_speed, s_psi, s_psi2, s_v)
    row_stats[i, ROW_VZ] = 0.0


@njit(**JIT_OPTIONS)
def _record_z(row_stats, accumulate, prof):
    if accumulate:
        for i in range(row_stats.shape[0]):
            prof[PROF_VZ, i] += row_stats[i, ROW_VZ]


@njit(**JIT_OPTIONS)
def _row_forces_and_rates(i, step, key, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z,
                          noise, bits, work, row_stats, coef, flags, limit, planar):  # fmt: skip
    """Steps 1-4a for every line of row i; returns the number of blown-up cells."""
    ny, nz, nx = psi.shape
    n_draw = (NDRAW if planar else NDRAW_CUBIC) * nx
    bad = 0
    for k in range(nz):
        km = k - 1 if k > 0 else nz - 1
        kp = k + 1 if k < nz - 1 else 0
        fill_row_noise(row_key(key, step, i + ny * k), bits[:n_draw], noise[:n_draw])
        bad += _force_line(i, k, km, kp, cur, nxt, bond_x, bond_y, bond_z, noise, coef, flags,
                           limit, planar)  # fmt: skip
        _rate_line(i, k, nxt, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar)
    return bad


@njit(**JIT_OPTIONS)
def _bond_row(i, psi, eps, bond_x, bond_y, bond_z, with_z):
    nz = psi.shape[1]
    for k in range(nz):
        kp = k + 1 if k < nz - 1 else 0
        _bond_line(i, k, kp, psi, eps, bond_x, bond_y, bond_z, with_z)


@njit(**JIT_OPTIONS)
def _limiter_row(i, psi, flux, limiter):
    nz = psi.shape[1]
    for k in range(nz):
        km = k - 1 if k > 0 else nz - 1
        kp = k + 1 if k < nz - 1 else 0
        _limiter_line(i, k, km, kp, psi, flux, limiter)


@njit(**JIT_OPTIONS)
def advance(
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, bond_z, noise, bits, work,
    row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit, planar,
):  # fmt: skip
    """Advance the cubic lattice by ``n_steps`` steps, serially (``arch.advance`` in 3D).

    Shapes: ``force``/``spare`` (12, ny, nz, nx), ``psi``, ``limiter``, ``moved``, ``bond_*``
    (ny, nz, nx), ``rate``/``flux`` (3, ny, nz, nx), ``noise``/``bits`` (rows, NDRAW_CUBIC nx),
    ``work`` (rows, 6 nx), ``row_stats`` (ny, N_ROW_STATS_CUBIC), ``prof`` (N_PROF_CUBIC, ny).
    Returns (steps done, diverged).
    """
    ny, nz, nx = psi.shape
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    with_z = not planar
    cur = force
    nxt = spare
    done = 0
    diverged = False
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in range(1, ny):
                _bond_row(i, psi, coef[EPS], bond_x, bond_y, bond_z, with_z)
        bad = 0
        for i in range(1, ny - 1):
            bad += _row_forces_and_rates(
                i, step, key, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z, noise[0],
                bits[0], work[0], row_stats, coef, flags, force_limit, planar,
            )  # fmt: skip
        for i in range(1, ny - 1):
            _limiter_row(i, psi, flux, limiter)
        for i in range(1, ny - 1):
            _psi_row(i, psi, rate, flux, limiter, moved, row_stats)
        _wall_row_stats(0, cur, psi, rate, row_stats)
        _wall_row_stats(ny - 1, cur, psi, rate, row_stats)
        _record(s, row_stats, accumulate, prof, series, nx * nz)
        _record_z(row_stats, accumulate, prof)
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
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, bond_z, noise, bits, work,
    row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit, planar,
):  # fmt: skip
    """:func:`advance` with each pass split over rows i on Numba's threads; bit-identical to
    it (each row writes only its own cells, sums and the scratch row of its thread)."""
    ny, nz, nx = psi.shape
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    with_z = not planar
    cur = force
    nxt = spare
    done = 0
    diverged = False
    row_bad = np.zeros(ny, dtype=np.int64)
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in prange(1, ny):
                _bond_row(i, psi, coef[EPS], bond_x, bond_y, bond_z, with_z)
        for i in prange(1, ny - 1):
            t = get_thread_id()
            row_bad[i] = _row_forces_and_rates(
                i, step, key, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z, noise[t],
                bits[t], work[t], row_stats, coef, flags, force_limit, planar,
            )  # fmt: skip
        for i in prange(1, ny - 1):
            _limiter_row(i, psi, flux, limiter)
        for i in prange(1, ny - 1):
            _psi_row(i, psi, rate, flux, limiter, moved, row_stats)
        _wall_row_stats(0, cur, psi, rate, row_stats)
        _wall_row_stats(ny - 1, cur, psi, rate, row_stats)
        _record(s, row_stats, accumulate, prof, series, nx * nz)
        _record_z(row_stats, accumulate, prof)
        cur, nxt = nxt, cur
        done = s + 1
        if row_bad.any():
            diverged = True
            break
    if done % 2 == 1:
        force[:] = cur
    return done, diverged

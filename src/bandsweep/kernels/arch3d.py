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

**Layout of the loops.** The kernels see each row i as one flat line of ``N = nz nx`` cells,
``m = k nx + j``, whose neighbours along j are m -+ 1 and along k are m -+ nx. A row is swept
in *segments* with constant neighbour offsets: the lines k = 1 .. nz-2 as one long segment
(offsets -1, +1, -nx, +nx), the first and last lines (whose k neighbours wrap around) as two
more, and the two end cells of every line (whose j neighbours wrap around) one by one. The
long segment also computes the line ends, with the wrong neighbours, and the end cells then
overwrite them: every stage writes other arrays than it reads, so the order does not matter.
Long loops matter: with lines of 32 cells the vector loops' prologues, remainders and the
scalar end cells cost a fifth of the time.

Parallel work is split over rows i (each owns its cells and its row sums), so the row-parallel
kernel is bit-identical to the serial one.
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
    KAPPA,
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
    STATIC_HOLD,
    STATIC_TOP,
    STUCK_X_BOTTOM,
    STUCK_X_TOP,
    STUCK_Z_BOTTOM,
    STUCK_Z_TOP,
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
    static_friction,
    transport_argument,
)
from bandsweep.kernels.arch import _wall_row_stats as arch_wall_row_stats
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
#: Scratch per thread, per cell of a row (nz nx): logarithm work (3 arguments, 3 results).
WORK_PER_CELL = 6
#: The cubic lattice adds one row sum and one profile to the square lattice's: the z velocity
#: (nothing drives it; its mean measures a sideways drift, docs/model.md).
ROW_VZ = N_ROW_STATS
N_ROW_STATS_CUBIC = N_ROW_STATS + 1
PROF_VZ = N_PROF
N_PROF_CUBIC = N_PROF + 1


@njit(inline="always", **JIT_OPTIONS)
def _k_offsets(k, nz, nx):
    """Offsets of the cells in front (k+1) and behind (k-1) in a flat row, periodic in k."""
    km = k - 1 if k > 0 else nz - 1
    kp = k + 1 if k < nz - 1 else 0
    return (km - k) * nx, (kp - k) * nx


# -- stage 0: penalty bonds -----------------------------------------------------------------------
@njit(**JIT_OPTIONS)
def _bond_row(i, psi, eps, kappa, bond_x, bond_y, bond_z, with_z, nx):
    """Penalty factors of the bonds of row i: to the right neighbour (j+1), to the one above
    (i-1) and to the front one (k+1); see ``arch._bond_row``."""
    n = psi.shape[1]
    for m in range(n - 1):
        bond_x[i, m] = bond_penalty(psi[i, m + 1] - psi[i, m], eps, kappa)
    for m in range(nx - 1, n, nx):  # the last cell of each line: its right neighbour wraps
        bond_x[i, m] = bond_penalty(psi[i, m - nx + 1] - psi[i, m], eps, kappa)
    for m in range(n):
        bond_y[i, m] = bond_penalty(psi[i - 1, m] - psi[i, m], eps, kappa)
    if with_z:
        for m in range(n - nx):
            bond_z[i, m] = bond_penalty(psi[i, m + nx] - psi[i, m], eps, kappa)
        for m in range(n - nx, n):
            bond_z[i, m] = bond_penalty(psi[i, m - n + nx] - psi[i, m], eps, kappa)


# -- stages 1-2: forces ---------------------------------------------------------------------------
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
def _square_faces(i, m, mjm, mjp, n, f, nf, bond_x, bond_y, noise, weights, c2, side, limit):
    """XP, XM, YP, YM of cell m of row i: ``arch._cell_forces`` term for term."""
    xp = f[XP, i, m]
    xm = f[XM, i, m]
    yp = f[YP, i, m]
    ym = f[YM, i, m]
    pen_x = c2 * ((-bond_x[i, mjm]) + side * bond_x[i, m])
    pen_y = c2 * ((-bond_y[i + 1, m]) + side * bond_y[i, m])
    line_xp = f[XP, i, mjm] + f[XP, i, mjp]
    line_xm = f[XM, i, mjm] + f[XM, i, mjp]
    line_yp = f[YP, i - 1, m] + f[YP, i + 1, m]
    line_ym = f[YM, i - 1, m] + f[YM, i + 1, m]
    new_xp = _edge(
        line_xp, xm, f[XM, i - 1, m], xp, pen_x, noise[np.uint64(TERM_XP * n) + m], weights
    )
    new_xm = _edge(
        line_xm, xp, f[XP, i + 1, m], xm, pen_x, noise[np.uint64(TERM_XM * n) + m], weights
    )
    new_yp = _edge(
        line_yp, ym, f[YM, i, mjp], yp, pen_y, noise[np.uint64(TERM_YP * n) + m], weights
    )
    new_ym = _edge(
        line_ym, yp, f[YP, i, mjm], ym, pen_y, noise[np.uint64(TERM_YM * n) + m], weights
    )
    nf[XP, i, m] = new_xp
    nf[XM, i, m] = new_xm
    nf[YP, i, m] = new_yp
    nf[YM, i, m] = new_ym
    return _blown(new_xp, new_xm, new_yp, new_ym, limit)


@njit(inline="always", **JIT_OPTIONS)
def _front_back_faces(
    i, m, mjm, mjp, mkm, mkp, n, f, nf, bond_x, bond_y, noise, weights, c2, side, limit
):  # fmt: skip
    """x and y on the front and back faces of cell m of row i (docs/model.md table).

    They touch the back face of the cell in front (k+1) and the front face of the one behind
    (k-1). y runs along i. x would run along j only, but then neither its line nor its
    touching face would leave the row: its row mean would be neutral and random-walk
    (docs/model.md). Its line average is taken over both directions of the face's plane, x and
    y, so that the walls (x force 0 on these faces) hold it.
    """
    pen_x = c2 * ((-bond_x[i, mjm]) + side * bond_x[i, m])
    pen_y = c2 * ((-bond_y[i + 1, m]) + side * bond_y[i, m])
    xf = f[XF, i, m]
    xb = f[XB, i, m]
    yf = f[YF, i, m]
    yb = f[YB, i, m]
    line = 0.5 * ((f[XF, i, mjm] + f[XF, i, mjp]) + (f[XF, i - 1, m] + f[XF, i + 1, m]))
    new_xf = _edge(line, xb, f[XB, i, mkp], xf, pen_x, noise[np.uint64(TERM_XF * n) + m], weights)
    line = 0.5 * ((f[XB, i, mjm] + f[XB, i, mjp]) + (f[XB, i - 1, m] + f[XB, i + 1, m]))
    new_xb = _edge(line, xf, f[XF, i, mkm], xb, pen_x, noise[np.uint64(TERM_XB * n) + m], weights)
    line = f[YF, i - 1, m] + f[YF, i + 1, m]
    new_yf = _edge(line, yb, f[YB, i, mkp], yf, pen_y, noise[np.uint64(TERM_YF * n) + m], weights)
    line = f[YB, i - 1, m] + f[YB, i + 1, m]
    new_yb = _edge(line, yf, f[YF, i, mkm], yb, pen_y, noise[np.uint64(TERM_YB * n) + m], weights)
    nf[XF, i, m] = new_xf
    nf[XB, i, m] = new_xb
    nf[YF, i, m] = new_yf
    nf[YB, i, m] = new_yb
    return _blown(new_xf, new_xb, new_yf, new_yb, limit)


@njit(inline="always", **JIT_OPTIONS)
def _z_faces(i, m, mjm, mjp, mkm, mkp, n, f, nf, bond_z, noise, weights, c2, side, limit):
    """z on the top, bottom, right and left faces of cell m of row i (docs/model.md table).

    On the top and bottom faces its line runs along z (k) and it touches the rows above and
    below. On the right and left faces it touches along x: like x on the front faces, its
    line average spans the face's plane, z and y, so that the walls hold its row mean.
    """
    pen_z = c2 * ((-bond_z[i, mkm]) + side * bond_z[i, m])
    zu = f[ZU, i, m]
    zd = f[ZD, i, m]
    zr = f[ZR, i, m]
    zl = f[ZL, i, m]
    line = f[ZU, i, mkm] + f[ZU, i, mkp]
    new_zu = _edge(
        line, zd, f[ZD, i - 1, m], zu, pen_z, noise[np.uint64(TERM_ZU * n) + m], weights
    )
    line = f[ZD, i, mkm] + f[ZD, i, mkp]
    new_zd = _edge(
        line, zu, f[ZU, i + 1, m], zd, pen_z, noise[np.uint64(TERM_ZD * n) + m], weights
    )
    line = 0.5 * ((f[ZR, i, mkm] + f[ZR, i, mkp]) + (f[ZR, i - 1, m] + f[ZR, i + 1, m]))
    new_zr = _edge(line, zl, f[ZL, i, mjp], zr, pen_z, noise[np.uint64(TERM_ZR * n) + m], weights)
    line = 0.5 * ((f[ZL, i, mkm] + f[ZL, i, mkp]) + (f[ZL, i - 1, m] + f[ZL, i + 1, m]))
    new_zl = _edge(line, zr, f[ZR, i, mjm], zl, pen_z, noise[np.uint64(TERM_ZL * n) + m], weights)
    nf[ZU, i, m] = new_zu
    nf[ZD, i, m] = new_zd
    nf[ZR, i, m] = new_zr
    nf[ZL, i, m] = new_zl
    return _blown(new_zu, new_zd, new_zr, new_zl, limit)


@njit(**JIT_OPTIONS)
def _force_segment(i, m0, m1, djm, djp, dkm, dkp, f, nf, bx, by, bz, noise, coef, flags,
                   limit, planar):  # fmt: skip
    """New face forces of cells m0 .. m1-1 of row i, whose neighbours are at the constant
    offsets djm, djp (along j) and dkm, dkp (along k). One loop per group of four components:
    one loop over all twelve spills registers and vectorises worse."""
    n = f.shape[2]
    w = (coef[A_LINE], coef[A_OPP], coef[A_TOUCH], coef[A_SELF], coef[C1], coef[SIGMA])
    c2 = coef[C2]
    side = -1.0 if flags[PENALTY_GRADIENT] != 0 else 1.0
    # Cell indices are unsigned: Numba wraps negative indices around, and with offsets only
    # known at run time LLVM cannot prove m + offset >= 0, keeps that select in every load and
    # does not vectorise the loop. (They are never negative.)
    bad = 0
    for m in range(m0, m1):
        u, ujm, ujp = np.uint64(m), np.uint64(m + djm), np.uint64(m + djp)
        bad += _square_faces(i, u, ujm, ujp, n, f, nf, bx, by, noise, w, c2, side, limit)
    if not planar:
        for m in range(m0, m1):
            u, ujm, ujp = np.uint64(m), np.uint64(m + djm), np.uint64(m + djp)
            ukm, ukp = np.uint64(m + dkm), np.uint64(m + dkp)
            bad += _front_back_faces(
                i, u, ujm, ujp, ukm, ukp, n, f, nf, bx, by, noise, w, c2, side, limit
            )
        for m in range(m0, m1):
            u, ujm, ujp = np.uint64(m), np.uint64(m + djm), np.uint64(m + djp)
            ukm, ukp = np.uint64(m + dkm), np.uint64(m + dkp)
            bad += _z_faces(i, u, ujm, ujp, ukm, ukp, n, f, nf, bz, noise, w, c2, side, limit)
    return bad


@njit(**JIT_OPTIONS)
def _force_row(i, f, nf, bx, by, bz, noise, coef, flags, limit, planar, nx, work, stuck):
    """Steps 1-2 for row i: new face forces (in segments, see the module docstring) and static
    friction. Returns the number of blown-up cells (the long segment's provisional line ends
    are checked too: they are combinations of the same forces, so they cannot blow up alone)."""
    ny, n = f.shape[1], f.shape[2]
    nz = n // nx
    args = (f, nf, bx, by, bz, noise, coef, flags, limit, planar)
    bad = 0
    if nz >= 3:
        bad += _force_segment(i, nx, n - nx, -1, 1, -nx, nx, *args)
    for k in range(0, nz, max(nz - 1, 1)):  # the first and the last line (one if nz = 1)
        dkm, dkp = _k_offsets(k, nz, nx)
        bad += _force_segment(i, k * nx + 1, (k + 1) * nx - 1, -1, 1, dkm, dkp, *args)
    for k in range(nz):
        dkm, dkp = _k_offsets(k, nz, nx)
        first, last = k * nx, (k + 1) * nx - 1
        bad += _force_segment(i, first, first + 1, nx - 1, 1, dkm, dkp, *args)
        bad += _force_segment(i, last, last + 1, -1, 1 - nx, dkm, dkp, *args)
    if flags[STATIC_BOTTOM] != 0 and i == ny - 2:
        _static_row(i, nf, work, stuck, coef, flags, planar, False)
    if flags[STATIC_TOP] != 0 and i == 1:
        _static_row(i, nf, work, stuck, coef, flags, planar, True)
    return bad


@njit(**JIT_OPTIONS)
def _static_row(i, nf, work, stuck, coef, flags, planar, top):
    """Static friction on the row next to a wall with zero force (``arch.static_friction``).

    hold: the wall face's x force cancels the rest of the cell's x force, (XP + XF) + XB at the
    bottom wall, while that is below F0, and the same for z with (ZU + ZR) + ZL: no lateral
    transport, along x or z. printed: XM := XP (or XP := XM at the top), as in 2D. ``work``
    holds the drive of each cell (it is free until the rates of the row are computed).
    """
    n = nf.shape[2]
    drive = work[:n]
    hold = flags[STATIC_HOLD] != 0
    wall_x, opp_x = (XP, XM) if top else (XM, XP)
    for m in range(n):
        drive[m] = nf[opp_x, i, m]
    if hold and not planar:
        for m in range(n):
            drive[m] = (drive[m] + nf[XF, i, m]) + nf[XB, i, m]
    static_friction(drive, nf[wall_x, i], stuck[STUCK_X_TOP if top else STUCK_X_BOTTOM], coef,
                    flags)  # fmt: skip
    if hold and not planar:
        wall_z, opp_z = (ZU, ZD) if top else (ZD, ZU)
        for m in range(n):
            drive[m] = (nf[opp_z, i, m] + nf[ZR, i, m]) + nf[ZL, i, m]
        stuck_z = stuck[STUCK_Z_TOP if top else STUCK_Z_BOTTOM]
        static_friction(drive, nf[wall_z, i], stuck_z, coef, flags)


# -- stages 3-4a: rates and out-limited fluxes ----------------------------------------------------
@njit(inline="always", **JIT_OPTIONS)
def _out_limited(p, vx, qy, qz):
    """Out-limiter: scale a cell's fluxes so that it gives at most the mass ``p`` it holds."""
    out = abs(vx) + abs(qy) + abs(qz)
    return p / out if out > p else 1.0


@njit(**JIT_OPTIONS)
def _rate_row(i, nf, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar):
    """Steps 3-4a for row i: rates sign(F_R) K ln(y) for x, y (and z), out-limited fluxes, and
    the row's sum of F_Rx (``arch._rate_row``)."""
    ny, n = psi.shape
    k_scale, k_f, sigma_psi = coef[K], coef[KF], coef[SIGMA_PSI]
    threshold = flags[TRANSPORT_THRESHOLD] != 0
    n_dir = 2 if planar else 3
    arg = work[: n_dir * n]
    log_arg = work[3 * n : (3 + n_dir) * n]
    if planar:
        for m in range(n):
            fx = nf[XP, i, m] + nf[XM, i, m]
            fy = nf[YP, i, m] + nf[YM, i, m]
            rate[0, i, m] = fx
            rate[1, i, m] = fy
            arg[m] = transport_argument(fx, k_f, threshold)
            arg[n + m] = transport_argument(fy, k_f, threshold)
    else:
        for m in range(n):
            # the extra faces are added after the square lattice's pair (module docstring)
            fx = (nf[XP, i, m] + nf[XM, i, m]) + (nf[XF, i, m] + nf[XB, i, m])
            fy = (nf[YP, i, m] + nf[YM, i, m]) + (nf[YF, i, m] + nf[YB, i, m])
            fz = (nf[ZU, i, m] + nf[ZD, i, m]) + (nf[ZR, i, m] + nf[ZL, i, m])
            rate[0, i, m] = fx
            rate[1, i, m] = fy
            rate[2, i, m] = fz
            arg[m] = transport_argument(fx, k_f, threshold)
            arg[n + m] = transport_argument(fy, k_f, threshold)
            arg[2 * n + m] = transport_argument(fz, k_f, threshold)
    log_ge1(arg, bits[: n_dir * n], log_arg)
    s_force = 0.0
    for m in range(n):
        s_force += rate[0, i, m]
    row_stats[i, ROW_FORCE] = s_force
    if not planar:
        for m in range(n):
            vz = math.copysign(k_scale * log_arg[2 * n + m], rate[2, i, m])
            rate[2, i, m] = vz + sigma_psi * noise[TERM_PSI_Z * n + m]
    up_blocked = i == 1
    down_blocked = i == ny - 2
    for m in range(n):
        vx = math.copysign(k_scale * log_arg[m], rate[0, i, m])
        vx += sigma_psi * noise[TERM_PSI_X * n + m]
        vy = math.copysign(k_scale * log_arg[n + m], rate[1, i, m])
        vy += sigma_psi * noise[TERM_PSI_Y * n + m]
        rate[0, i, m] = vx
        rate[1, i, m] = vy
        qy = 0.0 if (up_blocked and vy > 0.0) or (down_blocked and vy < 0.0) else vy
        # planar: rate[2] stays 0, and the z flux with it (adding 0 to |vx| + |qy| is exact)
        vz = rate[2, i, m]
        scale = _out_limited(psi[i, m], vx, qy, vz)
        flux[0, i, m] = vx * scale
        flux[1, i, m] = qy * scale
        flux[2, i, m] = vz * scale


# -- stage 4b: in-limiter -------------------------------------------------------------------------
@njit(inline="always", **JIT_OPTIONS)
def _inflow(i, m, mjm, mjp, mkm, mkp, flux):
    """Out-limited mass flowing into cell m of row i from its six neighbours."""
    return (
        _positive(flux[0, i, mjm])  # left neighbour moving +x
        + _positive(-flux[0, i, mjp])  # right neighbour moving -x
        + _positive(-flux[1, i - 1, m])  # cell above moving down
        + _positive(flux[1, i + 1, m])  # cell below moving up
        + _positive(flux[2, i, mkm])  # cell behind moving +z
        + _positive(-flux[2, i, mkp])  # cell in front moving -z
    )


@njit(**JIT_OPTIONS)
def _limiter_segment(i, m0, m1, djm, djp, dkm, dkp, psi, flux, limiter):
    for m in range(m0, m1):  # unsigned indices: see _force_segment
        u, ujm, ujp = np.uint64(m), np.uint64(m + djm), np.uint64(m + djp)
        ukm, ukp = np.uint64(m + dkm), np.uint64(m + dkp)
        inflow = _inflow(i, u, ujm, ujp, ukm, ukp, flux)
        room = 1.0 - psi[i, u]
        limiter[i, u] = room / inflow if inflow > room else 1.0


@njit(**JIT_OPTIONS)
def _limiter_row(i, psi, flux, limiter, nx):
    """Step 4b, the in-limiter: a cell receives at most the room it has left (in segments)."""
    n = psi.shape[1]
    nz = n // nx
    if nz >= 3:
        _limiter_segment(i, nx, n - nx, -1, 1, -nx, nx, psi, flux, limiter)
    for k in range(0, nz, max(nz - 1, 1)):  # the first and the last line (one if nz = 1)
        dkm, dkp = _k_offsets(k, nz, nx)
        _limiter_segment(i, k * nx + 1, (k + 1) * nx - 1, -1, 1, dkm, dkp, psi, flux, limiter)
    for k in range(nz):
        dkm, dkp = _k_offsets(k, nz, nx)
        first, last = k * nx, (k + 1) * nx - 1
        _limiter_segment(i, first, first + 1, nx - 1, 1, dkm, dkp, psi, flux, limiter)
        _limiter_segment(i, last, last + 1, -1, 1 - nx, dkm, dkp, psi, flux, limiter)


# -- stage 4c: mass moves -------------------------------------------------------------------------
@njit(**JIT_OPTIONS)
def _move_segment(i, m0, m1, djm, djp, dkm, dkp, psi, flux, limiter, moved, psi_next):
    for mm in range(m0, m1):  # unsigned indices: see _force_segment
        m, mjm, mjp = np.uint64(mm), np.uint64(mm + djm), np.uint64(mm + djp)
        mkm, mkp = np.uint64(mm + dkm), np.uint64(mm + dkp)
        qx = flux[0, i, m]
        qy = flux[1, i, m]
        qz = flux[2, i, m]
        # load both neighbours and select, rather than branch on the (random) flux sign: a
        # conditional load keeps LLVM from vectorising the loop
        lim_right, lim_left = limiter[i, mjp], limiter[i, mjm]
        lim_up, lim_down = limiter[i - 1, m], limiter[i + 1, m]
        lim_front, lim_back = limiter[i, mkp], limiter[i, mkm]
        out_x = abs(qx) * (lim_right if qx > 0.0 else lim_left)
        out_y = abs(qy) * (lim_up if qy > 0.0 else lim_down)
        out_z = abs(qz) * (lim_front if qz > 0.0 else lim_back)
        gain = _inflow(i, m, mjm, mjp, mkm, mkp, flux) * limiter[i, m]
        p = psi[i, m] - out_x - out_y - out_z + gain
        # rounding can leave -1e-17 or 1 + 1e-16; the limiters make anything larger impossible
        p = _positive(p)
        psi_next[i, m] = p if p < 1.0 else 1.0
        moved[i, m] = math.copysign(out_x, qx)


@njit(**JIT_OPTIONS)
def _psi_row(i, psi, rate, flux, limiter, moved, psi_next, row_stats, nx):
    """Step 4c for row i: the new psi (into ``psi_next``, in segments, then copied back: a
    provisional line end must not be read as the old psi) and the row sums."""
    n = psi.shape[1]
    nz = n // nx
    args = (psi, flux, limiter, moved, psi_next)
    if nz >= 3:
        _move_segment(i, nx, n - nx, -1, 1, -nx, nx, *args)
    for k in range(0, nz, max(nz - 1, 1)):  # the first and the last line (one if nz = 1)
        dkm, dkp = _k_offsets(k, nz, nx)
        _move_segment(i, k * nx + 1, (k + 1) * nx - 1, -1, 1, dkm, dkp, *args)
    for k in range(nz):
        dkm, dkp = _k_offsets(k, nz, nx)
        first, last = k * nx, (k + 1) * nx - 1
        _move_segment(i, first, first + 1, nx - 1, 1, dkm, dkp, *args)
        _move_segment(i, last, last + 1, -1, 1 - nx, dkm, dkp, *args)
    s_v = 0.0
    s_speed = 0.0
    s_psi = 0.0
    s_psi2 = 0.0
    s_flux = 0.0
    s_vz = 0.0
    for m in range(n):
        p = psi_next[i, m]
        psi[i, m] = p
        v = rate[0, i, m]
        s_v += v
        s_speed += abs(v)
        s_psi += p
        s_psi2 += p * p
        s_flux += moved[i, m]
        s_vz += rate[2, i, m]
    row_stats[i, ROW_V] = s_v
    row_stats[i, ROW_SPEED] = s_speed
    row_stats[i, ROW_PSI] = s_psi
    row_stats[i, ROW_PSI2] = s_psi2
    row_stats[i, ROW_FLUX] = s_flux
    row_stats[i, ROW_VZ] = s_vz


@njit(**JIT_OPTIONS)
def _wall_row_stats(i, f, psi, rate, row_stats):
    """The glued row's sums: the square lattice's, over the flat row, and no z velocity."""
    arch_wall_row_stats(i, f, psi, rate, row_stats)
    row_stats[i, ROW_VZ] = 0.0


@njit(**JIT_OPTIONS)
def _record_z(row_stats, accumulate, prof):
    if accumulate:
        for i in range(row_stats.shape[0]):
            prof[PROF_VZ, i] += row_stats[i, ROW_VZ]


@njit(**JIT_OPTIONS)
def _row_forces_and_rates(
    i, step, key, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z, noise, bits, work,
    row_stats, coef, flags, limit, planar, nx, stuck,
):  # fmt: skip
    """Steps 1-4a for row i; returns the number of blown-up cells. The row's draws are one
    counter stream, ``out[term N + m]`` (docs/model.md, "The cubic lattice")."""
    n = psi.shape[1]
    n_draw = (NDRAW if planar else NDRAW_CUBIC) * n
    fill_row_noise(row_key(key, step, i), bits[:n_draw], noise[:n_draw])
    bad = _force_row(
        i, cur, nxt, bond_x, bond_y, bond_z, noise, coef, flags, limit, planar, nx, work, stuck
    )
    _rate_row(i, nxt, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar)
    return bad


@njit(inline="always", **JIT_OPTIONS)
def _flat(a, n):
    """A view of ``a`` with its last two axes (nz, nx) merged into the flat row of n cells."""
    return a.reshape(a.shape[:-2] + (n,))  # noqa: RUF005 (tuple concatenation is what Numba types)


@njit(**JIT_OPTIONS)
def advance(
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, bond_z, psi_next, noise, bits,
    work, row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit,
    planar, stuck,
):  # fmt: skip
    """Advance the cubic lattice by ``n_steps`` steps, serially (``arch.advance`` in 3D).

    Shapes: ``force``/``spare`` (12, ny, nz, nx), ``psi``, ``limiter``, ``moved``, ``bond_*``,
    ``psi_next`` (ny, nz, nx), ``rate``/``flux`` (3, ny, nz, nx), ``noise``/``bits`` (rows,
    NDRAW_CUBIC nz nx), ``work`` (rows, 6 nz nx), ``row_stats`` (ny, N_ROW_STATS_CUBIC),
    ``prof`` (N_PROF_CUBIC, ny). All C-contiguous. Returns (steps done, diverged).
    """
    ny, nz, nx = psi.shape
    n = nz * nx
    f_a, f_b, r, q = _flat(force, n), _flat(spare, n), _flat(rate, n), _flat(flux, n)
    p, lim, mv, pn = _flat(psi, n), _flat(limiter, n), _flat(moved, n), _flat(psi_next, n)
    bx, by, bz = _flat(bond_x, n), _flat(bond_y, n), _flat(bond_z, n)
    st = _flat(stuck, n)
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    with_z = not planar
    cur = f_a
    nxt = f_b
    done = 0
    diverged = False
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in range(1, ny):
                _bond_row(i, p, coef[EPS], coef[KAPPA], bx, by, bz, with_z, nx)
        bad = 0
        for i in range(1, ny - 1):
            bad += _row_forces_and_rates(
                i, step, key, cur, nxt, p, r, q, bx, by, bz, noise[0], bits[0], work[0],
                row_stats, coef, flags, force_limit, planar, nx, st,
            )  # fmt: skip
        for i in range(1, ny - 1):
            _limiter_row(i, p, q, lim, nx)
        for i in range(1, ny - 1):
            _psi_row(i, p, r, q, lim, mv, pn, row_stats, nx)
        _wall_row_stats(0, cur, p, r, row_stats)
        _wall_row_stats(ny - 1, cur, p, r, row_stats)
        _record(s, row_stats, accumulate, prof, series, n)
        _record_z(row_stats, accumulate, prof)
        cur, nxt = nxt, cur
        done = s + 1
        if bad:
            diverged = True
            break
    if done % 2 == 1:
        force[:] = spare
    return done, diverged


@njit(**PARALLEL_JIT_OPTIONS)
def advance_parallel(
    force, spare, psi, rate, flux, limiter, moved, bond_x, bond_y, bond_z, psi_next, noise, bits,
    work, row_stats, coef, flags, key, step0, n_steps, accumulate, prof, series, force_limit,
    planar, stuck,
):  # fmt: skip
    """:func:`advance` with each pass split over rows i on Numba's threads; bit-identical to
    it (each row writes only its own cells, sums and the scratch row of its thread)."""
    ny, nz, nx = psi.shape
    n = nz * nx
    f_a, f_b, r, q = _flat(force, n), _flat(spare, n), _flat(rate, n), _flat(flux, n)
    p, lim, mv, pn = _flat(psi, n), _flat(limiter, n), _flat(moved, n), _flat(psi_next, n)
    bx, by, bz = _flat(bond_x, n), _flat(bond_y, n), _flat(bond_z, n)
    st = _flat(stuck, n)
    key = np.uint64(key)
    with_penalty = coef[C2] != 0.0
    with_z = not planar
    cur = f_a
    nxt = f_b
    done = 0
    diverged = False
    row_bad = np.zeros(ny, dtype=np.int64)
    for s in range(n_steps):
        step = step0 + s
        if with_penalty:
            for i in prange(1, ny):
                _bond_row(i, p, coef[EPS], coef[KAPPA], bx, by, bz, with_z, nx)
        for i in prange(1, ny - 1):
            t = get_thread_id()
            row_bad[i] = _row_forces_and_rates(
                i, step, key, cur, nxt, p, r, q, bx, by, bz, noise[t], bits[t], work[t],
                row_stats, coef, flags, force_limit, planar, nx, st,
            )  # fmt: skip
        for i in prange(1, ny - 1):
            _limiter_row(i, p, q, lim, nx)
        for i in prange(1, ny - 1):
            _psi_row(i, p, r, q, lim, mv, pn, row_stats, nx)
        _wall_row_stats(0, cur, p, r, row_stats)
        _wall_row_stats(ny - 1, cur, p, r, row_stats)
        _record(s, row_stats, accumulate, prof, series, n)
        _record_z(row_stats, accumulate, prof)
        cur, nxt = nxt, cur
        done = s + 1
        if row_bad.any():
            diverged = True
            break
    if done % 2 == 1:
        force[:] = spare
    return done, diverged

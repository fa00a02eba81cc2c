"""One pass of a step over one row of cells, on either lattice: bonds, forces, rates, limiters.

A row i is one flat line of ``n = nz nx`` cells, ``m = k nx + j`` (the square lattice is the
case nz = 1), whose neighbours along j are m -+ 1 and along k are m -+ nx. A row is swept in
*segments* with constant neighbour offsets (:func:`segments`, the walk written once): the lines
k = 1 .. nz-2 as one long segment (offsets -1, +1, -nx, +nx), the first and last lines (whose k
neighbours wrap around) as two more, and the two end cells of every line (whose j neighbours
wrap around) one by one. The long segment also computes the line ends, with the wrong
neighbours, and the end cells then overwrite them: every pass writes other arrays than it
reads, so the order does not matter. Long loops matter: with lines of 32 cells the vector
loops' prologues, remainders and the scalar end cells cost a fifth of the time.

A batch of square runs (``step.advance_batch``) interleaves them: cell j of run b of a row
is m = j runs + b, so that the vector loops run across the runs, whose rows are short
(:func:`batch_segments`: the middle columns, then the first and the last column, each a loop
over runs cells or more). Its sums are per run, over every runs-th cell.

Cell indices are unsigned: Numba wraps negative indices around, and with offsets only known at
run time LLVM cannot prove m + offset >= 0, keeps that select in every load and does not
vectorise the loop. (They are never negative.)

``planar`` (the square lattice, and a cubic one with components = "planar") skips the eight
extra face components and the z transport: their terms are added after the square ones in the
same order, and leaving out the zeros they are when off is exact, so a planar cubic lattice
one cell thick reproduces the square lattice bit for bit.

Boundaries are data (``resting``, ``closed``, rows as in ``arch.RESTING_*`` and
``arch.CLOSED_*``):
which rows static friction holds from which side, and which faces no mass crosses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bandsweep._config import JIT_OPTIONS
from bandsweep.kernels.arch import (
    A_LINE,
    A_OPP,
    A_SELF,
    A_TOUCH,
    C1,
    C2,
    CLOSED_ABOVE,
    CLOSED_BELOW,
    ENGAGED_X_BOTTOM,
    ENGAGED_X_TOP,
    ENGAGED_Z_BOTTOM,
    ENGAGED_Z_TOP,
    FACE_ISOTROPIC,
    FACE_PLANE,
    KF,
    N_PROF,
    PENALTY_GRADIENT,
    PROF_FLUX,
    PROF_FORCE,
    PROF_PSI,
    PROF_SPEED,
    PROF_V,
    RESTING_ABOVE,
    RESTING_BELOW,
    ROW_FLUX,
    ROW_FORCE,
    ROW_PSI,
    ROW_PSI2,
    ROW_SPEED,
    ROW_V,
    SERIES_MASS,
    SERIES_PSI_SPREAD,
    SERIES_SPEED,
    SIGMA,
    SIGMA_PSI,
    STATIC_HOLD,
    TRANSPORT_THRESHOLD,
    XM,
    XP,
    YM,
    YP,
    K,
)
from bandsweep.kernels.arch3d import PROF_VZ, ROW_VZ, XB, XF, YB, YF, ZD, ZL, ZR, ZU
from bandsweep.kernels.cell import (
    INLINE,
    bond_penalty,
    front_back_faces,
    in_limited,
    inflow_xy,
    kept_xy,
    out_limited,
    outflow,
    plus_inflow_z,
    square_faces,
    static_friction,
    through_open_face,
    transport_argument,
    transport_rate,
    unit_clip,
    without_friction,
    z_faces,
)
from bandsweep.kernels.mathfn import log_ge1
from bandsweep.kernels.rng import TERM_PSI_X, TERM_PSI_Y, TERM_PSI_Z

# Columns of the segment table: first and last + 1 cell, offsets of the j-1, j+1, k-1, k+1
# neighbours.
SEG_M0, SEG_M1, SEG_JM, SEG_JP, SEG_KM, SEG_KP = range(6)


@njit(**INLINE)
def _k_offsets(k, nz, nx):
    """Offsets of the cells in front (k+1) and behind (k-1) in a flat row, periodic in k."""
    km = k - 1 if k > 0 else nz - 1
    kp = k + 1 if k < nz - 1 else 0
    return (km - k) * nx, (kp - k) * nx


@njit(**JIT_OPTIONS)
def segments(nz, nx):
    """The segments of a row of nz lines of nx cells (module docstring), one per table row."""
    ends = range(0, nz, max(nz - 1, 1))  # the first and the last line (one if nz = 1)
    table = np.zeros((int(nz >= 3) + len(ends) + 2 * nz, 6), dtype=np.int64)
    s = 0
    if nz >= 3:
        table[s] = (nx, (nz - 1) * nx, -1, 1, -nx, nx)
        s += 1
    for k in ends:
        dkm, dkp = _k_offsets(k, nz, nx)
        table[s] = (k * nx + 1, (k + 1) * nx - 1, -1, 1, dkm, dkp)
        s += 1
    for k in range(nz):
        dkm, dkp = _k_offsets(k, nz, nx)
        first, last = k * nx, (k + 1) * nx - 1
        table[s] = (first, first + 1, nx - 1, 1, dkm, dkp)
        table[s + 1] = (last, last + 1, -1, 1 - nx, dkm, dkp)
        s += 2
    return table


@njit(**JIT_OPTIONS)
def batch_segments(runs, nx):
    """The segments of a row of a batch of ``runs`` runs, interleaved: cell j of run b is
    m = j runs + b, its j -+ 1 neighbours ``runs`` cells away, so a segment's loop runs across
    the runs (module docstring). The middle columns as one segment, the first and the last
    column (whose neighbours wrap around) as two more; none overlaps another."""
    n = runs * nx
    wrap = (nx - 1) * runs
    table = np.zeros((3, 6), dtype=np.int64)
    table[0] = (runs, n - runs, -runs, runs, 0, 0)
    table[1] = (0, runs, wrap, runs, 0, 0)
    table[2] = (n - runs, n, -runs, -wrap, 0, 0)
    return table


@njit(**INLINE)
def _cell(m, off):
    """Unsigned indices of cell m and of its j-1, j+1, k-1, k+1 neighbours, at the offsets
    ``off`` of its segment."""
    djm, djp, dkm, dkp = off
    return (
        np.uint64(m),
        np.uint64(m + djm),
        np.uint64(m + djp),
        np.uint64(m + dkm),
        np.uint64(m + dkp),
    )


@njit(**INLINE)
def _unpack(segs, s):
    """The range and the neighbour offsets of a segment as scalars: read from the table once,
    not in the loop (a store to a float array might alias it, as far as LLVM knows)."""
    offsets = (segs[s, SEG_JM], segs[s, SEG_JP], segs[s, SEG_KM], segs[s, SEG_KP])
    return segs[s, SEG_M0], segs[s, SEG_M1], offsets


# -- stage 0: penalty bonds -----------------------------------------------------------------------
@njit(**JIT_OPTIONS)
def bond_row(i, psi, eps, kappa, bond_x, bond_y, bond_z, with_z, nx, free_above, runs):
    """Penalty factors (``cell.bond_penalty``) of the bonds of row i: to the right neighbour
    (j+1), to the one above (i-1) and, cubic, to the front one (k+1). There is no bond across
    a free surface (``free_above``): the empty row above it pushes on nothing. ``runs`` > 1:
    the row of a batch, its runs interleaved (:func:`batch_segments`)."""
    n = psi.shape[1]
    if runs > 1:  # the right neighbour ``runs`` cells on, the last column's the first's
        for m in range(n - runs):
            bond_x[i, m] = bond_penalty(psi[i, m + runs] - psi[i, m], eps, kappa)
        for m in range(n - runs, n):
            bond_x[i, m] = bond_penalty(psi[i, m - n + runs] - psi[i, m], eps, kappa)
    else:
        for m in range(n - 1):
            bond_x[i, m] = bond_penalty(psi[i, m + 1] - psi[i, m], eps, kappa)
        for m in range(nx - 1, n, nx):  # the last cell of each line: its right neighbour wraps
            bond_x[i, m] = bond_penalty(psi[i, m - nx + 1] - psi[i, m], eps, kappa)
    if free_above:
        for m in range(n):
            bond_y[i, m] = 0.0
    else:
        for m in range(n):
            bond_y[i, m] = bond_penalty(psi[i - 1, m] - psi[i, m], eps, kappa)
    if with_z:
        for m in range(n - nx):
            bond_z[i, m] = bond_penalty(psi[i, m + nx] - psi[i, m], eps, kappa)
        for m in range(n - nx, n):
            bond_z[i, m] = bond_penalty(psi[i, m - n + nx] - psi[i, m], eps, kappa)


# -- stages 1-2: forces ---------------------------------------------------------------------------
@njit(**INLINE)
def _force_segment(i, segs, s, f, nf, bx, by, bz, noise, coef, flags, limit, planar, free):
    """New face forces of the cells of segment s of row i. One loop per group of four
    components: one loop over all twelve spills registers and vectorises worse. ``free`` is
    (free surface above, below) row i."""
    n = f.shape[2]
    w = (coef[A_LINE], coef[A_OPP], coef[A_TOUCH], coef[A_SELF], coef[C1], coef[SIGMA])
    w_up, w_down = without_friction(w, free[0]), without_friction(w, free[1])
    c2 = coef[C2]
    side = -1.0 if flags[PENALTY_GRADIENT] != 0 else 1.0
    m0, m1, off = _unpack(segs, s)
    # each reading its own loops, with its switches as constants (LLVM drops the others)
    if planar:
        return _face_loops(i, m0, m1, off, n, f, nf, bx, by, bz, noise, w, w_up, w_down, c2,
                           side, limit, False, False, False)  # fmt: skip
    if flags[FACE_PLANE] != 0:  # face_average = "plane"
        return _face_loops(i, m0, m1, off, n, f, nf, bx, by, bz, noise, w, w_up, w_down, c2,
                           side, limit, True, True, False)  # fmt: skip
    if flags[FACE_ISOTROPIC] != 0:  # face_average = "isotropic"
        return _face_loops(i, m0, m1, off, n, f, nf, bx, by, bz, noise, w, w_up, w_down, c2,
                           side, limit, True, False, True)  # fmt: skip
    # the default, "line": each face's line along its component's own direction
    return _face_loops(i, m0, m1, off, n, f, nf, bx, by, bz, noise, w, w_up, w_down, c2, side,
                       limit, True, False, False)  # fmt: skip


@njit(**INLINE)
def _face_loops(
    i, m0, m1, off, n, f, nf, bx, by, bz, noise, w, w_up, w_down, c2, side, limit, cubic, plane,
    iso,
):  # fmt: skip
    """The force loops of one segment: the square lattice's four faces, then (``cubic``, all
    components) the front and back faces and the z faces, each group in its own loop."""
    bad = 0
    for mm in range(m0, m1):
        m, mjm, mjp, mkm, mkp = _cell(mm, off)
        bad += square_faces(i, m, mjm, mjp, mkm, mkp, n, f, nf, bx, by, noise, w, w_up, w_down,
                            c2, side, limit, plane, iso)  # fmt: skip
    if cubic:
        for mm in range(m0, m1):
            m, mjm, mjp, mkm, mkp = _cell(mm, off)
            bad += front_back_faces(i, m, mjm, mjp, mkm, mkp, n, f, nf, bx, by, noise, w, c2,
                                    side, limit, plane, iso)  # fmt: skip
        for mm in range(m0, m1):
            m, mjm, mjp, mkm, mkp = _cell(mm, off)
            bad += z_faces(i, m, mjm, mjp, mkm, mkp, n, f, nf, bz, noise, w, w_up, w_down, c2,
                           side, limit, plane, iso)  # fmt: skip
    return bad


@njit(**JIT_OPTIONS)
def _static_row(i, nf, work, engaged, coef, flags, planar, top, where):
    """Static friction on the cells ``where`` of row i from a wall with zero force above
    (``top``) or below it.

    hold: the wall face's x force cancels the rest of the cell's x force, XP at the bottom
    wall, (XP + XF) + XB on the cubic lattice, while that is below F0, and the same for z with
    (ZU + ZR) + ZL: no lateral transport, along x or z. printed: XM := XP (or XP := XM at the
    top). ``work`` holds the cubic drive (it is free until the rates of the row are computed).
    """
    n = nf.shape[2]
    hold = flags[STATIC_HOLD] != 0
    wall_x, opp_x = (XP, XM) if top else (XM, XP)
    engaged_x = engaged[ENGAGED_X_TOP if top else ENGAGED_X_BOTTOM]
    if not hold or planar:
        static_friction(nf[opp_x, i], nf[wall_x, i], engaged_x, coef, flags, where)
        return
    drive = work[:n]
    for m in range(n):
        drive[m] = (nf[opp_x, i, m] + nf[XF, i, m]) + nf[XB, i, m]
    static_friction(drive, nf[wall_x, i], engaged_x, coef, flags, where)
    wall_z, opp_z = (ZU, ZD) if top else (ZD, ZU)
    for m in range(n):
        drive[m] = (nf[opp_z, i, m] + nf[ZR, i, m]) + nf[ZL, i, m]
    engaged_z = engaged[ENGAGED_Z_TOP if top else ENGAGED_Z_BOTTOM]
    static_friction(drive, nf[wall_z, i], engaged_z, coef, flags, where)


@njit(**JIT_OPTIONS)
def force_row(
    i, segs, f, nf, bx, by, bz, noise, coef, flags, limit, planar, work, engaged, resting,
    resting_rows, free,
):  # fmt: skip
    """Steps 1-2 for row i: new face forces (segment by segment) and static friction on the
    cells ``resting`` says (``resting_rows``: on any cell of the row). ``free`` is (free surface
    above, below) row i. Returns the number of blown-up cells (the long segment's provisional
    line ends are checked too: they are combinations of the same forces, so they cannot blow
    up alone)."""
    bad = 0
    for s in range(segs.shape[0]):
        bad += _force_segment(i, segs, s, f, nf, bx, by, bz, noise, coef, flags, limit, planar,
                              free)  # fmt: skip
    if resting_rows[RESTING_BELOW, i] != 0:
        _static_row(i, nf, work, engaged, coef, flags, planar, False, resting[RESTING_BELOW, i])
    if resting_rows[RESTING_ABOVE, i] != 0:
        _static_row(i, nf, work, engaged, coef, flags, planar, True, resting[RESTING_ABOVE, i])
    return bad


# -- stages 3-4a: rates and out-limited fluxes ----------------------------------------------------
@njit(**INLINE)
def _xy_rates(i, m, n, rate, log_arg, noise, k_scale, sigma_psi, closed_above, closed_below):
    """Rates vx, vy of cell m of row i (into ``rate``); returns vx and the y flux asked for."""
    eta_x, eta_y = noise[TERM_PSI_X * n + m], noise[TERM_PSI_Y * n + m]
    vx = transport_rate(log_arg[m], rate[0, i, m], k_scale, sigma_psi, eta_x)
    vy = transport_rate(log_arg[n + m], rate[1, i, m], k_scale, sigma_psi, eta_y)
    rate[0, i, m] = vx
    rate[1, i, m] = vy
    return vx, through_open_face(vy, closed_above, closed_below)


@njit(**JIT_OPTIONS)
def rate_row(i, nf, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar, closed):
    """Steps 3-4a for row i: rates sign(F_R) K ln(y) for x, y (and z), with y = 1 + k_f |F_R|
    (eq 6/11) or max(k_f |F_R|, 1) (eq 1), out-limited fluxes (none through the faces
    ``closed`` says), and the row's sum of F_Rx (the stress profile). ``work`` (2 n_dir n
    floats) and ``bits`` (n_dir n words) are scratch for the vectorised logarithm."""
    n = psi.shape[1]
    k_scale, k_f, sigma_psi = coef[K], coef[KF], coef[SIGMA_PSI]
    threshold = flags[TRANSPORT_THRESHOLD] != 0
    n_dir = 2 if planar else 3
    arg = work[: n_dir * n]
    log_arg = work[n_dir * n : 2 * n_dir * n]
    # F_R waits in ``rate`` until the rate replaces it; the cubic lattice's extra faces are
    # added after the square lattice's pair
    if planar:
        for m in range(n):
            fx = nf[XP, i, m] + nf[XM, i, m]
            fy = nf[YP, i, m] + nf[YM, i, m]
            rate[0, i, m] = fx
            rate[1, i, m] = fy
            arg[m] = transport_argument(fx, k_f, threshold)
            arg[n + m] = transport_argument(fy, k_f, threshold)
    else:
        # face_average = "isotropic": the mean of the two pair sums, so that a cell whose four
        # faces carry one force has the 2D resultant, as the walls do (docs/model.md,
        # departure 13); the other readings sum them (a loop-invariant test, which LLVM
        # unswitches: their loop and flop count are unchanged)
        iso = flags[FACE_ISOTROPIC] != 0
        for m in range(n):
            fx = (nf[XP, i, m] + nf[XM, i, m]) + (nf[XF, i, m] + nf[XB, i, m])
            fy = (nf[YP, i, m] + nf[YM, i, m]) + (nf[YF, i, m] + nf[YB, i, m])
            fz = (nf[ZU, i, m] + nf[ZD, i, m]) + (nf[ZR, i, m] + nf[ZL, i, m])
            if iso:
                fx, fy, fz = 0.5 * fx, 0.5 * fy, 0.5 * fz
            rate[0, i, m] = fx
            rate[1, i, m] = fy
            rate[2, i, m] = fz
            arg[m] = transport_argument(fx, k_f, threshold)
            arg[n + m] = transport_argument(fy, k_f, threshold)
            arg[2 * n + m] = transport_argument(fz, k_f, threshold)
    log_ge1(arg, bits[: n_dir * n], log_arg)
    groups = row_stats.shape[0]
    for g in range(groups):
        s_force = 0.0
        for m in range(g, n, groups):
            s_force += rate[0, i, m]
        row_stats[g, i, ROW_FORCE] = s_force
    above, below = closed[CLOSED_ABOVE, i] != 0, closed[CLOSED_BELOW, i] != 0
    if planar:  # no z flux: adding the zero it would be to |vx| + |qy| is exact
        for m in range(n):
            vx, qy = _xy_rates(i, m, n, rate, log_arg, noise, k_scale, sigma_psi, above, below)
            scale = out_limited(psi[i, m], abs(vx) + abs(qy))
            flux[0, i, m] = vx * scale
            flux[1, i, m] = qy * scale
        return
    for m in range(n):
        eta_z = noise[TERM_PSI_Z * n + m]
        rate[2, i, m] = transport_rate(
            log_arg[2 * n + m], rate[2, i, m], k_scale, sigma_psi, eta_z
        )
    for m in range(n):
        vx, qy = _xy_rates(i, m, n, rate, log_arg, noise, k_scale, sigma_psi, above, below)
        vz = rate[2, i, m]
        scale = out_limited(psi[i, m], abs(vx) + abs(qy) + abs(vz))
        flux[0, i, m] = vx * scale
        flux[1, i, m] = qy * scale
        flux[2, i, m] = vz * scale


# -- stage 4b: in-limiter -------------------------------------------------------------------------
@njit(**INLINE)
def _limiter_segment(i, segs, s, psi, flux, limiter, planar):
    m0, m1, off = _unpack(segs, s)
    if planar:  # no z inflow: adding the zeros it would be is exact
        for mm in range(m0, m1):
            m, mjm, mjp, _, _ = _cell(mm, off)
            limiter[i, m] = in_limited(psi[i, m], inflow_xy(i, m, mjm, mjp, flux))
        return
    for mm in range(m0, m1):
        m, mjm, mjp, mkm, mkp = _cell(mm, off)
        inflow = plus_inflow_z(inflow_xy(i, m, mjm, mjp, flux), i, mkm, mkp, flux)
        limiter[i, m] = in_limited(psi[i, m], inflow)


@njit(**JIT_OPTIONS)
def limiter_row(i, segs, psi, flux, limiter, planar):
    """Step 4b, the in-limiter: a cell receives at most the room it has left."""
    for s in range(segs.shape[0]):
        _limiter_segment(i, segs, s, psi, flux, limiter, planar)


# -- stage 4c: mass moves -------------------------------------------------------------------------
@njit(**INLINE)
def _new_psi_xy(i, m, mjm, mjp, psi, flux, limiter, moved):
    gain = inflow_xy(i, m, mjm, mjp, flux) * limiter[i, m]
    return unit_clip(kept_xy(i, m, mjm, mjp, psi, flux, limiter, moved) + gain)


@njit(**INLINE)
def _move_segment(i, segs, s, psi, flux, limiter, moved, psi_next, planar, in_place):
    m0, m1, off = _unpack(segs, s)
    if planar and in_place:  # psi itself, not an alias of it: that would stop vectorisation
        for mm in range(m0, m1):
            m, mjm, mjp, _, _ = _cell(mm, off)
            psi[i, m] = _new_psi_xy(i, m, mjm, mjp, psi, flux, limiter, moved)
    elif planar:
        for mm in range(m0, m1):
            m, mjm, mjp, _, _ = _cell(mm, off)
            psi_next[i, m] = _new_psi_xy(i, m, mjm, mjp, psi, flux, limiter, moved)
    else:
        for mm in range(m0, m1):
            m, mjm, mjp, mkm, mkp = _cell(mm, off)
            out_z = outflow(flux[2, i, m], limiter[i, mkp], limiter[i, mkm])
            inflow = plus_inflow_z(inflow_xy(i, m, mjm, mjp, flux), i, mkm, mkp, flux)
            kept = kept_xy(i, m, mjm, mjp, psi, flux, limiter, moved) - out_z
            psi_next[i, m] = unit_clip(kept + inflow * limiter[i, m])


@njit(**JIT_OPTIONS)
def psi_row(i, segs, psi, rate, flux, limiter, moved, psi_next, row_stats, planar, in_place):
    """Step 4c for row i: the new psi, segment by segment, and the row sums. Where segments
    overlap (``in_place`` false: nz >= 3) the new psi goes into ``psi_next`` and is copied back
    after: a provisional line end must not be read as the old psi. Otherwise each cell is
    written once, after its own old value is read, and psi takes the new values at once."""
    n = psi.shape[1]
    for s in range(segs.shape[0]):
        _move_segment(i, segs, s, psi, flux, limiter, moved, psi_next, planar, in_place)
    if not in_place:
        for m in range(n):
            psi[i, m] = psi_next[i, m]
    _row_sums(i, psi, rate, moved[i], row_stats)


@njit(**INLINE)
def _row_sums(i, psi, rate, moved_row, row_stats):
    """Sums over row i of vx, |vx|, psi, psi^2 and the realised x flux ``moved_row`` (and vz),
    per group of cells (``row_stats`` (groups, ny, stats): one group, the whole row, for a
    single run; each run of a batch, its cells every ``groups``-th). Each sum runs over its
    cells in order (fastmath is off: no vector reduction reorders it), so a run's sums in a
    batch are its sums alone, bit for bit."""
    n = psi.shape[1]
    groups = row_stats.shape[0]
    for g in range(groups):
        s_v = 0.0
        s_speed = 0.0
        s_psi = 0.0
        s_psi2 = 0.0
        s_flux = 0.0
        for m in range(g, n, groups):
            p = psi[i, m]
            v = rate[0, i, m]
            s_v += v
            s_speed += abs(v)
            s_psi += p
            s_psi2 += p * p
            s_flux += moved_row[m]
        row_stats[g, i, ROW_V] = s_v
        row_stats[g, i, ROW_SPEED] = s_speed
        row_stats[g, i, ROW_PSI] = s_psi
        row_stats[g, i, ROW_PSI2] = s_psi2
        row_stats[g, i, ROW_FLUX] = s_flux
        if rate.shape[0] > 2:
            s_vz = 0.0
            for m in range(g, n, groups):
                s_vz += rate[2, i, m]
            row_stats[g, i, ROW_VZ] = s_vz


# -- the glued rows and the reduction -------------------------------------------------------------
@njit(**JIT_OPTIONS)
def wall_row_stats(i, force, psi, rate, row_stats):
    """The row sums of glued row i, which moves rigidly with its wall (no z velocity)."""
    n = psi.shape[1]
    groups = row_stats.shape[0]
    # a glued row moves rigidly with its wall, at its rate, but like any cell it cannot move
    # more mass in a step than it holds: its realised flux is sign(v) min(|v|, psi)
    _row_sums(i, psi, rate, rate[0, i], row_stats)
    for g in range(groups):
        s_force = 0.0
        for m in range(g, n, groups):
            s_force += force[XP, i, m] + force[XM, i, m]
        row_stats[g, i, ROW_FORCE] = s_force
        s_flux = 0.0
        for m in range(g, n, groups):
            s_flux += _realised(rate[0, i, m], psi[i, m])
        row_stats[g, i, ROW_FLUX] = s_flux


@njit(**INLINE)
def _realised(v, p):
    """The x flux a glued cell of rate v and mass p realises: sign(v) min(|v|, p)."""
    return math.copysign(abs(v) if abs(v) < p else p, v)


@njit(**JIT_OPTIONS)
def field_row(i, psi, rate, moved, glued, field, nx):
    """Add row i's realised x flux and mass, summed along each line (over x), to the velocity
    field ``field`` ((2, ny, nz): flux, psi), from which vx(y, z) = <flux> / <psi>. A glued
    row's flux is its rate capped by its mass, as in :func:`wall_row_stats`."""
    nz = field.shape[2]
    for k in range(nz):
        s_flux = 0.0
        s_psi = 0.0
        for j in range(k * nx, (k + 1) * nx):
            p = psi[i, j]
            s_flux += _realised(rate[0, i, j], p) if glued else moved[i, j]
            s_psi += p
        field[0, i, k] += s_flux
        field[1, i, k] += s_psi


@njit(**JIT_OPTIONS)
def record(s, row_stats, accumulate, prof, series, n):
    """Reduce the row sums of step ``s`` (serially, in row order) of each group of cells
    (``row_stats`` (groups, ny, stats)) into its profiles ``prof[g]`` and series
    ``series[g]``; rows of n cells in all."""
    groups, ny = row_stats.shape[0], row_stats.shape[1]
    count = (ny - 2) * (n // groups)
    for g in range(groups):
        stats = row_stats[g]
        speed = 0.0
        mass_interior = 0.0
        psi2 = 0.0
        mass = 0.0
        for i in range(ny):
            mass += stats[i, ROW_PSI]
            if 0 < i < ny - 1:
                speed += stats[i, ROW_SPEED]
                mass_interior += stats[i, ROW_PSI]
                psi2 += stats[i, ROW_PSI2]
            if accumulate:
                prof[g, PROF_V, i] += stats[i, ROW_V]
                prof[g, PROF_SPEED, i] += stats[i, ROW_SPEED]
                prof[g, PROF_PSI, i] += stats[i, ROW_PSI]
                prof[g, PROF_FLUX, i] += stats[i, ROW_FLUX]
                prof[g, PROF_FORCE, i] += stats[i, ROW_FORCE]
        if accumulate and prof.shape[1] > N_PROF:
            for i in range(ny):
                prof[g, PROF_VZ, i] += stats[i, ROW_VZ]
        mean = mass_interior / count
        series[g, SERIES_SPEED, s] = speed / count
        series[g, SERIES_PSI_SPREAD, s] = np.sqrt(max(psi2 / count - mean * mean, 0.0))
        series[g, SERIES_MASS, s] = mass

"""The per-cell physics of one step (eqs 2-11), written once for both lattices.

Everything here is a small inline function of one cell, or of one row's cells: the generalized
edge update with its friction and penalty terms, the face updates of the square lattice's four
components and the cubic lattice's eight more, static friction, the transport rates, and the
out- and in-limiters. :mod:`bandsweep.kernels.rows` calls them cell by cell along a row.

The generalized force update, for a face with along-line neighbours L1, L2, the opposite face
O of the same cell, the touching face T of the neighbouring cell and itself S:

    S' = a_line (L1 + L2) + a_opp O + a_touch T + a_self S
         + c1 [theta(T - S) - 1/2] + c2 P(psi) + sigma eta

The presets choose the weights (``bandsweep.engine.coefficients.force_weights``). Cell indices are
unsigned (``rows.py`` says why); a row of the cubic lattice is one flat line of nz nx cells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bandsweep._config import JIT_OPTIONS
from bandsweep.kernels.arch import F0, STATIC_HOLD, STATIC_PERMANENT, XM, XP, YM, YP
from bandsweep.kernels.arch3d import XB, XF, YB, YF, ZD, ZL, ZR, ZU
from bandsweep.kernels.mathfn import exp_unit, log_ge1_array
from bandsweep.kernels.rng import (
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
)

INLINE = {**JIT_OPTIONS, "inline": "always"}


# -- forces (eqs 2-5 and 7-10) --------------------------------------------------------------------
@njit(**INLINE)
def friction(touching, itself):
    """theta(touching - itself) - 1/2 of eqs 7-10, with theta(0) = 1/2 (equal forces exert no
    friction). Written as (sign of the difference) / 2 so that it compiles without a branch:
    the sign is random in the band, and a mispredicted branch costs more than the arithmetic.
    """
    d = touching - itself
    return 0.5 * (np.float64(d > 0.0) - np.float64(d < 0.0))


@njit(**INLINE)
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


@njit(**INLINE)
def penalty(c2, bond_minus, bond_self, side):
    """The c2 term of eqs 7-10 of one direction from the bonds of the cell (to its + side
    neighbour) and of its - side neighbour, with differences d_plus, d_minus:

        printed  (eqs 7-10, side = +1):  s(d_plus) e^|d_plus| + s(d_minus) e^|d_minus|
        gradient (side = -1):            s(d_minus) e^|d_minus| - s(d_plus) e^|d_plus|

    where s(d_plus) e^|d_plus| = bond_self and s(d_minus) e^|d_minus| = -bond_minus exactly,
    since d and the factor are odd (IEEE + commutes, so both are exact rewrites).
    """
    return c2 * ((-bond_minus) + side * bond_self)


@njit(**INLINE)
def edge(line_sum, opposite, touching, itself, pen, eta, weights):
    """The generalized update of one face force (eqs 2-5 and 7-10, module docstring);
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


@njit(**INLINE)
def without_friction(weights, free):
    """``weights`` for a face whose touching face lies beyond a free surface (``free``): no
    friction, since nothing is there to rub against; the touching force itself is 0."""
    a_line, a_opp, a_touch, a_self, c1, sigma = weights
    return (a_line, a_opp, a_touch, a_self, 0.0 if free else c1, sigma)


@njit(**INLINE)
def in_plane(line_sum, cross_sum, plane):
    """The along-line sum of a face's component: along its own direction (the paper's line),
    or with ``plane`` the mean of the face's four in-plane neighbours standing for the pair,
    (L1 + L2 + L3 + L4) / 2, as x on the front faces always has (docs/model.md, departure of
    face_average = "plane"). ``plane`` is a constant of each loop: LLVM drops the other."""
    return 0.5 * (line_sum + cross_sum) if plane else line_sum


@njit(**INLINE)
def along_x_in_row(line_sum, across_sum, iso):
    """The along-line sum of x on the front and back faces (and of z on the right and left
    ones): the mean of the face's four in-plane neighbours standing for the pair, (L1 + L2 +
    L3 + L4) / 2, with L3, L4 across the gap (i -+ 1), as the line and plane readings have it;
    with ``iso`` the pair along the component's own direction alone, as for every other face.
    """
    return line_sum if iso else 0.5 * (line_sum + across_sum)


@njit(**INLINE)
def opposite(pair, others, iso):
    """The opposite term of a face's component: the face across the cell (the paper's x+ / x-
    pairing), or with ``iso`` (face_average = "isotropic") the mean of the cell's three other
    faces that carry the component, ``(O + (Q1 + Q2)) / 3``, where ``others`` is ``Q1 + Q2``,
    the pair whose normal is the other direction across the component (docs/model.md,
    departure 13). ``iso`` is a constant of each loop: LLVM drops the other."""
    return (pair + others) / 3.0 if iso else pair


@njit(**INLINE)
def blown(a, b, c, d, limit):
    """1 if one of four new forces exceeds ``limit`` or is not finite (x != x is NaN); bitwise
    | so that the check compiles without branches."""
    total = a + b + c + d
    return np.int64(
        (abs(a) > limit)
        | (abs(b) > limit)
        | (abs(c) > limit)
        | (abs(d) > limit)
        | (total != total)
    )


@njit(**INLINE)
def store_faces(nf, i, m, faces, values, limit):
    """Store the new forces ``values`` of the four components ``faces`` of cell m of row i;
    returns 1 if one of them blew up, else 0."""
    a, b, c, d = values
    nf[faces[0], i, m] = a
    nf[faces[1], i, m] = b
    nf[faces[2], i, m] = c
    nf[faces[3], i, m] = d
    return blown(a, b, c, d, limit)


@njit(**INLINE)
def square_faces(
    i, m, mjm, mjp, mkm, mkp, n, f, nf, bond_x, bond_y, noise, weights, w_up, w_down, c2, side,
    limit, plane, iso,
):  # fmt: skip
    """New XP, XM, YP, YM of cell m of row i; returns 1 if one of them blew up, else 0.

    The x+ edge touches the x- edge of the cell above (i - 1), the x- edge the x+ edge of the
    cell below; the y+ (right) edge touches the y- edge of the cell at mjp, the y- edge the y+
    edge of the one at mjm. Horizontal edges line up along j, vertical edges along i.
    ``w_up`` and ``w_down`` are the weights of the faces that touch the rows above and below:
    ``weights`` without friction where that face is a free surface. ``plane`` (cubic,
    face_average = "plane"): each line average spans the face's plane, the k -+ 1 neighbours
    (mkm, mkp) too, halved (:func:`in_plane`). ``iso`` (cubic, face_average = "isotropic"):
    each face's opposite term is the mean of the cell's other three faces of its component
    (:func:`opposite`; x: XF, XB; y: YF, YB).
    """
    xp = f[XP, i, m]
    xm = f[XM, i, m]
    yp = f[YP, i, m]
    ym = f[YM, i, m]
    # the front and back faces, read only with iso (a square lattice has none: LLVM drops it)
    xfb = f[XF, i, m] + f[XB, i, m] if iso else 0.0
    yfb = f[YF, i, m] + f[YB, i, m] if iso else 0.0
    pen_x = penalty(c2, bond_x[i, mjm], bond_x[i, m], side)
    pen_y = penalty(c2, bond_y[i + 1, m], bond_y[i, m], side)
    line_xp = in_plane(f[XP, i, mjm] + f[XP, i, mjp], f[XP, i, mkm] + f[XP, i, mkp], plane)
    line_xm = in_plane(f[XM, i, mjm] + f[XM, i, mjp], f[XM, i, mkm] + f[XM, i, mkp], plane)
    line_yp = in_plane(f[YP, i - 1, m] + f[YP, i + 1, m], f[YP, i, mkm] + f[YP, i, mkp], plane)
    line_ym = in_plane(f[YM, i - 1, m] + f[YM, i + 1, m], f[YM, i, mkm] + f[YM, i, mkp], plane)
    opp_xp = opposite(xm, xfb, iso)
    opp_xm = opposite(xp, xfb, iso)
    opp_yp = opposite(ym, yfb, iso)
    opp_ym = opposite(yp, yfb, iso)
    new_xp = edge(line_xp, opp_xp, f[XM, i - 1, m], xp, pen_x, noise[np.uint64(TERM_XP * n) + m],
                  w_up)  # fmt: skip
    new_xm = edge(
        line_xm, opp_xm, f[XP, i + 1, m], xm, pen_x, noise[np.uint64(TERM_XM * n) + m], w_down
    )
    new_yp = edge(
        line_yp, opp_yp, f[YM, i, mjp], yp, pen_y, noise[np.uint64(TERM_YP * n) + m], weights
    )
    new_ym = edge(
        line_ym, opp_ym, f[YP, i, mjm], ym, pen_y, noise[np.uint64(TERM_YM * n) + m], weights
    )
    faces = (XP, XM, YP, YM)
    return store_faces(nf, i, m, faces, (new_xp, new_xm, new_yp, new_ym), limit)


@njit(**INLINE)
def front_back_faces(
    i, m, mjm, mjp, mkm, mkp, n, f, nf, bond_x, bond_y, noise, weights, c2, side, limit, plane,
    iso,
):  # fmt: skip
    """x and y on the front and back faces of cell m of row i (cubic, docs/model.md table).

    They touch the back face of the cell in front (k+1) and the front face of the one behind
    (k-1). y runs along i. x would run along j only, but then neither its line nor its
    touching face would leave the row: its row mean would be neutral and random-walk
    (docs/model.md). Its line average is taken over both directions of the face's plane, x and
    y, so that the walls (x force 0 on these faces) hold it. With ``iso`` (face_average =
    "isotropic") x runs along j only, like XP and XM, and what holds it is its opposite term,
    the mean of XB (XF) and the top and bottom faces' XP, XM (:func:`opposite`); y likewise
    pairs with the mean of YB (YF), YP and YM.
    """
    pen_x = penalty(c2, bond_x[i, mjm], bond_x[i, m], side)
    pen_y = penalty(c2, bond_y[i + 1, m], bond_y[i, m], side)
    xf = f[XF, i, m]
    xb = f[XB, i, m]
    yf = f[YF, i, m]
    yb = f[YB, i, m]
    xpm = f[XP, i, m] + f[XM, i, m] if iso else 0.0
    ypm = f[YP, i, m] + f[YM, i, m] if iso else 0.0
    line = along_x_in_row(f[XF, i, mjm] + f[XF, i, mjp], f[XF, i - 1, m] + f[XF, i + 1, m], iso)
    new_xf = edge(line, opposite(xb, xpm, iso), f[XB, i, mkp], xf, pen_x,
                  noise[np.uint64(TERM_XF * n) + m], weights)  # fmt: skip
    line = along_x_in_row(f[XB, i, mjm] + f[XB, i, mjp], f[XB, i - 1, m] + f[XB, i + 1, m], iso)
    new_xb = edge(line, opposite(xf, xpm, iso), f[XF, i, mkm], xb, pen_x,
                  noise[np.uint64(TERM_XB * n) + m], weights)  # fmt: skip
    line = in_plane(f[YF, i - 1, m] + f[YF, i + 1, m], f[YF, i, mjm] + f[YF, i, mjp], plane)
    new_yf = edge(line, opposite(yb, ypm, iso), f[YB, i, mkp], yf, pen_y,
                  noise[np.uint64(TERM_YF * n) + m], weights)  # fmt: skip
    line = in_plane(f[YB, i - 1, m] + f[YB, i + 1, m], f[YB, i, mjm] + f[YB, i, mjp], plane)
    new_yb = edge(line, opposite(yf, ypm, iso), f[YF, i, mkm], yb, pen_y,
                  noise[np.uint64(TERM_YB * n) + m], weights)  # fmt: skip
    faces = (XF, XB, YF, YB)
    return store_faces(nf, i, m, faces, (new_xf, new_xb, new_yf, new_yb), limit)


@njit(**INLINE)
def z_faces(
    i, m, mjm, mjp, mkm, mkp, n, f, nf, bond_z, noise, weights, w_up, w_down, c2, side, limit,
    plane, iso,
):  # fmt: skip
    """z on the top, bottom, right and left faces of cell m of row i (cubic, docs/model.md).

    On the top and bottom faces its line runs along z (k) and it touches the rows above and
    below (with the weights ``w_up``, ``w_down``, as in :func:`square_faces`). On the right and
    left faces it touches along x: like x on the front faces, its line average spans the
    face's plane, z and y, so that the walls hold its row mean; with ``iso`` it runs along z
    only and each face pairs with the mean of the other three z faces (:func:`opposite`).
    """
    pen_z = penalty(c2, bond_z[i, mkm], bond_z[i, m], side)
    zu = f[ZU, i, m]
    zd = f[ZD, i, m]
    zr = f[ZR, i, m]
    zl = f[ZL, i, m]
    zrl = zr + zl if iso else 0.0
    zud = zu + zd if iso else 0.0
    line = in_plane(f[ZU, i, mkm] + f[ZU, i, mkp], f[ZU, i, mjm] + f[ZU, i, mjp], plane)
    new_zu = edge(line, opposite(zd, zrl, iso), f[ZD, i - 1, m], zu, pen_z,
                  noise[np.uint64(TERM_ZU * n) + m], w_up)  # fmt: skip
    line = in_plane(f[ZD, i, mkm] + f[ZD, i, mkp], f[ZD, i, mjm] + f[ZD, i, mjp], plane)
    new_zd = edge(line, opposite(zu, zrl, iso), f[ZU, i + 1, m], zd, pen_z,
                  noise[np.uint64(TERM_ZD * n) + m], w_down)  # fmt: skip
    line = along_x_in_row(f[ZR, i, mkm] + f[ZR, i, mkp], f[ZR, i - 1, m] + f[ZR, i + 1, m], iso)
    new_zr = edge(line, opposite(zl, zud, iso), f[ZL, i, mjp], zr, pen_z,
                  noise[np.uint64(TERM_ZR * n) + m], weights)  # fmt: skip
    line = along_x_in_row(f[ZL, i, mkm] + f[ZL, i, mkp], f[ZL, i - 1, m] + f[ZL, i + 1, m], iso)
    new_zl = edge(line, opposite(zr, zud, iso), f[ZR, i, mjm], zl, pen_z,
                  noise[np.uint64(TERM_ZL * n) + m], weights)  # fmt: skip
    faces = (ZU, ZD, ZR, ZL)
    return store_faces(nf, i, m, faces, (new_zu, new_zd, new_zr, new_zl), limit)


@njit(**JIT_OPTIONS)
def static_friction(drive, wall, engaged, coef, flags, where):
    """Static friction next to a wall with zero force (end of section 4b), on one row's cells.

    ``drive`` is the lateral force of each cell without its wall-side face (the opposite face
    x+ at the bottom; on the cubic lattice that plus the front and back faces), ``wall`` the
    wall-side face's force, set here while ``|drive| < F0``:

    - hold (default): ``wall := -drive``, so the resultant is 0 and the cell gets no lateral
      transport from its forces: the paper's stated purpose ("a condition of no transportation
      of grains laterally between cells, simulating the static friction");
    - printed: ``wall := drive``, the equality as printed, which doubles the resultant.

    With static_slip = "permanent" a cell whose drive once reaches F0 is released for good
    (``engaged`` records on which cells static friction is still engaged); "reversible" checks
    at every step. Only
    the cells ``where`` is nonzero (those next to the part of the wall with zero force) are
    concerned.
    """
    f0 = coef[F0]
    hold = flags[STATIC_HOLD] != 0
    permanent = flags[STATIC_PERMANENT] != 0
    for j in range(drive.shape[0]):
        if where[j] == 0:
            continue
        d = drive[j]
        engages = abs(d) < f0
        if permanent:
            engages = engages and engaged[j] != 0
            engaged[j] = engages
        if engages:
            wall[j] = -d if hold else d


# -- transport rates and fluxes (eqs 1, 6 and 11) -------------------------------------------------
@njit(**INLINE)
def transport_argument(f, k_f, threshold):
    """y in the transport rate K ln(y): 1 + k_f |F| (eq 6/11), or max(k_f |F|, 1) for the
    threshold law of eq 1 (no transport below f0 = 1/k_f)."""
    a = k_f * abs(f)
    if threshold:
        return a if a > 1.0 else 1.0
    return 1.0 + a


def signed_rate(f: float, k_scale: float, k_f: float, threshold: bool) -> float:
    """Transport rate sign(F) K ln(y) of one resultant force (Python, for the glued rows)."""
    y = np.array([getattr(transport_argument, "py_func", transport_argument)(f, k_f, threshold)])
    return math.copysign(k_scale * float(log_ge1_array(y)[0]), f)


@njit(**INLINE)
def transport_rate(log_arg, f, k_scale, sigma_psi, eta):
    """Signed rate v = sign(F_R) K ln(y) + sigma_psi eta of one direction (eq 6/11), from the
    logarithm of its transport argument and its resultant force."""
    return math.copysign(k_scale * log_arg, f) + sigma_psi * eta


@njit(**INLINE)
def through_open_face(vy, closed_above, closed_below):
    """The y flux a rate vy asks for: none through a closed face (the walls are impermeable)."""
    return 0.0 if (closed_above and vy > 0.0) or (closed_below and vy < 0.0) else vy


@njit(**INLINE)
def out_limited(p, out):
    """Out-limiter: the factor on a cell's fluxes so that it gives at most the mass ``p`` it
    holds, from the sum ``out`` of their magnitudes."""
    return p / out if out > p else 1.0


@njit(**INLINE)
def positive(x):
    # a plain select: Numba's max() handles NaN with branches that stop vectorisation
    return x if x > 0.0 else 0.0


@njit(**INLINE)
def inflow_xy(i, m, mjm, mjp, flux):
    """Out-limited mass flowing into cell m of row i from its x and y neighbours."""
    return (
        positive(flux[0, i, mjm])  # left neighbour moving +x
        + positive(-flux[0, i, mjp])  # right neighbour moving -x
        + positive(-flux[1, i - 1, m])  # cell above moving -y (down)
        + positive(flux[1, i + 1, m])  # cell below moving +y (up)
    )


@njit(**INLINE)
def plus_inflow_z(inflow_xy, i, mkm, mkp, flux):
    """``inflow_xy`` plus the inflow from the z neighbours (cubic), added one by one after the
    four others, in the order of the six-term sum."""
    return inflow_xy + positive(flux[2, i, mkm]) + positive(-flux[2, i, mkp])


@njit(**INLINE)
def in_limited(p, inflow):
    """In-limiter: the factor on the inflow so that a cell receives at most the room it has."""
    room = 1.0 - p
    return room / inflow if inflow > room else 1.0


@njit(**INLINE)
def outflow(q, lim_plus, lim_minus):
    """Mass a flux q gives to the neighbour it points at, scaled by that neighbour's limiter.
    Both limiters are loaded and one selected: a branch on the (random) sign, or a conditional
    load, keeps LLVM from vectorising the loop."""
    return abs(q) * (lim_plus if q > 0.0 else lim_minus)


@njit(**INLINE)
def kept_xy(i, m, mjm, mjp, psi, flux, limiter, moved):
    """psi of cell m of row i less what leaves through its x and y faces; records the realised
    x flux in ``moved``."""
    qx = flux[0, i, m]
    out_x = outflow(qx, limiter[i, mjp], limiter[i, mjm])
    out_y = outflow(flux[1, i, m], limiter[i - 1, m], limiter[i + 1, m])
    moved[i, m] = math.copysign(out_x, qx)
    return psi[i, m] - out_x - out_y


@njit(**INLINE)
def unit_clip(p):
    # rounding can leave -1e-17 or 1 + 1e-16; the limiters make anything larger impossible
    p = positive(p)
    return p if p < 1.0 else 1.0

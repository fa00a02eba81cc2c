"""The time loop: advance either lattice by n steps, serially or split over rows (one body).

One step, from forces F(t) and mass psi(t) (docs/model.md; the passes are in ``rows.py``):

1. every interior face force is updated from F(t) and psi(t) (eqs 2-5 / 7-10);
2. static friction holds the cells next to a wall with zero force (their wall-side force
   cancels the rest of their lateral force while that is below F0);
3. each interior cell gets signed transport rates v = sign(F_R) K ln(1 + k_f |F_R|) + eta_psi
   for each direction, from the resultant F_R of its new face forces (eq 6 / 11);
4. the rates become face fluxes to the neighbour they point at, scaled down where a cell would
   give more mass than it has or receive more than it has room for. All fluxes come from the
   state at the start of the step, so the result does not depend on the order of the cells,
   total mass is conserved to rounding and 0 <= psi <= 1 always.

Each lattice has one driver, serial (:func:`advance_square`, :func:`advance_cubic`) and
row-parallel (``*_parallel``): all four are the same body (``_steps``, inlined), compiled with
``prange`` as a plain ``range`` and the row passes inlined, or with every pass split over rows
on Numba's threads (``_time_loop``). The noise is a function of (seed, step, row, cell), every
row writes only its own cells and its thread's scratch row, and the row sums are reduced in a
fixed order, so serial and parallel are bit-identical.

Arguments are named structures of arrays (plain namedtuples, unpacked once by the driver).
On the cubic lattice every array is passed with its (nz, nx) axes merged into one flat row of
nz nx cells (``rows.py``); ``Model.nx`` is the length of a line.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import get_thread_id, njit, prange

from bandsweep._config import JIT_OPTIONS, PARALLEL_JIT_OPTIONS
from bandsweep.kernels.arch import C2, EPS, FREE_ABOVE, FREE_BELOW, KAPPA
from bandsweep.kernels.episodes import sample_rows
from bandsweep.kernels.rng import NDRAW, NDRAW_CUBIC, fill_lines_noise, fill_row_noise, row_key
from bandsweep.kernels.rows import (
    batch_segments,
    bond_row,
    field_row,
    force_row,
    limiter_row,
    psi_row,
    rate_row,
    record,
    segments,
    wall_row_stats,
)

#: What the step advances: forces (components, ny, n), psi (ny, n), rates (directions, ny, n)
#: and where static friction is still engaged (N_ENGAGED, n) uint8.
Lattice = namedtuple("Lattice", "force psi rate engaged")
#: Work buffers, contents free between calls except ``spare``'s glued rows (the wall forces)
#: and the glued rows of ``flux`` (0) and ``limiter`` (1). ``bond_z`` and ``psi_next`` are
#: (ny, n); ``noise``, ``bits`` and ``work`` have one row per thread that may run a pass.
Scratch = namedtuple(
    "Scratch",
    "spare flux limiter moved bond_x bond_y bond_z psi_next noise bits work row_stats",
)
#: Boundaries as data (uint8, ``arch`` has their rows): ``resting`` (2, ny, n) which cells
#: have a resting wall (zero force) below or above, where static friction acts, ``closed``
#: (2, ny) which faces of a row no mass crosses, ``free`` (2, ny) which faces of a row are a
#: free surface. The glued rows' forces
#: and rates (``Lattice``, per cell) are the rest of the boundary: a geometry is these arrays.
Boundary = namedtuple("Boundary", "resting closed free")
#: Coefficients and switches (``arch`` indices), the noise keys (uint64: one, the run's seed
#: key; a batch's, one per run), the divergence threshold, the length nx of a line and
#: ``planar`` (no extra cubic components: the square lattice).
Model = namedtuple("Model", "coef flags keys force_limit nx planar")
#: Output, one row per run (one; a batch's runs): ``prof[g]`` accumulates row sums when
#: ``accumulate``; ``series[g, :, s]`` gets step means; ``field`` (2, ny, nz), when it has
#: rows, accumulates the x flux and mass of each line.
Record = namedtuple("Record", "prof series accumulate field")
#: The agglomeration sample (``episodes.sample_rows``) taken after every step t with
#: ``t > phase`` and ``(t - phase) % every == 0`` (none when ``every`` is 0): cells above
#: ``level``, into the episode state ``run``, ``from_start``, ``complete``, ``censored`` and
#: ``totals`` of an ``agglomeration.EpisodeCounter``.
Sample = namedtuple("Sample", "every phase level run from_start complete censored totals")


def _time_loop(bond_row, force_row, rate_row, limiter_row, psi_row):
    """The time loop ``_steps`` over the given row passes (one body, compiled once per set).

    The serial drivers take the passes inlined (``inline="always"``: the same Python
    functions compiled again, :func:`_inlined`). Called once per row and pass instead, with
    some hundred words of arguments each, the square lattice of 32 x 32 runs a tenth slower
    (the long rows of 512 cells do not notice). The parallel drivers call them: parfor fails
    on their bodies inlined into a ``prange`` loop.
    """

    @njit(**{**JIT_OPTIONS, "inline": "always"})
    def _row_forces_and_rates(
        i, step, keys, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z, noise, bits, work,
        row_stats, coef, flags, limit, planar, engaged, resting, resting_rows, closed, free,
        segs,
    ):  # fmt: skip
        """Steps 1-4a for row i; returns the number of blown-up cells. The row's draws are one
        counter stream, ``out[term n + m]`` (docs/model.md, "The cubic lattice"); in a batch,
        one per run, interleaved (``rng.fill_lines_noise``; ``work``, free until the rates,
        holds the runs' row keys)."""
        n = psi.shape[1]
        n_draw = (NDRAW if planar else NDRAW_CUBIC) * n
        if keys.size == 1:
            fill_row_noise(row_key(keys[0], step, i), bits[:n_draw], noise[:n_draw])
        else:
            rkeys = work.view(np.uint64)[: keys.size]  # free until the rates
            for g in range(keys.size):
                rkeys[g] = row_key(keys[g], step, i)
            fill_lines_noise(rkeys, bits[:n_draw], noise[:n_draw])
        bad = force_row(i, segs, cur, nxt, bond_x, bond_y, bond_z, noise, coef, flags, limit,
                        planar, work, engaged, resting, resting_rows,
                        (free[FREE_ABOVE, i] != 0, free[FREE_BELOW, i] != 0))  # fmt: skip
        rate_row(i, nxt, psi, rate, flux, noise, work, bits, row_stats, coef, flags, planar,
                 closed)  # fmt: skip
        return bad

    @njit(**{**JIT_OPTIONS, "inline": "always"})
    def _steps(lat, scr, bnd, mdl, rec, smp, step0, n_steps, parallel, square, batch):
        """The body of every driver; ``prange`` is ``range`` in the serial ones.

        ``parallel``, ``square`` and ``batch`` are constants of each driver. A batch is square
        runs of one lattice interleaved in each row (cell j of run b at j runs + b,
        ``rows.batch_segments``), advanced through the same passes. The serial drivers must not
        call ``get_thread_id`` (its symbol exists only once Numba's threading layer is up,
        which a serial kernel loaded from the cache does not start). On the square lattice
        ``planar`` and the in-place psi update are constants too: LLVM then drops the cubic
        paths of the passes, and the short rows (128 cells) run a quarter faster than with the
        switches read at run time. The cubic lattice reads ``planar`` from the model and always
        goes through ``psi_next`` (valid for any nz; in place is only valid for nz < 3).

        The structures are unpacked once: an array taken out of a tuple is a new reference,
        and counting references row by row costs a tenth of the time on a 128 x 128 lattice.
        """
        force, psi, rate, engaged = lat
        spare, flux, limiter, moved, bond_x, bond_y, bond_z, psi_next, noise, bits, work, stats = (
            scr
        )
        resting, closed, free = bnd
        coef, flags, keys, limit, nx, planar = mdl
        planar = True if square or batch else planar
        prof, series, accumulate, field = rec
        with_field = accumulate and field.shape[1] > 0
        every, phase, level, ep_run, from_start, complete, censored, totals = smp
        ny, n = psi.shape
        runs = keys.size if batch else 1  # a constant of the single-run drivers
        segs = batch_segments(runs, nx) if batch else segments(n // nx, nx)
        eps, kappa = coef[EPS], coef[KAPPA]
        with_penalty = coef[C2] != 0.0
        with_z = not planar
        in_place = square or batch  # no segment overlaps another (rows.psi_row)
        threads = noise.shape[0]
        row_bad = np.zeros(ny, dtype=np.int64)
        resting_rows = np.zeros((2, ny), dtype=np.uint8)  # rows with a resting cell, once a call
        for side in range(2):
            for i in range(ny):
                resting_rows[side, i] = resting[side, i].any()
        cur = force
        nxt = spare
        done = 0
        diverged = False
        for s in range(n_steps):
            step = step0 + s
            if with_penalty:
                for i in prange(1, ny):
                    bond_row(i, psi, eps, kappa, bond_x, bond_y, bond_z, with_z, nx,
                             free[FREE_ABOVE, i] != 0, runs)  # fmt: skip
            for i in prange(1, ny - 1):
                t = get_thread_id() % threads if parallel else 0
                row_bad[i] = _row_forces_and_rates(
                    i, step, keys, cur, nxt, psi, rate, flux, bond_x, bond_y, bond_z, noise[t],
                    bits[t], work[t], stats, coef, flags, limit, planar, engaged, resting,
                    resting_rows, closed, free, segs,
                )  # fmt: skip
            for i in prange(1, ny - 1):
                limiter_row(i, segs, psi, flux, limiter, planar)
            for i in prange(1, ny - 1):
                psi_row(
                    i, segs, psi, rate, flux, limiter, moved, psi_next, stats, planar, in_place
                )
            wall_row_stats(0, cur, psi, rate, stats)
            wall_row_stats(ny - 1, cur, psi, rate, stats)
            if with_field:
                for i in prange(ny):
                    field_row(i, psi, rate, moved, i == 0 or i == ny - 1, field, nx)
            record(s, stats, accumulate, prof, series, n)
            # sampled here, not by stopping the call: a call and its Python every ten steps
            # cost more than the sample (episodes.py)
            since = step + 1 - phase
            if every > 0 and since > 0 and since % every == 0:
                sample_rows(psi, level, ep_run, from_start, complete, censored, totals)
            cur, nxt = nxt, cur
            done = s + 1
            if row_bad.any():
                diverged = True
                break
        if done % 2 == 1:
            force[:] = cur
        return done, diverged

    return _steps


def _inlined(dispatcher):
    """The same Python function compiled to be inlined into its caller (with the JIT off,
    NUMBA_DISABLE_JIT=1, a kernel is its Python function)."""
    return njit(**{**JIT_OPTIONS, "inline": "always"})(getattr(dispatcher, "py_func", dispatcher))


_steps_serial = _time_loop(*(_inlined(f) for f in (bond_row, force_row, rate_row, limiter_row,
                                                   psi_row)))  # fmt: skip
_steps_parallel = _time_loop(bond_row, force_row, rate_row, limiter_row, psi_row)


@njit(**JIT_OPTIONS)
def advance_square(lat, scr, bnd, mdl, rec, smp, step0, n_steps):
    """Advance the square lattice by ``n_steps`` steps from step ``step0``, serially.

    ``lat.force`` holds F(step0) on entry and the latest forces on return. Returns the number
    of steps done and whether the forces blew up (any |F| > ``force_limit`` or not finite),
    which ends the call early. ``smp`` is the agglomeration sample (``Sample``).
    """
    return _steps_serial(lat, scr, bnd, mdl, rec, smp, step0, n_steps, False, True, False)


@njit(**PARALLEL_JIT_OPTIONS)
def advance_square_parallel(lat, scr, bnd, mdl, rec, smp, step0, n_steps):
    """:func:`advance_square` with each pass split over rows on Numba's threads (bit-identical
    to it). ``scr.noise``, ``bits`` and ``work`` need one row per Numba thread."""
    return _steps_parallel(lat, scr, bnd, mdl, rec, smp, step0, n_steps, True, True, False)


@njit(**JIT_OPTIONS)
def advance_cubic(lat, scr, bnd, mdl, rec, smp, step0, n_steps):
    """:func:`advance_square` on the cubic lattice (each row flat, module docstring)."""
    return _steps_serial(lat, scr, bnd, mdl, rec, smp, step0, n_steps, False, False, False)


@njit(**PARALLEL_JIT_OPTIONS)
def advance_cubic_parallel(lat, scr, bnd, mdl, rec, smp, step0, n_steps):
    """:func:`advance_cubic` split over rows, as :func:`advance_square_parallel`."""
    return _steps_parallel(lat, scr, bnd, mdl, rec, smp, step0, n_steps, True, False, False)


@njit(**JIT_OPTIONS)
def advance_batch(lat, scr, bnd, mdl, rec, smp, step0, n_steps):
    """Advance a batch of square runs of one lattice and model by ``n_steps``, serially.

    Each row holds the runs' rows interleaved, cell j of run b at ``j runs + b``
    (``mdl.keys``: one noise key per run), every array (ny, runs nx); ``rec`` and ``smp``
    have one row per run. Each run's forces, psi, sums and samples are bit for bit those of
    :func:`advance_square` on it alone: its noise is its own stream
    (``rng.fill_lines_noise``), a cell's neighbours are its own run's (``runs`` cells away,
    ``rows.batch_segments``), and its sums run over its own cells in order. The vector loops
    then run across the runs, over rows ``runs`` times longer, which is what they need on a
    small lattice, and the wrapped first and last columns are vector loops too. Stops at the
    first step any run blows up (the caller reruns the batch's runs alone).
    """
    return _steps_serial(lat, scr, bnd, mdl, rec, smp, step0, n_steps, False, False, True)


#: The driver of each (lattice is cubic, row-parallel).
DRIVERS = {
    (False, False): advance_square,
    (False, True): advance_square_parallel,
    (True, False): advance_cubic,
    (True, True): advance_cubic_parallel,
}

"""A sample of the agglomeration episodes (``agglomeration.EpisodeCounter``), in one pass.

A run takes a sample every ten steps of its window, inside the step kernel's call
(``step._steps``): stopping the kernel for each sample cost a call and its Python every ten
steps, and as NumPy expressions a sample cost as much as a tenth of the ten steps' kernel time
on a 32 x 32 lattice.

An episode that ends is counted in a histogram of lengths (in samples): ``complete[k]`` or
``censored[k]`` episodes of ``k`` samples. Each needs room for the longest possible episode,
the number of samples taken (the caller makes it).
"""

from __future__ import annotations

from numba import njit

from bandsweep._config import JIT_OPTIONS

#: Entries of an EpisodeCounter's ``totals`` (int64): samples taken, cells seen above the level.
SAMPLES, ABOVE = 0, 1


@njit(**JIT_OPTIONS)
def sample_rows(psi, level, run, from_start, complete, censored, totals):
    """Advance the episodes by one sample, ``psi[1:-1] > level`` (cells in C order), for
    ``psi`` of shape (ny, n): the interior rows of a lattice, each flat on the cubic one.

    The state has one row per group of cells, every ``run.shape[0]``-th cell of a row of
    ``psi`` (one group for a single run; one per run of a batch, whose runs are interleaved,
    ``step.advance_batch``):
    ``run`` (int64) is the number of samples of each cell's live episode, ``from_start``
    (bool) whether it has lasted since the first sample; an episode that ends here counts in
    ``censored`` if it began at the first sample, else in ``complete``. ``totals`` counts the
    samples and the cells seen above the level.
    """
    ny, n = psi.shape
    groups = run.shape[0]
    size = n // groups
    for g in range(groups):
        n_above = 0
        g_run, g_start, g_complete, g_censored = run[g], from_start[g], complete[g], censored[g]
        for i in range(1, ny - 1):
            first = (i - 1) * size
            for j in range(size):
                # written out, not a helper per cell: one, even inlined, made a sample ten
                # times slower (21 against 2 us of CPU time at 32 x 32; its arrays' reference
                # counts)
                c = first + j
                now = psi[i, j * groups + g] > level
                length = g_run[c]
                began = g_start[c]
                if length > 0 and not now:
                    if began:
                        g_censored[length] += 1
                    else:
                        g_complete[length] += 1
                g_start[c] = began and now
                g_run[c] = (length + 1) * now
                n_above += now
        totals[g, SAMPLES] += 1
        totals[g, ABOVE] += n_above

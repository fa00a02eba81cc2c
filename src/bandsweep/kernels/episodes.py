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

    ``run`` (int64) is the number of samples of each cell's live episode, ``from_start``
    (bool) whether it has lasted since the first sample; an episode that ends here counts in
    ``censored`` if it began at the first sample, else in ``complete``. ``totals`` counts the
    samples and the cells seen above the level.
    """
    ny, n = psi.shape
    n_above = 0
    for i in range(1, ny - 1):
        first = (i - 1) * n
        for m in range(n):
            # written out, not a helper per cell: one, even inlined, made a sample ten times
            # slower (21 against 2 us of CPU time at 32 x 32; its arrays' reference counts)
            c = first + m
            now = psi[i, m] > level
            length = run[c]
            began = from_start[c]
            if length > 0 and not now:
                if began:
                    censored[length] += 1
                else:
                    complete[length] += 1
            from_start[c] = began and now
            run[c] = (length + 1) * now
            n_above += now
    totals[SAMPLES] += 1
    totals[ABOVE] += n_above

"""One sample of the agglomeration episodes (``agglomeration.EpisodeCounter``), in one pass.

A run takes a sample every ten steps of its window: as NumPy expressions (the ended episodes,
their censoring, the new run lengths) a sample cost as much as a tenth of the ten steps'
kernel time on a 32 x 32 lattice; here it is one loop over the cells.
"""

from __future__ import annotations

from numba import njit

from bandsweep._config import JIT_OPTIONS


@njit(**JIT_OPTIONS)
def take_sample(above, run, from_start, complete, censored):
    """Advance the episodes by one sample ``above`` (bool per cell).

    ``run`` (int64) is the number of samples of each cell's live episode, ``from_start``
    (bool) whether it has lasted since the first sample. An episode that ends here is written
    to ``complete``, or to ``censored`` if it began at the first sample, in cell order (each
    needs room for every cell). Returns (complete ones, censored ones, cells above).
    """
    n_complete = 0
    n_censored = 0
    n_above = 0
    for c in range(above.size):
        now = above[c]
        if run[c] > 0 and not now:
            if from_start[c]:
                censored[n_censored] = run[c]
                n_censored += 1
            else:
                complete[n_complete] = run[c]
                n_complete += 1
            from_start[c] = False
        from_start[c] = from_start[c] and now
        run[c] = run[c] + 1 if now else 0
        n_above += now
    return n_complete, n_censored, n_above

"""Samples of the agglomeration episodes (``agglomeration.EpisodeCounter``), one pass each.

A run takes a sample every ten steps of its window, inside the step kernel's call
(:func:`sample_rows`, from ``step._steps``): stopping the kernel for each sample cost a call
and its Python every ten steps, and as NumPy expressions a sample cost as much as a tenth of
the ten steps' kernel time on a 32 x 32 lattice. :func:`take_sample` takes one given sample.

An episode that ends is counted in a histogram of lengths (in samples): ``complete[k]`` or
``censored[k]`` episodes of ``k`` samples. Each needs room for the longest possible episode,
the number of samples taken (the caller makes it).
"""

from __future__ import annotations

from numba import njit

from bandsweep._config import JIT_OPTIONS

#: Entries of an EpisodeCounter's ``totals`` (int64): samples taken, cells seen above the level.
SAMPLES, ABOVE = 0, 1


@njit(**{**JIT_OPTIONS, "inline": "always"})
def _sample_cell(c, now, run, from_start, complete, censored):
    """Advance cell ``c``'s episode by one sample (``now``: it is above the level).

    ``run`` (int64) is the number of samples of each cell's live episode, ``from_start``
    (bool) whether it has lasted since the first sample; an episode that ends here counts in
    ``censored`` if it began at the first sample, else in ``complete``.
    """
    if run[c] > 0 and not now:
        if from_start[c]:
            censored[run[c]] += 1
        else:
            complete[run[c]] += 1
        from_start[c] = False
    from_start[c] = from_start[c] and now
    run[c] = run[c] + 1 if now else 0


@njit(**JIT_OPTIONS)
def take_sample(above, run, from_start, complete, censored, totals):
    """Advance the episodes by one sample ``above`` (bool per cell); see the module docstring."""
    n_above = 0
    for c in range(above.size):
        _sample_cell(c, above[c], run, from_start, complete, censored)
        n_above += above[c]
    totals[SAMPLES] += 1
    totals[ABOVE] += n_above


@njit(**JIT_OPTIONS)
def sample_rows(psi, level, run, from_start, complete, censored, totals):
    """:func:`take_sample` of ``psi[1:-1] > level`` (cells in C order), for ``psi`` of shape
    (ny, n): the interior rows of a lattice, each flat on the cubic one."""
    ny, n = psi.shape
    n_above = 0
    for i in range(1, ny - 1):
        for m in range(n):
            now = psi[i, m] > level
            _sample_cell((i - 1) * n + m, now, run, from_start, complete, censored)
            n_above += now
    totals[SAMPLES] += 1
    totals[ABOVE] += n_above

"""Agglomerations (section 5): cells filled above 60 percent of capacity, and how long they last.

The paper says agglomerations "sometimes" form and "quickly dissolve". A run samples ``psi``
every :data:`SAMPLE_EVERY` steps of its averaging window; :class:`EpisodeCounter` follows each
interior cell through the samples and measures its *episodes*, maximal runs of consecutive
samples with ``psi > LEVEL``. An episode seen in ``k`` consecutive samples lasts ``k *
SAMPLE_EVERY`` steps (to within one sampling interval either way).

Episodes cut by the window (alive at its first sample, or at its last) are *censored*: their
true lifetime is longer than what was seen. They are counted apart and never mixed into the
lifetime statistics of the complete episodes; their share is reported, and a large share means
the lifetimes are not brief but at least as long as the window.
"""

from __future__ import annotations

import math

import numpy as np

from bandsweep.kernels.episodes import ABOVE, SAMPLES, sample_rows
from bandsweep.measures.metric_specs import names

#: A cell is agglomerated while psi exceeds this (the paper: "above 60 percent of its capacity").
LEVEL = 0.6
#: Steps between two samples of psi: the resolution of the lifetimes. Ten steps is a hundredth
#: of the time a K = 0.1 transport rate needs to move a cell's whole mass, and costs about
#: 0.2 percent of a default run (2 us a sample at 32 x 32, inside the kernel call).
SAMPLE_EVERY = 10

#: The keys of :meth:`EpisodeCounter.metrics`.
METRIC_KEYS = names("agglomeration")


class EpisodeCounter:
    """Episodes of ``above`` (a boolean per cell) over a sequence of samples.

    The episodes that have ended are kept as histograms of their lengths in samples,
    ``complete[k]`` and ``censored[k]`` (``kernels/episodes.py``): the lifetime statistics
    depend only on those counts, and a sample in the step kernel (:meth:`kernel_state`)
    allocates nothing. :meth:`add` takes one given sample.

    Parameters
    ----------
    n_cells : int
        Cells followed (the shape of every sample, flattened).
    every : int
        Steps between samples; lifetimes are reported in steps.
    """

    def __init__(self, n_cells: int, every: int = SAMPLE_EVERY) -> None:
        self.every = int(every)
        self.run = np.zeros(n_cells, dtype=np.int64)  # samples of the episode now alive
        self.from_start = np.ones(n_cells, dtype=bool)  # that episode began at sample 0
        self.complete = np.zeros(1, dtype=np.int64)  # ended, uncensored episodes by length
        self.censored = np.zeros(1, dtype=np.int64)
        self.totals = np.zeros(2, dtype=np.int64)  # samples, cells seen above (episodes.py)

    @property
    def samples(self) -> int:
        return int(self.totals[SAMPLES])

    @property
    def above_total(self) -> int:
        return int(self.totals[ABOVE])

    def kernel_state(self, samples: int) -> tuple[np.ndarray, ...]:
        """The episode state as ``kernels.step.Sample`` takes it (``run``, ``from_start``,
        ``complete``, ``censored``, ``totals``, each a view with one row: the kernel keeps a
        row per run of a batch), with room for ``samples`` more samples."""
        need = self.samples + samples + 1  # the longest episode then possible, and length 0
        if self.complete.size < need:
            more = max(need, 2 * self.complete.size) - self.complete.size
            self.complete = np.concatenate([self.complete, np.zeros(more, dtype=np.int64)])
            self.censored = np.concatenate([self.censored, np.zeros(more, dtype=np.int64)])
        return tuple(a[None] for a in (self.run, self.from_start, self.complete, self.censored,
                                       self.totals))  # fmt: skip

    def add(self, above) -> None:
        """Take one sample: ``above[c]`` is True while cell ``c`` is agglomerated."""
        above = np.asarray(above, dtype=bool).reshape(-1)
        if above.size != self.run.size:
            raise ValueError(f"a sample has {above.size} cells, not {self.run.size}")
        # an episode alive since sample 0 stays left-censored (``from_start``); the sample is
        # the one interior row of a lattice of three, as the kernel's sampler takes it
        rows = np.zeros((3, above.size))
        rows[1] = above
        sample_rows(rows, 0.5, *self.kernel_state(1))

    def metrics(self) -> dict[str, float | int]:
        """Lifetime statistics in steps; NaN where there is nothing to measure.

        ``agglomeration_time_fraction``: mean over samples of the fraction of cells above the
        level. ``agglomeration_episodes``: episodes seen (complete and censored).
        ``agglomeration_censored_fraction``: share of them cut by the window's start or end.
        ``agglomeration_lifetime_mean``, ``_p95``, ``_max``: over the complete episodes.
        ``agglomeration_longest_censored``: the longest censored episode seen (a lower bound
        of its lifetime).
        """
        still_alive = self.run > 0
        lengths = np.arange(self.complete.size)
        complete = np.repeat(lengths, self.complete)
        censored = np.concatenate([np.repeat(lengths, self.censored), self.run[still_alive]])
        n = complete.size + censored.size
        life = complete * self.every
        cells = self.run.size
        return {
            "agglomeration_time_fraction": (
                self.above_total / (self.samples * cells) if self.samples and cells else math.nan
            ),
            "agglomeration_episodes": int(n),
            "agglomeration_censored_fraction": censored.size / n if n else math.nan,
            "agglomeration_lifetime_mean": float(life.mean()) if life.size else math.nan,
            "agglomeration_lifetime_p95": float(np.percentile(life, 95))
            if life.size
            else math.nan,
            "agglomeration_lifetime_max": float(life.max()) if life.size else math.nan,
            "agglomeration_longest_censored": (
                float(censored.max() * self.every) if censored.size else math.nan
            ),
        }


def undefined_episode_metrics() -> dict[str, float | int]:
    """What a run without a valid window (a diverged one) reports."""
    return {key: (0 if key == "agglomeration_episodes" else math.nan) for key in METRIC_KEYS}

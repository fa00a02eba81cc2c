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

from bandsweep.kernels.episodes import take_sample
from bandsweep.metric_specs import names

#: A cell is agglomerated while psi exceeds this (the paper: "above 60 percent of its capacity").
LEVEL = 0.6
#: Steps between two samples of psi: the resolution of the lifetimes. Ten steps is a hundredth
#: of the time a K = 0.1 transport rate needs to move a cell's whole mass, and costs about
#: 3 percent of a default run.
SAMPLE_EVERY = 10

#: The keys of :meth:`EpisodeCounter.metrics`.
METRIC_KEYS = names("agglomeration")


class EpisodeCounter:
    """Episodes of ``above`` (a boolean per cell) over a sequence of samples.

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
        self.complete: list[np.ndarray] = []  # lengths (samples) of ended, uncensored episodes
        self.censored: list[np.ndarray] = []
        self.samples = 0
        self.above_total = 0
        # take_sample's scratch: the episodes that end at a sample, complete and censored
        self._ended = (np.empty(n_cells, dtype=np.int64), np.empty(n_cells, dtype=np.int64))

    def add(self, above) -> None:
        """Take one sample: ``above[c]`` is True while cell ``c`` is agglomerated."""
        above = np.asarray(above, dtype=bool).reshape(-1)
        if above.size != self.run.size:
            raise ValueError(f"a sample has {above.size} cells, not {self.run.size}")
        # an episode alive since sample 0 stays left-censored (``from_start``)
        complete, censored = self._ended
        n_complete, n_censored, n_above = take_sample(
            above, self.run, self.from_start, complete, censored
        )
        if n_complete or n_censored:
            self.complete.append(complete[:n_complete].copy())
            self.censored.append(censored[:n_censored].copy())
        self.samples += 1
        self.above_total += int(n_above)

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
        complete = np.concatenate([*self.complete, np.zeros(0, dtype=np.int64)])
        censored = np.concatenate([*self.censored, self.run[still_alive]])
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

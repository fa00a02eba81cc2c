"""Whether the cells of a row move together: the chatter and the row coherence of a run.

At a small epsilon the penalty's sign-like kick of +-c2 can move more mass per step than the
density differences it corrects, and the x rate of a cell then reverses from one step to the
next: the rows *chatter*, and a time-averaged profile of them (an erf fit with R^2 near 1 to
a mixture of cells moving either way) can look like a band. Two shares, sampled every
:data:`SAMPLE_EVERY` steps of the averaging window on the interior cells (glued wall rows
excluded), tell a band from such a mixture (docs/model.md, "Chatter and row coherence"):

* ``reversal_share``: the share of cells whose x rate changes sign between two consecutive
  steps while moving faster than the transport noise at both (``vx(t - 1) vx(t) < 0`` and
  ``|vx| > NOISE_SIGMAS sigma_psi``);
* ``row_coherence``: the share of cells that do not move against their row: the sign of their
  x rate is that of the row's mean x rate at the same step, or they move no faster than the
  transport noise.

The rate a cell reports includes the transport noise (``sigma_psi``, a normal deviate per cell
and step), so the sign of a cell at rest, or of one in the band's centre moving slower than
the noise, is a coin toss every step. Counted as chatter, it made the row held by static
friction next to a resting wall "reverse" 48-51 percent per step, and a band with K = 0.005
(its wall speed twice sigma_psi) a "mixture" (the independent review, docs/model.md); only
motion above the noise can chatter.

Both are means over the samples: :class:`FlowCounter` accumulates them, the observer that
feeds it (``observers.FlowSampler``) picks the steps.
"""

from __future__ import annotations

import math

import numpy as np

from bandsweep.measures.metric_specs import names

#: Steps between two samples of the flow (each a pair of consecutive steps). 20 samples of a
#: 32 x 32 window of 10000 steps give each share to about 0.003 (the cells of one sample are
#: correlated, so less than their number says), and the 40 extra stops of the time loop cost
#: about 1 percent of the run.
SAMPLE_EVERY = 500

#: A cell moves, for the two shares, when its x rate is above this many standard deviations
#: of the transport noise (the rate of a resting cell is that noise alone: three sigmas leave
#: 0.3 percent of resting cells counted as moving).
NOISE_SIGMAS = 3.0

#: The keys of :meth:`FlowCounter.metrics`.
METRIC_KEYS = names("coherence")


def _row_cells(vx: np.ndarray) -> np.ndarray:
    """The interior rows' x rates, one row of cells per lattice row (either lattice)."""
    return vx[1:-1].reshape(vx.shape[0] - 2, -1)


class FlowCounter:
    """Running sums of the two shares over the samples of a window; ``noise`` is the rate a
    cell must exceed to count as moving (``NOISE_SIGMAS sigma_psi`` in a run)."""

    def __init__(self, noise: float = 0.0) -> None:
        self.noise = float(noise)
        self.before: np.ndarray | None = None  # x rates one step before the sample
        self.reversed = 0.0
        self.coherent = 0.0
        self.samples = 0

    def look_before(self, vx: np.ndarray) -> None:
        """Keep the x rates of the step before a sample."""
        self.before = _row_cells(vx).copy()

    def add(self, vx: np.ndarray) -> None:
        """Take one sample of the x rates ``vx`` (lattice order, glued rows included), one
        step after :meth:`look_before`."""
        if self.before is None:
            raise RuntimeError("a flow sample needs the rates of the step before it")
        now = _row_cells(vx)
        moving = np.abs(now) > self.noise
        flips = (self.before * now < 0.0) & moving & (np.abs(self.before) > self.noise)
        self.reversed += float(np.mean(flips))
        row = np.sign(now.mean(axis=1, keepdims=True))
        self.coherent += float(np.mean((np.sign(now) == row) | ~moving))
        self.samples += 1
        self.before = None

    def metrics(self) -> dict[str, float]:
        """``reversal_share`` and ``row_coherence``, means over the samples (NaN: none)."""
        if not self.samples:
            return undefined_metrics()
        return {
            "reversal_share": self.reversed / self.samples,
            "row_coherence": self.coherent / self.samples,
        }


def undefined_metrics() -> dict[str, float]:
    """What a run without a valid window (a diverged one, or one without samples) reports."""
    return dict.fromkeys(METRIC_KEYS, math.nan)

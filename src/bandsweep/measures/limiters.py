"""Where the mass limits bind: the share of cells, row by row, whose flux a limiter scaled.

The transport rate a cell's forces ask for (eq 6/11) is not what moves: the out-limiter scales
a cell's fluxes so that it gives at most the mass it holds, and the in-limiter scales what a
cell receives so that it takes at most the room it has left (docs/model.md, "4. Mass
transport"; "Where the mass limits bind" has what these shares measured).
Where they bind, the realised mass flux parts from the requested rate, and so do the band
measures taken on either profile (issue 18: at ny = 128 the flux's 10-90 width is 64-66 cells
against 70-71 on the rate). Two shares per row tell a reader where that happens:

* ``out_limited``: the share of the row's cells whose out-limiter bound at the sampled step
  (its x flux is not the x rate it asked for: the factor is exactly 1 otherwise);
* ``in_limited``: the share whose in-limiter bound (its factor is below 1).

Both are read from the kernel's own work arrays after a sampled step, not recomputed: the
out-limited face fluxes and the in-limiter factors of every cell. They are sampled at the
steps of the flow sampler (``coherence.SAMPLE_EVERY``), and averaged over the samples; the
glued wall rows, whose flux is a boundary condition, have none (NaN).
"""

from __future__ import annotations

import math

import numpy as np

from bandsweep.measures.metric_specs import names

#: The keys of :meth:`LimiterCounter.metrics`.
METRIC_KEYS = names("limiters")


def bound_shares(rate_x: np.ndarray, flux_x: np.ndarray, limiter: np.ndarray):
    """Per-row shares of the interior rows' cells whose out-limiter and in-limiter bound.

    ``rate_x`` is the x rate the forces asked for at a step, ``flux_x`` the out-limited x
    flux and ``limiter`` the in-limiter factors of the same step, in lattice order with the
    glued rows (either lattice: the cells of a row are all its cells, on the cubic lattice
    those of every line of the row). The out-limiter is judged on x alone: it scales all of a
    cell's fluxes by one factor, and the x rate, which always includes the transport noise,
    is never exactly 0.

    Returns
    -------
    (np.ndarray, np.ndarray)
        ``(out, in)``, each of length ``ny - 2``, lattice order.
    """
    ny = rate_x.shape[0]
    rate = rate_x[1:-1].reshape(ny - 2, -1)
    flux = flux_x[1:-1].reshape(ny - 2, -1)
    factor = limiter[1:-1].reshape(ny - 2, -1)
    return np.mean(flux != rate, axis=1), np.mean(factor < 1.0, axis=1)


class LimiterCounter:
    """Running per-row sums of :func:`bound_shares` over the samples of a window, for ``ny``
    lattice rows."""

    def __init__(self, ny: int) -> None:
        self.out = np.zeros(ny - 2)
        self.into = np.zeros(ny - 2)
        self.samples = 0

    def add(self, rate_x: np.ndarray, flux_x: np.ndarray, limiter: np.ndarray) -> None:
        """Take one sample: the arrays of one step (:func:`bound_shares`)."""
        out, into = bound_shares(rate_x, flux_x, limiter)
        self.out += out
        self.into += into
        self.samples += 1

    def profiles(self) -> dict[str, np.ndarray]:
        """``{"out_limited", "in_limited"}``: the mean shares of each lattice row over the
        samples, lattice order (row 0 the top wall), NaN at the glued rows and without
        samples."""
        ny = self.out.size + 2
        shares = {}
        for name, sums in (("out_limited", self.out), ("in_limited", self.into)):
            row = np.full(ny, np.nan)
            if self.samples:
                row[1:-1] = sums / self.samples
            shares[name] = row
        return shares

    def metrics(self) -> dict[str, float]:
        """``out_limited_share`` and ``in_limited_share``: the shares over every interior
        cell, mean over the samples (NaN: none)."""
        if not self.samples:
            return undefined_metrics()
        return {
            "out_limited_share": float(self.out.mean()) / self.samples,
            "in_limited_share": float(self.into.mean()) / self.samples,
        }


def undefined_metrics() -> dict[str, float]:
    """What a run without samples (a diverged one) reports."""
    return dict.fromkeys(METRIC_KEYS, math.nan)


def undefined_profiles(ny: int) -> dict[str, np.ndarray]:
    """The profiles of a run without samples (a diverged one): NaN in every row."""
    return LimiterCounter(ny).profiles()

"""The small-epsilon family (issue 18, item 2): where a band forms, where the rows chatter and
where the interior outruns its walls, over the density penalty c2 and the transport scale K.

At a small epsilon (eq 4's regulariser, docs/model.md departure 5) the c2 term is a
sign-like kick of +-c2, so "small epsilon" is a family of readings. Any sweep of the
complete model at epsilon < 1 that crosses at least two values of both c2 and K
(``sweeps/epsilon-family.toml``) is tabled here, one line per point: the chatter and the row
coherence (``bandsweep.measures.coherence``), the interior overshoot, the 10-90 width and the
share of runs that pass the band criterion (``bands.has_band``).
"""

from __future__ import annotations

import numpy as np

from bandsweep.measures.bands import has_band
from bandsweep.paper.tables import Tables

#: The columns a point's line shows, with their digits.
COLUMNS = (
    ("reversal_share", 3), ("row_coherence", 3), ("interior_overshoot", 2),
    ("width_10_90_cells", 1),
)  # fmt: skip


def family_runs(tables: Tables):
    """The runs of the complete model at epsilon < 1 in sweeps whose points cross c2 and K as
    a grid (every pair of at least two values of each: a design that scatters its points over
    parameter space, as the claims search does, is not a map of this family)."""
    runs = tables.runs
    small = (runs["model"] == "complete").to_numpy() & (runs["epsilon"].to_numpy(float) < 1.0)
    rows = runs[small]
    grids = []
    for sweep, g in rows.groupby("sweep", sort=True):
        n_c2, n_k = g["c2"].nunique(), g["K"].nunique()
        pairs = len(g[["c2", "K"]].drop_duplicates())
        if n_c2 >= 2 and n_k >= 2 and pairs == n_c2 * n_k:
            grids.append(sweep)
    return rows[rows["sweep"].isin(grids)]


def _mean(values, digits: int) -> str:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return f"{x.mean():.{digits}f}" if x.size else "n/a"


def family_markdown(tables: Tables) -> list[str]:
    """One line per (sweep, epsilon, F2/F1, c2, K): means over the replicates that ran ok
    (the 10-90 width "n/a" where no run has one: a step between two rows, or no transition),
    and the share of all of them that pass the band criterion."""
    rows = family_runs(tables)
    if rows.empty:
        return []
    lines = [
        "| sweep | epsilon | F2/F1 | c2 | K | n | reversal | coherence | overshoot | "
        "10-90 (cells) | band |",
        "| --- |" + " --- |" * 10,
    ]
    rows = rows.assign(passes_band=has_band(rows))
    keys = ["sweep", "epsilon", "wall_ratio", "c2", "K"]
    for (sweep, eps, ratio, c2, k), g in rows.groupby(keys, sort=True):
        ok = g[g["status"] == "ok"]
        share = float(g["passes_band"].mean())
        cells = [_mean(ok[c], d) for c, d in COLUMNS]
        lines.append(
            f"| `{sweep}` | {eps:g} | {ratio:g} | {c2:g} | {k:g} | {len(ok)}/{len(g)} | "
            + " | ".join(cells)
            + f" | {share:.2f} |"
        )
    return lines

"""Sweep files in one namespace: their types and run ids (:mod:`.definition`), reading a file
(:mod:`.parse`) and expanding it into an explicit run table (:mod:`.grid`).

The format of a sweep file is in ``docs/sweeps.md`` (and :mod:`.parse`). Every mistake is
reported as a :class:`SweepError` naming the file, the key and the value, before any run
starts. A run is identified by a content-addressed ``run_id`` and seeded from it, so results
never depend on the order, the worker or on other points of the grid.
"""

from bandsweep.sweep.definition import (
    LATER_FIELDS_OMITTED_AT,
    RATIO_SEPARATOR,
    RUN_ID_HEX_CHARS,
    RUN_ID_SCHEME,
    SQUARE_ONLY_DEFAULTS,
    TOP_LEVEL_KEYS,
    Axis,
    Run,
    Sweep,
    SweepError,
    canonical_json,
    run_id,
    run_seed,
)
from bandsweep.sweep.grid import expand, n_runs, points, run_table
from bandsweep.sweep.parse import load_sweep, parse_sweep

__all__ = [
    "LATER_FIELDS_OMITTED_AT",
    "RATIO_SEPARATOR",
    "RUN_ID_HEX_CHARS",
    "RUN_ID_SCHEME",
    "SQUARE_ONLY_DEFAULTS",
    "TOP_LEVEL_KEYS",
    "Axis",
    "Run",
    "Sweep",
    "SweepError",
    "canonical_json",
    "expand",
    "load_sweep",
    "n_runs",
    "parse_sweep",
    "points",
    "run_id",
    "run_seed",
    "run_table",
]

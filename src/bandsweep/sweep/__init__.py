"""Parameter sweeps: sweep files (:mod:`.spec`), execution (:mod:`.runner`), the Parquet store
and its loaders (:mod:`.store`), and summaries over replicates (:mod:`.summarize`)."""

from bandsweep.sweep.runner import run_sweep as _run_sweep
from bandsweep.sweep.spec import Run, Sweep, SweepError, expand, load_sweep, run_id, run_table
from bandsweep.sweep.store import load, load_failures, load_profiles, load_snapshots

__all__ = [
    "Run",
    "Sweep",
    "SweepError",
    "expand",
    "load",
    "load_failures",
    "load_profiles",
    "load_snapshots",
    "load_sweep",
    "run_id",
    "run_sweep",
    "run_table",
]


def run_sweep(sweep, out, **options):
    """Run a sweep into a directory (see :func:`bandsweep.sweep.runner.run_sweep`)."""
    return _run_sweep(sweep, out, **options)

"""bandsweep: simulate and map shear bands of the arch lattice model of dense granular matter.

>>> import bandsweep
>>> result = bandsweep.simulate(bandsweep.Params(nx=16, ny=16, steps=400, warmup=200))
>>> result.status
'ok'
"""

from bandsweep import _config  # noqa: F401  (sets Numba's cache directory before numba loads)
from bandsweep._version import __version__
from bandsweep.engine.params import Params, ParamsError
from bandsweep.simulation.batch import simulate_batch
from bandsweep.simulation.result import Result
from bandsweep.simulation.run import simulate

__all__ = [
    "Params", "ParamsError", "Result", "__version__", "load", "load_dataset", "load_fields",
    "load_profiles", "load_snapshots", "load_zones", "simulate", "simulate_batch",
]  # fmt: skip


def load(path, *, failed=False):
    """Metrics table of a sweep directory as a DataFrame (one row per run; with ``failed``,
    also the latest failed attempt of each run without a result)."""
    from bandsweep.sweep import store  # deferred: pandas, pyarrow

    return store.load(path, failed=failed)


def load_profiles(path):
    """Profiles table of a sweep directory, long format, keyed by ``run_id``."""
    from bandsweep.sweep import store  # deferred: pandas, pyarrow

    return store.load_profiles(path)


def load_snapshots(path):
    """Snapshots table of a sweep directory (vx, vy, psi per cell and step), long format."""
    from bandsweep.sweep import store  # deferred: pandas, pyarrow

    return store.load_snapshots(path)


def load_fields(path):
    """Split-bottom velocity fields of a sweep directory (vx, density, flux per height and
    line z, averaged along x and over time), long format, keyed by ``run_id``."""
    from bandsweep.sweep import store  # deferred: pandas, pyarrow

    return store.load_fields(path)


def load_zones(path):
    """Split-bottom shear-zone fits of a sweep directory (centre and width across the splits
    at each height, with bootstrap errors), keyed by ``run_id`` and ``height``."""
    from bandsweep.sweep import store  # deferred: pandas, pyarrow

    return store.load_zones(path)


def load_dataset(path, table="profiles"):
    """Profiles (or ``table="snapshots"``) of a sweep directory as an ``xarray.Dataset``:
    dimensions ``run`` and ``y`` (``step``, ``i``, ``j``), the swept parameters indexed
    coordinates of ``run`` (see :func:`bandsweep.sweep.dataset.load_dataset`; needs the ``xarray``
    extra)."""
    from bandsweep.sweep.dataset import load_dataset as _load_dataset  # deferred: pandas, pyarrow

    return _load_dataset(path, table)

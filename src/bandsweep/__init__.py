"""bandsweep: simulate and map shear bands of the arch lattice model of dense granular matter.

>>> import bandsweep
>>> result = bandsweep.simulate(bandsweep.Params(nx=16, ny=16, steps=400, warmup=200))
>>> result.status
'ok'
"""

from importlib.metadata import PackageNotFoundError, version

from bandsweep import _config  # noqa: F401  (sets Numba's cache directory before numba loads)
from bandsweep.params import Params
from bandsweep.result import Result
from bandsweep.run import simulate

try:
    __version__ = version("bandsweep")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = [
    "Params", "Result", "__version__", "load", "load_profiles", "load_snapshots", "simulate"
]  # fmt: skip


def load(path):
    """Metrics table of a sweep directory as a DataFrame (one row per run)."""
    from bandsweep.sweep.store import load as _load

    return _load(path)


def load_profiles(path):
    """Profiles table of a sweep directory, long format, keyed by ``run_id``."""
    from bandsweep.sweep.store import load_profiles as _load_profiles

    return _load_profiles(path)


def load_snapshots(path):
    """Snapshots table of a sweep directory (vx, vy, psi per cell and step), long format."""
    from bandsweep.sweep.store import load_snapshots as _load_snapshots

    return _load_snapshots(path)

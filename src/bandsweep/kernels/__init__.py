"""Numba kernels of the arch model: small functions over arrays that validate nothing.

The public wrappers (:mod:`bandsweep.stepper`, :mod:`bandsweep.run`) validate parameters,
allocate the state and call these. Importing this package sets up Numba's cache directory
first (:mod:`bandsweep._config`).
"""

from bandsweep import _config  # noqa: F401  (must run before numba is imported)

"""Numba settings in one place.

Where compiled kernels are cached is left to Numba (``cache=True``): next to the kernels'
sources in ``__pycache__`` when that is writable (an editable or user install), else Numba's
per-user cache directory (``numba.core.caching.UserWideCacheLocator``), or ``NUMBA_CACHE_DIR``
when the user sets it. bandsweep itself sets no environment variable: importing it must not
move the cache of the user's own Numba functions. Sweeps compile (or load) the kernels once in
the parent before starting workers, so workers only ever load the cache.
"""

from __future__ import annotations

# Options for every kernel. fastmath stays off: the kernels must agree with the NumPy reference
# to 1e-12 and give bit-identical results on every worker; error_model="numpy" drops the
# ZeroDivisionError checks from the inner loops (no kernel divides by a value that can be 0).
JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
PARALLEL_JIT_OPTIONS = {**JIT_OPTIONS, "parallel": True}
# The FMA peak of ``bandsweep bench`` (``kernels.flops.fma_chains``): a * x + b may be contracted
# into one fused multiply-add there, and only there.
PEAK_JIT_OPTIONS = {**JIT_OPTIONS, "fastmath": {"contract"}}

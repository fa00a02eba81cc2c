"""Numba settings in one place, and a writable on-disk cache for compiled kernels.

Importing this module before Numba points Numba's cache at a per-user directory unless the user
chose one (``NUMBA_CACHE_DIR``): an installed package's ``__pycache__`` may not be writable, and
every worker process of a sweep should load the kernels compiled once rather than compile them.
"""

from __future__ import annotations

import os
from pathlib import Path


def _default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bandsweep" / "numba"


if "NUMBA_CACHE_DIR" not in os.environ:
    try:
        _cache = _default_cache_dir()
        _cache.mkdir(parents=True, exist_ok=True)
        os.environ["NUMBA_CACHE_DIR"] = str(_cache)
    except OSError:  # read-only home: Numba falls back to its own default
        pass

# Options for every kernel. fastmath stays off: the kernels must agree with the NumPy reference
# to 1e-12 and give bit-identical results on every worker; error_model="numpy" drops the
# ZeroDivisionError checks from the inner loops (no kernel divides by a value that can be 0).
JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
PARALLEL_JIT_OPTIONS = {**JIT_OPTIONS, "parallel": True}

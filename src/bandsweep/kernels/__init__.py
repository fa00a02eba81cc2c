"""Numba kernels of the arch model: small functions over arrays that validate nothing.

The public wrappers (:mod:`bandsweep.engine.stepper`, :mod:`bandsweep.simulation.run`) validate
parameters, allocate the state and call these. Importing this package sets up Numba's cache
directory first (:mod:`bandsweep._config`), and drops the kernels' cached machine code when any
kernel source changed (:func:`drop_stale_cache`).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from bandsweep import _config  # noqa: F401  (must run before numba is imported)

#: The file beside the in-tree cache that holds the fingerprint of the kernel sources.
STAMP = "bandsweep-kernels.sha256"


def drop_stale_cache(package: Path = Path(__file__).parent) -> bool:
    """Delete the cached kernels of ``package`` when its sources changed since they were cached.

    Numba checks a cached function against its own source file only, but a cached function
    carries the code of every function it calls (numba/numba#1833): ``step.py``'s drivers
    inline ``rows.py``'s loops, which inline ``cell.py``'s physics. An edit of ``cell.py``
    alone would leave the drivers running the old physics from the cache, silently. A
    fingerprint of all the package's sources, kept beside the in-tree cache
    (``__pycache__``), drops the cache files when any source changes. Where that directory is
    not writable Numba caches per user, keyed by each file's path and time stamp, which an
    install renews; nothing is done there. One race is left: a process that imported the
    older sources and is still compiling can write its cache after a newer process wrote the
    stamp; after editing a kernel while such a process runs, delete ``__pycache__``.
    Returns whether files were dropped.
    """
    digest = hashlib.sha256()
    for source in sorted(package.glob("*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    cache = package / "__pycache__"
    stamp = cache / STAMP
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass  # no stamp yet (a new checkout) or none readable: start afresh
    try:
        cache.mkdir(exist_ok=True)
        stale = [p for p in cache.iterdir() if p.suffix in (".nbi", ".nbc")]
        for path in stale:
            path.unlink(missing_ok=True)
        partial = cache / f".{STAMP}.{os.getpid()}"
        partial.write_text(digest.hexdigest())
        partial.replace(stamp)  # atomic: a concurrent import reads the old stamp or the new
    except OSError:
        return False  # a read-only install: Numba's per-user cache is used instead
    return bool(stale)


drop_stale_cache()

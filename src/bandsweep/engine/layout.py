"""Lattice arrays that start at staggered places within a 4 KiB page.

A step reads some arrays and writes others at the same cell index. Where two of them start at
the same offset within a page (large allocations usually do: each is a fresh mapping, 16 bytes
in), or a few bytes apart, the CPU takes loads for dependents of earlier stores to the other
array (4K aliasing: it compares the low 12 address bits first) and waits. How the arrays happen
to lie then moves the square lattice's speed by 5-7% at 128 x 128 and 512 x 512, from one
process to the next. Giving each array its own slot, 320 bytes (five cache lines) apart, takes
the best of those layouts every time. Only where the data lies changes, never a value.
"""

from __future__ import annotations

import numpy as np

#: Bytes between the starts of consecutive slots, and of slot 0 past a page boundary.
SLOT_BYTES = 320
FIRST_BYTES = 64
PAGE = 4096


def staggered(shape: tuple[int, ...], slot: int, dtype: type | np.dtype = np.float64,
              fill: float = 0.0) -> np.ndarray:  # fmt: skip
    """A C-contiguous array of ``shape`` filled with ``fill`` that starts ``slot`` slots into
    a page (module docstring)."""
    dt = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
    buf = np.empty(nbytes + PAGE, dtype=np.uint8)
    start = (FIRST_BYTES + slot * SLOT_BYTES - buf.ctypes.data) % PAGE
    a = buf[start : start + nbytes].view(dt).reshape(shape)
    a[...] = fill
    return a

"""The noise generator's loops as Numba compiles them for this process's target.

Compiles ``kernels.rng.fill_row_noise`` afresh (cached code cannot be inspected) and prints,
for each loop of more than 20 instructions, how many of them work on ymm / zmm registers, how
many are scalar int -> double conversions (``cvtsi2sd``: AVX2 has no vector one for 64-bit
integers) and gathers (``vgather``, AVX-512 or fast-gather targets). Run it for the host and
for haswell (docs/performance.md, "The noise on AVX2")::

    python benchmarks/noise_asm.py
    env $(python -c "from bandsweep import bench; print(' '.join(f'{k}={v}' for k, v in
        bench.avx2_environment().items()))") python benchmarks/noise_asm.py
"""

from __future__ import annotations

import re
import warnings

import numpy as np
from numba import njit

from bandsweep._config import JIT_OPTIONS
from bandsweep.cli.bench import numba_target
from bandsweep.kernels import rng

BRANCH = re.compile(r"\tj(ne|b|a|l|g)\t(\.LBB\S+)")


def loops(asm: str, smallest: int = 20) -> list[tuple[str, list[str]]]:
    """(label, body) of every backward branch's loop in ``asm`` longer than ``smallest``."""
    lines = asm.splitlines()
    where = {line.rstrip(":"): n for n, line in enumerate(lines) if line.startswith(".LBB")}
    found = []
    for n, line in enumerate(lines):
        match = BRANCH.search(line)
        if match and where.get(match.group(2), n) < n:
            body = [x for x in lines[where[match.group(2)] + 1 : n + 1] if x.startswith("\t")]
            if len(body) > smallest:
                found.append((match.group(2), body))
    return found


def main() -> None:
    kernel = njit(**{**JIT_OPTIONS, "cache": False})(rng.fill_row_noise.py_func)
    kernel(np.uint64(1), np.empty(8, dtype=np.uint64), np.empty(8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        asm = kernel.inspect_asm(kernel.signatures[0])
    print(f"Numba target {numba_target()['cpu_name']}: fill_row_noise's loops")
    for label, body in loops(asm):
        count = {
            "ymm/zmm": sum(bool(re.search(r"%[yz]mm", x)) for x in body),
            "cvtsi2sd": sum("cvtsi2sd" in x for x in body),
            "vgather": sum("vgather" in x for x in body),
            "vpsllvq": sum("vpsllvq" in x for x in body),
            "vmulpd": sum("vmulpd" in x for x in body),
            "vpmuludq": sum("vpmuludq" in x for x in body),
        }
        print(f"  {label:10s} {len(body):4d} instructions: " + ", ".join(
            f"{v} {k}" for k, v in count.items() if v))  # fmt: skip


if __name__ == "__main__":
    main()

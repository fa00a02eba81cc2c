"""Shared test settings: one tolerance for kernel-versus-reference comparisons."""

import sys
from pathlib import Path

import numba
import pytest

# tests/naive.py is imported as a plain module by the kernel tests and the benchmarks
sys.path.insert(0, str(Path(__file__).parent))

#: Kernel against the NumPy reference (tests/naive.py). The two use the same noise and the same
#: elementary functions in the same order, so in practice they agree to the last bit; 1e-12
#: is the contract.
KERNEL_RTOL = 1e-12
KERNEL_ATOL = 1e-12

#: The coverage job runs the kernels as Python (NUMBA_DISABLE_JIT=1, .ci/run), some hundred
#: times slower than compiled. There a kernel-against-reference test runs a fifth of its steps,
#: which executes the same kernel lines (the job's coverage figure checks that), and a test of
#: the reference, which runs no kernel line that the comparisons do not, is skipped: the
#: compiled suite runs both in full.
NO_JIT = bool(numba.config.DISABLE_JIT)
reference_only = pytest.mark.skipif(
    NO_JIT, reason="NUMBA_DISABLE_JIT: a test of the reference, no kernel line of its own"
)


def steps(n: int) -> int:
    """``n`` steps, or ``n // 5`` under NUMBA_DISABLE_JIT (see :data:`NO_JIT`)."""
    return n // 5 if NO_JIT else n

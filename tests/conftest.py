"""Shared test settings: one tolerance for kernel-versus-reference comparisons."""

import sys
from pathlib import Path

# tests/naive.py is imported as a plain module by the kernel tests and the benchmarks
sys.path.insert(0, str(Path(__file__).parent))

#: Kernel against the NumPy reference (tests/naive.py). The two use the same noise and the same
#: elementary functions in the same order, so in practice they agree to the last bit; 1e-12
#: is the contract.
KERNEL_RTOL = 1e-12
KERNEL_ATOL = 1e-12

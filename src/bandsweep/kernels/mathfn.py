"""Elementary functions the kernels can vectorise.

Calls into the C library's ``exp`` and ``log`` cannot be vectorised by LLVM, and each cell and
step needs two of each (the density penalty of eqs 7-10, the transport rates of eq 6/11): as
library calls they cost as much as the rest of the step. These are fdlibm's algorithms (Sun
Microsystems, 1993; errors below 1 ulp) restricted to the arguments the model uses, written as
plain arithmetic and selects:

- ``exp_unit(x)`` for 0 <= x <= 1 (|psi_a - psi_b| with 0 <= psi <= 1);
- ``log_ge1(y, scratch, out)`` for finite y >= 1 (1 + k_f |F_R|), on arrays, since taking the
  exponent apart needs a bit view of the array.

The NumPy reference (``tests/naive.py``) calls the same code (``exp_unit_ufunc``,
``log_ge1_array``), so kernel and reference agree bit for bit; ``tests/test_mathfn.py`` checks
both against NumPy.
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize

from bandsweep._config import JIT_OPTIONS

_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_HALF_LN2 = 0.5 * 6.93147180559945309417e-01
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08


@njit(inline="always", **JIT_OPTIONS)
def exp_unit(x):
    """e**x for 0 <= x <= 1 (fdlibm's algorithm, branch-free), accurate to 1 ulp."""
    k = 1.0 if x > _HALF_LN2 else 0.0
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    return y * (1.0 + k)  # times 2**k, exact


@vectorize(["float64(float64)"], cache=True)
def exp_unit_ufunc(x):
    """``exp_unit`` as a NumPy ufunc (for the reference implementation and the tests)."""
    return exp_unit(x)


_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_SQRT2 = 1.4142135623730951
_MANTISSA = np.uint64((1 << 52) - 1)
_ONE_BITS = np.uint64(0x3FF0000000000000)
_S52 = np.uint64(52)


@njit(**JIT_OPTIONS)
def log_ge1(y, scratch, out):
    """out[k] = ln(y[k]) for finite y[k] >= 1 (fdlibm's algorithm, branch-free), to 1 ulp.

    ``scratch`` is a uint64 array of the same length. y = 2**e m with m in [1, 2), moved to
    [sqrt(2)/2, sqrt(2)) so that f = m - 1 is small; ln(1 + f) from the odd series in
    s = f / (2 + f).
    """
    y_bits = y.view(np.uint64)
    for k in range(y.size):
        b = y_bits[k]
        scratch[k] = (b & _MANTISSA) | _ONE_BITS
        out[k] = np.float64(np.int64(b >> _S52) - 1023)
    mantissa = scratch.view(np.float64)
    for k in range(y.size):
        m = mantissa[k]
        big = m > _SQRT2
        m = 0.5 * m if big else m  # exact
        dk = out[k] + (1.0 if big else 0.0)
        f = m - 1.0
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
        t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
        r = t2 + t1
        hfsq = 0.5 * f * f
        out[k] = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)


def log_ge1_array(y: np.ndarray) -> np.ndarray:
    """``log_ge1`` on any array (for the reference implementation and the tests)."""
    flat = np.ascontiguousarray(y, dtype=np.float64).ravel()
    out = np.empty_like(flat)
    log_ge1(flat, np.empty(flat.size, dtype=np.uint64), out)
    return out.reshape(np.shape(y))


def max_ulp_error(ours: np.ndarray, ref: np.ndarray) -> float:
    """Largest difference between two arrays in units of the last place of ``ref``."""
    return float(np.max(np.abs(ours - ref) / np.spacing(np.abs(ref))))

"""Counter-based Gaussian noise: every draw is a pure function of (seed, step, row, cell, term).

Why counter-based: a run's noise must not depend on which worker ran it, on the order in which
cells are visited, or on how many threads split a lattice. Each draw is

    bits = mix64(row_key(seed_key, step, row) + (term * nx + j + 1) * GOLDEN)
    eta  = ziggurat(bits)

``mix64`` is the SplitMix64 finaliser (Steele, Lea and Flood 2014): SplitMix64 is exactly
``mix64(state + n * GOLDEN)``, so within a row the draws are a SplitMix64 stream, which passes
BigCrush. The row key is itself two mixing rounds of (seed, step, row), so different rows, steps
and seeds start at unrelated points of that stream.

The normal variate uses the 256-layer ziggurat of Marsaglia and Tsang (2000) in the layout NumPy
uses (8 bits for the layer, 1 for the sign, 52 for the abscissa). The rare slow path (wedges and
tail, about 1.2 percent of draws) takes further bits from ``mix64`` of the previous ones, so it
stays a function of the same counter.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.core.extending import overload
from numba.cpython.unsafe.numbers import trailing_zeros

from bandsweep._config import JIT_OPTIONS

# Draws per interior cell and step: four edge forces (eqs 2-5 / 7-10) and two transport
# directions (eq 6 / 11).
NDRAW = 6
TERM_XP, TERM_XM, TERM_YP, TERM_YM, TERM_PSI_X, TERM_PSI_Y = range(NDRAW)
# The cubic lattice draws the square lattice's six terms first, then its eight extra face
# components and the z transport (docs/model.md, "The cubic lattice"), in one stream per row i
# whose draw term * nz * nx + k * nx + j goes to cell (i, k, j): one cell thick, it is the
# square lattice's noise.
NDRAW_CUBIC = 15
TERM_XF, TERM_XB, TERM_YF, TERM_YB, TERM_ZU, TERM_ZD, TERM_ZR, TERM_ZL, TERM_PSI_Z = range(
    NDRAW, NDRAW_CUBIC
)

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_GAMMA_ROW = np.uint64(0xD1B54A32D192ED03)
_GAMMA_RETRY = np.uint64(0xDA942042E4DD58B5)
_SEED_SALT = np.uint64(0x5851F42D4C957F2D)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_BYTE = np.uint64(0xFF)
_MASK52 = np.uint64((1 << 52) - 1)
_S8, _S9, _S11, _ONE = np.uint64(8), np.uint64(9), np.uint64(11), np.uint64(1)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def _ziggurat_tables(n: int = 256, r: float = 3.6541528853610088, v: float = 4.92867323399e-3):
    """Layer tables for a 52-bit abscissa (Marsaglia and Tsang 2000, ``zigset``)."""
    m1 = 2.0**52
    k = np.zeros(n)
    w = np.zeros(n)
    f = np.zeros(n)
    x = r
    q = v / np.exp(-0.5 * x * x)
    k[0] = (x / q) * m1
    w[0] = q / m1
    w[n - 1] = x / m1
    f[0] = 1.0
    f[n - 1] = np.exp(-0.5 * x * x)
    t = x
    for i in range(n - 2, 0, -1):
        x = np.sqrt(-2.0 * np.log(v / x + np.exp(-0.5 * x * x)))
        k[i + 1] = (x / t) * m1
        t = x
        f[i] = np.exp(-0.5 * x * x)
        w[i] = x / m1
    return np.floor(k).astype(np.uint64), w, f, r


_KI, _WI, _FI, _ZIG_R = _ziggurat_tables()
_ZIG_INV_R = 1.0 / _ZIG_R
# fill_row_noise's fast path: the layer's width signed, indexed by the low 9 bits (layer, sign)
_WI_SIGNED = np.concatenate((_WI, -_WI))
_LAYER_SIGN = np.uint64(0x1FF)
# the bits of the double 2**52: OR-ed with an integer below 2**52 they are 2**52 + that integer
_EXP52 = np.uint64(0x4330000000000000)
_TWO52 = 4503599627370496.0  # 2**52
# ... so the rectangle's edge k[layer] < 2**52 as the double 2**52 + k, by the same 9-bit index
# as the width: rabs < k exactly when 2**52 + rabs < 2**52 + k (both exact)
_KI_EXP52 = (np.concatenate((_KI, _KI)) | _EXP52).view(np.float64)
_ZERO = np.uint64(0)
_BLOCK = 64  # fill_row_noise's fast path marks its slow draws in one 64-bit word per block
_PICKS = 4  # slow draws taken out of a block's word without a branch (0.95 on average)


@njit(inline="always", **JIT_OPTIONS)
def mix64(z):
    """SplitMix64 finaliser: a bijection of uint64 with full avalanche."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(**JIT_OPTIONS)
def _seed_key(seed):
    return mix64(seed ^ _SEED_SALT)


def seed_key(seed: int) -> np.uint64:
    """The 64-bit key of a run's noise, from its integer seed in [0, 2**64).

    Returned as ``np.uint64``: a plain Python int below 2**63 would reach a kernel typed as
    int64, and Numba would then do the key arithmetic in float64.
    """
    return np.uint64(_seed_key(np.uint64(seed)))


@njit(inline="always", **JIT_OPTIONS)
def row_key(key, step, row):
    """Key of the draws of one lattice row at one time step."""
    h = mix64(key + np.uint64(step + 1) * GOLDEN)
    return mix64(h ^ (np.uint64(row + 1) * _GAMMA_ROW))


@njit(inline="always", **JIT_OPTIONS)
def _unit(bits):
    """A double in [0, 1) from the top 53 bits."""
    return np.float64(bits >> _S11) * _TO_UNIT


@njit(**JIT_OPTIONS)
def _normal_slow(bits):
    # Wedge or tail of the ziggurat: retry with bits derived from the previous ones. As
    # Marsaglia and Tsang write it (and tests/naive_rng.py): x = +-rabs w[idx], accepted in the
    # rectangle; layer 0 is the tail; else bits = mix64(bits + G), x accepted under the curve,
    # else bits = mix64(bits + G) and start again. Almost half the wedge tests fail, and then
    # the retry almost always lands in a rectangle: so the retry's rectangle test is made
    # before the wedge test's outcome is known, and the two common outcomes are one
    # predictable branch (half as long a call: 13 against 28 ns per slow draw on znver3).
    while True:
        idx = bits & _BYTE
        rabs = (bits >> _S9) & _MASK52
        x = np.float64(rabs) * _WI_SIGNED[bits & _LAYER_SIGN]
        if rabs < _KI[idx]:
            return x
        if idx == 0:
            sign = (bits >> _S8) & _ONE
            extra = bits
            while True:
                extra = mix64(extra + _GAMMA_RETRY)
                xx = -_ZIG_INV_R * np.log1p(-_unit(extra))
                extra = mix64(extra + _GAMMA_RETRY)
                yy = -np.log1p(-_unit(extra))
                if yy + yy > xx * xx:
                    return -(_ZIG_R + xx) if sign else _ZIG_R + xx
        wedge = mix64(bits + _GAMMA_RETRY)
        inside = (_FI[idx - 1] - _FI[idx]) * _unit(wedge) + _FI[idx] < np.exp(-0.5 * x * x)
        bits = mix64(wedge + _GAMMA_RETRY)
        retry_rabs = (bits >> _S9) & _MASK52
        retry = np.float64(retry_rabs) * _WI_SIGNED[bits & _LAYER_SIGN]
        if inside | (retry_rabs < _KI[bits & _BYTE]):
            return x if inside else retry


@njit(inline="always", **JIT_OPTIONS)
def normal(bits):
    """Standard normal variate from 64 random bits (ziggurat fast path inline)."""
    idx = bits & _BYTE
    rabs = (bits >> _S9) & _MASK52
    if rabs < _KI[idx]:
        x = np.float64(rabs) * _WI[idx]
        return -x if (bits >> _S8) & _ONE else x
    return _normal_slow(bits)


def _lowest_bit(word):
    """Position of the lowest set bit of a uint64 (64 for 0), without Numba (NUMBA_DISABLE_JIT)."""
    return np.uint64((int(word) & -int(word)).bit_length() - 1 if word else 64)


@overload(_lowest_bit, jit_options={"inline": "always"})
def _lowest_bit_jit(word):
    # compiled: LLVM's cttz, one tzcnt (numba.cpython.unsafe.numbers.trailing_zeros)
    return lambda word: np.uint64(trailing_zeros(word))


@njit(**JIT_OPTIONS)
def fill_row_noise(rkey, bits, out):
    """Fill ``out[term * nx + j]`` with the draws of one row, ``out.size = NDRAW * nx``.

    Draw k of the row is ``normal(mix64(rkey + (k + 1) * GOLDEN))``, bit for bit. ``bits`` is
    scratch space of the same length. Written so that both loops vectorise on AVX2 as on
    AVX-512 (docs/performance.md, "The noise on AVX2"):

    - the counter is stepped by adding GOLDEN, not multiplied (a 64-bit vector multiply is
      three 32-bit ones on AVX2);
    - ``float64(rabs)`` is made without an integer -> double conversion (x86 has a vector one
      only with AVX-512DQ; without it the ziggurat loop compiled to scalar code): the hashing
      loop ORs the 52-bit abscissa into the mantissa of 2**52 and stores those bits in ``out``,
      which read as a double is 2**52 + rabs exactly; the fast path subtracts 2**52, and tests
      the rectangle on that double against 2**52 + k;
    - the sign is the table's: ``x * -w == -(x * w)`` exactly; the hashing loop leaves in
      ``bits`` only the 9-bit index (layer, sign) of both tables, so the fast path's emulated
      gathers load it once per draw;
    - the fast path marks its slow draws (1.5 percent, those outside their layer's rectangle)
      as bits of one word per block of 64 draws, which a vector OR reduces; the first four of
      a block are taken out of the word without a branch (``tzcnt``) into a list at the front
      of ``bits``, so one loop redoes the row's slow draws: the mispredicted exits of a loop
      per block (or of a test per group of words) cost more than the draws themselves.
    """
    n = out.size
    mantissa = out.view(np.uint64)
    counter = np.uint64(rkey)
    for k in range(n):
        counter += GOLDEN  # rkey + (k + 1) * GOLDEN
        b = mix64(counter)
        bits[k] = b & _LAYER_SIGN
        mantissa[k] = ((b >> _S9) & _MASK52) | _EXP52
    slow = _fast_path(bits, out)
    for p in range(slow):
        k = bits[p]
        out[k] = _normal_slow(mix64(np.uint64(rkey) + (k + _ONE) * GOLDEN))


@njit(inline="always", **JIT_OPTIONS)
def _fast_path(bits, out):
    """The ziggurat's fast path over hashed draws (:func:`fill_row_noise`), in place; returns
    how many draws need the slow path, their positions in ``bits[:slow]``."""
    n = out.size
    # unsigned indices: a signed one would make LLVM wrap negative ones and not vectorise
    slow = _ZERO  # bits[:slow] are the slow draws' positions; never past a consumed block
    for block in range((n + _BLOCK - 1) // _BLOCK):
        start = np.uint64(block * _BLOCK)
        end = np.uint64(min(block * _BLOCK + _BLOCK, n))
        outside = _ZERO
        for k in range(start, end):
            layer_sign = bits[k]
            shifted = out[k]  # 2**52 + rabs
            out[k] = (shifted - _TWO52) * _WI_SIGNED[layer_sign]
            outside |= np.uint64(shifted >= _KI_EXP52[layer_sign]) << (k - start)
        last = end - _ONE
        for _ in range(_PICKS):
            # with no bit left this writes a spare slot that the next position overwrites;
            # when every draw so far was slow, last at last, which is then its right value
            bits[min(slow, last)] = min(start + _lowest_bit(outside), last)
            slow += np.uint64(outside != _ZERO)
            outside &= outside - _ONE
        while outside:
            bits[slow] = start + _lowest_bit(outside)
            slow += _ONE
            outside &= outside - _ONE
    return slow


@njit(**JIT_OPTIONS)
def fill_lines_noise(rkeys, bits, out):
    """Fill ``out`` with the draws of one row of a batch of runs, interleaved: cell j of run
    g is ``m = j runs + g`` (``runs = rkeys.size``), and ``out[term n + m]`` (``n`` cells in
    the row) is the draw ``out[term nx + j]`` that :func:`fill_row_noise` makes for run g
    alone, keyed by its row key ``rkeys[g]``, bit for bit. Draw k of every run lies at
    ``k runs + g``: one hashing loop over the runs' counters at each k, then the fast path
    and the slow draws of :func:`fill_row_noise` over the whole row (each draw is a function
    of its own bits), so a batch's noise costs what one long row's does. ``bits`` is scratch
    of the same length."""
    runs = rkeys.size
    n = out.size
    mantissa = out.view(np.uint64)
    step = _ZERO
    o = 0
    for _ in range(n // runs):
        step += GOLDEN  # (k + 1) * GOLDEN
        for g in range(runs):
            b = mix64(rkeys[g] + step)
            bits[o + g] = b & _LAYER_SIGN
            mantissa[o + g] = ((b >> _S9) & _MASK52) | _EXP52
        o += runs
    slow = _fast_path(bits, out)
    wide = np.uint64(runs)
    for p in range(slow):
        m = bits[p]
        k, g = m // wide, m % wide
        out[m] = _normal_slow(mix64(rkeys[g] + (k + _ONE) * GOLDEN))


@njit(**JIT_OPTIONS)
def fill_step_noise(key, step, out):
    """Fill ``out[term, i, j]`` with the draws the model kernel makes at ``step``.

    The reference implementation (``tests/naive.py``) consumes these so that it sees exactly
    the noise the fused kernel generates inline.
    """
    _, ny, nx = out.shape
    row = np.empty(NDRAW * nx)
    bits = np.empty(NDRAW * nx, dtype=np.uint64)
    for i in range(ny):
        fill_row_noise(row_key(np.uint64(key), step, i), bits, row)
        for term in range(NDRAW):
            for j in range(nx):  # a slice assignment per term: 0.5 ns per draw, this 0.2
                out[term, i, j] = row[term * nx + j]


@njit(**JIT_OPTIONS)
def fill_step_noise_cubic(key, step, out):
    """Fill ``out[term, i, k, j]`` with the draws the cubic kernel makes at ``step``.

    The draws of row i are one stream keyed by the row, ``term * nz * nx + k * nx + j``, so a
    lattice one cell thick (nz = 1) draws exactly the square lattice's noise. ``out.shape[0]``
    is ``NDRAW_CUBIC`` (all components) or ``NDRAW`` (planar).
    """
    n_terms, ny, nz, nx = out.shape
    n = nz * nx
    row = np.empty(n_terms * n)
    bits = np.empty(n_terms * n, dtype=np.uint64)
    for i in range(ny):
        fill_row_noise(row_key(np.uint64(key), step, i), bits, row)
        for term in range(n_terms):
            for k in range(nz):
                for j in range(nx):
                    out[term, i, k, j] = row[term * n + k * nx + j]


@njit(**JIT_OPTIONS)
def fill_normals(key, out):
    """Fill a flat array with a stream of standard normals (for statistical tests)."""
    rkey = row_key(np.uint64(key), 0, 0)
    for n in range(out.size):
        out[n] = normal(mix64(rkey + np.uint64(n + 1) * GOLDEN))

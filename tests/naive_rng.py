"""The kernels' Gaussian noise written from its definition alone, one draw at a time.

The definition is ``bandsweep.kernels.rng``'s module docstring: draw k of a row is
``normal(mix64(row_key + (k + 1) * GOLDEN))``, ``mix64`` the SplitMix64 finaliser, ``normal``
the 256-layer ziggurat of Marsaglia and Tsang (2000) in NumPy's layout (8 bits for the layer,
1 for the sign, 52 for the abscissa), its wedges and tail retried with bits ``mix64(bits +
GAMMA_RETRY)`` of the previous ones. Here in Python integers (reduced modulo 2**64 by hand) and
floats, with the algorithm as Marsaglia and Tsang print it, so it shares nothing with the
kernel's vectorised loops. It imports nothing from bandsweep: the constants and the layer
tables (``zigset``, in NumPy double precision as the definition computes them) are its own.
"""

from __future__ import annotations

import math

import numpy as np

MASK64 = (1 << 64) - 1
MASK52 = (1 << 52) - 1
GOLDEN = 0x9E3779B97F4A7C15
GAMMA_ROW = 0xD1B54A32D192ED03
GAMMA_RETRY = 0xDA942042E4DD58B5
SEED_SALT = 0x5851F42D4C957F2D
M1, M2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
NDRAW, NDRAW_CUBIC = 6, 15


def mix64(z: int) -> int:
    z = ((z ^ (z >> 30)) * M1) & MASK64
    z = ((z ^ (z >> 27)) * M2) & MASK64
    return z ^ (z >> 31)


def unmix64(z: int) -> int:
    """The inverse of :func:`mix64`: the counter whose draw has the bits ``z``."""
    z ^= (z >> 31) ^ (z >> 62)
    z = (z * pow(M2, -1, 1 << 64)) & MASK64
    z ^= (z >> 27) ^ (z >> 54)
    z = (z * pow(M1, -1, 1 << 64)) & MASK64
    return z ^ (z >> 30) ^ (z >> 60)


def seed_key(seed: int) -> int:
    return mix64(seed ^ SEED_SALT)


def row_key(key: int, step: int, row: int) -> int:
    h = mix64((key + (step + 1) * GOLDEN) & MASK64)
    return mix64(h ^ (((row + 1) * GAMMA_ROW) & MASK64))


def zigset(n=256, r=3.6541528853610088, v=4.92867323399e-3):
    """Marsaglia and Tsang's layer tables, for a 52-bit abscissa: (k, w, f, r)."""
    m1 = 2.0**52
    k, w, f = [0] * n, [0.0] * n, [0.0] * n
    x = r
    q = v / np.exp(-0.5 * x * x)
    k[0] = math.floor((x / q) * m1)
    w[0], w[n - 1] = float(q / m1), float(x / m1)
    f[0], f[n - 1] = 1.0, float(np.exp(-0.5 * x * x))
    t = x
    for i in range(n - 2, 0, -1):
        x = np.sqrt(-2.0 * np.log(v / x + np.exp(-0.5 * x * x)))
        k[i + 1] = math.floor((x / t) * m1)
        t = x
        f[i] = float(np.exp(-0.5 * x * x))
        w[i] = float(x / m1)
    return k, w, f, r


KI, WI, FI, R = zigset()


def unit(bits: int) -> float:
    """A double in [0, 1) from the top 53 bits."""
    return float(bits >> 11) * (1.0 / 9007199254740992.0)


def normal(bits: int) -> tuple[float, str]:
    """(the draw, which part of the ziggurat made it: "rectangle", "wedge" or "tail")."""
    path = "rectangle"
    while True:
        layer, sign, rabs = bits & 0xFF, (bits >> 8) & 1, (bits >> 9) & MASK52
        x = -(float(rabs) * WI[layer]) if sign else float(rabs) * WI[layer]
        if rabs < KI[layer]:
            return x, path
        if layer == 0:  # beyond the base strip: Marsaglia's exponential tail
            while True:
                bits = mix64((bits + GAMMA_RETRY) & MASK64)
                xx = -(1.0 / R) * math.log1p(-unit(bits))
                bits = mix64((bits + GAMMA_RETRY) & MASK64)
                yy = -math.log1p(-unit(bits))
                if yy + yy > xx * xx:
                    return (-(R + xx) if sign else R + xx), "tail"
        path = "wedge"
        bits = mix64((bits + GAMMA_RETRY) & MASK64)
        if (FI[layer - 1] - FI[layer]) * unit(bits) + FI[layer] < math.exp(-0.5 * x * x):
            return x, path
        bits = mix64((bits + GAMMA_RETRY) & MASK64)


def row_draws(rkey: int, n: int) -> tuple[np.ndarray, list[str]]:
    """The n draws of the row keyed ``rkey`` and the path of each."""
    pairs = [normal(mix64((rkey + (k + 1) * GOLDEN) & MASK64)) for k in range(n)]
    return np.array([x for x, _ in pairs]), [p for _, p in pairs]


def step_noise(seed: int, step: int, shape: tuple[int, ...]) -> np.ndarray:
    """``out[term, i, (k,) j]``: row i's draws are one stream, ``term * nz * nx + k * nx + j``."""
    n_terms, ny, *line = shape
    out = np.empty(shape)
    for i in range(ny):
        draws, _ = row_draws(row_key(seed_key(seed), step, i), n_terms * math.prod(line))
        out[:, i] = draws.reshape(n_terms, *line)
    return out

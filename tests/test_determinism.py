"""Same parameters and seed: bit-identical results, in one process and across processes."""

import hashlib
import subprocess
import sys

import numpy as np

from bandsweep import Params, simulate

PARAMS = dict(nx=12, ny=10, steps=300, warmup=100, seed=123456789)

FINGERPRINT = """
import hashlib, numpy as np
from bandsweep import Params, simulate
r = simulate(Params(**{params!r}))
h = hashlib.sha256()
for a in (r.rate_profile, r.density_profile, r.block_rate, *r.fields.values(),
          *r.series.values()):
    h.update(np.ascontiguousarray(a).tobytes())
h.update(repr(sorted(r.metrics.items())).encode())
print(h.hexdigest())
"""


def fingerprint(result) -> str:
    h = hashlib.sha256()
    for a in (result.rate_profile, result.density_profile, result.block_rate,
              *result.fields.values(), *result.series.values()):  # fmt: skip
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted(result.metrics.items())).encode())
    return h.hexdigest()


def test_twice_in_one_process():
    a = simulate(Params(**PARAMS))
    b = simulate(Params(**PARAMS))
    assert fingerprint(a) == fingerprint(b)


def test_across_processes():
    here = fingerprint(simulate(Params(**PARAMS)))
    code = FINGERPRINT.format(params=PARAMS)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here


def test_another_seed_differs():
    a = simulate(Params(**PARAMS))
    b = simulate(Params(**{**PARAMS, "seed": 7}))
    assert fingerprint(a) != fingerprint(b)

"""bandsweep's vectorisable exp and log against NumPy (within 1 ulp on the model's domain)."""

import numpy as np

from bandsweep.kernels.mathfn import exp_unit_ufunc, log_ge1_array, max_ulp_error


def test_exp_unit_within_one_ulp_on_unit_interval():
    x = np.concatenate([np.linspace(0.0, 1.0, 200_001), np.random.default_rng(0).random(200_000)])
    assert max_ulp_error(exp_unit_ufunc(x), np.exp(x)) <= 1.0
    assert exp_unit_ufunc(np.array([0.0]))[0] == 1.0


def test_log_ge1_within_one_ulp():
    gen = np.random.default_rng(1)
    y = np.concatenate(
        [
            1.0 + gen.random(100_000) * 1e-9,  # near 1, where log(1 + x) is tiny
            1.0 + gen.random(100_000),
            1.0 + gen.random(100_000) * 4000,  # 1 + k_f |F| up to the blow-up limit
            10.0 ** (gen.random(100_000) * 300),
        ]
    )
    ours = log_ge1_array(y)
    assert max_ulp_error(ours, np.log(y)) <= 1.0
    assert log_ge1_array(np.array([1.0]))[0] == 0.0
    np.testing.assert_allclose(
        log_ge1_array(np.array([np.e, 2.0, 4001.0])), [1.0, np.log(2), np.log(4001)], rtol=2e-16
    )

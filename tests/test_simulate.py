"""simulate(): the Result it returns and the invariants every preset keeps."""

import numpy as np
import pytest

from bandsweep import Params, simulate
from bandsweep.engine.params import MODELS, PENALTIES, TRANSPORTS
from bandsweep.simulation.result import STATUS_DIVERGED, STATUS_OK
from bandsweep.simulation.run import MAX_BLOCKS

SMALL = dict(nx=12, ny=10, steps=400, warmup=200)


@pytest.fixture(scope="module")
def result():
    return simulate(Params(**SMALL, seed=4))


def test_profiles_are_aligned_and_ascend_in_y(result):
    ny = SMALL["ny"]
    assert result.status == STATUS_OK and result.ok and result.message == ""
    np.testing.assert_allclose(result.y, np.linspace(0, 1, ny))
    for name in ("rate_profile", "speed_profile", "density_profile", "flux_profile",
                 "force_profile"):  # fmt: skip
        assert getattr(result, name).shape == (ny,)
    # bottom wall (y = 0) moves in -x, top wall in +x, at the wall speed
    assert result.rate_profile[0] == pytest.approx(-result.wall_speed)
    assert result.rate_profile[-1] == pytest.approx(result.wall_speed)
    assert np.all(result.speed_profile >= np.abs(result.rate_profile) - 1e-15)
    assert result.force_profile[[0, -1]] == pytest.approx([-2.0, 2.0])


def test_fields_series_blocks(result):
    ny, nx = SMALL["ny"], SMALL["nx"]
    for name in ("psi", "force_xp", "force_xm", "force_yp", "force_ym", "vx", "vy"):
        assert result.fields[name].shape == (ny, nx)
    assert result.block_rate.shape == (MAX_BLOCKS, ny)
    np.testing.assert_allclose(result.block_rate.mean(0), result.rate_profile)
    assert len(result.series["step"]) == SMALL["steps"] == result.steps_done
    assert set(result.series) == {"step", "mean_speed", "psi_spread", "total_mass"}
    assert result.runtime > 0
    frame = result.profiles_frame()
    assert list(frame.columns) == [
        "y", "rate", "speed", "density", "flux", "force", "out_limited", "in_limited",
        "mass_velocity",
    ]  # fmt: skip


def test_the_former_names_of_the_rate_profile_warn_and_alias_it(result):
    # velocity_profile held the requested rate, not the profile of record (issue 20)
    with pytest.warns(DeprecationWarning, match="rate_profile"):
        assert result.velocity_profile is result.rate_profile
    with pytest.warns(DeprecationWarning, match="block_rate"):
        assert result.block_velocity is result.block_rate


def test_metrics_are_reported(result):
    m = result.metrics
    expected = {
        "band_center", "band_width", "width_10_90", "center_moment", "width_moment",
        "stagnant_fraction", "band_center_err", "band_width_err", "stationary",
        "density_mean", "density_spread", "density_max", "agglomerated_fraction",
    }  # fmt: skip
    assert expected <= set(m)
    assert 0 <= m["band_center"] <= 1
    assert m["density_mean"] == pytest.approx(0.5, abs=1e-12)


def test_overrides_and_progress():
    calls = []
    r = simulate(Params(**SMALL), sigma=0.02, progress=lambda done, total: calls.append(done))
    assert r.params.sigma == 0.02
    assert calls[-1] == SMALL["steps"] and calls == sorted(calls)


OPTION_CASES = [
    (m, p, t) for m in MODELS for p in PENALTIES for t in TRANSPORTS if m != "complete-literal"
] + [("complete-literal", "gradient", "log1p")]


@pytest.mark.parametrize(("model", "penalty", "transport"), OPTION_CASES)
@pytest.mark.parametrize("F2", [1.0, 0.0])
def test_invariants(model, penalty, transport, F2):
    params = Params(nx=16, ny=12, steps=1500, warmup=500, model=model, penalty=penalty,
                    transport=transport, F2=F2, sigma=0.03, seed=2)  # fmt: skip
    r = simulate(params)
    mass = r.series["total_mass"]
    start = 0.5 * params.nx * params.ny
    # mass moves only by rounding: 1e-12 relative over 1500 steps of ~1e3 additions each
    np.testing.assert_allclose(mass, start, rtol=1e-12)
    psi = r.fields["psi"]
    assert psi.min() >= 0.0 and psi.max() <= 1.0
    if model != "complete-literal":
        assert r.status == STATUS_OK
        for name in ("force_xp", "force_xm", "force_yp", "force_ym"):
            assert np.all(np.isfinite(r.fields[name]))


def test_literal_complete_model_diverges_as_a_status_not_a_crash():
    # c1 drives the undamped period-2 mode of the printed equations (docs/model.md)
    r = simulate(Params(model="complete-literal", nx=8, ny=8, steps=3000, warmup=100, c1=0.3))
    assert r.status == STATUS_DIVERGED and not r.ok
    assert 0 < r.steps_done < 3000
    assert "exceeded" in r.message and str(r.steps_done) in r.message
    assert np.isnan(r.metrics["band_center"]) and r.metrics["fit_converged"] is False
    assert np.all(np.isnan(r.rate_profile))
    # what was computed before the blow-up is kept
    assert len(r.series["total_mass"]) == r.steps_done


def test_stabilised_complete_model_does_not_diverge_there():
    r = simulate(Params(model="complete", nx=8, ny=8, steps=3000, warmup=100, c1=0.3))
    assert r.status == STATUS_OK


def test_importing_bandsweep_leaves_the_numba_cache_of_the_user_alone():
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = "import os, bandsweep; print(os.environ.get('NUMBA_CACHE_DIR', 'unset'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "unset"


def block_series_one_by_one(series, start, sizes):
    """The block means of (mean speed, psi spread) as first written: one slice per block."""
    window = series[:, start:]
    out = np.full((len(sizes), 2), np.nan)
    start = 0
    for b, n in enumerate(sizes):
        part = window[:, start : start + n]
        if part.shape[1] == n:
            out[b] = part[0].mean(), part[1].mean()
        start += n
    return out


def test_block_means_of_the_series_are_the_slices_one_by_one_bit_for_bit():
    from bandsweep.simulation.result import _block_series

    rng = np.random.default_rng(1)
    for trial in range(300):
        n_blocks = int(rng.integers(1, 250))
        if trial % 3 == 0:  # any sizes (an extended window, coarsened), else one or two
            sizes = [int(n) for n in rng.integers(1, 60, n_blocks)]
        else:
            base = int(rng.integers(1, 80))
            sizes = [base + 1] * int(rng.integers(0, 5)) * (trial % 3 == 1) + [base] * n_blocks
        start = int(rng.integers(0, 100))
        cut = int(rng.integers(0, sum(sizes) + 1)) if trial % 4 == 0 else 0  # a diverged run
        series = 10 * rng.standard_normal((3, start + sum(sizes) - cut))
        expected = block_series_one_by_one(series, start, sizes)
        assert _block_series(series, start, sizes).tobytes() == expected.tobytes()

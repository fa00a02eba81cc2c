"""The split-bottom cell's measures (bandsweep.measures.split_bottom) on synthetic fields of known
zones, and once on a tiny simulated cell."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

from bandsweep import Params, simulate
from bandsweep.measures.split_bottom import (
    COLUMNS,
    SPLIT_METRICS,
    ZONE_VALUES,
    SplitField,
    SurfaceProfile,
    centre_line_velocity,
    collapse,
    collapse_rms,
    split_metrics,
    surface_profile,
    zone_fits,
    zone_profile,
)

NZ = 32
STRIP = range(8, 24)  # splits at z = 7.5 and 23.5
SPLITS = (7.5, 23.5)
Z = np.arange(NZ, dtype=float)
METRIC_KEYS = {
    "surface_width", "surface_width_err", "surface_centre", "surface_centre_err",
    "surface_amplitude", "surface_r2", "dome_height", "reaches_surface", "strip_speed",
    "strip_rate", "zone_width_slope", "surface_rest_speed", "merge_height",
}  # fmt: skip


def synthetic(amplitude, centre, width, *, nz=NZ, strip=STRIP, blocks=20, noise=0.02, seed=1):
    """A field (heights 0 .. H+1) of known zones per height, with white noise per block and
    cell; the parameters are arrays over heights 0 .. H+1 (or scalars, with H = 8)."""
    a, c, w = np.broadcast_arrays(*(np.atleast_1d(np.asarray(p, float)) for p in
                                    (amplitude, centre, width)))  # fmt: skip
    if a.size == 1:
        a, c, w = (np.full(10, p[0]) for p in (a, c, w))
    splits = (strip.start - 0.5, strip.stop - 0.5)
    z = np.arange(nz, dtype=float)
    clean = zone_profile(z, a, c, w, splits, nz)  # (ny, nz)
    rng = np.random.default_rng(seed)
    block_v = clean + noise * rng.standard_normal((blocks, *clean.shape))
    return SplitField(block_v.mean(axis=0), block_v, strip, 1.0), clean


# -- the model -----------------------------------------------------------------------------------
def test_model_is_periodic_and_its_images_converge():
    # a zone as wide as a third of the period: its images overlap, and the sum must have them all
    z = np.arange(-NZ, 2 * NZ, dtype=float)
    v = zone_profile(z, 1.0, 0.5, 10.0, SPLITS, NZ)
    assert np.allclose(v[:NZ], v[NZ : 2 * NZ], atol=1e-12)
    shifts = NZ * np.arange(-40, 41)[:, None]
    brute = 0.5 * (erf((Z - 7.0 + shifts) / 10.0) - erf((Z - 24.0 + shifts) / 10.0)).sum(axis=0)
    assert np.allclose(zone_profile(Z, 1.0, 0.5, 10.0, SPLITS, NZ), brute, atol=1e-13)
    # without the images the profile is wrong by more than a tenth of the strip speed
    single = 0.5 * (erf((Z - 7.0) / 10.0) - erf((Z - 24.0) / 10.0))
    assert np.max(np.abs(single - brute)) > 0.1


# -- zone_fits -----------------------------------------------------------------------------------
def test_recovers_known_zone_within_its_bootstrap_error():
    field, _ = synthetic(0.9, 0.7, 2.5)
    fits = zone_fits(field, n_boot=200, seed=0)
    assert list(fits.columns) == list(COLUMNS)
    assert list(fits["height"]) == list(range(1, 9)) and fits.index.name == "height"
    assert fits["ok"].all() and fits["resolved"].all() and not fits["on_bound"].any()
    # noise 0.02 per block and cell over 20 blocks: the errors are a few hundredths of a cell
    assert (fits["width_err"] < 0.05).all() and (fits["centre_err"] < 0.05).all()
    # each estimate within 4 bootstrap standard errors of the truth (and so within 0.2 cells)
    assert (np.abs(fits["width"] - 2.5) < 4 * fits["width_err"]).all()
    assert (np.abs(fits["centre"] - 0.7) < 4 * fits["centre_err"]).all()
    assert np.allclose(fits["amplitude"], 0.9, atol=0.01)
    assert (fits["r2"] > 0.99).all()


def test_bootstrap_error_matches_scatter_over_independent_noise():
    # the bootstrap error of one run should be the spread of the estimate over many runs
    spread, boot = [], []
    for seed in range(60):
        field, _ = synthetic(1.0, -0.4, 1.5, seed=seed)
        row = zone_fits(SplitField(field.velocity[:3], field.block_velocity[:, :3], STRIP, 1.0),
                        n_boot=100, seed=seed).iloc[0]  # fmt: skip
        spread.append((row["centre"], row["width"]))
        boot.append((row["centre_err"], row["width_err"]))
    ratio = np.mean(boot, axis=0) / np.std(spread, axis=0, ddof=1)
    # 60 runs know the spread to about 9% (200 runs gave ratios 1.00 and 0.92): within 1.35
    assert np.all((ratio > 1 / 1.35) & (ratio < 1.35)), ratio


def test_wide_zone_needs_the_periodic_images():
    # W = 9 on a period of 32: the two zones and their images overlap everywhere
    field, _ = synthetic(1.0, 1.0, 9.0, noise=0.01)
    fits = zone_fits(field, n_boot=50)
    assert fits["ok"].all()
    assert np.allclose(fits["width"], 9.0, atol=4 * fits["width_err"].max() + 1e-3)
    assert np.allclose(fits["centre"], 1.0, atol=4 * fits["centre_err"].max() + 1e-3)


def test_flat_and_invalid_fields_give_nan_not_an_exception():
    flat = np.zeros((10, NZ))
    for velocity in (flat, np.full((10, NZ), np.nan)):
        fits = zone_fits(SplitField(velocity, np.stack([velocity] * 4), STRIP, 1.0))
        assert not fits["ok"].any()
        assert fits[["centre", "centre_err", "width", "width_err", "amplitude"]].isna().all().all()
        metrics = split_metrics(SplitField(velocity, None, STRIP, 1.0))
        assert set(metrics) == METRIC_KEYS and math.isnan(metrics["surface_width"])


def test_step_zone_is_not_resolved():
    # a zone much narrower than a cell: the centre is reported, the width is NaN
    field, _ = synthetic(1.0, 0.0, 0.1, noise=0.01)
    fits = zone_fits(field, n_boot=20)
    assert fits["ok"].all() and not fits["resolved"].any()
    assert fits["width"].isna().all() and (fits["centre"].abs() < 0.5).all()
    assert fits[["width_err", "centre_err"]].isna().all().all()


def test_bootstrap_is_reproducible_and_optional():
    field, _ = synthetic(1.0, 0.3, 2.0)
    first, again = zone_fits(field, seed=3), zone_fits(field, seed=3)
    assert first.equals(again)
    no_blocks = zone_fits(field._replace(block_velocity=None))
    assert no_blocks["centre_err"].isna().all()
    assert np.allclose(no_blocks["width"], first["width"])


def test_not_a_split_bottom_result():
    with pytest.raises(ValueError, match="split-bottom"):
        zone_fits(object())


# -- split_metrics -------------------------------------------------------------------------------
def test_dome_height_where_the_centre_line_falls_below_half():
    heights = np.arange(18)  # H = 16
    amplitude = np.clip(1.0 - heights / 9.0, 0.02, None)  # 1/2 at h = 4.5
    field, clean = synthetic(amplitude, 0.0, 1.5, noise=0.0)
    u = centre_line_velocity(field)
    assert np.allclose(u, clean[:17, 15:17].mean(axis=1))
    metrics = split_metrics(field, n_boot=0)
    assert metrics["dome_height"] == pytest.approx(4.5, abs=1e-6)
    assert metrics["reaches_surface"] is False


def test_zone_reaching_the_surface_and_the_width_slope():
    heights = np.arange(18)
    field, _ = synthetic(1.0, 0.1 * heights, 1.0 + 0.2 * heights, noise=0.005)
    metrics = split_metrics(field, n_boot=50)
    assert set(metrics) == METRIC_KEYS
    assert math.isnan(metrics["dome_height"]) and metrics["reaches_surface"] is True
    assert metrics["surface_width"] == pytest.approx(4.2, abs=4 * metrics["surface_width_err"])
    assert metrics["surface_centre"] == pytest.approx(1.6, abs=4 * metrics["surface_centre_err"])
    assert metrics["surface_amplitude"] == pytest.approx(1.0, abs=0.01)
    assert metrics["zone_width_slope"] == pytest.approx(0.2, abs=0.01)
    assert metrics["strip_speed"] == 1.0
    # the line farthest from both splits, at the surface: the clean profile there, within
    # 3 noise sd of one block-mean cell (0.005 / sqrt(20))
    far = (STRIP.stop + (NZ - len(STRIP)) // 2) % NZ
    clean = zone_profile(np.arange(NZ, dtype=float), 1.0, 1.6, 4.2, SPLITS, NZ)[far]
    assert metrics["surface_rest_speed"] == pytest.approx(clean, abs=3 * 0.005 / 20**0.5)


# -- collapse ------------------------------------------------------------------------------------
def _surface(width, centre, shape="erf"):
    strip = range(16, 32)  # nz = 48: the two zones stay apart for W <= 4
    nz, z = 48, np.arange(48, dtype=float)
    if shape == "erf":
        u = zone_profile(z, 1.0, centre, width, (15.5, 31.5), nz)
    else:  # linear ramps over 4 W, no erf
        left, right = 15.5 - centre, 31.5 + centre
        u = np.clip(0.5 + (z - left) / (4 * width), 0, 1) * np.clip(
            0.5 + (right - z) / (4 * width), 0, 1
        )
    velocity = np.zeros((3, nz))
    velocity[1] = u
    return SplitField(velocity, None, strip, 1.0)


@pytest.mark.parametrize("shape", ["erf", "ramp"])
def test_collapse_of_surface_profiles(shape):
    fields = [_surface(w, c, shape) for w, c in ((1.5, 0.0), (2.5, 0.5), (4.0, -0.5))]
    profiles = [surface_profile(f, label=i) for i, f in enumerate(fields)]
    folded = collapse(profiles)
    assert list(folded.columns) == ["label", "side", "x", "u"]
    assert set(folded["label"]) == {0, 1, 2} and set(folded["side"]) == {"left", "right"}
    rms = collapse_rms(folded)
    if shape == "erf":  # the fits are exact; 4e-4 is the other zone's tail at W = 4
        assert rms < 1e-3
    else:  # the best erf through a ramp misses it by 2.6% of the step, 60 times the above
        assert rms > 0.01


def test_collapse_folds_each_side_onto_the_erf():
    prof = SurfaceProfile(Z, zone_profile(Z, 0.8, 0.5, 2.0, SPLITS, NZ), SPLITS, NZ, 0.5, 2.0, 0.8)
    folded = collapse([prof])
    # the resting side is negative: the points over the part at rest have u < 1/2
    assert (folded.loc[folded["x"] < -0.5, "u"] < 0.5).all()
    assert collapse_rms(folded) < 1e-6
    skipped = prof._replace(width=math.nan)
    assert collapse([skipped]).empty and math.isnan(collapse_rms(collapse([skipped])))


# -- a simulated cell ----------------------------------------------------------------------------
def test_split_metrics_of_a_tiny_simulated_cell():
    params = Params(
        lattice="cubic", geometry="split-bottom", nx=4, nz=16, ny=10, steps=600, warmup=300
    )
    result = simulate(params)
    metrics = split_metrics(result, n_boot=20)
    assert list(metrics) == list(SPLIT_METRICS) and set(SPLIT_METRICS) == METRIC_KEYS
    assert math.isfinite(metrics["strip_speed"]) and metrics["strip_speed"] > 0
    # V is the glued strip row's <flux>/<psi>: its rate over its mass, half a cell
    assert metrics["strip_rate"] == result.wall_speed
    bottom = result.density_field[0, params.strip.start]
    assert metrics["strip_speed"] == pytest.approx(result.wall_speed / bottom, rel=1e-9)
    rate = split_metrics(SplitField.of(result, unit="rate"), n_boot=0)
    assert rate["strip_speed"] == result.wall_speed
    fits = zone_fits(result, n_boot=20)
    assert list(fits["height"]) == list(range(1, 9))
    assert all(isinstance(v, (float, bool)) for v in metrics.values())


def test_merge_height_is_where_the_part_at_rest_moves_at_half_the_strip_speed():
    # the part at rest lifted uniformly by 0.1 h strip speeds under a plug of 0.9: it passes
    # half the speed over the strip centre (0.45) first at h = 5; the fits of such rows, a
    # bump on an offset, must not pass for zones (no amplitude above 1.5 strip speeds)
    from bandsweep.measures.split_bottom import merge_height

    heights = np.arange(12)
    field, _ = synthetic(0.9, 0.0, 1.0, noise=0.0)
    velocity = np.array(field.velocity)
    rest = np.ones(NZ, dtype=bool)
    rest[STRIP.start : STRIP.stop] = False
    velocity = np.tile(velocity[:1], (12, 1))
    velocity[:, rest] = (0.1 * heights)[:, None]
    velocity[:, ~rest] = 0.9
    merged = SplitField(velocity, None, STRIP, 1.0)
    assert merge_height(merged) == 5.0
    fits = zone_fits(merged, n_boot=0)
    assert (fits["amplitude"].dropna() <= 1.5).all()
    # from h = 5 up no zone is measured: flagged, not ok, no values (at the source)
    assert fits["above_merge"].tolist() == [h >= 5 for h in range(1, 11)]
    assert not fits.loc[fits["above_merge"], "ok"].any()
    assert fits.loc[fits["above_merge"], list(ZONE_VALUES)].isna().all().all()
    assert math.isnan(merge_height(synthetic(0.9, 0.0, 1.0, noise=0.0)[0]))
    assert not zone_fits(synthetic(0.9, 0.0, 1.0, noise=0.0)[0], n_boot=0)["above_merge"].any()


def test_zone_fits_stored_before_above_merge_are_judged_as_zone_fits_judges():
    from bandsweep.measures.split_bottom import judge_stored_zones

    heights = np.arange(12)
    field, _ = synthetic(0.9, 0.0, np.linspace(1.0, 3.0, 12), noise=0.0)
    velocity = np.array(field.velocity)
    rest = np.ones(NZ, dtype=bool)
    rest[STRIP.start : STRIP.stop] = False
    velocity[:, rest] += (0.1 * heights)[:, None]  # the part at rest dragged: merged at h = 5
    merged = SplitField(velocity, None, STRIP, 1.0)
    today = zone_fits(merged, n_boot=0)
    stored = today.drop(columns="above_merge")  # as written before the flag
    above = today["above_merge"].to_numpy()
    assert above.any() and (~above).any()
    stored.loc[above, ["centre", "width", "amplitude", "r2", "ok"]] = [1.0, 3.0, 0.6, 0.9, True]
    pd.testing.assert_frame_equal(judge_stored_zones(stored, merged), today)
    # an older version's amplitude bound was wider: a fit on today's bound is no zone either
    below = np.flatnonzero(~above & today["ok"].to_numpy())[0]
    stored.iloc[below, stored.columns.get_loc("amplitude")] = 1.6
    judged = judge_stored_zones(stored, merged)
    assert not judged["ok"].iloc[below] and math.isnan(judged["width"].iloc[below])

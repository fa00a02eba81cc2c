"""The split-bottom zone fits' two optimisers on the same inputs (issue 20, item 6).

``bandsweep.measures.split_bottom`` fits the two-zone erf model with two implementations of one
least squares problem: scipy's bounded ``least_squares`` (trust-region reflective, three starts)
for the fit of each height, and a hand-written Levenberg-Marquardt, batched over the bootstrap's
resamples (:func:`~bandsweep.measures.split_bottom.refit_batch`), for the refits behind the errors.
Each benchmark here times one of them on a job the other one does now, on the same synthetic field,
and records in ``extra_info`` how far its answer is from the one the code gives
(``max_dev_over_err``: the largest difference of c or W over the height's bootstrap error), so that
the figures say what replacing one by the other would cost and change:

* ``zone-fit-full``: the fit of every height, ``least_squares`` from the three starts (the
  code) against the batched LM from the same starts, the best cost kept;
* ``zone-fit-bootstrap``: the refits of 200 resamples at every height, the batched LM (the
  code) against ``least_squares`` one resample at a time, from the full fit as the LM starts.

Measured (AMD EPYC, 2 cores shared with other jobs at load 5 to 7; best of 3 rounds, one
for least_squares' bootstrap; ``pytest benchmarks/test_bench_zone_fits.py --benchmark-only
--noconftest``), nz = 64, 24 heights (W from 0.3 to 10 cells), 20 blocks, 200 resamples:

======================  =============  ==========  ==========================================
job                     least_squares  batched LM  the LM against least_squares
======================  =============  ==========  ==========================================
fit of 24 heights       0.295 s        0.035 s     c, W within 1.6e-6 of their errors
bootstrap, 24 x 200     23.9 s         0.50 s      c_err, W_err within 1.7e-7 of themselves
11 hard profiles        1.98 s         1.17 s      6 off by 0.01-1.7 cells, 3 not converged
======================  =============  ==========  ==========================================

So the batched LM earns its place in the bootstrap: least_squares one resample at a time
would make the bootstrap 48 times slower for the same errors. It does not replace
least_squares in the fit of each height: on well-posed profiles the two agree (above), but
on the hard ones the fit must get right, from the three cold starts, the projected LM lands
elsewhere (``test_zone_fit_hard_profiles``, :data:`HARD`: an amplitude above its bound, a
zone against the strip, W = 20 on a period of 32, a step of W = 0.1: c or W off by 0.01 to
1.7 cells on 6 of the 11 profiles, 3 of them not converged), where the bounded
trust-region solver is the reference the on-bound verdicts were measured with.
Replacing it would change the zones of exactly the runs whose verdicts are delicate.

Run with ``--noconftest``: the fits need no kernel, and the shared conftest compiles them all.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from bandsweep.measures import split_bottom as sb

NZ = 64
STRIP = range(16, 48)  # splits at z = 15.5 and 47.5, 32 lines at rest
HEIGHTS = 24
BLOCKS = 20
N_BOOT = 200
NOISE = 0.02  # per block and cell, in strip speeds: a few hundredths of a cell of error


def field() -> sb.SplitField:
    """A field of known zones, narrow at the bottom (a step, W = 0.3) and wide at the top
    (W = 10, the two zones' tails overlapping the period), centre drifting outward, with white
    noise per block and cell."""
    h = np.arange(HEIGHTS + 2, dtype=float)
    width = np.geomspace(0.3, 10.0, h.size)
    centre = np.linspace(-0.3, 1.5, h.size)
    amplitude = np.linspace(0.95, 0.8, h.size)
    z = np.arange(NZ, dtype=float)
    splits = (STRIP.start - 0.5, STRIP.stop - 0.5)
    clean = sb.zone_profile(z, amplitude, centre, width, splits, NZ)
    rng = np.random.default_rng(2020)
    blocks = clean + NOISE * rng.standard_normal((BLOCKS, *clean.shape))
    return sb.SplitField(blocks.mean(axis=0), blocks, STRIP, 1.0)


FIELD = field()
Z = np.arange(NZ, dtype=float)
U = np.asarray(FIELD.velocity)[1 : HEIGHTS + 1]  # heights 1 .. H
STARTS = (0.6, 2.0, 0.25 * NZ)  # the code's starting widths (_fit_one)


def scipy_full_fits() -> np.ndarray:
    """The code's fit of each height (``_fit_one``): (H, 3), NaN where it failed."""
    out = np.full((HEIGHTS, 3), np.nan)
    for i, u in enumerate(U):
        p = sb._fit_one(Z, u, FIELD)
        if p is not None:
            out[i] = p
    return out


def lm_full_fits(iterations: int = 200) -> np.ndarray:
    """The batched LM from the code's three starts at every height at once, the least cost
    kept: (H, 3)."""
    low, high = sb._bounds(FIELD)
    middle = list(STRIP)[len(STRIP) // 2]
    starts, rows = [], []
    for u in U:
        amp = float(np.clip(u[middle], *sb.AMPLITUDE_BOUNDS)) if u[middle] > 0 else u.max()
        for w0 in STARTS:
            starts.append(np.clip([max(amp, 1e-3), 0.0, w0], low, high))
            rows.append(u)
    u_all = np.array(rows)
    p, _ = sb.refit_batch(Z, u_all, np.array(starts), FIELD, iterations=iterations)
    model = sb.zone_profile(Z, p[:, 0], p[:, 1], p[:, 2], FIELD.splits, NZ)
    cost = np.sum((model - u_all) ** 2, axis=1).reshape(HEIGHTS, len(STARTS))
    best = np.argmin(cost, axis=1)
    return p.reshape(HEIGHTS, len(STARTS), 3)[np.arange(HEIGHTS), best]


def resampled_means(seed: int = 0) -> np.ndarray:
    """The bootstrap's resample means, as ``_bootstrap`` draws them: (n_boot, H, nz)."""
    blocks = np.asarray(FIELD.block_velocity)[:, 1 : HEIGHTS + 1]
    picks = np.random.default_rng(seed).integers(0, BLOCKS, size=(N_BOOT, BLOCKS))
    counts = np.stack([np.bincount(p, minlength=BLOCKS) for p in picks]) / BLOCKS
    return np.tensordot(counts, blocks, axes=1)


MEANS = resampled_means()
FULL = scipy_full_fits()


def lm_bootstrap() -> np.ndarray:
    """The code's refits (``refit_batch`` per height, from the full fit): (H, 2) standard
    deviations of c and W over the converged refits."""
    out = np.full((HEIGHTS, 2), np.nan)
    for i in range(HEIGHTS):
        start = np.repeat(FULL[i : i + 1], N_BOOT, axis=0)
        p, ok = sb.refit_batch(Z, MEANS[:, i], start, FIELD)
        out[i] = p[ok][:, 1:].std(axis=0, ddof=1)
    return out


def scipy_bootstrap() -> np.ndarray:
    """The same refits by ``least_squares``, one resample at a time (bounded, the code's
    tolerances, from the full fit): (H, 2)."""
    low, high = sb._bounds(FIELD)
    splits = FIELD.splits
    out = np.full((HEIGHTS, 2), np.nan)
    for i in range(HEIGHTS):
        fits = []
        for u in MEANS[:, i]:

            def residuals(p, u=u):
                return sb._model_and_jacobian(p[None], Z, splits, NZ)[0][0] - u

            def jacobian(p):
                return sb._model_and_jacobian(p[None], Z, splits, NZ)[1][0]

            fit = least_squares(
                residuals, np.clip(FULL[i], low, high), jac=jacobian, bounds=(low, high),
                x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200,
            )  # fmt: skip
            fits.append(fit.x)
        out[i] = np.array(fits)[:, 1:].std(axis=0, ddof=1)
    return out


ERRORS = lm_bootstrap()  # the code's centre and width errors per height


def _record(benchmark, fits: np.ndarray, reference: np.ndarray, what: str) -> None:
    """Largest deviation from the code's answer, in units of the height's bootstrap error,
    over the heights with a resolved zone (W >= 0.5: a step has no width nor error)."""
    resolved = FULL[:, 2] >= sb.RESOLVED_WIDTH
    dev = np.abs(fits - reference)[resolved][:, -2:] / ERRORS[resolved]
    benchmark.extra_info["what"] = what
    benchmark.extra_info["heights"] = HEIGHTS
    benchmark.extra_info["max_dev_over_err"] = float(np.nanmax(dev))
    benchmark.extra_info["seconds_per_height"] = benchmark.stats.stats.min / HEIGHTS


@pytest.mark.parametrize("optimiser", ["least_squares", "batched-lm"])
def test_zone_full_fits(benchmark, optimiser):
    benchmark.group = "zone-fit-full"
    run = scipy_full_fits if optimiser == "least_squares" else lm_full_fits
    fits = benchmark.pedantic(run, rounds=3, warmup_rounds=1)
    _record(benchmark, fits[:, 1:], FULL[:, 1:], "(c, W) of the fit of each height")


@pytest.mark.parametrize("optimiser", ["least_squares", "batched-lm"])
def test_zone_bootstrap(benchmark, optimiser):
    benchmark.group = "zone-fit-bootstrap"
    run = scipy_bootstrap if optimiser == "least_squares" else lm_bootstrap
    errors = benchmark.pedantic(run, rounds=3 if optimiser == "batched-lm" else 1)
    _record(benchmark, errors, ERRORS, "(c_err, W_err) of each height")


#: Profiles where the fits must not be fooled: (amplitude, centre, width, noise) on nz = 32.
HARD = {
    "amplitude above its bound": (1.8, 0.5, 2.0, 0.0),
    "amplitude above its bound, noisy": (1.8, 0.5, 2.0, 0.02),
    "centre against the strip": (0.9, -7.9, 1.0, 0.0),
    "centre against the strip, noisy": (0.9, -7.9, 1.0, 0.02),
    "centre against the part at rest": (0.9, 7.9, 1.0, 0.02),
    "W = 20 on a period of 32": (0.9, 0.5, 20.0, 0.0),
    "W = 20, noisy": (0.9, 0.5, 20.0, 0.02),
    "a step, W = 0.1": (0.9, 0.2, 0.1, 0.0),
    "a step, noisy": (0.9, 0.2, 0.1, 0.02),
    "W = 3": (0.9, 0.3, 3.0, 0.02),
    "tiny amplitude, noisy": (0.02, 0.3, 2.0, 0.02),
}


def hard_fits(optimiser: str) -> tuple[np.ndarray, np.ndarray]:
    """(fits (n, 3), converged (n,)) of :data:`HARD` by one optimiser, from the code's starts."""
    nz, strip = 32, range(8, 24)
    z = np.arange(nz, dtype=float)
    small = sb.SplitField(np.zeros((3, nz)), None, strip, 1.0)
    low, high = sb._bounds(small)
    rng = np.random.default_rng(1)
    fits, converged = [], []
    for a, c, w, noise in HARD.values():
        u = sb.zone_profile(z, a, c, w, small.splits, nz) + noise * rng.standard_normal(nz)
        if optimiser == "least_squares":
            fits.append(sb._fit_one(z, u, small))
            converged.append(True)
            continue
        amp = float(np.clip(u[16], *sb.AMPLITUDE_BOUNDS)) if u[16] > 0 else float(u.max())
        starts = np.array([np.clip([max(amp, 1e-3), 0.0, w0], low, high) for w0 in
                           (0.6, 2.0, 0.25 * nz)])  # fmt: skip
        p, ok = sb.refit_batch(z, np.repeat(u[None], 3, axis=0), starts, small, iterations=200)
        model = sb.zone_profile(z, p[:, 0], p[:, 1], p[:, 2], small.splits, nz)
        best = int(np.argmin(np.sum((model - u) ** 2, axis=1)))
        fits.append(p[best])
        converged.append(bool(ok[best]))
    return np.array(fits), np.array(converged)


@pytest.mark.parametrize("optimiser", ["least_squares", "batched-lm"])
def test_zone_fit_hard_profiles(benchmark, optimiser):
    benchmark.group = "zone-fit-hard"
    fits, converged = benchmark.pedantic(hard_fits, args=(optimiser,), rounds=1)
    reference, _ = hard_fits("least_squares")
    dev = np.abs(fits - reference)[:, 1:].max(axis=1)
    benchmark.extra_info["max_dev_cells"] = float(dev.max())
    benchmark.extra_info["profiles_off_by_0.01_cells"] = int((dev > 0.01).sum())
    benchmark.extra_info["not_converged"] = int((~converged).sum())

"""Measures of the split-bottom cell: the shear zone's centre and width at each height.

The linear split-bottom cell (docs/model.md, "The split-bottom cell") is periodic in z with a
moving strip of lines ``k in strip`` in the middle of the bottom, so two splits, at
``split_left = strip.start - 1/2`` and ``split_right = strip.stop - 1/2`` (cell centres at
integer z). At each height h = 1 .. H of the filling the velocity across z, in units of the
strip speed V, is fitted with the two mirror-image zones of Fenistein and van Hecke's form
(Nature 425, 256, 2003; one zone is ``v/V = 1/2 [1 + erf((z - z_c) / W)]``), summed over the
periodic images::

    v(z)/V = A/2 sum_n [erf((z - z_L + n nz) / W) - erf((z - z_R + n nz) / W)],
    z_L = split_left - c,   z_R = split_right + c.

``c`` is the zone centre's offset from its split, the same on both sides by the cell's mirror
symmetry about the strip centre: ``c > 0`` moved outward (away from the strip, over the part at
rest), ``c < 0`` inward (over the strip). Everything here is a pure function of NumPy arrays
(or of a :class:`~bandsweep.simulation.result.Result` of the split-bottom cell, read once into a
:class:`SplitField`); a fit that fails or stops on a bound gives NaN, never an exception.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy.optimize import least_squares
from scipy.special import erf

from bandsweep.engine.params import strip_lines
from bandsweep.measures.bands import ON_BOUND_TOL, erf_slope
from bandsweep.measures.metric_specs import METRICS
from bandsweep.measures.metrics import mass_velocity

#: Bootstrap resamples of the time blocks behind the zone fits' errors (the planar cell's errors
#: need none: :mod:`bandsweep.measures.blocks` linearises its measures).
BOOTSTRAP_SAMPLES = 200
#: A zone narrower than this (cells) is a step between two lines: its width is not measured.
RESOLVED_WIDTH = 0.5
#: Bounds of the width, cells: below the lower one the zone is a step; at the upper one (the
#: period) the two zones have merged into a nearly flat profile and W trades against A.
WIDTH_MIN = 0.05
#: Bounds of the amplitude: A > 0 (the moving side moves along +x), at most 1.5 strip speeds:
#: no grain outruns the strip (measured at most 0.93 of it just above), and a fit that wants
#: more trades amplitude for width on a profile without plateaus (the two zones have met
#: above the part at rest, which then moves too): on the bound, it is no measurement.
AMPLITUDE_BOUNDS = (1e-6, 1.5)
#: erf(x) is 1 to double precision beyond this: images farther away than it do not count.
ERF_REACH = 6.0
#: The moving region above the strip centre ends where v/V falls below this level.
DOME_LEVEL = 0.5
#: The part at rest is dragged along when it moves faster than this (strip speeds): above the
#: drift of a single line at rest (0.04-0.07, docs/model.md).
MERGE_MIN_SPEED = 0.1
#: The zone_fits columns (``ok``, ``resolved``, ``on_bound``, ``above_merge`` are flags).
COLUMNS = (
    "height", "centre", "centre_err", "width", "width_err", "amplitude", "r2", "ok",
    "resolved", "on_bound", "n_boot_converged", "above_merge",
)  # fmt: skip
#: The values of a zone fit, NaN where a height has no zone (``ok`` False).
ZONE_VALUES = ("centre", "centre_err", "width", "width_err", "amplitude", "r2")
# Two optimisers of one least-squares problem, each where it earns its place
# (benchmarks/test_bench_zone_fits.py, issue 20): scipy's bounded least_squares fits each
# height from three cold starts (_fit_one), a hand-written Levenberg-Marquardt batched over
# the resamples refits the bootstrap from that fit (refit_batch). On 24 heights x 200
# resamples the batched LM takes 0.50 s where least_squares one resample at a time takes
# 23.9 s, for the same errors (within 2e-7 of themselves); on the fit itself it agrees on
# well-posed profiles (8x faster) but lands elsewhere on hard ones (6 of 11: an amplitude
# above its bound, a zone against the strip, a step, W near the period; c or W off by up to
# 1.7 cells), where the bounded trust-region solver is the reference.
_LM_ITERATIONS = 30  # batched Levenberg-Marquardt steps of a bootstrap refit (from the full fit)
_LM_TOL = 1e-6  # relative parameter change below which a refit has converged


class SplitField(NamedTuple):
    """A split-bottom run's velocity field, as the measures read it.

    ``velocity``: (ny, nz) x velocity of each line along x, ascending height (row 0 the glued
    bottom, rows 1 .. ny-2 the filling, row ny-1 the empty row above it); ``block_velocity``:
    the same per time block (blocks, ny, nz), or None (no errors); ``strip``: the lines k of the
    moving strip; ``strip_speed``: V, the unit of the fits; ``strip_rate``: the strip's
    transport rate (``Result.wall_speed``), NaN when not known.
    """

    velocity: np.ndarray
    block_velocity: np.ndarray | None
    strip: range
    strip_speed: float
    strip_rate: float = math.nan

    @classmethod
    def of(cls, source, unit: str = "strip") -> SplitField:
        """``source`` itself if a SplitField, else the one of a split-bottom Result.

        ``unit`` is V: ``"strip"``, the strip's speed in the velocity field's own unit, the
        mass velocity <flux>/<psi> of the glued bottom row over the strip (its transport rate
        over its mass: twice ``Result.wall_speed`` for the half-filled glued row); or
        ``"rate"``, ``Result.wall_speed`` itself (K ln(1 + 2 k_f F1), capacity per step).
        """
        if isinstance(source, SplitField):
            return source
        if unit not in ("strip", "rate"):
            raise ValueError(f"unit={unit!r} must be 'strip' or 'rate'")
        if getattr(source, "flux_field", None) is None:
            raise ValueError("split-bottom measures need a Result of geometry='split-bottom'")
        velocity, strip = source.velocity_field, source.params.strip
        rate = float(source.wall_speed)
        blocks = mass_velocity(
            _coarse(source.block_flux_field), _coarse(source.block_density_field)
        )
        speed = float(np.mean(velocity[0, strip.start : strip.stop]))
        if unit == "rate" or not (math.isfinite(speed) and speed > 0):
            speed = rate
        return cls(velocity, blocks, strip, speed, rate)

    @classmethod
    def stored(cls, run, field_rows) -> SplitField | None:
        """The field of a stored run: ``run`` its runs-table row (``ny``, ``nz``,
        ``strip_width``, ``strip_speed``, ``strip_rate``), ``field_rows`` its rows of the fields
        table (``height``, ``z``, ``velocity``: ``Result.velocity_field``, as the run measured
        it); None when they do not make a field (no rows, no strip speed)."""
        speed = float(run["strip_speed"]) if run["strip_speed"] is not None else math.nan
        if field_rows is None or not len(field_rows) or not (math.isfinite(speed) and speed > 0):
            return None
        velocity = np.full((int(run["ny"]), int(run["nz"])), np.nan)
        heights, lines = field_rows["height"].to_numpy(), field_rows["z"].to_numpy()
        velocity[heights, lines] = field_rows["velocity"].to_numpy(dtype=float)
        strip = strip_lines(int(run["nz"]), int(run["strip_width"]))
        rate = run.get("strip_rate", math.nan)
        return cls(velocity, None, strip, speed, math.nan if rate is None else float(rate))

    @property
    def nz(self) -> int:
        return int(np.shape(self.velocity)[1])

    @property
    def rest_line(self) -> int:
        """The line k over the part at rest farthest from both splits."""
        return (self.strip.stop + (self.nz - len(self.strip)) // 2) % self.nz

    @property
    def splits(self) -> tuple[float, float]:
        """z of the left and right splits (the strip's edges, between cell centres)."""
        return self.strip.start - 0.5, self.strip.stop - 0.5

    @property
    def filling(self) -> int:
        """H, the height of the filling in cells."""
        return int(np.shape(self.velocity)[0]) - 2


# -- the two-zone model -----------------------------------------------------------------------
def _images(z, edges, width, nz: int) -> np.ndarray:
    """Image offsets n nz, n = -N .. N: enough that every image left out has its edge more
    than ``ERF_REACH`` widths from every z (its erf is +-1 and cancels between the edges)."""
    span = float(np.max(np.abs(np.subtract.outer(np.asarray(edges).ravel(), [z.min(), z.max()]))))
    reach = max(0, math.ceil((ERF_REACH * float(np.max(width)) + span) / nz) - 1)
    return nz * np.arange(-reach, reach + 1, dtype=float)


def zone_profile(z, amplitude, centre, width, splits, nz: int) -> np.ndarray:
    """v(z)/V of the periodic two-zone model; parameters may be arrays of shape (m,) (then
    the result is (m, len(z)))."""
    z = np.asarray(z, dtype=float)
    a, c, w = (np.asarray(p, dtype=float)[..., None, None] for p in (amplitude, centre, width))
    shift = _images(z, [splits[0] - c, splits[1] + c], w, nz)[:, None]
    left = erf((z - (splits[0] - c) + shift) / w)
    right = erf((z - (splits[1] + c) + shift) / w)
    return 0.5 * a[..., 0, :] * (left - right).sum(axis=-2)


def _model_and_jacobian(p: np.ndarray, z: np.ndarray, splits, nz: int):
    """Model (m, n) and Jacobian (m, n, 3) in (A, c, W) for parameter rows ``p`` (m, 3)."""
    a, c, w = (p[:, i, None, None] for i in range(3))
    shift = _images(z, [splits[0] - c, splits[1] + c], w, nz)[:, None]
    s_left = (z - (splits[0] - c) + shift) / w
    s_right = (z - (splits[1] + c) + shift) / w
    g_left = erf_slope(s_left)
    g_right = erf_slope(s_right)
    shape = 0.5 * (erf(s_left) - erf(s_right)).sum(axis=1)
    d_centre = (0.5 * a / w * (g_left + g_right)).sum(axis=1)
    d_width = (0.5 * a / w * (g_right * s_right - g_left * s_left)).sum(axis=1)
    model = p[:, 0, None] * shape
    return model, np.stack([shape, d_centre, d_width], axis=-1)


def _bounds(field: SplitField) -> tuple[np.ndarray, np.ndarray]:
    """(A, c, W) bounds: c from both zones at the strip centre to both at the resting part's."""
    width = len(field.strip)
    low = np.array([AMPLITUDE_BOUNDS[0], -0.5 * width, WIDTH_MIN])
    high = np.array([AMPLITUDE_BOUNDS[1], 0.5 * (field.nz - width), float(field.nz)])
    return low, high


# -- fits ---------------------------------------------------------------------------------------
def _fit_one(z: np.ndarray, u: np.ndarray, field: SplitField) -> np.ndarray | None:
    """Best (A, c, W) of a few starts by scipy's bounded least squares; None if it failed."""
    if not np.all(np.isfinite(u)) or np.ptp(u) == 0:
        return None
    low, high = _bounds(field)
    splits, nz = field.splits, field.nz
    middle = list(field.strip)[len(field.strip) // 2]
    amp = float(np.clip(u[middle], *AMPLITUDE_BOUNDS)) if u[middle] > 0 else float(u.max())

    def residuals(p):
        return _model_and_jacobian(p[None], z, splits, nz)[0][0] - u

    def jacobian(p):
        return _model_and_jacobian(p[None], z, splits, nz)[1][0]

    best = None
    for w0 in (0.6, 2.0, 0.25 * nz):
        p0 = np.clip([max(amp, 1e-3), 0.0, w0], low, high)
        try:
            fit = least_squares(
                residuals, p0, jac=jacobian, bounds=(low, high), x_scale="jac",
                xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200,
            )  # fmt: skip
        except (ValueError, np.linalg.LinAlgError):
            continue
        if np.all(np.isfinite(fit.x)) and (best is None or fit.cost < best.cost):
            best = fit
    return None if best is None else best.x


def _on_bound(p: np.ndarray, low: np.ndarray, high: np.ndarray) -> bool:
    """Centre or amplitude on a bound, or width on its upper one (the lower one is a step):
    within ``ON_BOUND_TOL`` of the parameter's range, as the planar band's fit judges."""
    tol = ON_BOUND_TOL * (high - low)
    near = (p - low <= tol) | (high - p <= tol)
    return bool(near[0] or near[1] or high[2] - p[2] <= tol[2])


def refit_batch(
    z, u, start, field: SplitField, iterations: int = _LM_ITERATIONS
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt refits of many profiles ``u`` (m, nz) at once, from ``start``
    (m, 3), projected onto the bounds: the bootstrap's resamples, close to the full fit.

    Returns the parameters (m, 3) and whether each refit converged (m,)."""
    z = np.asarray(z, dtype=float)
    low, high = _bounds(field)
    p = np.clip(np.array(start, dtype=float), low, high)
    lam = np.full(len(p), 1e-3)
    model, jac = _model_and_jacobian(p, z, field.splits, field.nz)
    cost = np.sum((model - u) ** 2, axis=1)
    done = np.zeros(len(p), dtype=bool)
    for _ in range(iterations):
        act = np.flatnonzero(~done)  # converged refits drop out of the batch
        if act.size == 0:
            break
        r = model[act] - u[act]
        jtj = np.einsum("mni,mnj->mij", jac[act], jac[act])
        grad = np.einsum("mni,mn->mi", jac[act], r)
        scale = np.eye(3) * jtj.diagonal(axis1=1, axis2=2)[:, None]
        damped = jtj + lam[act, None, None] * scale + 1e-12 * np.eye(3)
        step = -np.linalg.solve(damped, grad[..., None])[..., 0]
        trial = np.clip(p[act] + step, low, high)
        t_model, t_jac = _model_and_jacobian(trial, z, field.splits, field.nz)
        t_cost = np.sum((t_model - u[act]) ** 2, axis=1)
        better = t_cost <= cost[act]
        change = np.max(np.abs(trial - p[act]) / (np.abs(p[act]) + 1e-3), axis=1)
        up = act[better]
        p[up], model[up], jac[up], cost[up] = (
            trial[better], t_model[better], t_jac[better], t_cost[better],
        )  # fmt: skip
        lam[act] = np.where(better, lam[act] / 3.0, lam[act] * 4.0)
        done[act] = (better & (change < _LM_TOL)) | (lam[act] > 1e8)  # 1e8: no step lowers it
    return p, done


def _r2(u: np.ndarray, model: np.ndarray) -> float:
    ss_tot = float(np.sum((u - u.mean()) ** 2))
    return 1.0 - float(np.sum((u - model) ** 2)) / ss_tot


def zone_fits(source, n_boot: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> pd.DataFrame:
    """The two-zone fit at each height h = 1 .. H, with bootstrap errors over time blocks.

    Parameters
    ----------
    source : Result or SplitField
        A split-bottom run (or its velocity field, block fields, strip and strip speed V; a
        Result's V is the glued strip row's <flux>/<psi>, see :meth:`SplitField.of`).
    n_boot : int
        Bootstrap resamples of the time blocks (0: no errors).
    seed : int
        Seed of the resampling (``np.random.default_rng(seed)``): reproducible errors.

    Returns
    -------
    DataFrame, one row per height (index ``height``), columns ``COLUMNS``:
        ``centre`` (c, cells; > 0 outward), ``width`` (W, cells), ``amplitude`` (A, in strip
        speeds), ``r2`` of the fit on v/V; ``centre_err``, ``width_err``: standard deviation
        (ddof 1) of c and W over refits of resamples of the blocks with replacement (each on
        the resample's mean of the block velocities), NaN with fewer than two blocks or two
        converged refits; ``n_boot_converged`` counts them. ``ok`` False (all values NaN)
        when the line is flat, the fit failed, or c, A or the upper bound of W stopped it
        (``on_bound``), and at or above the :func:`merge_height` (``above_merge``, not fitted:
        the two zones have met above the part at rest, the profile is a bump on a moving
        background and its "width" would measure the background). ``resolved`` False when
        W < 0.5 cells: the zone is a step between two lines, c is only known within that
        cell (|c| < 1/2: the zone is at the split) and W and both errors are NaN.
    """
    field = SplitField.of(source)
    u_all = np.asarray(field.velocity, dtype=float) / field.strip_speed
    heights = np.arange(1, field.filling + 1)
    z = np.arange(field.nz, dtype=float)
    low, high = _bounds(field)
    above = above_merge(heights, merge_height(field))
    rows = []
    params = np.full((heights.size, 3), np.nan)
    for i, h in enumerate(heights):
        row = dict.fromkeys(COLUMNS, math.nan) | {
            "height": int(h), "ok": False, "resolved": False, "on_bound": False,
            "n_boot_converged": 0, "above_merge": bool(above[i]),
        }  # fmt: skip
        p = None if above[i] else _fit_one(z, u_all[h], field)
        if p is not None:
            row["on_bound"] = _on_bound(p, low, high)
            row["ok"] = not row["on_bound"]
        if row["ok"] and p is not None:
            params[i] = p
            model = zone_profile(z, p[0], p[1], p[2], field.splits, field.nz)
            fitted = {"amplitude": p[0], "centre": p[1], "width": p[2]}
            row |= fitted | {"r2": _r2(u_all[h], model)}
            row["resolved"] = bool(p[2] >= RESOLVED_WIDTH)
        rows.append(row)
    frame = pd.DataFrame(rows, columns=list(COLUMNS)).set_index("height", drop=False)
    errors = _bootstrap(field, heights, params, n_boot, seed)
    if errors is not None:
        frame["centre_err"], frame["width_err"], frame["n_boot_converged"] = errors
        # a step's c sits anywhere in a flat valley of the cost within its cell: the scatter
        # of the refits is where they stopped, not an error
        frame.loc[~frame["resolved"], ["width", "width_err", "centre_err"]] = math.nan
    else:
        frame.loc[~frame["resolved"], "width"] = math.nan
    return frame


#: Blocks the zone fits' bootstrap resamples: the run's fine time blocks (``run.MAX_BLOCKS``)
#: merged into this many, each longer than the flow's correlation time, as the bootstrap
#: takes them to be independent (the Couette measures count the correlation instead:
#: ``bandsweep.measures.blocks``).
ZONE_BLOCKS = 20


def _coarse(blocks: np.ndarray) -> np.ndarray:
    """Neighbouring time blocks merged into at most :data:`ZONE_BLOCKS` (their means)."""
    groups = np.array_split(np.arange(len(blocks)), min(ZONE_BLOCKS, len(blocks)))
    return np.stack([blocks[g].mean(axis=0) for g in groups])


def _bootstrap(field: SplitField, heights, params, n_boot: int, seed: int):
    """Standard errors of c and W per height over block resamples (None: no blocks)."""
    blocks = field.block_velocity
    if blocks is None or n_boot < 2 or len(blocks) < 2:
        return None
    if seed is None:
        raise ValueError("seed must be given: bootstrap errors are meant to be reproducible")
    blocks = np.asarray(blocks, dtype=float)[:, heights] / field.strip_speed
    n_blocks = len(blocks)
    picks = np.random.default_rng(seed).integers(0, n_blocks, size=(n_boot, n_blocks))
    counts = np.stack([np.bincount(p, minlength=n_blocks) for p in picks]) / n_blocks
    means = np.tensordot(counts, blocks, axes=1)  # (n_boot, heights, nz)
    fitted = np.flatnonzero(np.all(np.isfinite(params), axis=1))
    centre_err = np.full(heights.size, np.nan)
    width_err = np.full(heights.size, np.nan)
    kept = np.zeros(heights.size, dtype=int)
    if fitted.size == 0:
        return centre_err, width_err, kept
    z = np.arange(field.nz, dtype=float)
    for i in fitted:  # height by height: each needs only the images of its own width
        u = means[:, i]
        p, converged = refit_batch(z, u, np.repeat(params[i : i + 1], n_boot, axis=0), field)
        sample = p[converged & np.all(np.isfinite(u), axis=1)]
        kept[i] = len(sample)
        if kept[i] >= 2:
            centre_err[i], width_err[i] = sample[:, 1:].std(axis=0, ddof=1)
    return centre_err, width_err, kept


# -- run metrics --------------------------------------------------------------------------------
def _crossing_down(h: np.ndarray, u: np.ndarray, level: float) -> float:
    """The first height where ``u``, walked upward, falls below ``level`` (interpolated)."""
    below = u < level
    if not below.any():
        return math.nan
    k = int(np.argmax(below))
    if k == 0:
        return float(h[0])
    return float(h[k - 1] + (level - u[k - 1]) * (h[k] - h[k - 1]) / (u[k] - u[k - 1]))


def centre_line_velocity(source) -> np.ndarray:
    """v/V above the strip centre at heights 0 .. H (the mean of the middle line or two)."""
    field = SplitField.of(source)
    lines = list(field.strip)
    middle = lines[(len(lines) - 1) // 2 : len(lines) // 2 + 1]
    u = np.asarray(field.velocity, dtype=float)[: field.filling + 1, middle]
    return u.mean(axis=1) / field.strip_speed


#: The keys of :func:`split_metrics`, each with its one-line meaning.
SPLIT_METRICS = {spec.name: spec.description for spec in METRICS if spec.family == "split"}


def split_metrics(source, fits: pd.DataFrame | None = None, **fit_options) -> dict:
    """Scalar metrics of one split-bottom run, the keys of ``SPLIT_METRICS`` (floats, NaN
    when undefined; ``reaches_surface`` a bool, False for an invalid field).

    ``fits`` is its :func:`zone_fits` table (computed with ``fit_options`` when not given).
    ``dome_height`` is interpolated linearly between the heights either side of the first
    one, from the bottom row up, where v/V above the strip centre is below 1/2 (NaN if none);
    ``zone_width_slope`` needs three heights with a resolved width.
    """
    field = SplitField.of(source)
    if fits is None:
        fits = zone_fits(field, **fit_options)
    top = fits.loc[field.filling]
    u = centre_line_velocity(field)
    dome = _crossing_down(np.arange(u.size, dtype=float), u, DOME_LEVEL)
    return {
        "surface_width": _number(top, "width"),
        "surface_width_err": _number(top, "width_err"),
        "surface_centre": _number(top, "centre"),
        "surface_centre_err": _number(top, "centre_err"),
        "surface_amplitude": _number(top, "amplitude"),
        "surface_r2": _number(top, "r2"),
        "dome_height": dome,
        "reaches_surface": bool(np.all(np.isfinite(u)) and not math.isfinite(dome)),
        "strip_speed": float(field.strip_speed),
        "strip_rate": float(field.strip_rate),
        "zone_width_slope": _slope(fits["height"], fits["width"]),
        "surface_rest_speed": _rest_speed(field),
        "merge_height": merge_height(field),
    }


def merge_height(source) -> float:
    """The lowest height h = 1 .. H where the line farthest from both splits moves at more
    than half the speed over the strip centre, and at more than ``MERGE_MIN_SPEED`` strip
    speeds (NaN if none): the two zones have met above the part at rest, and the shear has
    left the split (a plug that dies out above the strip while nothing moves is a dome)."""
    field = SplitField.of(source)
    far = field.rest_line
    u = np.asarray(field.velocity, dtype=float)
    strip = centre_line_velocity(field) * field.strip_speed
    for h in range(1, field.filling + 1):
        moving = u[h, far] > MERGE_MIN_SPEED * field.strip_speed
        if strip[h] > 0 and moving and u[h, far] > 0.5 * strip[h]:
            return float(h)
    return math.nan


def above_merge(heights, merge: float) -> np.ndarray:
    """Which ``heights`` are at or above the ``merge`` height (none when it is NaN): there the
    two zones have met above the part at rest, and no zone is measured."""
    heights = np.asarray(heights)
    return np.isfinite(merge) & (heights >= merge)


def judge_stored_zones(zones: pd.DataFrame, field: SplitField) -> pd.DataFrame:
    """A run's zone fits as stored by a version before ``above_merge``, judged by the rule
    :func:`zone_fits` applies today: no zone at or above the :func:`merge_height` of the run's
    ``field``, nor where the stored (A, c, W) lie on today's bounds (:func:`_on_bound`; older
    versions allowed a larger amplitude). Those heights get ``ok`` False and NaN values, as
    :func:`zone_fits` gives them; the other rows are as stored."""
    zones = zones.copy()
    low, high = _bounds(field)
    stored = zones[["amplitude", "centre", "width"]].to_numpy(dtype=float)
    bound = np.array([_on_bound(p, low, high) for p in stored], dtype=bool)
    above = above_merge(zones["height"].to_numpy(), merge_height(field))
    no_zone = above | bound
    zones.loc[no_zone, list(ZONE_VALUES)] = math.nan
    zones["ok"] = zones["ok"].fillna(False).astype(bool).to_numpy() & ~no_zone
    zones["above_merge"] = above
    return zones


def _rest_speed(field: SplitField) -> float:
    """v/V at the surface line farthest from both splits, over the part at rest."""
    rest = np.asarray(field.velocity, dtype=float)[field.filling, field.rest_line]
    return float(rest / field.strip_speed)


def _number(row, key: str) -> float:
    """One value of a table row as a float (NaN stays NaN)."""
    return float(np.asarray(row[key], dtype=float))


def _slope(h, w) -> float:
    h, w = np.asarray(h, dtype=float), np.asarray(w, dtype=float)
    keep = np.isfinite(w)
    if keep.sum() < 3:
        return math.nan
    return float(np.polyfit(h[keep], w[keep], 1)[0])


# -- collapse of the surface profiles -----------------------------------------------------------
class SurfaceProfile(NamedTuple):
    """One filling's surface profile v/V against z, its splits and its fitted zone."""

    z: np.ndarray
    u: np.ndarray
    splits: tuple[float, float]
    nz: int
    centre: float
    width: float
    amplitude: float = 1.0
    label: object = None


def surface_profile(source, fits: pd.DataFrame | None = None, label=None) -> SurfaceProfile:
    """The surface row (h = H) of a split-bottom run with its zone fit, for :func:`collapse`."""
    field = SplitField.of(source)
    fits = zone_fits(field, n_boot=0) if fits is None else fits
    top = fits.loc[field.filling]
    u = np.asarray(field.velocity, dtype=float)[field.filling] / field.strip_speed
    return SurfaceProfile(
        np.arange(field.nz, dtype=float), u, field.splits, field.nz,
        _number(top, "centre"), _number(top, "width"), _number(top, "amplitude"), label,
    )  # fmt: skip


def collapse(profiles) -> pd.DataFrame:
    """Fold every filling's surface profile onto one axis, ``x = (z - z_c) / W``.

    Each point belongs to the zone of its nearer split (periodic distance); ``x`` is measured
    from that zone's centre (``z_L = split_left - c``, ``z_R = split_right + c``), positive
    towards the strip (the moving side), negative over the part at rest, so that every zone of
    every filling should lie on ``1/2 [1 + erf(x)]``. Columns: ``label`` (the profile's, or
    its index), ``side`` (``"left"``/``"right"``), ``x`` and ``u``, v/V over the amplitude A.
    Profiles whose centre or width is not finite are left out.
    """
    parts = []
    for index, prof in enumerate(profiles):
        if not (math.isfinite(prof.centre) and math.isfinite(prof.width) and prof.width > 0):
            continue
        z = np.asarray(prof.z, dtype=float)
        u = np.asarray(prof.u, dtype=float) / prof.amplitude
        nz = prof.nz
        left, right = prof.splits[0] - prof.centre, prof.splits[1] + prof.centre
        d_left = (z - left + 0.5 * nz) % nz - 0.5 * nz  # signed periodic distance, (-nz/2, nz/2]
        d_right = (right - z + 0.5 * nz) % nz - 0.5 * nz
        near_left = np.abs(d_left) <= np.abs(d_right)
        x = np.where(near_left, d_left, d_right) / prof.width
        label = index if prof.label is None else prof.label
        parts.append(
            pd.DataFrame(
                {"label": [label] * z.size, "side": np.where(near_left, "left", "right"),
                 "x": x, "u": u}
            )
        )  # fmt: skip
    if not parts:
        return pd.DataFrame(columns=["label", "side", "x", "u"])
    return pd.concat(parts, ignore_index=True)


def collapse_rms(folded: pd.DataFrame, x_max: float = 2.0) -> float:
    """Root-mean-square deviation of a :func:`collapse` from ``1/2 [1 + erf(x)]`` over the
    points with ``|x| <= x_max`` (the zone itself: the plateaus agree with any step); NaN when
    there is none. Small (a few percent of the step) when the fillings collapse."""
    near = np.abs(folded["x"].to_numpy(dtype=float)) <= x_max
    if not near.any():
        return math.nan
    x, u = folded["x"].to_numpy(dtype=float)[near], folded["u"].to_numpy(dtype=float)[near]
    return float(np.sqrt(np.mean((u - 0.5 * (1.0 + erf(x))) ** 2)))


def run_split_metrics(result) -> tuple[dict, dict | None]:
    """The split metrics of any run (NaN outside the split-bottom cell or for a diverged run,
    and ``reaches_surface`` False outside it, as a diverged run's flags are NaN: every run has
    the same metric columns) and its zone fits as a dict of aligned arrays (None outside the
    split-bottom cell)."""
    if getattr(result, "flux_field", None) is None:
        return outside_metrics(), None
    if not result.ok:
        return dict.fromkeys(SPLIT_METRICS, math.nan), None
    fits = zone_fits(result, seed=result.params.seed % 2**32)
    zones = {name: fits[name].to_numpy() for name in COLUMNS}
    return split_metrics(result, fits), zones


def outside_metrics() -> dict:
    """The split metrics of a run outside the split-bottom cell: NaN, and ``reaches_surface``
    False (there is no moving region above a strip to reach it)."""
    return dict.fromkeys(SPLIT_METRICS, math.nan) | {"reaches_surface": False}

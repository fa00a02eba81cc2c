"""Run one simulation of the arch model: :func:`simulate` and its :class:`Result`."""

from __future__ import annotations

import bisect
import contextlib
import math
import numbers
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bandsweep import agglomeration
from bandsweep.kernels import arch, arch3d
from bandsweep.kernels.rng import NDRAW, NDRAW_CUBIC, seed_key
from bandsweep.params import Params

#: A run is declared diverged when any edge force exceeds this multiple of the largest of the
#: wall forces and the force scale 1/k_f. Stable presets stay within a few wall forces.
FORCE_LIMIT_FACTOR = 100.0
#: Time blocks of the averaging window (bootstrap errors, stationarity check).
MAX_BLOCKS = 20
#: Steps per kernel call during warm-up: a compromise between progress updates and overhead.
WARMUP_CHUNK = 2000
#: Lattices with at least this many cells (square or cubic) run the row-parallel kernel when
#: threads > 1.
PARALLEL_MIN_CELLS = 256 * 256
#: Bootstrap resamples of the band centre and width: a 7 percent relative error on the errors,
#: at a tenth of the cost of a default run (32 x 32, 20000 steps).
BOOTSTRAP_SAMPLES = 100

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"


def force_weights(params: Params) -> tuple[float, float, float, float]:
    """Weights (a_line, a_opp, a_touch, a_self) of the generalized force update.

    ``simple`` (eqs 2-5): the plain average of five edges, 1/5 each (the along-line pair counts
    two). ``complete-literal`` (eqs 7-10 as printed): alpha times the along-line mean plus beta
    times the opposite edge, over alpha + beta. ``complete``: the same with the edge itself in
    the along-line mean, (L1 + S + L2)/3, which damps the period-2 mode the printed form leaves
    undamped (docs/model.md).
    """
    if params.model == "simple":
        return 0.2, 0.2, 0.2, 0.2
    total = params.alpha + params.beta
    if params.model == "complete-literal":
        return params.alpha / (2 * total), params.beta / total, 0.0, 0.0
    third = params.alpha / (3 * total)
    return third, params.beta / total, 0.0, third


def kernel_inputs(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """The coefficient and switch vectors the kernels read."""
    coef = np.zeros(arch.N_COEF)
    coef[[arch.A_LINE, arch.A_OPP, arch.A_TOUCH, arch.A_SELF]] = force_weights(params)
    coef[arch.C1] = params.c1
    coef[arch.C2] = params.c2
    coef[arch.EPS] = params.epsilon
    coef[arch.K] = params.K
    coef[arch.KF] = params.k_f
    coef[arch.SIGMA] = params.sigma
    coef[arch.SIGMA_PSI] = params.sigma_psi
    coef[arch.F0] = params.F0
    coef[arch.KAPPA] = params.kappa
    flags = np.zeros(arch.N_FLAGS, dtype=np.int64)
    flags[arch.PENALTY_GRADIENT] = params.penalty == "gradient"
    flags[arch.TRANSPORT_THRESHOLD] = params.transport == "threshold"
    flags[arch.STATIC_TOP] = params.F1 == 0
    flags[arch.STATIC_BOTTOM] = params.F2 == 0
    flags[arch.STATIC_HOLD] = params.static_friction == "hold"
    flags[arch.STATIC_PERMANENT] = params.static_slip == "permanent"
    return coef, flags


def wall_velocity(params: Params, wall_force: float) -> float:
    """Transport rate of a glued wall row whose x edges both carry ``wall_force``."""
    threshold = params.transport == "threshold"
    return arch.signed_rate(2.0 * wall_force, params.K, params.k_f, threshold)


def force_limit(params: Params) -> float:
    # F0 is a threshold, not a force the lattice carries: it must not move the divergence test
    return FORCE_LIMIT_FACTOR * max(params.F1, params.F2, 1.0 / params.k_f)


def n_profiles(params: Params) -> int:
    """Profiles the kernels accumulate: velocity, speed, density, flux, force (and vz)."""
    return arch3d.N_PROF_CUBIC if params.cubic else arch.N_PROF


def row_positions(ny: int) -> np.ndarray:
    """y of each row centre, ascending: 0 at the bottom (F2) wall row, 1 at the top (F1) row."""
    return np.linspace(0.0, 1.0, ny)


@dataclass
class State:
    """The lattice state and the work buffers of one run (lattice order: row 0 at the top).

    Shapes are given for the square lattice; on the cubic one every (ny, nx) is (ny, nz, nx),
    ``force`` has the 12 face components of ``arch3d``, ``rate`` and ``flux`` 3 directions.
    """

    force: np.ndarray  # (4, ny, nx): x+, x-, y+, y-
    spare: np.ndarray
    psi: np.ndarray  # (ny, nx)
    rate: np.ndarray  # (2, ny, nx): signed x and y transport rates
    flux: np.ndarray  # (2, ny, nx): out-limited face fluxes
    limiter: np.ndarray  # (ny, nx)
    moved: np.ndarray  # (ny, nx): realised x flux
    bond_x: np.ndarray  # (ny, nx): penalty factor of the bond to the right neighbour
    bond_y: np.ndarray  # (ny, nx): ... and to the neighbour above
    noise: np.ndarray  # (rows, NDRAW * nx): one scratch row per thread
    bits: np.ndarray  # (rows, NDRAW * nx) uint64
    work: np.ndarray  # (rows, 4 * nx)
    row_stats: np.ndarray  # (ny, N_ROW_STATS)
    stuck: np.ndarray  # (N_STUCK, nx) uint8: cells still held by static friction
    step: int = 0
    bond_z: np.ndarray | None = None  # cubic: (ny, nz, nx), to the neighbour in front (k+1)
    psi_next: np.ndarray | None = None  # cubic: (ny, nz, nx), the new psi of a row

    def scratch_rows(self, rows: int) -> None:
        """Make sure the noise scratch has ``rows`` rows (1 serial, one per Numba thread)."""
        if self.noise.shape[0] < rows:
            self.noise = np.zeros((rows, self.noise.shape[1]))
            self.bits = np.zeros((rows, self.bits.shape[1]), dtype=np.uint64)
            self.work = np.zeros((rows, self.work.shape[1]))


def initial_state(params: Params) -> State:
    """Uniform half-full lattice, zero interior forces, walls glued (sections 4a and 5).

    The glued rows carry the wall force on their two x faces (top and bottom), zero on every
    other component, on either lattice.
    """
    ny, nx = params.ny, params.nx
    cells = (ny, params.nz, nx) if params.cubic else (ny, nx)
    components = arch3d.N_COMPONENTS if params.cubic else 4
    directions = 3 if params.cubic else 2
    force = np.zeros((components, *cells))
    force[arch.XP : arch.XM + 1, 0] = params.F1
    force[arch.XP : arch.XM + 1, ny - 1] = -params.F2
    rate = np.zeros((directions, *cells))
    rate[0, 0] = wall_velocity(params, params.F1)
    rate[0, ny - 1] = wall_velocity(params, -params.F2)
    # scratch per thread: the draws of one row (a line of nx cells on the square lattice, its
    # nz nx cells on the cubic one) and the logarithm's work
    row = nx * params.nz
    n_draw = NDRAW_CUBIC * row if params.cubic else NDRAW * nx
    n_work = arch3d.WORK_PER_CELL * row if params.cubic else 4 * nx
    return State(
        force=force,
        spare=force.copy(),
        psi=np.full(cells, 0.5),
        rate=rate,
        flux=np.zeros((directions, *cells)),
        limiter=np.ones(cells),
        moved=np.zeros(cells),
        bond_x=np.zeros(cells),
        bond_y=np.zeros(cells),
        bond_z=np.zeros(cells) if params.cubic else None,
        psi_next=np.zeros(cells) if params.cubic else None,
        noise=np.zeros((1, n_draw)),
        bits=np.zeros((1, n_draw), dtype=np.uint64),
        work=np.zeros((1, n_work)),
        row_stats=np.zeros((ny, arch3d.N_ROW_STATS_CUBIC if params.cubic else arch.N_ROW_STATS)),
        stuck=np.ones((arch.N_STUCK, *cells[1:]), dtype=np.uint8),
    )


def advance(
    state: State,
    params: Params,
    n_steps: int,
    *,
    prof: np.ndarray | None = None,
    threads: int = 1,
    force_parallel: bool = False,
) -> tuple[np.ndarray, bool]:
    """Advance ``state`` in place by ``n_steps``; returns (series, diverged).

    ``prof`` (shape (n_profiles(params), ny)), when given, accumulates row sums of the steps.
    """
    coef, flags = kernel_inputs(params)
    accumulate = prof is not None
    if prof is None:
        prof = np.zeros((n_profiles(params), params.ny))
    series = np.zeros((arch.N_SERIES, n_steps))
    large = params.cells >= PARALLEL_MIN_CELLS
    use_parallel = threads > 1 and (force_parallel or large)
    if use_parallel:
        import numba

        state.scratch_rows(numba.config.NUMBA_NUM_THREADS)
    lattice = (
        state.force, state.spare, state.psi, state.rate, state.flux, state.limiter,
        state.moved, state.bond_x, state.bond_y,
    )  # fmt: skip
    run = (
        state.noise, state.bits, state.work, state.row_stats, coef, flags,
        seed_key(params.seed), state.step, n_steps, accumulate, prof, series,
        force_limit(params), state.stuck,
    )  # fmt: skip
    with _numba_threads(threads if use_parallel else None):
        if params.cubic:
            kernel = arch3d.advance_parallel if use_parallel else arch3d.advance
            planar = params.components == "planar"
            done, diverged = kernel(*lattice, state.bond_z, state.psi_next, *run[:-1], planar,
                                    state.stuck)  # fmt: skip
        else:
            kernel = arch.advance_parallel if use_parallel else arch.advance
            done, diverged = kernel(*lattice, *run)
    state.step += done
    return series[:, :done], diverged


@contextlib.contextmanager
def _numba_threads(threads: int | None):
    """Run the row-parallel kernel on ``threads`` threads (at most Numba's pool size)."""
    if threads is None:
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(before)


@dataclass
class Result:
    """Outcome of one run. Profiles are ordered by ascending ``y`` (bottom wall first); fields
    are in lattice order (row 0 is the top wall row)."""

    params: Params
    status: str
    message: str
    steps_done: int
    y: np.ndarray
    velocity_profile: np.ndarray
    speed_profile: np.ndarray
    density_profile: np.ndarray
    flux_profile: np.ndarray
    force_profile: np.ndarray
    block_velocity: np.ndarray
    block_speed: np.ndarray
    block_density: np.ndarray
    series: dict[str, np.ndarray]
    fields: dict[str, np.ndarray]
    metrics: dict[str, Any]
    wall_speed: float
    runtime: float
    extra: dict[str, Any] = field(default_factory=dict)
    #: cubic lattice: the mean z velocity of each row (ascending y), None on the square one
    vz_profile: np.ndarray | None = None

    @property
    def mass_velocity_profile(self) -> np.ndarray:
        """The profile of record: the realised mass flux of each row over its mass, <flux> /
        <psi> (the mass-weighted mean velocity of the grains, in cells per step); the band
        metrics are measured on it."""
        return mass_velocity(self.flux_profile, self.density_profile)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    def profiles_frame(self):
        """The profiles as a pandas DataFrame, one row per lattice row."""
        import pandas as pd

        return pd.DataFrame(
            {
                "y": self.y,
                "velocity": self.velocity_profile,
                "speed": self.speed_profile,
                "density": self.density_profile,
                "flux": self.flux_profile,
                "force": self.force_profile,
                "mass_velocity": self.mass_velocity_profile,
            }
        )

    def series_frame(self):
        import pandas as pd

        return pd.DataFrame(self.series)


def _block_sizes(n: int, n_blocks: int) -> list[int]:
    base, rest = divmod(n, n_blocks)
    return [base + (1 if b < rest else 0) for b in range(n_blocks)]


def simulate(
    params: Params | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
    snapshot_steps: Iterable[int] = (),
    **overrides: Any,
) -> Result:
    """Run the arch model with ``params`` and measure its shear band.

    Parameters
    ----------
    params
        The run's parameters; ``None`` means the defaults. Keyword ``overrides`` replace
        fields (``simulate(sigma=0.02)``).
    progress
        Called as ``progress(steps_done, steps_total)`` after each chunk of steps.
    threads
        Numba threads for one large lattice (>= 256 x 256 cells); results are bit-identical
        for any value.
    snapshot_steps
        Steps (0 = the initial state, at most ``steps``) at which to record the ``vx``,
        ``vy`` and ``psi`` fields, in ``result.extra["snapshots"]`` as ``{step: {"vx": ...,
        "vy": ..., "psi": ...}}`` (lattice order; on the cubic lattice the middle plane
        k = nz // 2). Recording changes no other result.

    Returns
    -------
    Result
        Profiles averaged along the walls and over the steps after ``warmup``, in
        ``MAX_BLOCKS`` time blocks; final fields; per-step series; metrics; ``status`` is
        ``"ok"`` or ``"diverged"`` (forces blew up; profiles and metrics are then NaN).
    """
    params = Params() if params is None else params
    if overrides:
        params = params.replace(**overrides)
    snapshot_steps = checked_snapshot_steps(snapshot_steps, params.steps)
    t0 = time.perf_counter()
    state = initial_state(params)
    series_chunks: list[np.ndarray] = []
    diverged = False
    watch = _Watch(params, snapshot_steps)
    watch.observe(state)

    def run(n: int, prof: np.ndarray | None = None) -> bool:
        # stop at every sample and snapshot step: chunked advance is bit-identical to one call
        end, div = state.step + n, False
        while state.step < end and not div:
            stop = watch.next_stop(state.step, end)
            chunk, div = advance(state, params, stop - state.step, prof=prof, threads=threads)
            series_chunks.append(chunk)
            watch.observe(state)
        if progress is not None:
            progress(state.step, params.steps)
        return div

    for n in _block_sizes(params.warmup, max(1, -(-params.warmup // WARMUP_CHUNK))):
        if n and not diverged:
            diverged = run(n)
    n_blocks = min(MAX_BLOCKS, params.averaging_steps)
    sizes = _block_sizes(params.averaging_steps, n_blocks)
    block_prof = np.full((n_blocks, n_profiles(params), params.ny), np.nan)
    for b, n in enumerate(sizes):
        if diverged:
            break
        prof = np.zeros((n_profiles(params), params.ny))
        diverged = run(n, prof)
        block_prof[b] = prof / (n * params.row_cells)
    result = _result(params, state, block_prof, sizes, series_chunks, diverged, t0)
    lifetimes = agglomeration.undefined_metrics() if diverged else watch.episodes.metrics()
    clash = result.metrics.keys() & lifetimes.keys()
    if clash:  # as in run_metrics: one namespace, no silent overwrite
        raise RuntimeError(f"metric names defined twice: {sorted(clash)}")
    result.metrics.update(lifetimes)
    if snapshot_steps:
        result.extra["snapshots"] = watch.snapshots
    return result


def checked_snapshot_steps(steps: Iterable[int], total: int) -> list[int]:
    """Sorted distinct snapshot steps, each an integer in [0, total]; ValueError otherwise."""
    if isinstance(steps, str | bytes) or not isinstance(steps, Iterable):
        raise ValueError(f"snapshot_steps={steps!r} must be a list of integer steps")
    checked = set()
    for step in steps:
        if isinstance(step, bool) or not isinstance(step, numbers.Integral):
            raise ValueError(f"snapshot step {step!r} must be an integer")
        if not 0 <= step <= total:
            raise ValueError(f"snapshot step {step} must be in [0, steps={total}]")
        checked.add(int(step))
    return sorted(checked)


class _Watch:
    """What a run records between kernel calls: psi samples for the agglomeration episodes
    (every ``agglomeration.SAMPLE_EVERY`` steps of the averaging window) and snapshots."""

    def __init__(self, params: Params, snapshot_steps: list[int]) -> None:
        self.warmup, self.every = params.warmup, agglomeration.SAMPLE_EVERY
        self.snapshot_steps = snapshot_steps
        self.snapshots: dict[int, dict[str, np.ndarray]] = {}
        self.episodes = agglomeration.EpisodeCounter(
            (params.ny - 2) * params.row_cells, self.every
        )

    def next_stop(self, step: int, end: int) -> int:
        k = bisect.bisect_right(self.snapshot_steps, step)
        snapshot = self.snapshot_steps[k] if k < len(self.snapshot_steps) else end
        sample = self.warmup + self.every * (max(step - self.warmup, -1) // self.every + 1)
        return min(end, snapshot, sample)

    def observe(self, state: State) -> None:
        step = state.step
        if step > self.warmup and (step - self.warmup) % self.every == 0:
            self.episodes.add(state.psi[1:-1] > agglomeration.LEVEL)
        if step in self.snapshot_steps and step not in self.snapshots:
            vx, vy, psi = state.rate[0], state.rate[1], state.psi
            if psi.ndim == 3:  # cubic: the middle plane, the one plot_snapshot shows
                k = psi.shape[1] // 2
                vx, vy, psi = vx[:, k], vy[:, k], psi[:, k]
            self.snapshots[step] = {"vx": vx.copy(), "vy": vy.copy(), "psi": psi.copy()}


#: Band metrics also reported for the requested transport rate (suffix ``_rate``) beside those
#: of the profile of record, the realised mass flux.
RATE_METRICS = (
    "band_center", "band_width", "width_10_90", "width_10_90_cells", "zero_crossing",
    "fit_r2", "band_at_wall", "stagnant_rows_bottom", "stagnant_rows_top",
)  # fmt: skip


def run_metrics(
    *, y, mass_velocity_profile, block_mass_velocity, velocity_profile, speed_profile, psi,
    block_series, wall_speed, valid, seed, noise_speed=0.0, vz_profile=None,
) -> dict[str, Any]:  # fmt: skip
    """Band, density and window metrics of one run (NaN band metrics when not ``valid``).

    The band metrics are measured on the profile of record, the realised mass-flux velocity
    (<flux> / <psi> per row: what the grains did, after the limiters), with bootstrap errors
    over its time blocks; the main ones are measured on the requested transport rate too
    (``RATE_METRICS``, suffix ``_rate``). Both judge "at rest" on the mean speed, ``|v|``
    averaged over time and the row, above the speed the transport noise alone gives
    (``noise_speed``). ``interior_overshoot`` is the largest mean |v| of an interior row over
    the wall speed: above 1, the interior moves faster than the wall that drives it (the fixed
    force scales c1 and c2 inject force of their own; docs/model.md).

    ``vz_mean`` is the cubic lattice's mean z velocity over the interior rows and the averaging
    window, in units of the wall speed (nothing drives z: it measures a sideways drift); NaN on
    the square lattice and for a diverged run.
    """
    from bandsweep import metrics

    parts = []
    if valid:
        # the band is measured on the interior rows: the glued wall rows are boundary
        # conditions, their velocity imposed rather than measured (and not comparable with
        # the interior's once the limiters saturate it, e.g. k_f = 200)
        inner = slice(1, -1)
        at_rest = {
            "wall_speed": wall_speed, "speed": speed_profile[inner], "noise_speed": noise_speed,
        }  # fmt: skip
        parts.append(metrics.band_metrics(y[inner], mass_velocity_profile[inner], **at_rest))
        rate = metrics.band_metrics(y[inner], velocity_profile[inner], **at_rest)
        parts.append({f"{k}_rate": rate[k] for k in RATE_METRICS})
        parts.append(
            metrics.bootstrap_band(
                y[inner], block_mass_velocity[:, inner], n_boot=BOOTSTRAP_SAMPLES, seed=seed
            )
        )
        overshoot = float(np.max(np.abs(velocity_profile[1:-1])) / wall_speed)
        parts.append({"interior_overshoot": overshoot})
        parts.append(metrics.stationarity(block_series))
    else:
        undefined = metrics.undefined_metrics()
        parts.append(undefined)
        parts.append({f"{k}_rate": undefined[k] for k in RATE_METRICS})
        parts.append({"interior_overshoot": math.nan})
    parts.append(metrics.density_metrics(psi[1:-1]))
    vz_mean = math.nan
    if valid and vz_profile is not None:
        vz_mean = float(np.mean(vz_profile[1:-1]) / wall_speed)
    parts.append({"vz_mean": vz_mean})
    out: dict[str, Any] = {}
    for part in parts:
        # the metric families share one namespace (the columns of a sweep's table): a name
        # used twice would silently overwrite a metric
        clash = out.keys() & part.keys()
        if clash:
            raise RuntimeError(f"metric names defined twice: {sorted(clash)}")
        out.update(part)
    return out


#: A row whose time-averaged mass is below this holds no grains: it moves none (velocity 0).
EMPTY_ROW = 1e-9


def mass_velocity(flux: np.ndarray, density: np.ndarray) -> np.ndarray:
    """<flux> / <psi> row by row; 0 for a row that holds no mass (the printed penalty empties
    whole rows), which moves none. NaN stays NaN (a diverged run)."""
    held = density > EMPTY_ROW
    with np.errstate(invalid="ignore", divide="ignore"):
        velocity = np.where(held, flux / np.where(held, density, 1.0), 0.0)
    return np.where(np.isnan(density) | np.isnan(flux), np.nan, velocity)


def _cap_wall_flux(prof: np.ndarray) -> None:
    """A glued wall row moves rigidly at its rate, but like any cell it cannot move more mass
    in a step than it holds: its realised flux is sign(v) min(|v|, psi) (the kernels record its
    rate). ``prof`` is [..., profile, row], rows ascending; changed in place."""
    for row in (0, -1):
        flux, psi = prof[..., arch.PROF_FLUX, row], prof[..., arch.PROF_PSI, row]
        prof[..., arch.PROF_FLUX, row] = np.sign(flux) * np.minimum(np.abs(flux), psi)


def _result(params, state, block_prof, sizes, series_chunks, diverged, t0) -> Result:
    ny = params.ny
    # lattice row i sits at y = 1 - i/(ny-1): flip rows so that profiles ascend in y
    blocks = block_prof[:, :, ::-1].copy()
    _cap_wall_flux(blocks)
    weights = np.asarray(sizes, dtype=float) / params.averaging_steps
    mean = (
        np.tensordot(weights, blocks, axes=1)
        if not diverged
        else np.full(blocks.shape[1:], np.nan)
    )
    series = np.concatenate(series_chunks, axis=1) if series_chunks else np.zeros((3, 0))
    wall_speed = max(abs(wall_velocity(params, params.F1)), abs(wall_velocity(params, params.F2)))
    y = row_positions(ny)
    if diverged:
        status = STATUS_DIVERGED
        message = (
            f"edge forces exceeded {force_limit(params):g} (or became non-finite) at step "
            f"{state.step}; the model '{params.model}' is unstable for these parameters"
        )
    else:
        status, message = STATUS_OK, ""
    metrics = run_metrics(
        y=y,
        mass_velocity_profile=mass_velocity(mean[arch.PROF_FLUX], mean[arch.PROF_PSI]),
        block_mass_velocity=mass_velocity(blocks[:, arch.PROF_FLUX], blocks[:, arch.PROF_PSI]),
        velocity_profile=mean[arch.PROF_V],
        speed_profile=mean[arch.PROF_SPEED],
        noise_speed=params.sigma_psi * math.sqrt(2.0 / math.pi),
        psi=state.psi,
        block_series=_block_series(series, params, sizes),
        wall_speed=wall_speed,
        valid=not diverged,
        seed=params.seed % 2**32,
        vz_profile=mean[arch3d.PROF_VZ] if params.cubic else None,
    )
    return Result(
        params=params,
        status=status,
        message=message,
        steps_done=state.step,
        y=y,
        velocity_profile=mean[arch.PROF_V],
        speed_profile=mean[arch.PROF_SPEED],
        density_profile=mean[arch.PROF_PSI],
        flux_profile=mean[arch.PROF_FLUX],
        force_profile=mean[arch.PROF_FORCE],
        block_velocity=blocks[:, arch.PROF_V],
        block_speed=blocks[:, arch.PROF_SPEED],
        block_density=blocks[:, arch.PROF_PSI],
        series={
            "step": np.arange(1, series.shape[1] + 1),
            "mean_speed": series[arch.SERIES_SPEED],
            "psi_spread": series[arch.SERIES_PSI_SPREAD],
            "total_mass": series[arch.SERIES_MASS],
        },
        fields=_fields(state),
        metrics=metrics,
        wall_speed=wall_speed,
        runtime=time.perf_counter() - t0,
        vz_profile=mean[arch3d.PROF_VZ].copy() if params.cubic else None,
    )


def _fields(state: State) -> dict[str, np.ndarray]:
    """Final fields: psi, every force component, the rates (cubic: (ny, nz, nx) arrays)."""
    fields = {"psi": state.psi.copy()}
    for c, name in enumerate(arch3d.COMPONENT_NAMES[: state.force.shape[0]]):
        fields[f"force_{name}"] = state.force[c].copy()
    for d, name in enumerate("xyz"[: state.rate.shape[0]]):
        fields[f"v{name}"] = state.rate[d].copy()
    return fields


def _block_series(series: np.ndarray, params: Params, sizes: list[int]) -> np.ndarray:
    """Means of (mean speed, psi spread) over each time block of the averaging window."""
    window = series[:, params.warmup :]
    out = np.full((len(sizes), 2), np.nan)
    start = 0
    for b, n in enumerate(sizes):
        part = window[:, start : start + n]
        if part.shape[1] == n:
            out[b] = part[arch.SERIES_SPEED].mean(), part[arch.SERIES_PSI_SPREAD].mean()
        start += n
    return out


def warm_up(*, parallel: bool = False, lattice: str = "square") -> Result:
    """Compile (or load from Numba's cache) the kernels of ``lattice`` once, with a tiny run;
    returns it.

    Sweeps call this in the parent before starting workers, so that workers only ever load the
    cache and concurrent compiles cannot race on it, and once in each worker. The tiny run's
    metrics tell a sweep which metric columns its tables have (the same on either lattice).
    """
    shape = {"nx": 4, "ny": 8}
    if lattice == "cubic":
        shape = {**shape, "lattice": "cubic", "nz": 3}
    result = simulate(Params(**shape, steps=3, warmup=1, seed=0))
    if parallel:
        params = Params(**shape, steps=2, warmup=1)
        advance(initial_state(params), params, 1, threads=2, force_parallel=True)
    return result

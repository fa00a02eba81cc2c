"""Run one simulation: :func:`simulate`, its time loop in chunks and blocks, and ``warm_up``."""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable, Iterable
from typing import Any, cast

import numpy as np

from bandsweep.engine import limits
from bandsweep.engine.lines import Batch
from bandsweep.engine.params import Params
from bandsweep.engine.state import initial_state, n_profiles
from bandsweep.engine.stepper import advance
from bandsweep.engine.workspace import Workspace
from bandsweep.measures import agglomeration, coherence, limiters, metrics
from bandsweep.simulation.geometry import Geometry, geometry_of
from bandsweep.simulation.observers import (
    AgglomerationSampler,
    FlowSampler,
    Observer,
    Snapshots,
    fire,
    next_stop,
)
from bandsweep.simulation.result import Result, build_result

#: Time blocks of the averaging window (errors, convergence check): short enough that the
#: autocorrelation of the band measures is resolved (50 steps at the default 10000-step window,
#: against correlation times of several hundred steps), few enough to cost nothing.
MAX_BLOCKS = 200
#: Steps per kernel call during warm-up: a compromise between progress updates and overhead.
WARMUP_CHUNK = 2000


def block_sizes(n: int, n_blocks: int) -> list[int]:
    base, rest = divmod(n, n_blocks)
    return [base + (1 if b < rest else 0) for b in range(n_blocks)]


def warmup_chunks(params: Params) -> list[int]:
    """The kernel calls of the warm-up, in steps (of at most :data:`WARMUP_CHUNK`)."""
    return block_sizes(params.warmup, max(1, -(-params.warmup // WARMUP_CHUNK)))


def window_blocks(params: Params) -> list[int]:
    """The time blocks of a run's fixed window, in steps (:data:`MAX_BLOCKS` of them)."""
    return block_sizes(params.averaging_steps, min(MAX_BLOCKS, params.averaging_steps))


def simulate(
    params: Params | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
    snapshot_steps: Iterable[int] = (),
    max_memory: float | None = limits.DEFAULT_MAX_MEMORY,
    geometry: Geometry | None = None,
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
    max_memory
        Refuse the run, before anything is allocated, if its estimated memory
        (:func:`bandsweep.engine.limits.run_memory`, with its snapshots) is above this many bytes
        (default 4 GB); ``None``: no limit.
    geometry
        The run's geometry unit (:mod:`bandsweep.simulation.geometry`: its line fields, its
        measures at the end, its sweep record); ``None`` means that of ``params.geometry``. It must
        run on the boundaries of ``params.geometry``, which the engine builds.

    Returns
    -------
    Result
        Profiles averaged along the walls and over the steps after ``warmup``, in
        ``MAX_BLOCKS`` time blocks; the geometry's line fields, averaged the same way; final
        fields; per-step series; metrics (the geometry's among them); ``status`` is
        ``"ok"`` or ``"diverged"`` (forces blew up; profiles and metrics are then NaN).

    Raises
    ------
    TypeError
        ``params`` is not a Params (a dict: pass ``Params(**d)`` or ``simulate(**d)``).
    ValueError
        A bad field value (:class:`~bandsweep.engine.params.ParamsError`), threads or snapshot
        steps; a run above ``max_memory`` (:class:`~bandsweep.engine.limits.LimitError`); a
        ``geometry`` on other boundaries than ``params.geometry``.
    """
    params = Params() if params is None else params
    if not isinstance(params, Params):  # a dict or a string failed later, an AttributeError
        hint = (
            "; for a dict d, pass Params(**d) or simulate(**d)" if isinstance(params, dict) else ""
        )
        raise TypeError(
            f"params must be a Params or None, not {type(params).__name__} {params!r:.40}{hint}"
        )
    if overrides:
        params = params.replace(**overrides)
    geometry = geometry_of(params) if geometry is None else geometry
    geometry.check(params)
    limits.check_threads(threads)
    snapshot_steps = checked_snapshot_steps(snapshot_steps, params.steps)
    if max_memory is not None:
        limits.check_run_memory(params, checked_limit(max_memory), len(snapshot_steps),
                                "max_memory=", "in bytes, or None for no limit")  # fmt: skip
    t0 = time.perf_counter()
    state = initial_state(params)
    workspace = Workspace.for_state(state, params)
    series_chunks: list[np.ndarray] = []
    diverged = False
    sampler, snapshots = AgglomerationSampler(params), Snapshots(snapshot_steps)
    # the agglomeration samples are taken inside the kernel calls; the flow's pairs of steps
    # (20 in a default window) and the snapshots stop a block
    flow = FlowSampler(params, workspace)
    observers: tuple[Observer, ...] = (flow, snapshots) if snapshot_steps else (flow,)
    fire(observers, state)

    def run(n: int, prof: np.ndarray | None = None, field: np.ndarray | None = None) -> bool:
        # stop wherever an observer fires: chunked advance is bit-identical to one call
        end, div = state.step + n, False
        while state.step < end and not div:
            n_steps = next_stop(observers, state.step, end) - state.step
            chunk, div = advance(state, params, n_steps, prof=prof, field=field, threads=threads,
                                 workspace=workspace,
                                 sample=sampler.in_kernel(state.step, n_steps))  # fmt: skip
            series_chunks.append(chunk)
            fire(observers, state)
        if progress is not None:
            progress(state.step, max(params.steps, state.step))
        return div

    for n in warmup_chunks(params):
        if n and not diverged:
            diverged = run(n)
    window = Window(params, geometry)
    for n in window_blocks(params):
        if diverged:
            window.add(n, None, None)  # blocks never run stay NaN
            continue
        prof, field = window.new_sums()
        diverged = run(n, prof, field)
        window.add(n, prof, field)

    def measured() -> Result:
        return build_result(params, state, window, series_chunks, diverged, t0)

    result = measured()
    checks: list[dict] = []  # the band at each check of an extended run
    while params.extends and not diverged and state.step < params.max_steps:
        checks.append(_band_check(result))
        if converged(checks, params):
            break
        start = result.metrics["stationary_from"]
        if not result.metrics["stationary"] and math.isfinite(start):
            # a drift: leave out the transient the check found (a stationary window keeps
            # all its blocks, however Chodera's start falls on its noise)
            window.drop_before(int(start))
        # double the window: the check is made O(log) times, each extension costs at most
        # as much as the run so far
        more = min(window.steps, params.max_steps - state.step)
        for n in block_sizes(more, max(1, round(more / window.block_steps))):
            prof, field = window.new_sums()
            diverged = run(n, prof, field)
            window.add(n, prof, field)
            if diverged:
                break
        window.coarsen(MAX_BLOCKS)
        result = measured()
    finish(result, geometry, sampler, flow, diverged)
    if snapshot_steps:
        result.extra["snapshots"] = snapshots.snapshots
    return result


def finish(
    result: Result,
    geometry: Geometry,
    sampler: AgglomerationSampler,
    flow: FlowSampler,
    diverged: bool,
) -> None:
    """Complete a run's ``result`` with what its samplers saw (agglomeration lifetimes, the
    flow's chatter, the limiter shares) and its geometry's measures at the end."""
    ny = result.params.ny
    if diverged:
        lifetimes = agglomeration.undefined_episode_metrics()
        chatter = coherence.undefined_metrics()
        bound, bound_rows = limiters.undefined_metrics(), limiters.undefined_profiles(ny)
    else:
        lifetimes = sampler.episodes.metrics()
        chatter = flow.flow.metrics()
        bound, bound_rows = flow.limits.metrics(), flow.limits.profiles()
    # lattice order -> ascending y, as every profile
    result.out_limited_profile = bound_rows["out_limited"][::-1].copy()
    result.in_limited_profile = bound_rows["in_limited"][::-1].copy()
    measured_metrics, extra = geometry.run_measures(result)
    result.metrics = metrics.merged(result.metrics, lifetimes, chatter, bound, measured_metrics)
    result.extra.update(extra)


#: An extended run's window must be at least this many of the longest band autocorrelation
#: time any of its checks measured: a short window can miss a slow motion of the band that an
#: earlier, longer look saw (the review's seed 37 of a 12 x 12 lattice: tau 25 steps at 4000
#: steps, 2967 at 64000).
MIN_WINDOW_TAUS = 10.0


def _band_check(result: Result) -> dict:
    """What one convergence check of an extended run saw: the band (the erf centre, else the
    band position, which every profile has), its error, its autocorrelation time, the window."""
    m = result.metrics
    name = "band_center" if math.isfinite(m["band_center_err"]) else "band_position"
    return {
        "value": m[name], "err": m[f"{name}_err"], "tau": m["band_tau"],
        "stationary": bool(m["stationary"]), "window": result.steps_done - m["window_start"],
    }  # fmt: skip


def converged(checks: list[dict], params: Params) -> bool:
    """Whether an extended run may stop after its latest check.

    The latest window passed the convergence check with the band's error at most
    ``err_target``; so did the check before it (one pass can be a fluke: the run goes on at
    least once past its first passing window), and the two windows' bands agree within two
    combined errors; and the window is at least :data:`MIN_WINDOW_TAUS` times the longest
    band autocorrelation time any check measured.
    """
    if len(checks) < 2:
        return False
    now, before = checks[-1], checks[-2]
    for check in (now, before):
        if not (check["stationary"] and math.isfinite(check["err"])):
            return False
        if check["err"] > params.err_target:
            return False
    agree = abs(now["value"] - before["value"]) <= 2.0 * math.hypot(now["err"], before["err"])
    taus = [c["tau"] for c in checks if math.isfinite(c["tau"])]
    long_enough = now["window"] >= MIN_WINDOW_TAUS * max(taus, default=math.inf)
    return agree and long_enough


class Window:
    """The averaging window of a run: its time blocks' profile sums (and the sums of the line
    fields its ``geometry`` declares), their lengths in steps, and the step the window starts
    at.

    A block's mean is its sum over ``steps x cells``; merging two neighbouring blocks adds
    their sums, so coarsening changes no block mean but the merged ones, and the window's
    mean not at all beyond rounding.
    """

    def __init__(self, params: Params, geometry: Geometry) -> None:
        self.params = params
        self.geometry = geometry
        self.start = params.warmup
        self.field_shape = geometry.field_shape(params)
        self.sizes: list[int] = []
        self._prof: list[np.ndarray] = []
        self._field: list[np.ndarray | None] = []

    def new_sums(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Zeroed profile and field sums of one block, for the kernels to accumulate into."""
        field = None if self.field_shape is None else np.zeros(self.field_shape)
        return np.zeros((n_profiles(self.params), self.params.ny)), field

    def add(self, n: int, prof: np.ndarray | None, field: np.ndarray | None) -> None:
        """Append a block of ``n`` steps with its sums; ``prof`` None: a block never run
        (its means are NaN)."""
        if prof is None:
            prof = np.full((n_profiles(self.params), self.params.ny), np.nan)
            field = None if self.field_shape is None else np.full(self.field_shape, np.nan)
        self.sizes.append(n)
        self._prof.append(prof)
        self._field.append(field)

    @property
    def steps(self) -> int:
        return sum(self.sizes)

    @property
    def block_steps(self) -> float:
        return self.steps / len(self.sizes)

    def drop_before(self, step: int) -> None:
        """Leave out the blocks that end at or before ``step``: a transient the convergence
        check found (it looks for one in the first half of the window only)."""
        while len(self.sizes) > 1 and self.start + self.sizes[0] <= step:
            self.start += self.sizes.pop(0)
            self._prof.pop(0)
            self._field.pop(0)

    def coarsen(self, max_blocks: int) -> None:
        """Merge neighbouring pairs of blocks until there are at most ``max_blocks``."""
        while len(self.sizes) > max_blocks:
            pairs = range(0, len(self.sizes) - 1, 2)
            odd = len(self.sizes) % 2
            self.sizes = [self.sizes[b] + self.sizes[b + 1] for b in pairs] + (
                self.sizes[-1:] if odd else []
            )
            self._prof = [self._prof[b] + self._prof[b + 1] for b in pairs] + (
                self._prof[-1:] if odd else []
            )
            self._field = [_add(self._field[b], self._field[b + 1]) for b in pairs] + (
                self._field[-1:] if odd else []
            )

    def block_means(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The blocks' mean profiles (blocks, profiles, ny) and, with the geometry's line
        fields, their mean fields (blocks, fields, ny, nz), lattice row order."""
        p = self.params
        prof = np.stack(
            [s / (n * p.row_cells) for s, n in zip(self._prof, self.sizes, strict=True)]
        )
        if self.field_shape is None:
            return prof, None
        # with line fields every block holds its sums (add() gives a block never run NaN ones)
        sums = cast(list[np.ndarray], self._field)
        mean = self.geometry.field_mean
        field = np.stack([mean(s, n, p) for s, n in zip(sums, self.sizes, strict=True)])
        return prof, field


def _add(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    return None if a is None or b is None else a + b


def checked_limit(max_memory: object) -> float:
    """``max_memory`` as a number of bytes; ValueError naming it unless it is a number > 0."""
    number = isinstance(max_memory, numbers.Real) and not isinstance(max_memory, bool)
    if not number or not float(max_memory) > 0:  # type: ignore[arg-type]
        raise ValueError(
            f"max_memory={max_memory!r} must be a number of bytes > 0, or None for no limit"
        )
    return float(max_memory)  # type: ignore[arg-type]


def checked_snapshot_steps(steps: Iterable[int], total: int) -> list[int]:
    """Sorted distinct snapshot steps, each an integer in [0, total]; ValueError otherwise."""
    if isinstance(steps, str | bytes) or not isinstance(steps, Iterable):
        raise ValueError(f"snapshot_steps={steps!r} must be a list of integer steps")
    checked: set[int] = set()
    for step in steps:
        if isinstance(step, bool) or not isinstance(step, numbers.Integral):
            raise ValueError(f"snapshot step {step!r} must be an integer")
        if not 0 <= step <= total:
            raise ValueError(f"snapshot step {step} must be in [0, steps={total}]")
        checked.add(int(step))
    return sorted(checked)


def warm_up(*, parallel: bool = False, lattice: str = "square") -> Result:
    """Compile (or load from Numba's cache) the kernels of ``lattice`` once, with a tiny run;
    returns it.

    Sweeps call this in the parent before starting workers, so that workers only ever load the
    cache and concurrent compiles cannot race on it, and once in each worker. The tiny run's
    metrics tell a sweep which metric columns its tables have (the same on either lattice).
    """
    shape: dict[str, Any] = {"nx": 4, "ny": 8}
    if lattice == "cubic":
        shape = {**shape, "lattice": "cubic", "nz": 3}
    result = simulate(Params(**shape, steps=3, warmup=1, seed=0))
    if lattice == "square":  # the kernel of batches (simulation.batch), a batch of two
        batch = Batch.of([Params(**shape, steps=2, warmup=1, seed=s) for s in (0, 1)])
        batch.advance(1)
    if parallel:
        params = Params(**shape, steps=2, warmup=1)
        advance(initial_state(params), params, 1, threads=2, force_parallel=True)
    return result

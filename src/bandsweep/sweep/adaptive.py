"""Adaptive sweeps: the ``[adaptive]`` section of a sweep file, where a learner of the
``adaptive`` package chooses the points of 1 to 3 float dimensions, and the rounds that run
them through the ordinary engine (:func:`bandsweep.sweep.runner.run_sweep`).

::

    [adaptive]
    c1 = [0.003, 0.3]        # bounds of each adaptive dimension (1 to 3 of them)
    c2 = [0.01, 1.0]
    log = ["c1", "c2"]       # optional: these dimensions are learned on a log10 scale
    target = "has_band"      # a numeric run metric, or an indicator of INDICATORS
    goal = { runs = 60 }     # per map; or { loss = 0.05 }, or both (the first reached)
    batch = 8                # optional: points asked per map and round (default 8)
    missing = 0.0            # optional: the value told for a point without a finite target

Each grid point of ``[grid]`` and ``[[zip]]`` (crossed with ``[base]``) is one *map* with its
own learner. Every asked point runs ``replicates`` times; its value is the mean of the target
over the replicates that have a finite one. A point becomes ordinary runs (content-addressed
run_ids, seeds derived from them), so the tables are those of any sweep.

Determinism: the learners ask in rounds of a fixed size (``batch``, never the number of
workers) and are told each round's values in the order of the points' first run_id, once the
whole round is done. A learner is a deterministic function of what it was told, so a restarted
sweep rebuilds it by replaying the rounds from the runs on disk (no state file): it asks the
first round again, finds its runs done, tells their values, asks the second, ... and runs the
first round whose runs are not all done. A finished sweep rerun runs nothing.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import numbers
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bandsweep.engine import params as params_module
from bandsweep.measures.bands import has_band
from bandsweep.sweep.definition import (
    RATIO_SEPARATOR,
    Axis,
    Run,
    Sweep,
    SweepError,
    run_id,
    suggest,
)
from bandsweep.sweep.definition import run_seed as derive_seed
from bandsweep.sweep.grid import points, resolve
from bandsweep.sweep.load import load
from bandsweep.sweep.manifest import read_manifest
from bandsweep.sweep.parts import StoreError
from bandsweep.sweep.schema import DONE_STATUSES, METRIC_COLUMNS, RUNS, STATUS_FAILED

if TYPE_CHECKING:
    import pandas as pd

    from bandsweep.sweep.runner import SweepOptions, SweepOutcome

#: The extra that installs the ``adaptive`` package (pyproject.toml).
EXTRA = "adaptive"
INSTALL_HINT = f"pip install 'bandsweep[{EXTRA}]'"
#: Keys of ``[adaptive]`` that are not dimensions.
OPTION_KEYS = ("target", "goal", "log", "batch", "missing")
GOAL_KEYS = ("runs", "loss")
MAX_DIMENSIONS = 3
DEFAULT_BATCH = 8
#: A learner's coordinate is written into a run's parameters to this many significant digits
#: (its run_id hashes the value: a short form reads well and is the same on every machine).
SIGNIFICANT_DIGITS = 12
WHERE = "[adaptive]"


# -- indicators -----------------------------------------------------------------------------------
def _has_band(runs: pd.DataFrame) -> Any:
    """1 where the run has a band by the claims' criterion
    (:func:`bandsweep.measures.bands.has_band`: a converged erf fit inside the gap, R^2 >= 0.9,
    10-90 width <= a third of the gap, rows whose cells move together), else 0 (a diverged run
    too)."""
    return has_band(runs).astype(float)


#: Targets computed from a run's metrics, beside the metric columns themselves: name ->
#: function of a runs table giving one float per row.
INDICATORS: dict[str, Callable[[pd.DataFrame], Any]] = {"has_band": _has_band}


# -- the section ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dimension:
    """One adaptive dimension: a float Params field (or a ratio key) between two bounds."""

    key: str
    low: float
    high: float
    log: bool = False

    @property
    def learner_bounds(self) -> tuple[float, float]:
        """The bounds in the learner's coordinate (log10 of the value on a log scale)."""
        return self.to_learner(self.low), self.to_learner(self.high)

    def to_learner(self, value: float) -> float:
        return math.log10(value) if self.log else float(value)

    def from_learner(self, u: float) -> float:
        """The parameter value of a learner coordinate, rounded and kept within the bounds."""
        value = 10.0**u if self.log else float(u)
        value = float(f"{value:.{SIGNIFICANT_DIGITS}g}")
        return min(self.high, max(self.low, value))


@dataclass(frozen=True)
class AdaptiveSpec:
    """A checked ``[adaptive]`` section."""

    dimensions: tuple[Dimension, ...]
    target: str
    goal_runs: int | None = None
    goal_loss: float | None = None
    batch: int = DEFAULT_BATCH
    missing: float = 0.0

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(d.key for d in self.dimensions)


def read_adaptive(
    path: Path, section: Any, base: dict, axes: Sequence[Axis], need_package: bool = True
) -> AdaptiveSpec:
    """Check an ``[adaptive]`` section; every mistake is a :class:`SweepError` naming the key.

    ``need_package``: refuse the section when the ``adaptive`` package is not installed (a
    sweep to run needs it; a results directory read back does not).
    """

    def error(message: str) -> SweepError:
        return SweepError(f"{path}: {WHERE} {message}")

    if not isinstance(section, dict):
        raise SweepError(f"{path}: adaptive = {section!r} must be a table: write [adaptive]")
    if need_package and importlib.util.find_spec("adaptive") is None:
        raise error(f"needs the adaptive package, which is not installed: {INSTALL_HINT}")
    keys = [key for key in section if key not in OPTION_KEYS]
    if not keys:
        raise error("has no dimension: give 1 to 3 bounds such as c2 = [0.01, 1.0]")
    if len(keys) > MAX_DIMENSIONS:
        raise error(f"has {len(keys)} dimensions ({', '.join(keys)}): at most {MAX_DIMENSIONS}")
    taken = {**dict.fromkeys(base, "[base]"), **{k: a.where for a in axes for k in a.keys}}
    log = _read_log(error, section.get("log", []), keys)
    dims = tuple(_read_dimension(error, key, section[key], key in log, taken) for key in keys)
    return AdaptiveSpec(
        dimensions=dims,
        target=_read_target(error, section.get("target")),
        **_read_goal(error, section.get("goal")),
        batch=_read_batch(error, section.get("batch", DEFAULT_BATCH)),
        missing=_read_missing(error, section.get("missing", 0.0)),
    )


def _read_log(error, log: Any, keys: list[str]) -> set[str]:
    if not isinstance(log, list) or not all(isinstance(k, str) for k in log):
        raise error(f"log = {log!r} must be a list of dimension names, e.g. log = [{keys[0]!r}]")
    for key in log:
        if key not in keys:
            raise error(f"log = {log!r}: {key!r} is not a dimension of [adaptive]")
    return set(log)


def _read_dimension(error, key: str, bounds: Any, log: bool, taken: dict) -> Dimension:
    names = params_module.field_names()
    floats = [name for name in names if params_module.FIELD_KINDS[name] == "float"]
    set_by = {k.partition(RATIO_SEPARATOR)[0]: k for k in taken if RATIO_SEPARATOR in k}
    set_by.update((k, k) for k in taken if RATIO_SEPARATOR not in k)
    target, _, reference = key.partition(RATIO_SEPARATOR)
    if key in taken or target in set_by:
        other = key if key in taken else set_by[target]
        raise error(f"{key} sets {target}, which {taken[other]} {other} also sets")
    if RATIO_SEPARATOR in key:
        for name in (target, reference):
            if name not in floats:
                raise error(f"{key}: {name!r} is not a float parameter{suggest(name, floats)}")
        if RATIO_SEPARATOR in set_by.get(reference, ""):
            raise error(f"{key}: {reference} is itself set by a ratio; chained ratios are not "
                        "supported")  # fmt: skip
    elif key == "seed" or key not in names:
        raise error(f"unknown parameter {key!r}{suggest(key, [*OPTION_KEYS, *floats])}")
    elif key not in floats:
        kind = params_module.FIELD_KINDS[key]
        article = "an" if kind == "int" else "a"
        raise error(f"{key} is {article} {kind} parameter: an adaptive dimension is a float field")
    if (
        not isinstance(bounds, list)
        or len(bounds) != 2
        or not all(_is_number(v) for v in bounds)
        or not bounds[0] < bounds[1]
    ):
        raise error(f"{key} = {bounds!r} must be two finite numbers [low, high], low < high")
    low, high = float(bounds[0]), float(bounds[1])
    if key in params_module.RANGES:
        lo, hi, why = params_module.RANGES[key]
        if low < lo or high > hi or (lo > 0 and low == 0):
            raise error(f"{key} = {bounds!r} is outside {key}'s range [{lo:g}, {hi:g}] ({why})")
    if log and low <= 0:
        raise error(f"{key} = {bounds!r}: a log-scale dimension needs low > 0")
    return Dimension(key, low, high, log)


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)


def numeric_metrics() -> list[str]:
    """The run metrics a learner can follow: the float, int and bool columns."""
    return [name for name, kind in METRIC_COLUMNS.items() if kind != "str"]


def _read_target(error, target: Any) -> str:
    if target is None:
        raise error("target is missing: a run metric such as 'band_center', or 'has_band'")
    candidates = [*INDICATORS, *numeric_metrics()]
    if not isinstance(target, str) or target not in candidates:
        raise error(
            f"target = {target!r} is neither a numeric run metric nor an indicator "
            f"({', '.join(INDICATORS)}){suggest(str(target), candidates)}"
        )
    return target


def _read_goal(error, goal: Any) -> dict[str, Any]:
    usage = "must be { runs = N } or { loss = x } (or both: the first reached ends a map)"
    if not isinstance(goal, dict) or not goal or any(k not in GOAL_KEYS for k in goal):
        raise error(f"goal = {goal!r} {usage}")
    runs, loss = goal.get("runs"), goal.get("loss")
    if runs is not None and (isinstance(runs, bool) or not isinstance(runs, int) or runs < 1):
        raise error(f"goal = {goal!r}: runs must be an integer >= 1 (the runs of each map)")
    if loss is not None and (not _is_number(loss) or loss <= 0):
        raise error(f"goal = {goal!r}: loss must be a number > 0 (the learner's loss to reach)")
    return {"goal_runs": runs, "goal_loss": None if loss is None else float(loss)}


def _read_batch(error, batch: Any) -> int:
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 1000:
        raise error(f"batch = {batch!r} must be an integer from 1 to 1000 (points per round)")
    return batch


def _read_missing(error, missing: Any) -> float:
    if not _is_number(missing):
        raise error(f"missing = {missing!r} must be a finite number")
    return float(missing)


def spec_of_text(text: str, path: str | Path = "<sweep>") -> AdaptiveSpec | None:
    """The ``[adaptive]`` section of a sweep file's text (as a manifest keeps it), or None;
    read without the ``adaptive`` package. None too for a text that is not a sweep file."""
    try:
        data = tomllib.loads(text)
        if "adaptive" not in data:
            return None
        return read_adaptive(Path(path), data["adaptive"], {}, (), need_package=False)
    except (tomllib.TOMLDecodeError, SweepError):
        return None


def spec_of(directory: str | Path) -> AdaptiveSpec | None:
    """The ``[adaptive]`` section of the sweep that last ran in ``directory`` (from its
    manifest), or None for a grid sweep or a directory without a readable manifest."""
    try:
        manifest = read_manifest(Path(directory))
    except StoreError:
        return None
    sessions = manifest.get("sessions") or []
    sha = sessions[-1].get("sweep_sha256") if sessions else None
    text = (manifest.get("sweep_files") or {}).get(sha)
    return spec_of_text(text, Path(directory)) if isinstance(text, str) else None


# -- maps: one learner per grid point -------------------------------------------------------------
def _unused(_point: Any) -> float:
    raise RuntimeError("bandsweep runs the points itself: the learner's function is not called")


def make_learner(spec: AdaptiveSpec) -> Any:
    """Learner1D, Learner2D or LearnerND over the dimensions' learner coordinates."""
    try:
        import adaptive
    except ImportError:
        raise SweepError(
            f"an [adaptive] sweep needs the adaptive package: {INSTALL_HINT}"
        ) from None
    bounds = [d.learner_bounds for d in spec.dimensions]
    if len(bounds) == 1:
        return adaptive.Learner1D(_unused, bounds=bounds[0])
    if len(bounds) == 2:
        return adaptive.Learner2D(_unused, bounds=bounds)
    return adaptive.LearnerND(_unused, bounds=bounds)


@dataclass
class Map:
    """One grid point's adaptive map: its fixed values, its learner and the points told."""

    point: dict[str, tuple[Any, str]]
    learner: Any
    ndim: int
    told: int = 0

    def ask(self, n: int) -> list[tuple[float, ...]]:
        points, _ = self.learner.ask(n)
        return [(float(p),) if self.ndim == 1 else tuple(float(x) for x in p) for p in points]

    def tell(self, point: tuple[float, ...], value: float) -> None:
        self.learner.tell(point[0] if self.ndim == 1 else point, value)
        self.told += 1

    def loss(self) -> float:
        return float(self.learner.loss())

    def label(self) -> str:
        fixed = [(k, v) for k, (v, where) in self.point.items() if where != "[base]"]
        return ", ".join(f"{k}={v!r}" for k, v in fixed) or "the map"


def maps_of(sweep: Sweep) -> list[Map]:
    """One :class:`Map` per grid point of the sweep, in file order."""
    spec = _spec(sweep)
    return [Map(point, make_learner(spec), len(spec.dimensions)) for point in points(sweep)]


def _spec(sweep: Sweep) -> AdaptiveSpec:
    if sweep.adaptive is None:
        raise ValueError(f"{sweep.path} has no [adaptive] section")
    return sweep.adaptive


def runs_at(sweep: Sweep, grid_point: dict, values: dict[str, float]) -> list[Run]:
    """The runs (one per replicate) of a grid point at the adaptive dimensions' ``values``."""
    point = {**grid_point, **{key: (value, WHERE) for key, value in values.items()}}
    resolved, ratios = resolve(sweep.path, point)
    late = [step for step in sweep.snapshot_steps if step > resolved.steps]
    if late:
        raise SweepError(
            f"{sweep.path}: snapshots = {list(sweep.snapshot_steps)}: step {late[0]} is after "
            f"the end of a run with steps={resolved.steps}"
        )
    runs = []
    for replicate in range(sweep.replicates):
        rid = run_id(resolved, replicate)
        seed = derive_seed(sweep.root_seed, rid)
        runs.append(Run(rid, replicate, seed, resolved.replace(seed=seed), ratios))
    return runs


def check_corners(sweep: Sweep) -> None:
    """Every grid point at every corner of the bounds is a valid run (``SweepError`` naming
    the key otherwise), before anything is written."""
    spec = _spec(sweep)
    for grid_point in points(sweep):
        for corner in itertools.product(*((d.low, d.high) for d in spec.dimensions)):
            runs_at(sweep, grid_point, dict(zip(spec.keys, corner, strict=True)))


# -- values of the runs ---------------------------------------------------------------------------
def run_values(spec: AdaptiveSpec, runs: pd.DataFrame) -> dict[str, float]:
    """``{run_id: target}`` of the done runs of a runs table (NaN where undefined)."""
    done = runs[runs["status"].astype(str).isin(DONE_STATUSES)]
    if done.empty:
        return {}
    if spec.target in INDICATORS:
        values = np.asarray(INDICATORS[spec.target](done), dtype=float)
    else:
        column = done[spec.target].astype("Float64")  # bool, int and float, nulls as NaN
        values = column.to_numpy(dtype=float, na_value=np.nan)
    return dict(zip(done["run_id"], values.tolist(), strict=True))


def point_value(spec: AdaptiveSpec, values: Iterable[float]) -> float:
    """The value told for a point: the mean of its replicates' finite values, else
    ``missing`` (a learner cannot be told NaN)."""
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else spec.missing


def _on_disk(spec: AdaptiveSpec, out: Path) -> tuple[dict[str, float], dict[str, int]]:
    """(``{run_id: target}``, ``{run_id: seed}``) of the done runs in ``out``."""
    if not (out / RUNS).is_dir():
        return {}, {}
    runs = load(out)
    values = run_values(spec, runs)
    seeds = {rid: int(seed) for rid, seed in zip(runs["run_id"], runs["seed"], strict=True)}
    return values, {rid: seeds[rid] for rid in values}


# -- the rounds -----------------------------------------------------------------------------------
@dataclass
class _Round:
    """What one round asks: per map, its points and each point's runs."""

    asked: list[tuple[Map, list[tuple[tuple[float, ...], list[Run]]]]] = field(
        default_factory=list
    )

    @property
    def runs(self) -> list[Run]:
        unique = {r.run_id: r for _, pts in self.asked for _, runs in pts for r in runs}
        return list(unique.values())


def _finished(spec: AdaptiveSpec, m: Map, replicates: int) -> bool:
    if spec.goal_runs is not None and m.told * replicates >= spec.goal_runs:
        return True
    return spec.goal_loss is not None and m.told > 0 and m.loss() <= spec.goal_loss


def _ask_round(sweep: Sweep, maps: list[Map]) -> _Round:
    spec = _spec(sweep)
    round_ = _Round()
    for m in maps:
        if _finished(spec, m, sweep.replicates):
            continue
        n = spec.batch
        if spec.goal_runs is not None:
            n = min(n, math.ceil(spec.goal_runs / sweep.replicates) - m.told)
        asked = []
        for point in m.ask(n):
            pairs = zip(spec.dimensions, point, strict=True)
            values = {d.key: d.from_learner(u) for d, u in pairs}
            asked.append((point, runs_at(sweep, m.point, values)))
        round_.asked.append((m, asked))
    return round_


def _tell_round(spec: AdaptiveSpec, round_: _Round, values: dict[str, float]) -> None:
    """Each map told its points' values in the order of their first run_id (never the order
    the runs completed in)."""
    for m, asked in round_.asked:
        for point, runs in sorted(asked, key=lambda item: item[1][0].run_id):
            m.tell(point, point_value(spec, [values.get(r.run_id, math.nan) for r in runs]))


def run_adaptive(
    sweep: Sweep,
    out: Path,
    opts: SweepOptions,
    outcome: SweepOutcome,
    run_round: Callable[..., SweepOutcome],
) -> SweepOutcome:
    """Run an adaptive sweep into ``out`` round by round (see the module's docstring).

    Each round's runs go through ``run_round(sweep, out, **options)``, the grid engine
    (:func:`bandsweep.sweep.runner.run_sweep`, which hands itself in: this module sits below
    the engine and does not import it); ``outcome`` (empty) is filled and returned.
    """
    spec = _spec(sweep)
    t0 = time.perf_counter()
    if opts.force:
        raise SweepError(
            f"{sweep.path}: --force is not supported for an [adaptive] sweep (its points "
            "depend on the runs on disk): give a new --out, or remove the directory"
        )
    maps = maps_of(sweep)
    check_corners(sweep)
    goal_total = None if spec.goal_runs is None else spec.goal_runs * len(maps)
    if goal_total is not None and goal_total > opts.max_runs:
        raise SweepError(
            f"{sweep.path}: {WHERE} goal = {{runs = {spec.goal_runs}}} over {len(maps)} maps is "
            f"{goal_total} runs, more than the limit of {opts.max_runs} (--max-runs)"
        )
    stream = sys.stderr if opts.stream is None else opts.stream
    values, seeds = _on_disk(spec, out)
    inner = replace(opts, quiet=True, stream=stream)
    n_round = 0
    while True:
        round_ = _ask_round(sweep, maps)
        runs = round_.runs
        if not runs:
            break
        if outcome.total + len(runs) > opts.max_runs:
            print(f"bandsweep: adaptive: stopped at the limit of {opts.max_runs} runs "
                  "(--max-runs) before the loss goal", file=stream)  # fmt: skip
            break
        n_round += 1
        todo = _pending(runs, out, seeds)
        outcome.total += len(runs)
        outcome.skipped += len(runs) - len(todo)
        if todo:
            done = run_round(sweep, out, **_as_options(inner, runs))
            outcome.counts.update(done.counts)
            outcome.errors.update(done.errors)
            if done.counts[STATUS_FAILED]:
                print(
                    f"bandsweep: adaptive: round {n_round} has failed runs: the learners "
                    "wait for them; run the same command again to retry",
                    file=stream,
                )
                break
            values, seeds = _on_disk(spec, out)
        _tell_round(spec, round_, values)
        if todo and not opts.quiet:
            print(progress_line(spec, maps, sweep.replicates, n_round), file=stream, flush=True)
    outcome.wall_time = time.perf_counter() - t0
    return outcome


def _pending(runs: list[Run], out: Path, seeds: dict[str, int]) -> list[Run]:
    """The runs not done in ``out``; refuses a directory whose runs have other seeds."""
    for run in runs:
        if seeds.get(run.run_id, run.seed) != run.seed:
            raise StoreError(
                f"{out} holds run {run.run_id} with seed {seeds[run.run_id]}, but this sweep "
                f"gives it seed {run.seed} (another root seed?): use another --out"
            )
    return [run for run in runs if run.run_id not in seeds]


def _as_options(opts: SweepOptions, runs: list[Run]) -> dict[str, Any]:
    return {**{f.name: getattr(opts, f.name) for f in fields(opts)}, "runs": tuple(runs)}


def progress_line(spec: AdaptiveSpec, maps: list[Map], replicates: int, n_round: int) -> str:
    """``bandsweep: adaptive round 3: 48/120 runs of the goal, loss 0.031 (goal 0.01)``."""
    done = sum(m.told for m in maps) * replicates
    runs = f"{done}/{spec.goal_runs * len(maps)} runs" if spec.goal_runs else f"{done} runs"
    losses = [m.loss() for m in maps if not _finished(spec, m, replicates)]
    loss = max(losses) if losses else max(m.loss() for m in maps)
    goal = f" (goal {spec.goal_loss:g})" if spec.goal_loss is not None else ""
    where = f", {len(maps)} maps" if len(maps) > 1 else ""
    return f"bandsweep: adaptive round {n_round}: {runs}, loss {loss:.3g}{goal}{where}"

"""Grid expansion: a checked :class:`Sweep` into its explicit run table, every run validated."""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bandsweep.engine import params as params_module
from bandsweep.engine.params import Params
from bandsweep.sweep.definition import RATIO_SEPARATOR, Run, Sweep, SweepError, run_id, run_seed


# -- expansion ------------------------------------------------------------------------------------
def points(sweep: Sweep) -> Iterator[dict[str, tuple[Any, str]]]:
    """The grid points of a sweep: ``{key: (value, where)}``, base included, in file order."""
    base = {key: (value, "[base]") for key, value in sweep.base.items()}
    for combo in itertools.product(*(axis.points for axis in sweep.axes)):
        point = dict(base)
        for axis, values in zip(sweep.axes, combo, strict=True):
            point.update({key: (v, axis.where) for key, v in zip(axis.keys, values, strict=True)})
        yield point


def n_runs(sweep: Sweep) -> int:
    """How many runs a sweep expands to (points x replicates), computed without expanding."""
    return math.prod(len(axis.points) for axis in sweep.axes) * sweep.replicates


def expand(sweep: Sweep, progress=None) -> list[Run]:
    """Expand a sweep into its runs (points x replicates), validating each through Params.

    ``progress``, when given, is called with the number of runs expanded so far (a large
    sweep file takes a while).

    Raises
    ------
    SweepError
        The first run that :class:`~bandsweep.engine.params.Params` rejects, naming the key and
        value that caused it; or two runs that are the same run (a repeated value).
    """
    if sweep.adaptive is not None:
        raise SweepError(
            f"{sweep.path}: an [adaptive] sweep has no run table before it runs (a learner "
            "chooses its points): run it with 'bandsweep sweep'"
        )
    runs: list[Run] = []
    seen: dict[str, dict] = {}
    for point in points(sweep):
        resolved, ratios = resolve(sweep.path, point)
        for replicate in range(sweep.replicates):
            rid = run_id(resolved, replicate)
            if rid in seen:
                raise _duplicate_error(sweep.path, seen[rid], point)
            seen[rid] = point
            late = [step for step in sweep.snapshot_steps if step > resolved.steps]
            if late:
                raise SweepError(
                    f"{sweep.path}: snapshots = {list(sweep.snapshot_steps)}: step {late[0]} is "
                    f"after the end of a run with steps={resolved.steps}"
                )
            seed = run_seed(sweep.root_seed, rid)
            runs.append(Run(rid, replicate, seed, resolved.replace(seed=seed), ratios))
            if progress is not None:
                progress(len(runs))
    return runs


def run_table(sweep: Sweep):
    """The explicit run table of a sweep as a pandas DataFrame, one row per run.

    Columns: ``run_id``, ``replicate``, ``seed``, every Params field (resolved, ``seed``
    excepted) and one column per ratio key of the file.
    """
    import pandas as pd

    runs = expand(sweep)
    frame = pd.DataFrame([{**run.record(), **run.ratios} for run in runs])
    return frame.astype({"seed": "uint64"})


def resolve(path: Path, point: dict[str, tuple[Any, str]]) -> tuple[Params, dict[str, float]]:
    values = {key: value for key, (value, _) in point.items() if RATIO_SEPARATOR not in key}
    origin = {key: f"{where} {key} = {value!r}" for key, (value, where) in point.items()}
    ratios: dict[str, float] = {}
    for key, (ratio, where) in point.items():
        if RATIO_SEPARATOR in key:
            target, _, reference = key.partition(RATIO_SEPARATOR)
            ratios[key] = _number(path, f"{where} {key}", ratio)
            values[target] = ratios[key] * _reference_value(path, point, reference, values)
            origin[target] = f"{where} {key} = {ratio!r} (so {target}={values[target]!r})"
    try:
        return Params(**values, seed=0), ratios
    except ValueError as exc:
        raise _params_error(path, origin, point, exc) from None


def _number(path: Path, what: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise SweepError(f"{path}: {what} = {value!r} must be a finite number")
    return float(value)


def _reference_value(path: Path, point: dict, reference: str, values: dict) -> float:
    if reference in values:
        where = point[reference][1]
        return _number(path, f"{where} {reference}", values[reference])
    default: Any = {f.name: f.default for f in params_module.fields()}[reference]
    if default is None:
        raise SweepError(
            f"{path}: a ratio refers to {reference}, which has no fixed default: set {reference} "
            "in [base] or [grid]"
        )
    return float(default)


def _params_error(path: Path, origin: dict, point: dict, exc: ValueError) -> SweepError:
    message = str(exc)
    name = getattr(exc, "field", "")  # a ParamsError names its field
    if name in origin:
        return SweepError(f"{path}: {origin[name]}: {message}")
    settings = ", ".join(f"{key}={value!r}" for key, (value, _) in point.items()) or "defaults"
    defaults = {f.name: f.default for f in params_module.fields()}
    if name in defaults:  # the culprit is a default the file did not override
        settings = f"{name} not set (default {defaults[name]!r}), {settings}"
    return SweepError(f"{path}: the run with {settings}: {message}")


def _duplicate_error(path: Path, first: dict, second: dict) -> SweepError:
    def show(point):
        return ", ".join(f"{key}={value!r}" for key, (value, _) in point.items()) or "defaults"

    return SweepError(
        f"{path}: two grid points are the same run ({show(first)} and {show(second)}): "
        "remove the repeated value"
    )

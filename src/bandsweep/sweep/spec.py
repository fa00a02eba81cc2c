"""Sweep files: parse and check a ``sweeps/*.toml`` file, and expand it into an explicit run table.

A sweep file (format in ``docs/sweeps.md``)::

    seed = 20240501          # root seed: every run's seed is derived from it and the run_id
    replicates = 3
    snapshots = [0, 20000]   # optional: steps at which every run records vx, vy and psi

    [base]                   # Params fields shared by every run
    model = "complete"
    F1 = 1.0

    [grid]                   # lists that are crossed with each other
    F2_over_F1 = [0, 0.5, 1] # ratio form: F2 = ratio * F1

    [[zip]]                  # lists of equal length that vary together (one axis of the cross)
    sigma = [0.005, 0.01]
    sigma_psi = [0.005, 0.01]

Every mistake is reported as a :class:`SweepError` naming the file, the key and the value, before
any run starts. A run is identified by a content-addressed ``run_id`` (:func:`run_id`) and seeded
from it (:func:`run_seed`), so results never depend on the order, the worker or on other points
of the grid.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import numbers
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bandsweep import params as params_module
from bandsweep.params import Params

TOP_LEVEL_KEYS = (
    "name", "description", "seed", "replicates", "snapshots", "base", "grid", "zip"
)  # fmt: skip
#: ``A_over_B = r`` sets field A to ``r * B``.
RATIO_SEPARATOR = "_over_"
#: Bumped when the canonical form hashed by :func:`run_id` changes (it changes every run_id).
RUN_ID_SCHEME = "bandsweep.run/1"
RUN_ID_HEX_CHARS = 16
#: Fields left out of a square-lattice run's canonical form (their values are fixed there).
SQUARE_ONLY_DEFAULTS = ("lattice", "nz", "components")
#: Fields that came later, left out of the canonical form at the value that reproduces the
#: physics from before they existed: those run_ids (and result directories) stay valid, and a
#: run at the new default static friction ("hold") gets a run_id of its own. The geometry
#: fields came with the split-bottom cell: a Couette run (strip_width 0) keeps its run_id.
LATER_FIELDS_OMITTED_AT = {
    "static_friction": "printed", "static_slip": "reversible", "kappa": 1.0,
    "geometry": "couette", "strip_width": 0,
}  # fmt: skip


class SweepError(ValueError):
    """A mistake in a sweep file; the message names the file, the key and the value."""


@dataclass(frozen=True)
class Axis:
    """One axis of the cross product: a ``[grid]`` list, or a ``[[zip]]`` group of tied lists."""

    where: str  # "[grid]" or "[[zip]] #2"
    keys: tuple[str, ...]
    points: tuple[tuple[Any, ...], ...]  # one tuple of values (aligned with keys) per point


@dataclass(frozen=True)
class Sweep:
    """A parsed, checked sweep file (before expansion into runs)."""

    path: Path
    text: str
    name: str
    description: str
    root_seed: int
    replicates: int
    base: dict[str, Any]
    axes: tuple[Axis, ...]
    #: Steps at which every run records its vx, vy and psi fields (``snapshots = [...]``).
    snapshot_steps: tuple[int, ...] = ()

    @property
    def sha256(self) -> str:
        """sha256 of the file's text, as recorded in the provenance."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def swept_keys(self) -> tuple[str, ...]:
        """The keys the file varies, as written (ratio keys included)."""
        return tuple(key for axis in self.axes for key in axis.keys)

    @property
    def ratio_keys(self) -> tuple[str, ...]:
        """The ratio keys (``A_over_B``) used anywhere in the file, in order of appearance."""
        keys = [*self.base, *self.swept_keys]
        return tuple(key for key in keys if RATIO_SEPARATOR in key)


@dataclass(frozen=True)
class Run:
    """One row of the run table: what a run is, before it runs."""

    run_id: str
    replicate: int
    seed: int
    params: Params
    ratios: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        """The row as a flat dict: run_id, replicate, seed, Params fields, ratio columns."""
        values = self.params.to_dict()
        values.pop("seed")
        return {"run_id": self.run_id, "replicate": self.replicate, "seed": self.seed, **values}


# -- run_id and seed ------------------------------------------------------------------------------
def canonical_json(params: Params, replicate: int) -> str:
    """The text hashed into a run_id: resolved Params fields except ``seed``, and the replicate.

    Keys are sorted, floats are written with ``repr`` (shortest round-trip form, so 0.1 and
    0.1000001 differ while 1 and 1.0 of a float field are the same value), ints as ints.
    """
    values = params.to_dict()
    values.pop("seed")
    if values["lattice"] == "square":
        # the lattice fields came after the square lattice's run_ids were fixed: leaving their
        # square values out keeps those run_ids (and resumable result directories) valid
        for name in SQUARE_ONLY_DEFAULTS:
            values.pop(name)
    for name, legacy in LATER_FIELDS_OMITTED_AT.items():
        if values[name] == legacy:
            values.pop(name)
    payload = {"params": values, "replicate": int(replicate), "scheme": RUN_ID_SCHEME}
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(params: Params, replicate: int) -> str:
    """Content address of a run: the first 16 hex digits of sha256(:func:`canonical_json`)."""
    digest = hashlib.sha256(canonical_json(params, replicate).encode()).hexdigest()
    return digest[:RUN_ID_HEX_CHARS]


def run_seed(root_seed: int, run_id: str) -> int:
    """The 64-bit seed of a run, from the sweep's root seed and the run's own identity.

    ``SeedSequence(entropy=root_seed, spawn_key=(high 32 bits, low 32 bits of the run_id))``
    generates two 32-bit words, combined as ``words[0] << 32 | words[1]``. Because the spawn key
    is the run_id, a run keeps its seed whatever the worker, the order, or the other points of
    the grid.
    """
    spawn_key = (int(run_id[:8], 16), int(run_id[8:16], 16))
    words = np.random.SeedSequence(entropy=root_seed, spawn_key=spawn_key).generate_state(
        2, dtype=np.uint32
    )
    return (int(words[0]) << 32) | int(words[1])


# -- reading a sweep file -------------------------------------------------------------------------
def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file.

    Parameters
    ----------
    path
        A ``.toml`` sweep file.

    Returns
    -------
    Sweep
        The checked file. Call :func:`expand` (or :func:`run_table`) to validate every run.

    Raises
    ------
    SweepError
        Unreadable or malformed file, unknown key, wrong type, empty list.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: cannot read the sweep file ({exc})") from None
    return parse_sweep(text, path)


def parse_sweep(text: str, path: str | Path = "<sweep>") -> Sweep:
    """Check the text of a sweep file (see :func:`load_sweep`)."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: malformed TOML: {exc}") from None
    where = _Where(path)
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            raise where.error(f"unknown top-level key {key!r}{_suggest(key, TOP_LEVEL_KEYS)}")
    base = _read_base(where, data.get("base", {}))
    axes = _read_grid(where, data.get("grid", {})) + _read_zips(where, data.get("zip", []))
    _check_overlaps(where, base, axes)
    _check_ratios(where, base, axes)
    return Sweep(
        path=path,
        text=text,
        name=_read_string(where, data, "name", default=path.stem),
        description=_read_string(where, data, "description", default=""),
        root_seed=_read_root_seed(where, data),
        replicates=_read_replicates(where, data),
        snapshot_steps=_read_snapshots(where, data),
        base=base,
        axes=tuple(axes),
    )


@dataclass(frozen=True)
class _Where:
    path: Path

    def error(self, message: str) -> SweepError:
        return SweepError(f"{self.path}: {message}")


def _suggest(key: str, candidates) -> str:
    candidates = list(candidates)
    folded = {c.lower(): c for c in candidates}
    if key.lower() in folded:
        return f" (did you mean {folded[key.lower()]!r}?)"
    close = difflib.get_close_matches(key, candidates, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _read_string(where: _Where, data: dict, key: str, default: str) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise where.error(f"{key} = {value!r} must be a string")
    return value


def _read_root_seed(where: _Where, data: dict) -> int:
    if "seed" not in data:
        raise where.error(
            "missing top-level seed: add e.g. 'seed = 1' above the tables (the root seed from "
            "which every run's seed is derived)"
        )
    seed = data["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise where.error(f"seed = {seed!r} must be an integer >= 0 (the root seed)")
    return seed


def _read_replicates(where: _Where, data: dict) -> int:
    value = data.get("replicates", 1)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise where.error(f"replicates = {value!r} must be an integer >= 1")
    return value


def _read_snapshots(where: _Where, data: dict) -> tuple[int, ...]:
    """``snapshots = [0, 2500, 20000]``: distinct integer steps >= 0 (checked against each
    run's ``steps`` when the sweep is expanded)."""
    if "snapshots" not in data:
        return ()
    steps = data["snapshots"]
    if not isinstance(steps, list) or not steps:
        raise where.error(
            f"snapshots = {steps!r} must be a non-empty list of steps, e.g. [0, 100]"
        )
    for step in steps:
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            raise where.error(f"snapshots = {steps!r}: {step!r} must be an integer step >= 0")
    if len(set(steps)) < len(steps):
        raise where.error(f"snapshots = {steps!r} repeats a step")
    return tuple(sorted(steps))


def _check_key(where: _Where, table: str, key: str) -> None:
    """A key of [base], [grid] or [[zip]] must be a Params field or a ratio ``A_over_B``."""
    names = params_module.field_names()
    if key == "seed":
        raise where.error(
            f"{table} seed is not allowed: run seeds are derived from the root seed, set the "
            "top-level 'seed = ...' instead"
        )
    if RATIO_SEPARATOR in key:
        _check_ratio_key(where, table, key)
    elif key not in names:
        raise where.error(f"{table} unknown parameter {key!r}{_suggest(key, names)}")


def _check_ratio_key(where: _Where, table: str, key: str) -> None:
    target, _, reference = key.partition(RATIO_SEPARATOR)
    floats = [f.name for f in params_module.fields() if _kind(f) == "float"]
    for name in (target, reference):
        if name not in floats:
            raise where.error(
                f"{table} {key}: {name!r} is not a float parameter{_suggest(name, floats)}; "
                "a ratio key is written A_over_B (A = value * B)"
            )
    if target == reference:
        raise where.error(f"{table} {key}: a parameter cannot be a ratio of itself")


def _check_scalar(where: _Where, table: str, key: str, value: Any) -> None:
    if isinstance(value, list | dict):
        hint = "; put lists in [grid] or [[zip]]" if isinstance(value, list) else ""
        raise where.error(f"{table} {key} = {value!r} must be a single value{hint}")


def _read_base(where: _Where, base: Any) -> dict[str, Any]:
    if not isinstance(base, dict):
        raise where.error(f"base = {base!r} must be a table: write [base]")
    for key, value in base.items():
        _check_key(where, "[base]", key)
        _check_scalar(where, "[base]", key, value)
    return dict(base)


def _read_list(where: _Where, table: str, key: str, values: Any) -> list:
    _check_key(where, table, key)
    if not isinstance(values, list):
        raise where.error(f"{table} {key} = {values!r} must be a list, e.g. {key} = [{values!r}]")
    if not values:
        raise where.error(f"{table} {key} = [] is empty: give at least one value")
    for value in values:
        _check_scalar(where, table, key, value)
    return values


def _read_grid(where: _Where, grid: Any) -> list[Axis]:
    if not isinstance(grid, dict):
        raise where.error(f"grid = {grid!r} must be a table: write [grid]")
    axes = []
    for key, values in grid.items():
        values = _read_list(where, "[grid]", key, values)
        axes.append(Axis("[grid]", (key,), tuple((v,) for v in values)))
    return axes


def _read_zips(where: _Where, zips: Any) -> list[Axis]:
    zips = [zips] if isinstance(zips, dict) else zips  # [zip] (one table) or [[zip]] (several)
    if not isinstance(zips, list) or not all(isinstance(z, dict) for z in zips):
        raise where.error(f"zip = {zips!r} must be tables: write [[zip]] with lists below it")
    return [_read_zip(where, f"[[zip]] #{n}", z) for n, z in enumerate(zips, start=1)]


def _read_zip(where: _Where, table: str, tied: dict) -> Axis:
    if not tied:
        raise where.error(f"{table} is empty: give two or more lists of equal length")
    lists = {key: _read_list(where, table, key, values) for key, values in tied.items()}
    lengths = {key: len(values) for key, values in lists.items()}
    if len(set(lengths.values())) > 1:
        sizes = ", ".join(f"{key} has {n}" for key, n in lengths.items())
        raise where.error(f"{table} lists vary together and must have equal lengths: {sizes}")
    return Axis(table, tuple(lists), tuple(zip(*lists.values(), strict=True)))


def _check_overlaps(where: _Where, base: dict, axes: list[Axis]) -> None:
    """A parameter is set in one place only: [base] and [grid] together would be ambiguous."""
    seen = {key: "[base]" for key in base}
    for axis in axes:
        for key in axis.keys:
            if key in seen:
                raise where.error(f"{key} is set in both {seen[key]} and {axis.where}")
            seen[key] = axis.where


def _check_ratios(where: _Where, base: dict, axes: list[Axis]) -> None:
    """A ratio's target is set only by the ratio; its reference is a plain field, not a ratio."""
    keys = {**{k: "[base]" for k in base}, **{k: a.where for a in axes for k in a.keys}}
    targets: dict[str, str] = {}
    for key, table in keys.items():
        if RATIO_SEPARATOR not in key:
            continue
        target, _, reference = key.partition(RATIO_SEPARATOR)
        if target in keys or target in targets:
            other = f"{keys[target]} {target}" if target in keys else targets[target]
            raise where.error(f"{table} {key} sets {target}, which {other} also sets")
        targets[target] = key
    for key, table in keys.items():
        if RATIO_SEPARATOR in key:
            reference = key.partition(RATIO_SEPARATOR)[2]
            if reference in targets:
                raise where.error(
                    f"{table} {key}: {reference} is itself set by {targets[reference]}; "
                    "chained ratios are not supported"
                )


def _kind(f) -> str:
    """'int', 'float' or 'str' from a Params field's type hints."""
    return params_module.FIELD_KINDS[f.name]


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
        The first run that :class:`~bandsweep.params.Params` rejects, naming the key and value
        that caused it; or two runs that are the same run (a repeated value).
    """
    runs: list[Run] = []
    seen: dict[str, dict] = {}
    for point in points(sweep):
        resolved, ratios = _resolve(sweep.path, point)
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


def _resolve(path: Path, point: dict[str, tuple[Any, str]]) -> tuple[Params, dict[str, float]]:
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
    default = {f.name: f.default for f in params_module.fields()}[reference]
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

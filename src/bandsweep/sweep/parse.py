"""Reading a sweep file: parse and check a ``sweeps/*.toml`` file into a :class:`Sweep`.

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
Every mistake is reported as a :class:`SweepError` naming the file, the key and the value, before
any run starts.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bandsweep.engine import params as params_module
from bandsweep.sweep.adaptive import read_adaptive
from bandsweep.sweep.definition import (
    RATIO_SEPARATOR,
    TOP_LEVEL_KEYS,
    Axis,
    Sweep,
    SweepError,
    suggest,
    unsafe_name_reason,
)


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
        with path.open("rb") as file:  # never more than the cap: /dev/zero has no end
            data = file.read(MAX_FILE_BYTES + 1)
        _check_size(path, len(data))
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: cannot read the sweep file ({exc})") from None
    return parse_sweep(text, path)


#: Largest sweep file: its text is kept in the manifest, and tomllib holds all of it and more
#: in memory (a 50 MB file took 1.1 GB). A grid of thousands of values takes tens of kB.
MAX_FILE_BYTES = 1 << 20


def _check_size(path: Path, size: int) -> None:
    if size > MAX_FILE_BYTES:
        raise SweepError(
            f"{path}: the sweep file is larger than {MAX_FILE_BYTES} bytes (1 MiB), the limit: a "
            "sweep file lists values, and even a grid of thousands of them takes tens of kB"
        )


def parse_sweep(text: str, path: str | Path = "<sweep>") -> Sweep:
    """Check the text of a sweep file (see :func:`load_sweep`)."""
    path = Path(path)
    _check_size(path, len(text) if len(text) > MAX_FILE_BYTES else len(text.encode()))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: malformed TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise SweepError(
            f"{path}: malformed TOML: arrays or inline tables nested too deeply (a sweep "
            "file's values are numbers, strings and lists of them)"
        ) from None
    where = _Where(path)
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            raise where.error(f"unknown top-level key {key!r}{suggest(key, TOP_LEVEL_KEYS)}")
    base = _read_base(where, data.get("base", {}))
    axes = _read_grid(where, data.get("grid", {})) + _read_zips(where, data.get("zip", []))
    _check_overlaps(where, base, axes)
    _check_ratios(where, base, axes)
    adaptive = None
    if "adaptive" in data:
        adaptive = read_adaptive(path, data["adaptive"], base, axes)
    return Sweep(
        path=path,
        text=text,
        name=_read_name(where, data, default=path.stem),
        description=_read_string(where, data, "description", default=""),
        root_seed=_read_root_seed(where, data),
        replicates=_read_replicates(where, data),
        snapshot_steps=_read_snapshots(where, data),
        base=base,
        axes=tuple(axes),
        adaptive=adaptive,
    )


@dataclass(frozen=True)
class _Where:
    path: Path

    def error(self, message: str) -> SweepError:
        return SweepError(f"{self.path}: {message}")


def _read_string(where: _Where, data: dict, key: str, default: str) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise where.error(f"{key} = {value!r} must be a string")
    return value


def _read_name(where: _Where, data: dict, default: str) -> str:
    """``name``: one safe file name, as ``bandsweep figures`` names its files after it."""
    name = _read_string(where, data, "name", default)
    reason = unsafe_name_reason(name)
    if reason is not None:
        key = "name" if "name" in data else "name (the sweep file's name)"
        raise where.error(
            f"{key} = {name!r} {reason}: a sweep's name is used as a file name; give one such "
            "as 'paper-fig1' (letters, digits, '-', '_')"
        )
    return name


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
        raise where.error(f"{table} unknown parameter {key!r}{suggest(key, names)}")


def _check_ratio_key(where: _Where, table: str, key: str) -> None:
    target, _, reference = key.partition(RATIO_SEPARATOR)
    floats = [f.name for f in params_module.fields() if field_kind(f) == "float"]
    for name in (target, reference):
        if name not in floats:
            raise where.error(
                f"{table} {key}: {name!r} is not a float parameter{suggest(name, floats)}; "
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


def field_kind(f) -> str:
    """'int', 'float' or 'str' from a Params field's type hints."""
    return params_module.FIELD_KINDS[f.name]

"""A sweep's profiles and snapshots as labelled arrays (``xarray.Dataset``).

The tables on disk stay long Parquet tables, the right form for one row per run and for
pandas, DuckDB or Polars. This module builds the dense, labelled view on top of the public
loaders (:func:`bandsweep.load`, :func:`bandsweep.load_profiles`,
:func:`bandsweep.load_snapshots`), never on the files themselves:

* dimension ``run``, with the swept parameters, ``replicate`` and ``run_id`` as coordinates
  of it, each with its own index, so that ``ds.sel(F2_over_F1=0.5)`` (the runs of that value,
  still along ``run``) and ``ds.groupby("c1").mean()`` read like the question, and
  :func:`as_grid` lays the runs out on the grid; ``seed`` is a coordinate of ``run`` too;
* dimension ``y`` for the profiles, ``step``, ``i`` and ``j`` for the snapshots;
* the per-run columns of the runs table (status, metrics, runtime, ...) as variables of
  ``run``, the parameters that do not vary as scalar coordinates;
* units (``units``), names (``long_name``) and descriptions (``description``) in ``attrs``.

xarray is an optional extra: ``pip install "bandsweep[xarray]"``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bandsweep._version import __version__
from bandsweep.engine.params import field_names
from bandsweep.engine.params_help import FIELD_HELP
from bandsweep.measures.metric_specs import SPECS
from bandsweep.sweep.definition import RATIO_SEPARATOR, swept_parameters
from bandsweep.sweep.load import load, load_profiles, load_snapshots
from bandsweep.sweep.schema import PROFILE_COLUMNS, SNAPSHOT_FIELDS

#: Tables :func:`load_dataset` can return.
TABLES = ("profiles", "snapshots")

_Y = (
    "position across the gap",
    "1",
    "fraction of the gap: 0 at the bottom (F2, -x) wall row, 1 at the top (F1, +x) wall row",
)
#: (long_name, units, description) of the variables and coordinates the Dataset may have,
#: the metrics apart (:data:`bandsweep.measures.metric_specs.METRICS` declares theirs). Units as in
#: docs/model.md: forces in the unit of F1, mass in cell capacities, time in steps.
ATTRS: dict[str, tuple[str, str, str]] = {
    "y": _Y,
    "row": ("lattice row of the profile", "1", "0 at the bottom (F2) wall, ascending y"),
    "rate": (
        "x transport rate",
        "capacity / step",
        "signed requested x transport rate of the row, averaged along the walls and over the "
        "averaging window (the profile of record, the mass-flux velocity, is flux / density)",
    ),
    "speed": ("speed", "capacity / step", "mean speed of the row's cells, time-averaged"),
    "density": ("density psi", "capacity", "mean grain mass of the row's cells, time-averaged"),
    "flux": ("x mass flux", "capacity / step", "realised x mass flux of the row, time-averaged"),
    "force": ("resultant x force F_R", "force", "mean resultant x force of the row's cells"),
    "step": ("time step", "steps", "the step recorded; 0 is the initial state"),
    "i": ("lattice row", "1", "0 at the top (F1) wall row, ny - 1 at the bottom (F2) one"),
    "j": ("lattice column", "1", "along the walls (x, periodic)"),
    "vx": ("x transport rate", "capacity / step", "the cell's x velocity at that step"),
    "vy": ("y transport rate", "capacity / step", "the cell's y velocity (+y up) at that step"),
    "psi": ("grain mass psi", "capacity", "the cell's mass at that step, 0 <= psi <= 1"),
    "run_id": ("run id", "", "content address of the run (docs/sweeps.md)"),
    "replicate": ("replicate", "1", "replicate index of the grid point, 0-based"),
    "seed": ("seed", "", "the run's noise seed, derived from the root seed and run_id"),
    "status": ("status", "", "ok, diverged or failed"),
    "error": ("error", "", "exception text, worker death or divergence message"),
    "runtime": ("run time", "s", "seconds the run took on its worker"),
    "steps_done": ("steps done", "steps", "steps simulated (fewer when diverged)"),
    "completed_at": ("completed at", "", "when the sweep received the result, UTC"),
}
#: Units of the Params fields (docs/model.md, "Parameters").
PARAM_UNITS = {
    "nx": "cells", "ny": "cells", "nz": "cells", "steps": "steps", "warmup": "steps",
    "F1": "force", "F2": "force", "F0": "force", "sigma": "force",
    "sigma_psi": "capacity / step", "K": "capacity / step", "k_f": "1 / force",
    "c1": "force", "c2": "force", "alpha": "1", "beta": "1", "epsilon": "capacity",
}  # fmt: skip


def _xarray():
    try:
        import xarray
    except ImportError:
        raise ImportError(
            "bandsweep.load_dataset needs xarray: pip install 'bandsweep[xarray]'"
        ) from None
    return xarray


def load_dataset(path: str | Path, table: str = "profiles"):
    """The profiles or snapshots of a sweep directory as an ``xarray.Dataset``.

    Parameters
    ----------
    path
        A sweep directory (or a runs file written by ``bandsweep simulate --out``).
    table : {"profiles", "snapshots"}
        ``"profiles"``: variables ``rate``, ``speed``, ``density``, ``flux``, ``force`` of
        dimensions ``(run, y)``. ``"snapshots"``: ``vx``, ``vy``, ``psi`` of dimensions
        ``(run, step, i, j)``, with ``y`` (``1 - i/(ny-1)``) a coordinate of ``i`` (of
        ``(run, i)`` when ``ny`` is swept); empty when the sweep recorded none.

    Returns
    -------
    xarray.Dataset
        Dimension ``run`` has one entry per run of :func:`bandsweep.load` (failed runs too,
        with NaN arrays). The swept parameters (as
        :func:`bandsweep.sweep.definition.swept_parameters` names them: ``F2_over_F1`` rather
        than ``F2``), ``replicate`` and ``run_id`` are coordinates of ``run``, each indexed
        (select on one per ``sel`` call: ``ds.sel(F2_over_F1=0.5).sel(c1=0.05)``). The other
        columns of the runs table are variables (metrics, ``status``) or coordinates
        (``seed``, parameters tied to a swept one) of ``run``; parameters that do not vary
        are scalar coordinates. When the lattice size is swept, the ``y`` (``j``) values are
        the union of the runs' and a run has NaN at the others.

    Examples
    --------
    >>> ds = bandsweep.load_dataset("results/quickstart")  # doctest: +SKIP
    >>> ds.rate.sel(F2_over_F1=0.5).mean("run")  # doctest: +SKIP
    >>> ds.groupby("F2_over_F1").mean().band_center  # doctest: +SKIP
    >>> as_grid(ds).band_center  # (F2_over_F1, replicate)  # doctest: +SKIP

    ``ds.to_zarr("quickstart.zarr")`` (needs ``zarr``) or ``ds.to_netcdf("quickstart.nc",
    engine="h5netcdf")`` (needs ``h5netcdf``) writes it to a file.
    """
    if table not in TABLES:
        raise ValueError(f"table={table!r} must be one of {TABLES}")
    xr = _xarray()
    runs = load(path, failed=True)
    run_coords, run_vars, scalars, index = _run_variables(runs)
    if table == "profiles":
        arrays, coords = _profiles(load_profiles(path), runs["run_id"])
    else:
        arrays, coords = _snapshots(load_snapshots(path), runs)
    ds = xr.Dataset({**run_vars, **arrays}, coords={**coords, **run_coords, **scalars})
    # one index per coordinate, not a MultiIndex: selecting on one keeps the dimension run
    # (a MultiIndex renames it after its second-last level, e.g. to replicate)
    for name in [*index, "run_id"]:
        ds = ds.set_xindex(name)
    for name, variable in ds.variables.items():
        variable.attrs.update(_attrs(str(name)))
    ds.attrs.update(
        title=f"bandsweep {table} of {Path(path)}",
        source=str(Path(path)),
        bandsweep_version=__version__,
        swept_parameters=", ".join(index[:-1]),
        conventions="y = 0 at the bottom (F2) wall row, 1 at the top (F1) row; lattice row "
        "i = 0 at the top wall; docs/sweeps.md",
    )
    return ds


def _run_variables(runs) -> tuple[dict, dict, dict, list[str]]:
    """(coordinates of run, variables of run, scalar coordinates, the run index's levels)."""
    swept = swept_parameters(runs)
    index = [*swept, "replicate"]
    params = set(field_names()) | {c for c in runs.columns if RATIO_SEPARATOR in c}
    coords, variables, scalars = {}, {}, {}
    for name in runs.columns:
        values = _numpy(runs[name])
        if name in index or name in ("run_id", "seed"):
            coords[name] = ("run", values)
        elif name in params and len(runs) and runs[name].nunique(dropna=False) == 1:
            scalars[name] = values[0]
        elif name in params:
            coords[name] = ("run", values)  # varies with a swept one (F2 with F2_over_F1)
        else:
            variables[name] = ("run", values)
    return coords, variables, scalars, index


def _numpy(column) -> np.ndarray:
    """A runs-table column as a NumPy array xarray takes: strings as objects, nullable ints
    and bools as float with NaN, timestamps as UTC without a time zone."""

    if (
        isinstance(column.dtype, pd.CategoricalDtype)
        or column.dtype == object
        or pd.api.types.is_string_dtype(column.dtype)
    ):
        return np.array([None if pd.isna(v) else str(v) for v in column], object)
    if isinstance(column.dtype, pd.DatetimeTZDtype):
        return column.dt.tz_convert("UTC").dt.tz_localize(None).to_numpy("datetime64[ns]")
    if isinstance(column.dtype, pd.BooleanDtype | pd.Int64Dtype):
        if column.isna().any():
            return column.to_numpy(dtype=float, na_value=math.nan)
        return column.to_numpy(dtype=bool if column.dtype == "boolean" else np.int64)
    return column.to_numpy()


def _positions(run_ids, keys) -> np.ndarray:

    return pd.Index(run_ids).get_indexer(keys)


def _profiles(frame, run_ids) -> tuple[dict, dict]:
    """Variables (run, y) from the long profiles table."""
    ys = np.unique(frame["y"].to_numpy(float))
    run = _positions(run_ids, frame["run_id"])
    at = np.searchsorted(ys, frame["y"].to_numpy(float))
    arrays = {}
    for name in PROFILE_COLUMNS[1:]:
        values = np.full((len(run_ids), len(ys)), math.nan)
        values[run, at] = frame[name].to_numpy(float)
        arrays[name] = (("run", "y"), values)
    return arrays, {"y": ys}


def _snapshots(frame, runs) -> tuple[dict, dict]:
    """Variables (run, step, i, j) from the long snapshots table, y as a coordinate of i."""
    steps = np.unique(frame["step"].to_numpy(np.int64))
    ny = int(frame["i"].max()) + 1 if len(frame) else 0
    nx = int(frame["j"].max()) + 1 if len(frame) else 0
    shape = (len(runs), len(steps), ny, nx)
    where = (
        _positions(runs["run_id"], frame["run_id"]),
        np.searchsorted(steps, frame["step"].to_numpy(np.int64)),
        frame["i"].to_numpy(np.intp),
        frame["j"].to_numpy(np.intp),
    )
    arrays = {}
    for name in SNAPSHOT_FIELDS:
        values = np.full(shape, math.nan)
        values[where] = frame[name].to_numpy(float)
        arrays[name] = (("run", "step", "i", "j"), values)
    coords: dict[str, Any] = {"step": steps, "i": np.arange(ny), "j": np.arange(nx)}
    run_ny = runs["ny"].to_numpy(float) if "ny" in runs else np.array([ny] * len(runs), float)
    i = np.arange(ny)
    y = 1.0 - i[None, :] / (run_ny[:, None] - 1.0)
    y[i[None, :] >= run_ny[:, None]] = math.nan  # rows beyond a smaller run's lattice
    if len(runs) and np.all(run_ny == run_ny[0]):
        coords["y"] = ("i", y[0])
    else:
        coords["y"] = (("run", "i"), y)
    return arrays, coords


def _attrs(name: str) -> dict[str, str]:
    if name in ATTRS:
        long_name, units, description = ATTRS[name]
    elif name in SPECS:
        spec = SPECS[name]
        long_name, units, description = spec.long_name, spec.units, spec.description
    elif RATIO_SEPARATOR in name:
        a, _, b = name.partition(RATIO_SEPARATOR)
        long_name, units, description = f"{a} / {b}", "1", f"{a} = value * {b}"
    elif name in PARAM_UNITS or name in FIELD_HELP:
        long_name, units, description = name, PARAM_UNITS.get(name, ""), FIELD_HELP.get(name, "")
    else:  # a column of an older version, no longer declared
        long_name, units, description = name, "", ""
    attrs = {"long_name": long_name, "units": units, "description": description}
    # no units on strings, flags and times: a time's units are xarray's encoding, not ours
    return {key: value for key, value in attrs.items() if value}


def as_grid(ds):
    """The runs of :func:`load_dataset` laid out on the sweep's grid: dimension ``run``
    replaced by the swept parameters and ``replicate`` (NaN where the grid has no run).

    >>> as_grid(bandsweep.load_dataset("results/quickstart")).band_center.sizes  # doctest: +SKIP
    Frozen({'F2_over_F1': 6, 'replicate': 3})
    """
    levels = [*swept_levels(ds), "replicate"]
    flat = ds.drop_indexes([*levels, "run_id"])
    if len(levels) == 1:  # nothing swept: the replicates are the grid
        return flat.swap_dims(run="replicate").set_xindex("replicate")
    return flat.set_index(run=levels).unstack("run")


def swept_levels(ds) -> list[str]:
    """The swept parameters of a :func:`load_dataset` Dataset (its ``swept_parameters``)."""
    return [name for name in ds.attrs.get("swept_parameters", "").split(", ") if name]


def to_frame(ds):
    """A :func:`load_dataset` Dataset as a long pandas DataFrame, one row per run (and ``y``,
    or ``step``, ``i``, ``j``), with the swept parameters, ``replicate`` and ``run_id`` as
    columns (``Dataset.to_dataframe`` leaves out coordinates that carry an index)."""
    indexed = [*swept_levels(ds), "replicate", "run_id"]
    return ds.drop_indexes(indexed).reset_coords(indexed).to_dataframe().reset_index()

"""Load the Parquet tables of sweep directories, and select runs by what they are.

Runs are selected by what they are (their parameter columns), not by the directory they sit
in: "the paper's parameter values" are the ``Params`` defaults, or the ``reference`` of the
:class:`Tables` (:func:`at_paper_values`), the
reading is given by ``model``, ``penalty`` and ``transport``, the wall case by ``F2 / F1``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import numpy as np

from bandsweep.engine.params import PRESET_DEFAULTS, Params
from bandsweep.measures.metrics import (
    mass_velocity,
    merged,
    profile_band_metrics,
    profile_shape_metrics,
)
from bandsweep.measures.split_bottom import SplitField, split_metrics
from bandsweep.sweep import store
from bandsweep.sweep.adaptive import spec_of
from bandsweep.sweep.definition import LATER_FIELDS_OMITTED_AT, safe_name
from bandsweep.sweep.manifest import read_manifest
from bandsweep.sweep.parts import StoreError, StoreWarning

if TYPE_CHECKING:
    import pandas as pd

#: The readings of the model the verdicts are given for: name -> required column values. Every
#: complete reading but "static=printed" uses the static friction that holds (docs/model.md,
#: departure 10); the epsilon readings are the paper's "small" epsilon (departure 5).
_COMPLETE: dict[str, str | float] = {
    "model": "complete", "penalty": "gradient", "transport": "log1p",
    "static_friction": "hold", "epsilon": 1.0,
}  # fmt: skip
READINGS: dict[str, dict[str, str | float]] = {
    "simple": {"model": "simple", "transport": "log1p", "epsilon": 1.0},
    "complete": _COMPLETE,
    "complete-literal": {**_COMPLETE, "model": "complete-literal"},
    "penalty=printed": {**_COMPLETE, "penalty": "printed"},
    "transport=threshold": {**_COMPLETE, "transport": "threshold"},
    "static=printed": {**_COMPLETE, "static_friction": "printed"},
    "epsilon=0.1": {**_COMPLETE, "epsilon": 0.1},
    "epsilon=0.01": {**_COMPLETE, "epsilon": 0.01},
    "epsilon=0.001": {**_COMPLETE, "epsilon": 0.001},
}
#: The paper's three wall cases (Figures 5-7), by F2 / F1.
WALL_CASES = {"F1 = F2": 1.0, "F1 = 2 F2": 0.5, "F2 = 0": 0.0}
#: Parameters that define a reading or a wall case; every other one is at its default in the
#: runs "at the paper's values".
READING_COLUMNS = ("model", "penalty", "transport", "static_friction", "epsilon")
#: Columns that came after the first tables, with the value those tables were computed with
#: (the same values leave them out of a run's identity).
LEGACY_COLUMNS = LATER_FIELDS_OMITTED_AT
WALL_COLUMNS = ("F1", "F2")
#: The lattice columns and their square-lattice values (tables older than the cubic lattice).
LATTICE_DEFAULTS = {"lattice": "square", "nz": 1, "components": "all"}


def _empty_frame() -> pd.DataFrame:
    import pandas as pd

    return pd.DataFrame()


@dataclass
class SplitTables:
    """The split-bottom runs of the sweeps (``geometry = "split-bottom"``): their runs, their
    velocity fields and their zone fits (``bandsweep.load_fields``, ``load_zones``), each
    with the ``sweep`` column; empty frames where there are none."""

    runs: pd.DataFrame = field(default_factory=_empty_frame)
    fields: pd.DataFrame = field(default_factory=_empty_frame)
    zones: pd.DataFrame = field(default_factory=_empty_frame)


@dataclass
class Tables:
    """The runs, profiles and snapshots of several sweep directories, side by side.

    Every frame has a ``sweep`` column (the sweep's name) and ``sweep_file``; rows are keyed by
    (``sweep``, ``run_id``): two sweeps may hold the same run with different seeds.
    """

    runs: pd.DataFrame
    profiles: pd.DataFrame
    snapshots: pd.DataFrame
    #: The parameter values that count as "the paper's" (default: the Params defaults).
    reference: Params = field(default_factory=Params)
    #: The readings judged (default :data:`READINGS`).
    readings: dict = field(default_factory=lambda: dict(READINGS))
    #: The split-bottom runs, kept apart: every claim is about the planar Couette cell.
    split: SplitTables = field(default_factory=SplitTables)
    #: The ``[adaptive]`` section of each adaptive sweep, by sweep name (drawn as maps).
    adaptive: dict = field(default_factory=dict)


def load_tables(directories: Iterable[str | Path], reference: Params | None = None) -> Tables:
    """Load and concatenate the tables of sweep directories (see :class:`Tables`)."""
    import pandas as pd

    runs, profiles, snapshots, fields, zones = [], [], [], [], []
    adaptive = {}
    for directory in directories:
        directory = Path(directory)
        name, sweep_file = _sweep_identity(directory)
        tag = {"sweep": name, "sweep_file": sweep_file}
        spec = spec_of(directory)
        if spec is not None:
            adaptive[name] = spec
        runs.append(store.load(directory).assign(**tag))
        profiles.append(store.load_profiles(directory).assign(**tag))
        snapshots.append(store.load_snapshots(directory).assign(**tag))
        fields.append(store.load_fields(directory).assign(**tag))
        zones.append(store.load_zones(directory).assign(**tag))
    if not runs:
        raise ValueError("no sweep directory given")
    frame = pd.concat(runs, ignore_index=True)
    # tables written before the cubic lattice have no lattice columns: they are square
    for column, default in LATTICE_DEFAULTS.items():
        frame[column] = frame[column].fillna(default) if column in frame else default
    for column, legacy in LEGACY_COLUMNS.items():
        frame[column] = frame[column].fillna(legacy) if column in frame else legacy
    frame["nz"] = frame["nz"].astype(int)
    for column in (
        "model", "penalty", "transport", "status", "lattice", "components", "static_friction",
        "static_slip", "geometry", "face_average",
    ):  # fmt: skip
        frame[column] = frame[column].astype(str)
    frame["wall_ratio"] = frame["F2"] / frame["F1"]
    profiles = pd.concat(profiles, ignore_index=True)
    is_split = frame["geometry"] == "split-bottom"
    split_fields = pd.concat(fields, ignore_index=True)
    split_zones = pd.concat(zones, ignore_index=True)
    split = SplitTables(
        refresh_split_metrics(frame[is_split].reset_index(drop=True), split_fields, split_zones),
        split_fields,
        split_zones,
    )
    frame = frame[~is_split].reset_index(drop=True)
    keys = set(zip(frame["sweep"], frame["run_id"], strict=True))
    planar = [k in keys for k in zip(profiles["sweep"], profiles["run_id"], strict=True)]
    profiles = profiles[np.asarray(planar, dtype=bool)].reset_index(drop=True)
    frame = refresh_band_metrics(frame, profiles)
    tables = Tables(
        frame, profiles, pd.concat(snapshots, ignore_index=True), reference or Params()
    )
    tables.split = split
    tables.adaptive = adaptive
    return tables


def refresh_band_metrics(runs, profiles):
    """The runs table with its band metrics measured again from the stored profiles, with
    today's ``bandsweep.measures.metrics`` (the verdicts then follow the current definitions,
    whatever version wrote the tables): on the interior rows' mass-flux velocity, and the ``_rate``
    twins on the requested rate, and the profile's shape (``metrics.SHAPE_METRICS``), as
    ``metrics.run_metrics`` does during a run. The bootstrap errors and the other metrics are the
    run's."""
    keys = list(zip(runs["sweep"], runs["run_id"], strict=True))
    noise_speed = runs["sigma_psi"].to_numpy(dtype=float) * math.sqrt(2.0 / math.pi)
    noise = dict(zip(keys, noise_speed, strict=True))
    values: dict[tuple[str, str], dict] = {}
    for key, group in profiles.groupby(["sweep", "run_id"], sort=False):
        speed = group["speed"].to_numpy()
        v = mass_velocity(group["flux"].to_numpy(), group["density"].to_numpy())
        rate = group["rate"].to_numpy()
        finite = np.all(np.isfinite(v)) and np.all(np.isfinite(rate))
        wall_speed = max(speed[0], speed[-1])  # the glued rows' |v|: their rate
        if not finite or key not in noise or not wall_speed > 0:
            continue
        y = group["y"].to_numpy()
        values[key] = merged(
            profile_band_metrics(y, v, rate, speed, wall_speed, noise[key]),
            profile_shape_metrics(y, v, group["density"].to_numpy(), _force(group)),
        )
    if "tanh_rmse" in runs:
        # no table holds an older definition of the tanh fit's residual: a stored value is
        # the run's own, and an unbounded fit redone at load can land a rounding apart; a
        # part written before the metric holds null, and takes the fit made here
        stored = dict(zip(keys, runs["tanh_rmse"].to_numpy(dtype=float), strict=True))
        for key, fresh in values.items():
            if not math.isnan(stored.get(key, math.nan)):
                fresh.pop("tanh_rmse", None)
    return _with_fresh_metrics(runs, values)


def _force(group):
    """The stored force profile of one run (None in tables older than the column)."""
    return group["force"].to_numpy() if "force" in group else None


def refresh_split_metrics(runs, fields, zones):
    """The split-bottom runs table with its split metrics (``split_bottom.SPLIT_METRICS``)
    measured again from the stored velocity fields and zone fits, with today's
    :func:`bandsweep.measures.split_bottom.split_metrics`, as ``split_bottom.run_split_metrics``
    does during a run: ``zones`` are the zone fits as ``bandsweep.load_zones`` returns them (a part
    written before ``above_merge`` judged by today's rule), so the surface zone of a run is its
    zones table's row at h = H. For a run written by this version the values are its own, bit for
    bit. Runs without a stored field or zone fits keep theirs."""
    if not len(runs) or not len(zones):
        return runs
    at = {key: i for i, key in enumerate(zip(runs["sweep"], runs["run_id"], strict=True))}
    stored = dict(tuple(fields.groupby(["sweep", "run_id"], sort=False))) if len(fields) else {}
    values: dict[tuple[str, str], dict] = {}
    for key, fits in zones.groupby(["sweep", "run_id"], sort=False):
        if key not in at or runs["status"].iloc[at[key]] != "ok":
            continue
        run = runs.iloc[at[key]]
        field = SplitField.stored(run, stored.get(key))
        fits = fits.set_index("height", drop=False)
        if field is not None and field.filling in fits.index:
            values[key] = split_metrics(field, fits)
    return _with_fresh_metrics(runs, values)


#: A metric that one run's fresh values leave out (its stored value stands) while another's
#: carry it: told apart from a fresh NaN, which replaces the stored value.
_KEEP_STORED = object()


def _with_fresh_metrics(runs, values: dict):
    """``runs`` with the metrics of ``values`` ({(sweep, run_id): {metric: value}}) in place of
    the stored ones for those runs (a metric the tables did not have yet is added). A run whose
    values leave a metric out keeps its stored one, whatever the other runs' values hold."""
    if not values:
        return runs
    import pandas as pd

    columns = list(dict.fromkeys(name for m in values.values() for name in m))
    fresh = pd.DataFrame(
        [
            {"sweep": k[0], "run_id": k[1], "_fresh": True}
            | {name: m.get(name, _KEEP_STORED) for name in columns}
            for k, m in values.items()
        ]
    )
    merged = runs.merge(fresh, on=["sweep", "run_id"], how="left", suffixes=("", "__new"))
    renewed = merged["_fresh"].eq(True).to_numpy()
    for column in columns:
        new = f"{column}__new"
        if new not in merged:  # a metric the tables did not have yet: NaN where left out
            merged[column] = (
                merged[column]
                .map(lambda value: np.nan if value is _KEEP_STORED else value)
                .infer_objects()
            )
            continue
        old = merged[column].astype(object).to_numpy()
        given = merged[new].astype(object).to_numpy()
        kept = np.array([value is _KEEP_STORED for value in given], dtype=bool)
        column_values = pd.Series(
            np.where(renewed & ~kept, given, old), index=merged.index
        ).infer_objects()
        words = column_values.map(lambda value: type(value) is str)
        if column_values.dtype == object and not words.any():
            column_values = pd.to_numeric(column_values)  # ints with NaN: float
        merged[column] = column_values
        merged = merged.drop(columns=new)
    return merged.drop(columns="_fresh")


def _sweep_identity(directory: Path) -> tuple[str, str]:
    """(sweep name, sweep file) from the manifest's last session, else the directory name.

    The name names figure files, so it is made a safe file name: a manifest is a file anyone
    can edit, and one written before names were checked may hold a path.
    """
    fallback = directory.resolve().name
    try:
        sessions = read_manifest(directory)["sessions"]
    except StoreError as exc:  # the parts are the record: the figures are drawn all the same
        warnings.warn(f"{exc}; named after the directory meanwhile", StoreWarning, stacklevel=2)
        sessions = []
    if sessions:
        last = sessions[-1]
        name = last.get("sweep_name", fallback)
        file = last.get("sweep_file", "")
        return safe_name(name if isinstance(name, str) else fallback), (
            shown_sweep_file(file) if isinstance(file, str) else ""
        )
    return safe_name(fallback), ""


def shown_sweep_file(file: str) -> str:
    """The sweep file as the tables show it: as given when relative; an absolute path (a sweep
    run as ``bandsweep sweep /path/to/x.toml``) by its ``sweeps/`` folder and name when it
    sits in one, else by its name, so that no machine's directories reach a document."""
    path = PurePosixPath(file)
    if not path.is_absolute():
        return file
    return f"{path.parent.name}/{path.name}" if path.parent.name == "sweeps" else path.name


def reading_of(run) -> str:
    """The reading (a key of :data:`READINGS`) one run (a row of the runs table) belongs to,
    or its model, penalty and transport when it is none of them."""
    for name, values in READINGS.items():
        if all(_same(run[column], value) for column, value in values.items()):
            return name
    return ", ".join(f"{c}={run[c]}" for c in READING_COLUMNS)


def _same(a, b) -> bool:
    return bool(np.isclose(a, b)) if isinstance(b, float) else a == b


def reading_mask(runs, reading: str, readings: dict | None = None):
    """Rows of ``runs`` that are the given reading (a key of ``readings``, default
    :data:`READINGS`)."""
    mask = np.ones(len(runs), dtype=bool)
    for column, value in (readings or READINGS)[reading].items():
        if isinstance(value, float):
            mask &= np.isclose(runs[column].to_numpy(dtype=float), value)
        else:
            mask &= (runs[column] == value).to_numpy()
    return mask


def at_paper_values(runs, reference: Params | None = None, free: Sequence[str] = ()):
    """Rows whose parameters, other than the reading, the wall forces and ``free``, are those
    of ``reference`` (default: the Params defaults). The preset's coefficients (c1, c2, F0)
    are the reference's for the complete presets and the simple preset's own (zero) for the
    simple model, which has no friction and no density term."""
    reference = reference or Params()
    defaults = reference.to_dict()
    preset = PRESET_DEFAULTS["complete"]
    mask = np.ones(len(runs), dtype=bool)
    for name, value in defaults.items():
        if name in (*READING_COLUMNS, *WALL_COLUMNS, "seed", *preset, *free):
            continue
        if name not in runs:  # tables written before the field existed hold its default
            continue
        if isinstance(value, str):  # lattice, components, the model options
            mask &= (runs[name].astype(str) == value).to_numpy()
        else:
            mask &= np.isclose(runs[name].to_numpy(dtype=float), value)
    simple = (runs["model"] == "simple").to_numpy()
    for coefficient in (c for c in preset if c not in free):
        # the simple model has no friction and no penalty whatever the reference
        expected = np.where(simple, PRESET_DEFAULTS["simple"][coefficient], defaults[coefficient])
        mask &= np.isclose(runs[coefficient].to_numpy(dtype=float), expected)
    return mask

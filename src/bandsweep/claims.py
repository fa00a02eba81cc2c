"""Verdicts on the paper's claims, computed from the Parquet tables of sweeps.

Each ``claim_N`` function takes the loaded :class:`Tables` of one or more sweep directories and
returns a :class:`Claim`: one :class:`Verdict` per reading of the model (:data:`READINGS`),
each with its measured evidence and the sweep files it came from. Nothing is hard-coded: the
same function gives another verdict when the tables say otherwise.

Runs are selected by what they are (their parameter columns), not by the directory they sit
in: "the paper's parameter values" are the ``Params`` defaults, or the ``reference`` of the
:class:`Tables` (:func:`at_paper_values`), the
reading is given by ``model``, ``penalty`` and ``transport``, the wall case by ``F2 / F1``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bandsweep.agglomeration import SAMPLE_EVERY
from bandsweep.metrics import mass_velocity
from bandsweep.params import PRESET_DEFAULTS, Params

#: The readings of the model the verdicts are given for: name -> required column values. Every
#: complete reading but "static=printed" uses the static friction that holds (docs/model.md,
#: departure 10); the epsilon readings are the paper's "small" epsilon (departure 5).
_COMPLETE = {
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
#: Columns that came after the first tables, with the value those tables were computed with.
LEGACY_COLUMNS = {"static_friction": "printed", "static_slip": "reversible", "kappa": 1.0}
WALL_COLUMNS = ("F1", "F2")
#: A band is a localised transition: an erf fit that converged inside the gap (not on a bound)
#: and explains at least 90 percent of the profile's variance (``fit_r2``), and a 10-90
#: transition narrower than a third of the gap, so that at least two thirds of the gap move
#: with one wall or the other to within 10 percent: most of the material moves as blocks and
#: the shear is confined to a minority of it. (A linear, Couette-like profile spans 0.8 of the
#: gap; the default complete model at 32 x 32 spans 0.45.)
BAND_MAX_WIDTH = 1.0 / 3.0
BAND_MIN_R2 = 0.9
#: "A few granular diameters": the band's 10-90 width in cells stays bounded as the gap grows
#: when the exponent b of a power-law fit w ~ ny^b over the gap heights is within this many of
#: its standard errors (from the replicates' scatter) of 0.
BOUNDED_SE = 2.0
#: Density "uniform": the time-averaged row densities stay within this range (max - min over
#: the interior rows), 5 percent of a cell's capacity, a twelfth of the 0.6 agglomeration level.
DENSITY_MAX_RANGE = 0.05
#: Agglomerations "brief": 95 percent of the complete episodes end within this many steps, a
#: tenth of the ~2000-step relaxation of the force profile across a 32-row gap (docs/model.md),
#: and at most this share of episodes is cut by the averaging window (still alive at its end).
BRIEF_P95_STEPS = 200.0
BRIEF_MAX_CENSORED = 0.05
#: "A large mass next to the wall does not move": at least this share of the interior rows,
#: contiguous from the resting wall, stagnant, and more than the one row that static friction
#: holds (that row is at rest by construction: it is the friction, not a resting mass).
LARGE_STAGNANT_SHARE = 0.1
LARGE_STAGNANT_MIN_ROWS = 2
#: Claim 8: "about half" of the rows move each way when the +x share is within this of 1/2
#: (3 rows of 30), and rows are "organised" when this share of cells moves with its row.
HALF_TOLERANCE = 0.1
ORGANISED = 0.9
#: The lattice columns and their square-lattice values (tables older than the cubic lattice).
LATTICE_DEFAULTS = {"lattice": "square", "nz": 1, "components": "all"}
#: Square against cubic: the band centres agree when they differ by less than this many
#: combined standard errors (replicate scatter), or by less than half a row.
SAME_CENTRE_SE = 2.0


# -- tables ---------------------------------------------------------------------------------------
@dataclass
class Tables:
    """The runs, profiles and snapshots of several sweep directories, side by side.

    Every frame has a ``sweep`` column (the sweep's name) and ``sweep_file``; rows are keyed by
    (``sweep``, ``run_id``): two sweeps may hold the same run with different seeds.
    """

    runs: object
    profiles: object
    snapshots: object
    #: The parameter values that count as "the paper's" (default: the Params defaults).
    reference: Params = field(default_factory=Params)
    #: The readings judged (default :data:`READINGS`).
    readings: dict = field(default_factory=lambda: dict(READINGS))
    #: :func:`profile_measures`, computed once for the claims that need them.
    _measures: object = field(default=None, init=False, repr=False, compare=False)


def load_tables(directories: Iterable[str | Path], reference: Params | None = None) -> Tables:
    """Load and concatenate the tables of sweep directories (see :class:`Tables`)."""
    import pandas as pd

    from bandsweep.sweep import store

    runs, profiles, snapshots = [], [], []
    for directory in directories:
        directory = Path(directory)
        name, sweep_file = _sweep_identity(directory)
        tag = {"sweep": name, "sweep_file": sweep_file}
        runs.append(store.load(directory).assign(**tag))
        profiles.append(store.load_profiles(directory).assign(**tag))
        snapshots.append(store.load_snapshots(directory).assign(**tag))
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
        "static_slip",
    ):  # fmt: skip
        frame[column] = frame[column].astype(str)
    frame["wall_ratio"] = frame["F2"] / frame["F1"]
    profiles = pd.concat(profiles, ignore_index=True)
    frame = refresh_band_metrics(frame, profiles)
    return Tables(frame, profiles, pd.concat(snapshots, ignore_index=True), reference or Params())


def refresh_band_metrics(runs, profiles):
    """The runs table with its band metrics measured again from the stored profiles, with
    today's ``bandsweep.metrics`` (the verdicts then follow the current definitions, whatever
    version wrote the tables): on the interior rows' mass-flux velocity, and the ``_rate``
    twins on the requested rate, as ``metrics.run_metrics`` does during a run. The bootstrap
    errors and the other metrics are the run's."""
    from bandsweep.metrics import profile_band_metrics

    noise = dict(
        zip(
            zip(runs["sweep"], runs["run_id"], strict=True),
            runs["sigma_psi"].to_numpy(dtype=float) * math.sqrt(2.0 / math.pi),
            strict=True,
        )
    )
    values: dict[tuple[str, str], dict] = {}
    for key, group in profiles.groupby(["sweep", "run_id"], sort=False):
        speed = group["speed"].to_numpy()
        v = mass_velocity(group["flux"].to_numpy(), group["density"].to_numpy())
        rate = group["velocity"].to_numpy()
        finite = np.all(np.isfinite(v)) and np.all(np.isfinite(rate))
        wall_speed = max(speed[0], speed[-1])  # the glued rows' |v|: their rate
        if not finite or key not in noise or not wall_speed > 0:
            continue
        y = group["y"].to_numpy()
        values[key] = profile_band_metrics(y, v, rate, speed, wall_speed, noise[key])
    if not values:
        return runs
    import pandas as pd

    fresh = pd.DataFrame(
        [{"sweep": k[0], "run_id": k[1], "_fresh": True, **m} for k, m in values.items()]
    )
    merged = runs.merge(fresh, on=["sweep", "run_id"], how="left", suffixes=("", "__new"))
    renewed = merged["_fresh"].eq(True).to_numpy()
    for column in fresh.columns.drop(["sweep", "run_id", "_fresh"]):
        new = f"{column}__new"
        if new not in merged:  # a metric the tables did not have yet
            continue
        old = merged[column].astype(object).to_numpy()
        column_values = pd.Series(
            np.where(renewed, merged[new].astype(object).to_numpy(), old), index=merged.index
        ).infer_objects()
        if column_values.dtype == object and not column_values.map(type).eq(str).any():
            column_values = pd.to_numeric(column_values)  # ints with NaN: float
        merged[column] = column_values
        merged = merged.drop(columns=new)
    return merged.drop(columns="_fresh")


def _sweep_identity(directory: Path) -> tuple[str, str]:
    """(sweep name, sweep file) from the manifest's last session, else the directory name."""
    manifest = directory / "manifest.json"
    if manifest.exists():
        sessions = json.loads(manifest.read_text(encoding="utf-8")).get("sessions", [])
        if sessions:
            last = sessions[-1]
            return last.get("sweep_name", directory.name), last.get("sweep_file", "")
    return directory.name, ""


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


def has_band(runs):
    """The band criterion of a run: ok, erf fit converged inside the gap (not on a bound) with
    R^2 >= BAND_MIN_R2, and a transition (``width_10_90``) narrower than BAND_MAX_WIDTH of the
    gap. All on the profile of record, the realised mass flux."""
    ok = (runs["status"] == "ok").to_numpy()
    fit = runs["fit_converged"].fillna(False).astype(bool).to_numpy().copy()
    if "fit_on_bound" in runs:
        fit &= ~runs["fit_on_bound"].fillna(False).astype(bool).to_numpy()
    r2 = runs["fit_r2"].to_numpy(dtype=float)
    width = runs["width_10_90"].to_numpy(dtype=float)
    return ok & fit & (r2 >= BAND_MIN_R2) & (width <= BAND_MAX_WIDTH)


# -- measures from the profiles -------------------------------------------------------------------
def profile_measures(tables: Tables):
    """Per run (``sweep``, ``run_id``), on the profile of record (the realised mass-flux
    velocity, flux / density): ``density_range`` (max - min of the interior rows' density),
    ``stagnant_rows`` (interior rows at rest, contiguous from the bottom wall, by the run
    metrics' rule, ``bands.at_rest_level``), ``wall_step`` (share of the velocity change across
    the gap taken between the bottom wall row and the first interior row),
    ``steepest_at_wall`` (that step is the largest of the profile) and ``band_position``
    (:func:`_zero_crossing`). Computed once per :class:`Tables`."""
    if tables._measures is None:
        tables._measures = _profile_measures(tables)
    return tables._measures


def _profile_measures(tables: Tables):
    import pandas as pd

    from bandsweep.bands import at_rest_level, stagnant_rows

    rows = []
    noise = {
        (sweep, rid): sigma_psi * math.sqrt(2.0 / math.pi)
        for sweep, rid, sigma_psi in tables.runs[["sweep", "run_id", "sigma_psi"]].itertuples(
            index=False
        )
    }
    for (sweep, rid), group in tables.profiles.groupby(["sweep", "run_id"], sort=False):
        # the profile of record, the mass-flux velocity <flux> / <psi> (Result.profiles_frame's
        # "mass_velocity"; the tables keep flux and density)
        v = mass_velocity(group["flux"].to_numpy(), group["density"].to_numpy())
        speed = group["speed"].to_numpy()
        density = group["density"].to_numpy()[1:-1]
        if not np.all(np.isfinite(v)):
            rows.append((sweep, rid, math.nan, math.nan, math.nan, False, math.nan, math.nan))
            continue
        span = v[-1] - v[0]
        steps = np.abs(np.diff(v))
        # where the velocity changes sign, else (F2 = 0: no sign change) where |v| is least
        position = _zero_crossing(group["y"].to_numpy(), v)
        level = at_rest_level(max(speed[0], speed[-1]), noise.get((sweep, rid), 0.0))
        stagnant = stagnant_rows(speed[1:-1], level)
        rows.append(
            (
                sweep,
                rid,
                float(np.ptp(density)),
                stagnant,
                float((v[1] - v[0]) / span) if span else math.nan,
                bool(np.argmax(steps) == 0),
                position,
                float(v[1] / v[-1]) if v[-1] else math.nan,
            )
        )
    columns = [
        "sweep",
        "run_id",
        "density_range",
        "stagnant_rows",
        "wall_step",
        "steepest_at_wall",
        "band_position",
        "first_row_velocity",
    ]
    return pd.DataFrame(rows, columns=columns)


def _zero_crossing(y: np.ndarray, v: np.ndarray) -> float:
    """The band's position: the sign change of v nearest mid-gap (linear interpolation), else
    the row where |v| is least (the paper's Figure 1d: "its module is almost zero")."""
    sign = np.sign(v)
    k = np.flatnonzero(sign[:-1] * sign[1:] < 0)
    if k.size == 0:
        return float(y[np.argmin(np.abs(v))])
    crossings = y[k] - v[k] * (y[k + 1] - y[k]) / (v[k + 1] - v[k])
    return float(crossings[np.argmin(np.abs(crossings - 0.5 * (y[0] + y[-1])))])


def with_profile_measures(tables: Tables):
    """The runs table joined with :func:`profile_measures`."""
    return tables.runs.merge(profile_measures(tables), on=["sweep", "run_id"], how="left")


# -- verdicts -------------------------------------------------------------------------------------
HOLDS, FAILS, NO_DATA = "holds", "fails", "not measured"


@dataclass
class Verdict:
    reading: str
    verdict: str
    evidence: str
    sweeps: list[str] = field(default_factory=list)


@dataclass
class Claim:
    number: int
    text: str
    verdicts: list[Verdict]

    def verdict_of(self, reading: str) -> str:
        return next(v.verdict for v in self.verdicts if v.reading == reading)


def _mean_sem(values) -> tuple[float, float, int]:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    n = values.size
    if n == 0:
        return math.nan, math.nan, 0
    sem = float(values.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return float(values.mean()), sem, n


def _fmt(mean: float, sem: float, n: int, digits: int = 3) -> str:
    if not math.isfinite(mean):
        return "n/a"
    if abs(mean) < 0.5 * 10.0**-digits:  # no "-0.000"
        mean = 0.0
    text = f"{mean:.{digits}f}"
    return (text if not math.isfinite(sem) else f"{text} ± {sem:.{digits}f}") + f" (n={n})"


def _sweeps(rows) -> list[str]:
    return sorted({f for f in rows["sweep_file"] if f} or set(rows["sweep"]))


def _half_row(rows) -> float:
    return 0.5 / (float(rows["ny"].iloc[0]) - 1.0)


def _per_reading(
    runs,
    judge: Callable[[object], tuple[str, str, object]],
    *,
    reference: Params,
    readings: dict | None = None,
    paper_values: bool = True,
    count_diverged: bool = True,
) -> list[Verdict]:
    """Apply ``judge`` to the ok runs of each reading; it returns (verdict, evidence, the rows
    it used). A reading whose runs all diverged fails, from the status column."""
    verdicts = []
    readings = readings or READINGS
    base = at_paper_values(runs, reference) if paper_values else np.ones(len(runs), dtype=bool)
    for reading in readings:
        rows = runs[base & reading_mask(runs, reading, readings)]
        if rows.empty:
            verdicts.append(Verdict(reading, NO_DATA, "no runs of this reading in the tables"))
            continue
        diverged = int((rows["status"] == "diverged").sum())
        if diverged == len(rows):
            steps = rows["steps_done"].to_numpy(dtype=float)
            verdicts.append(
                Verdict(
                    reading,
                    f"{FAILS}: diverges",
                    f"status diverged in {diverged}/{len(rows)} runs (forces blow up after "
                    f"{np.nanmin(steps):.0f}-{np.nanmax(steps):.0f} steps): no profile",
                    _sweeps(rows),
                )
            )
            continue
        ok = rows[rows["status"] == "ok"]
        verdict, evidence, used = judge(ok)
        if diverged and count_diverged:
            evidence += f"; {diverged}/{len(rows)} runs diverged"
        verdicts.append(Verdict(reading, verdict, evidence, _sweeps(used)))
    return verdicts


def _wall(rows, ratio: float):
    return rows[np.isclose(rows["wall_ratio"].to_numpy(dtype=float), ratio)]


def _combine(parts: Sequence[tuple[str, bool]]) -> str:
    """'holds' when every condition holds, 'fails' when none, else 'holds only for ...'."""
    held = [name for name, ok in parts if ok]
    if len(held) == len(parts):
        return HOLDS
    if not held:
        return FAILS
    return f"holds only for {', '.join(held)}"


# -- the claims -----------------------------------------------------------------------------------
def claim_1(tables: Tables) -> Claim:
    """F1 = F2: the band forms at the centre."""

    def judge(ok):
        rows = _wall(ok, 1.0)
        if rows.empty:
            return NO_DATA, "no F1 = F2 runs", rows
        band = has_band(rows)
        mean, sem, n = _mean_sem(rows["band_center"])
        # centred: within two standard errors, or half a row (the lattice's resolution)
        tol = max(2 * sem if math.isfinite(sem) else 0.0, _half_row(rows))
        centred = band.all() and abs(mean - 0.5) <= tol
        evidence = (
            f"band_center {_fmt(mean, sem, n)} (tolerance ±{tol:.3f}); band in "
            f"{int(band.sum())}/{len(rows)} runs"
        )
        return (HOLDS if centred else FAILS), evidence, rows

    return Claim(
        1,
        "F1 = F2: the band forms at the centre.",
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def claim_2(tables: Tables) -> Claim:
    """The band follows the wall forces, toward the weaker wall as F2/F1 falls."""

    measures = profile_measures(tables)

    def judge(ok):
        rows = ok.merge(measures, on=["sweep", "run_id"], how="left")
        ratios = sorted(set(np.round(rows["wall_ratio"], 6)))
        if len(ratios) < 3:
            return NO_DATA, "fewer than three wall ratios", rows
        stats = [_mean_sem(_wall(rows, r)["band_position"]) for r in ratios]
        means = np.array([m for m, _, _ in stats])
        sems = np.nan_to_num(np.array([s for _, s, _ in stats]))
        # each step up in F2/F1 moves the band up, to within two combined standard errors
        steps_ok = np.diff(means) > -2 * np.hypot(sems[1:], sems[:-1])
        span = means[-1] - means[0]
        moved = span > max(2 * math.hypot(sems[0], sems[-1]), 2 * _half_row(rows))
        listed = ", ".join(f"{r:g}: {m:.3f}" for r, m in zip(ratios, means, strict=True))
        evidence = f"band_position by F2/F1 ({listed}); shift {span:+.3f}"
        return (HOLDS if steps_ok.all() and moved else FAILS), evidence, rows

    text = (
        "The band position follows the wall forces; it moves toward the weaker wall as F2/F1 "
        "falls."
    )
    return Claim(
        2,
        text,
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def _resting_wall(ok, runs_measures):
    rows = _wall(ok, 0.0)
    return rows.merge(runs_measures, on=["sweep", "run_id"], how="left")


def claim_3(tables: Tables) -> Claim:
    """Simple model, F2 = 0: the band sits at the stationary wall."""
    measures = profile_measures(tables)

    def judge(ok):
        rows = _resting_wall(ok, measures)
        if rows.empty:
            return NO_DATA, "no F2 = 0 runs", rows
        stag, stag_sem, n = _mean_sem(rows["stagnant_rows"])
        step, step_sem, _ = _mean_sem(rows["wall_step"])
        steepest = rows["steepest_at_wall"].astype(bool)
        # at the wall: no stagnant interior row, and the profile's steepest step is the one
        # between the resting wall row and the first interior row
        at_wall = stag < 0.5 and steepest.all()
        evidence = (
            f"stagnant rows next to the wall {_fmt(stag, stag_sem, n, 1)}; first row step "
            f"{_fmt(step, step_sem, n, 2)} of the velocity change; steepest step at the wall "
            f"in {int(steepest.sum())}/{len(rows)} runs"
        )
        return (HOLDS if at_wall else FAILS), evidence, rows

    return Claim(
        3,
        "Simple model, F2 = 0: the band sits at the stationary wall.",
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def claim_4(tables: Tables) -> Claim:
    """Complete model, F2 = 0: band close to the wall but not at it, a large resting mass."""
    measures = profile_measures(tables)

    def judge(ok):
        rows = _resting_wall(ok, measures)
        if rows.empty:
            return NO_DATA, "no F2 = 0 runs", rows
        interior = float(rows["ny"].iloc[0]) - 2
        stag, stag_sem, n = _mean_sem(rows["stagnant_rows"])
        steepest = rows["steepest_at_wall"].astype(bool)
        large = max(math.ceil(LARGE_STAGNANT_SHARE * interior), LARGE_STAGNANT_MIN_ROWS)
        parts = [
            ("a large resting mass", stag >= large),
            ("band off the wall", not steepest.any()),
        ]
        decay = _mean_sem(rows["wall_decay_length"]) if "wall_decay_length" in rows else None
        evidence = (
            f"stagnant rows next to the wall {_fmt(stag, stag_sem, n, 1)} of {interior:.0f} "
            f"(large: >= {large}); steepest step at the wall in "
            f"{int(steepest.sum())}/{len(rows)} runs"
            + (f"; wall decay length {_fmt(*decay, 1)} rows" if decay and decay[2] else "")
        )
        return _combine(parts), evidence, rows

    text = (
        "Complete model, F2 = 0: the band forms close to the stationary wall but not at it, "
        "and a large mass next to that wall does not move."
    )
    return Claim(
        4,
        text,
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def claim_4_static_friction(tables: Tables) -> list[str]:
    """Claim 4 against F0 (complete model, F2 = 0): one line per static-friction rule, slip
    mode and F0 value in the tables; the held row's velocity is the first interior row's, in
    units of the moving wall's."""
    runs = with_profile_measures(tables)
    mask = (runs["model"] == "complete").to_numpy() & np.isclose(runs["wall_ratio"], 0.0)
    mask &= at_paper_values(runs, tables.reference, free=("F0", "static_friction", "static_slip"))
    mask &= (runs["penalty"] == "gradient").to_numpy() & (runs["transport"] == "log1p").to_numpy()
    mask &= np.isclose(runs["epsilon"].to_numpy(dtype=float), 1.0)
    rows = runs[mask & (runs["status"] == "ok")]
    lines = []
    keys = ["static_friction", "static_slip", "F0"]
    for (rule, slip, f0), group in rows.groupby(keys, sort=True):
        stag = _mean_sem(group["stagnant_rows"])
        held = _mean_sem(group["first_row_velocity"])
        decay = _mean_sem(group["wall_decay_length"]) if "wall_decay_length" in group else None
        lines.append(
            f"static_friction = {rule}, {slip}, F0 = {f0:g}: first interior row at "
            f"{_fmt(*held, 3)} of the wall speed, stagnant rows {_fmt(*stag, 1)}"
            + (f", wall decay length {_fmt(*decay, 1)} rows" if decay else "")
        )
    return lines


def claim_5(tables: Tables) -> Claim:
    """The density stays uniform; agglomerations (psi > 0.6) appear only briefly."""
    measures = profile_measures(tables)

    def judge(ok):
        rows = ok.merge(measures, on=["sweep", "run_id"], how="left")
        parts, notes = [], []
        rows = rows[np.isin(np.round(rows["wall_ratio"], 6), list(WALL_CASES.values()))]
        for case, ratio in WALL_CASES.items():
            group = _wall(rows, ratio)
            if group.empty:
                continue
            rng = _mean_sem(group["density_range"])
            p95 = _mean_sem(group["agglomeration_lifetime_p95"])
            cens = _mean_sem(group["agglomeration_censored_fraction"])
            frac = _mean_sem(group["agglomeration_time_fraction"])
            uniform = rng[0] <= DENSITY_MAX_RANGE
            brief = p95[0] <= BRIEF_P95_STEPS and cens[0] <= BRIEF_MAX_CENSORED
            parts.append((case, uniform and brief))
            notes.append(
                f"{case}: density range {rng[0]:.3f}, agglomerated {frac[0]:.3f} of cells, "
                f"lifetime p95 {p95[0]:.0f} steps, censored {cens[0]:.3f}"
            )
        if not parts:
            return NO_DATA, "no runs in the paper's wall cases", rows
        resolution = f" (psi sampled every {SAMPLE_EVERY} steps)"
        return _combine(parts), "; ".join(notes) + resolution, rows

    text = (
        "The density stays uniform; agglomerations above 60 percent of capacity appear only "
        "briefly and dissolve."
    )
    return Claim(
        5,
        text,
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def claim_6(tables: Tables) -> Claim:
    """The complete model gives a more pronounced band and no agglomerations (than simple)."""
    runs = tables.runs
    base = at_paper_values(runs, tables.reference) & np.isclose(runs["wall_ratio"], 1.0)
    simple = runs[base & reading_mask(runs, "simple") & (runs["status"] == "ok")]
    ref_w = _mean_sem(simple["width_10_90"])
    ref_a = _mean_sem(simple["agglomeration_time_fraction"])

    def judge(ok):
        rows = _wall(ok, 1.0)
        if rows.empty or not ref_w[2]:
            return NO_DATA, "no F1 = F2 runs of this reading and the simple model", rows
        if rows["model"].iloc[0] == "simple":
            evidence = f"width_10_90 {_fmt(*ref_w)}, agglomerated fraction {_fmt(*ref_a)}"
            return "reference", evidence, rows
        w = _mean_sem(rows["width_10_90"])
        a = _mean_sem(rows["agglomeration_time_fraction"])
        # more pronounced: narrower by more than two combined errors and by at least one row
        # spacing (a smaller difference is invisible on the lattice)
        margin = max(
            2 * math.hypot(np.nan_to_num(w[1]), np.nan_to_num(ref_w[1])), 2 * _half_row(rows)
        )
        narrower = w[0] < ref_w[0] - margin
        none = a[0] == 0.0
        fewer = a[0] < ref_a[0] - 2 * math.hypot(np.nan_to_num(a[1]), np.nan_to_num(ref_a[1]))
        band = "band more pronounced" if narrower else "band not more pronounced"
        agg = (
            "no agglomerations"
            if none
            else ("fewer agglomerations, not none" if fewer else "no fewer agglomerations")
        )
        verdict = HOLDS if narrower and none else f"{FAILS} ({band}; {agg})"
        evidence = (
            f"width_10_90 {_fmt(*w)} vs simple {ref_w[0]:.3f} (needs < {ref_w[0] - margin:.3f}); "
            f"agglomerated fraction {_fmt(*a)} vs simple {ref_a[0]:.3f}"
        )
        return verdict, evidence, rows

    text = "The complete model gives a more pronounced band and no agglomerations."
    return Claim(
        6, text, _per_reading(runs, judge, reference=tables.reference, readings=tables.readings)
    )


#: A band is "centred" at F1 = F2 when its erf centre is within this of mid-gap (1.5 rows).
CENTRED = 0.05


def phase_grid(runs, x: str, y: str):
    """Per point of an (x, y) grid: runs, share with a band, and over the runs with a band the
    mean band width (``width_10_90``, rows) and mean |band_center - 0.5|; the share of
    diverged runs."""
    frame = runs.assign(
        diverged=runs["status"] == "diverged",
        band=has_band(runs),
        width_rows=runs["width_10_90"] * (runs["ny"] - 1),
        center_dev=(runs["band_center"] - 0.5).abs(),
    )
    grouped = frame.groupby([x, y], sort=True)
    table = grouped.agg(
        n=("band", "size"), band_share=("band", "mean"), diverged_share=("diverged", "mean")
    )
    banded = frame[frame["band"]].groupby([x, y])
    table["width_rows"] = banded["width_rows"].mean()
    table["center_dev"] = banded["center_dev"].mean()
    return table.reset_index()


#: The pairs of swept parameters that make phase diagrams, when a sweep crosses them.
PHASE_AXES = (("c1", "c2"), ("k_f", "sigma"))


def phase_sweeps(tables: Tables) -> list[tuple[str, str, str, object]]:
    """(sweep name, x, y, runs) of the sweeps that cross a pair of :data:`PHASE_AXES` over at
    least 3 x 3 values at F1 = F2, every other parameter but sigma_psi fixed."""
    found = []
    others = (
        "model", "penalty", "transport", "static_friction", "epsilon", "c1", "c2", "k_f",
        "sigma", "F0", "ny", "nx", "nz", "lattice", "steps",
    )  # fmt: skip
    for name, rows in tables.runs.groupby("sweep", sort=True):
        if name.startswith("search-claims"):  # a design over six axes, not a 2-D grid
            continue
        rows = rows[np.isclose(rows["wall_ratio"], 1.0)]
        for x, y in PHASE_AXES:
            fixed = all(rows[c].nunique() == 1 for c in others if c not in (x, y))
            if fixed and rows[x].nunique() >= 3 and rows[y].nunique() >= 3:
                found.append((name, x, y, rows))
    return found


def claim_7(tables: Tables) -> Claim:
    """Changing the parameters changes the details but not the formation of the band."""
    import pandas as pd

    grids = phase_sweeps(tables)

    def judge(ok):
        parts, notes, used = [], [], ok.iloc[:0]
        if ok.empty:
            return NO_DATA, "no ok runs of this reading", ok
        first = ok.iloc[0]
        same = {c: first[c] for c in READING_COLUMNS}
        for name, x, y, rows in grids:
            # every run of the reading in the grid, diverged ones included
            mine = rows[np.logical_and.reduce([rows[c] == v for c, v in same.items()])]
            if mine.empty:
                continue
            used = pd.concat([used, mine])
            grid = phase_grid(mine, x, y)
            banded = grid["band_share"] >= 0.5  # a band when at least half the replicates have one
            parts.append((f"{x} x {y}", bool(banded.all())))
            missing = grid[~banded]
            where = "; ".join(
                f"{x}={px:g}: {y} in {{{', '.join(f'{v:g}' for v in g[y])}}}"
                for px, g in missing.groupby(x)
            )
            centred = int((banded & (grid["center_dev"] <= CENTRED)).sum())
            diverged = grid[grid["diverged_share"] > 0]
            pairs = zip(diverged[x], diverged[y], diverged["diverged_share"], strict=True)
            blown = ", ".join(f"({a:g}, {b:g}): {share:.0%}" for a, b, share in pairs)
            notes.append(
                f"{name}: band at {int(banded.sum())}/{len(grid)} points"
                + (f", none at {where}" if where else "")
                + f"; width {grid['width_rows'].min():.1f}-{grid['width_rows'].max():.1f} rows"
                + f"; centred (|y_c - 0.5| <= {CENTRED}) at {centred} of them"
                + (f"; runs diverged at ({x}, {y}) = {blown}" if blown else "")
            )
        if not parts:
            return NO_DATA, "no phase-diagram sweep of this reading", used
        verdict = _combine(parts)
        if verdict != HOLDS:
            verdict = "holds only in part of parameter space"
        return verdict, "; ".join(notes), used

    text = (
        "Changing the parameters changes the details but not the formation of the band "
        "(phase diagrams over two swept parameters)."
    )
    return Claim(
        7,
        text,
        # divergence is reported per grid point by judge; a count over every run of the
        # reading in every table would not be about the phase diagrams
        _per_reading(
            tables.runs,
            judge,
            reference=tables.reference,
            readings=tables.readings,
            paper_values=False,
            count_diverged=False,
        ),
    )


def organisation(snapshots, runs):
    """Per run and snapshot step: ``plus_share`` (interior rows whose mean vx > 0) and
    ``row_order`` (share of moving interior cells whose vx has the sign of their row's mean;
    NaN when no interior cell moves)."""
    import pandas as pd

    rows = []
    for (sweep, rid, step), g in snapshots.groupby(["sweep", "run_id", "step"], sort=True):
        ny, nx = int(g["i"].max()) + 1, int(g["j"].max()) + 1
        vx = g["vx"].to_numpy().reshape(ny, nx)[1:-1]
        mean = vx.mean(axis=1)
        moving = vx != 0
        agree = (np.sign(vx) == np.sign(mean)[:, None]) & moving
        order = agree.sum() / moving.sum() if moving.any() else math.nan
        rows.append((sweep, rid, int(step), float(np.mean(mean > 0)), float(order)))
    frame = pd.DataFrame(rows, columns=["sweep", "run_id", "step", "plus_share", "row_order"])
    keys = ["sweep", "run_id", "model", "penalty", "transport", "wall_ratio", "steps"]
    return frame.merge(runs[keys], on=["sweep", "run_id"], how="left")


def claim_8(tables: Tables) -> Claim:
    """Figure 1: rows of equal velocity organise until about half move each way."""
    org = organisation(tables.snapshots, tables.runs) if len(tables.snapshots) else None

    def judge(ok):
        if org is None:
            return NO_DATA, "no snapshots", ok.iloc[:0]
        keys = ["sweep", "run_id"]
        mine = org.merge(ok[keys], on=keys)  # a run_id may sit in several sweeps: match both
        mine = mine[np.isclose(mine["wall_ratio"], 1.0)]
        used = ok.merge(mine[keys].drop_duplicates(), on=keys)
        if mine.empty:
            return NO_DATA, "no F1 = F2 snapshots of this reading", used
        moving = mine[mine["row_order"].notna()]
        first = moving[moving["step"] == moving["step"].min()]
        last = mine[mine["step"] == mine.groupby("run_id")["step"].transform("max")]
        start = _mean_sem(first["row_order"])
        end = _mean_sem(last["row_order"])
        half = _mean_sem(last["plus_share"])
        reached = moving[moving["row_order"] >= ORGANISED].groupby("run_id")["step"].min()
        parts = [
            ("about half each way", abs(half[0] - 0.5) <= HALF_TOLERANCE),
            ("rows organise", start[0] < ORGANISED <= end[0]),
        ]
        when = (
            "never"
            if not len(reached)
            else f"{reached.min():.0f}"
            + (f"-{reached.max():.0f}" if reached.max() > reached.min() else "")
        )
        evidence = (
            f"cells moving with their row: {start[0]:.2f} at step {first['step'].min()}, "
            f"{end[0]:.2f} at the end (>= {ORGANISED} from step {when}); rows moving +x at "
            f"the end {_fmt(*half, 2)}"
        )
        return _combine(parts), evidence, used

    text = "Figure 1: rows of equal velocity organise until about half move each way."
    return Claim(
        8,
        text,
        _per_reading(tables.runs, judge, reference=tables.reference, readings=tables.readings),
    )


def width_in_cells(runs) -> dict[int, tuple[float, float, int]]:
    """10-90 width in cells (mean, s.e., n over ok runs) per gap height ny, F1 = F2."""
    rows = _wall(runs, 1.0)
    return {
        int(ny): _mean_sem(group["width_10_90_cells"])
        for ny, group in rows.groupby("ny", sort=True)
    }


def claim_9(tables: Tables) -> Claim:
    """A band is a few granular diameters wide: its width in cells stays bounded as the gap
    grows (what the paper implies of "a few granular diameters", section 1)."""

    def judge(ok):
        if "width_10_90_cells" not in ok:
            return NO_DATA, "no width_10_90_cells column (tables older than the metric)", ok
        free = at_paper_values(ok, tables.reference, free=("ny", "steps", "warmup"))
        rows = ok[free & np.isclose(ok["wall_ratio"], 1.0)]
        widths = width_in_cells(rows)
        if len(widths) < 3:
            return NO_DATA, "fewer than three gap heights at F1 = F2", rows
        heights = sorted(widths)
        listed = ", ".join(f"{ny}: {w:.1f}" for ny, (w, _, _) in widths.items())
        try:
            law = fit_power_law(
                heights,
                [widths[h][0] for h in heights],
                [widths[h][1] for h in heights],
                "ny",
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            return NO_DATA, f"10-90 width in cells by ny ({listed}); no fit ({exc})", rows
        # bounded: the exponent of w ~ ny^b is consistent with 0 within BOUNDED_SE of its
        # error (the replicates' scatter, inflated by the fit's chi^2 when that exceeds 1);
        # a band that is a fixed share of the gap has b = 1
        bounded = law.exponent <= BOUNDED_SE * law.exponent_err
        evidence = (
            f"10-90 width in cells by ny ({listed}); w ∝ ny^({law.exponent:.2f} ± "
            f"{law.exponent_err:.1g}), chi²/dof {law.chi2_dof:.1f}: "
            + ("consistent with a bounded width" if bounded else "grows with the gap")
        )
        return (HOLDS if bounded else FAILS), evidence, rows

    text = (
        "A shear band is a few granular diameters wide: its width in cells stays bounded as "
        "the gap grows (implied, section 1)."
    )
    return Claim(
        9,
        text,
        _per_reading(
            tables.runs,
            judge,
            reference=tables.reference,
            readings=tables.readings,
            paper_values=False,
        ),
    )


def width_cells_markdown(tables: Tables) -> list[str]:
    """The 10-90 width in cells against ny, one row per reading (F1 = F2, paper's values but
    the gap height and the run length)."""
    runs = tables.runs[tables.runs["status"] == "ok"]
    if "width_10_90_cells" not in runs:
        return []
    base = at_paper_values(runs, tables.reference, free=("ny", "steps", "warmup"))
    table = {r: width_in_cells(runs[base & reading_mask(runs, r)]) for r in READINGS}
    heights = sorted({ny for w in table.values() for ny in w})
    if len(heights) < 3:
        return []
    lines = [
        "| reading | " + " | ".join(f"ny = {h}" for h in heights) + " |",
        "| --- |" + " --- |" * len(heights),
    ]
    for reading, widths in table.items():
        cells = [_fmt(*widths[h], digits=1) if h in widths else "—" for h in heights]
        lines.append(f"| {reading} | " + " | ".join(cells) + " |")
    return lines


CLAIMS = (claim_1, claim_2, claim_3, claim_4, claim_5, claim_6, claim_7, claim_8, claim_9)


def all_claims(tables: Tables) -> list[Claim]:
    return [claim(tables) for claim in CLAIMS]


# -- beyond the paper: band shape and width laws -------------------------------------------------
#: Width laws leave out bands narrower than one row: there the erf width measures how the
#: step falls between two rows, not the band.
MIN_LAW_WIDTH_ROWS = 1.0


@dataclass
class PowerLaw:
    parameter: str
    exponent: float
    exponent_err: float
    prefactor: float
    r2: float
    chi2_dof: float
    n_points: int
    xs: np.ndarray
    widths: np.ndarray
    errors: np.ndarray
    sweep: str
    #: (x, w) of the points left out of the fit (narrower than MIN_LAW_WIDTH_ROWS)
    excluded: tuple = (np.zeros(0), np.zeros(0))

    @property
    def max_deviation(self) -> float:
        """Largest |w / fit - 1| over the fitted points."""
        fit = self.prefactor * self.xs**self.exponent
        return float(np.max(np.abs(self.widths / fit - 1.0)))

    def describe(self) -> str:
        """One line: exponent, fit quality and the verdict (good: R^2 >= 0.95 in log-log and
        chi^2/dof <= 3 with the replicates' standard errors)."""
        quality = "fits well" if self.r2 >= 0.95 and self.chi2_dof <= 3 else "fits badly"
        left_out = ", ".join(f"{x:g}" for x in self.excluded[0])
        return (
            f"w ∝ {self.parameter}^({self.exponent:.2f} ± {self.exponent_err:.1g}), "
            f"R² = {self.r2:.3f} (log-log), χ²/dof = {self.chi2_dof:.1f} over {self.n_points} "
            f"points, largest deviation {self.max_deviation:.0%}: {quality}"
            + (f" (left out, w < {MIN_LAW_WIDTH_ROWS:g} row: {left_out})" if left_out else "")
        )


def fit_power_law(x, w, w_err, parameter: str = "x", sweep: str = "") -> PowerLaw:
    """Weighted least squares of log w = log A + b log x (errors: w_err / w), with
    ``np.polyfit(..., w=1/sigma, cov="unscaled")``; the exponent's error is inflated by the
    scatter when chi^2/dof > 1. Raises ValueError with fewer than three usable points."""
    x, w, w_err = (np.asarray(a, dtype=float) for a in (x, w, w_err))
    keep = np.isfinite(x) & np.isfinite(w) & (w > 0) & (x > 0)
    x, w, w_err = x[keep], w[keep], w_err[keep]
    if x.size < 3:
        raise ValueError(f"{parameter}: at least three points with a band are needed")
    lx, lw = np.log(x), np.log(w)
    sig = np.where(np.isfinite(w_err) & (w_err > 0), w_err / w, np.nanmedian(w_err / w))
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, 0.05)
    (slope, intercept), cov = np.polyfit(lx, lw, 1, w=1.0 / sig, cov="unscaled")
    resid = lw - (slope * lx + intercept)
    dof = max(x.size - 2, 1)
    chi2 = float(np.sum((resid / sig) ** 2) / dof)
    ss_tot = float(np.sum((lw - lw.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else math.nan
    err = math.sqrt(cov[0, 0] * max(chi2, 1.0))
    return PowerLaw(
        parameter, float(slope), err, float(math.exp(intercept)), r2, chi2, int(x.size),
        x, w, w_err, sweep,
    )  # fmt: skip


def width_laws(tables: Tables, failures: list[str] | None = None) -> list[PowerLaw]:
    """Band width (the erf width w, in rows: the quantity Fenistein and van Hecke fit) against
    k_f, sigma and the gap height ny, at F1 = F2 (complete model, other parameters at the
    paper's values). Each law comes from the sweep with the most values. Runs count when their
    erf fit is good (R^2 >= BAND_MIN_R2) and resolves the band (w at least half a row): the
    width is what is measured, so the band criterion's width limit does not apply. A law whose
    fit fails is left out and described in ``failures`` (when given), never raised."""
    failures = [] if failures is None else failures
    runs = tables.runs
    runs = runs[reading_mask(runs, "complete") & np.isclose(runs["wall_ratio"], 1.0)]
    good = (runs["status"] == "ok") & runs["fit_converged"].fillna(False).astype(bool)
    good &= (runs["fit_r2"] >= BAND_MIN_R2) & runs["band_resolved"].fillna(False).astype(bool)
    runs = runs[good].assign(width_rows=lambda r: r["band_width"] * (r["ny"] - 1))
    defaults = tables.reference.to_dict()
    laws = []
    for parameter in ("k_f", "sigma", "ny"):
        fixed = [n for n in ("k_f", "sigma", "ny", "nx", "c1", "c2", "F0") if n != parameter]
        rows = runs
        for name in fixed:
            value = (
                defaults[name] if name not in ("c1", "c2") else PRESET_DEFAULTS["complete"][name]
            )
            rows = rows[np.isclose(rows[name].to_numpy(dtype=float), value)]
        if parameter != "ny":
            rows = rows[np.isclose(rows["steps"], defaults["steps"])]
        best = max(rows.groupby("sweep"), key=lambda kv: kv[1][parameter].nunique(), default=None)
        if best is None or best[1][parameter].nunique() < 3:
            continue
        name, rows = best
        stats = rows.groupby(parameter)["width_rows"].agg(["mean", "std", "count"])
        sem = stats["std"] / np.sqrt(stats["count"])
        wide = (stats["mean"] >= MIN_LAW_WIDTH_ROWS).to_numpy()
        try:
            law = fit_power_law(stats.index[wide], stats["mean"][wide], sem[wide], parameter, name)
        except (ValueError, np.linalg.LinAlgError) as exc:  # one failed fit is a finding
            failures.append(f"{parameter} (`{name}`): no fit ({exc})")
            continue
        law.excluded = (stats.index[~wide].to_numpy(), stats["mean"][~wide].to_numpy())
        laws.append(law)
    return laws


def erf_shape(tables: Tables) -> dict[str, float]:
    """How well an erf describes the band (complete model, F1 = F2, paper's values): mean R^2
    and RMS residual over amplitude of the erf fits, and of a tanh fit for comparison."""
    from scipy.optimize import curve_fit

    runs = tables.runs
    mask = at_paper_values(runs, tables.reference) & reading_mask(runs, "complete")
    mask &= (runs["status"] == "ok").to_numpy()
    rows = runs[mask & np.isclose(runs["wall_ratio"], 1.0)]
    if rows.empty:
        return {}
    profiles = tables.profiles.merge(rows[["sweep", "run_id"]], on=["sweep", "run_id"])
    tanh_rms = []
    for _, g in profiles.groupby(["sweep", "run_id"]):
        y, v = g["y"].to_numpy(), mass_velocity(g["flux"].to_numpy(), g["density"].to_numpy())
        amp = 0.5 * abs(v[-1] - v[0])

        def tanh(y, a, b, c, w):
            return a + b * np.tanh((y - c) / w)

        p, _ = curve_fit(tanh, y, v, p0=[0.0, amp, 0.5, 0.1], maxfev=5000)
        tanh_rms.append(np.sqrt(np.mean((tanh(y, *p) - v) ** 2)) / amp)
    rms = rows["fit_rmse"] / rows["erf_amplitude"].abs()
    return {
        "n_runs": len(rows),
        "erf_r2": float(rows["fit_r2"].mean()),
        "erf_rms_over_amplitude": float(rms.mean()),
        "tanh_rms_over_amplitude": float(np.mean(tanh_rms)),
        "width_rows": float((rows["band_width"] * (rows["ny"] - 1)).mean()),
    }


# -- markdown -------------------------------------------------------------------------------------
def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims table: one row per claim and reading."""
    lines = [
        "| # | claim | reading | verdict | evidence | sweep |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for claim in claims:
        for k, v in enumerate(claim.verdicts):
            text = _cell(claim.text) if k == 0 else ""
            number = str(claim.number) if k == 0 else ""
            sweeps = ", ".join(f"`{s}`" for s in v.sweeps)
            verdict = f"**{_cell(v.verdict)}**"
            evidence = _cell(v.evidence)
            lines.append(
                f"| {number} | {text} | {v.reading} | {verdict} | {evidence} | {sweeps} |"
            )
    return "\n".join(lines)


def _cell(text: str) -> str:
    """Text safe inside a markdown table cell (a bare '|' would end the cell)."""
    return text.replace("|", "\\|")


# -- square against cubic lattice -----------------------------------------------------------------
def lattice_comparison(tables: Tables) -> list[dict]:
    """Band centre, width and z drift of each lattice at each F2/F1 of the sweeps that hold
    both lattices (ok runs; other parameters as they are in the sweep), and whether the two
    centres agree (within :data:`SAME_CENTRE_SE` combined standard errors or half a row)."""
    out = []
    runs = tables.runs[tables.runs["status"] == "ok"]
    for sweep, rows in runs.groupby("sweep", sort=True):
        if rows["lattice"].nunique() < 2:
            continue
        for ratio, at_ratio in rows.groupby("wall_ratio", sort=True):
            entry = {"sweep": sweep, "sweep_file": _sweeps(at_ratio), "wall_ratio": ratio}
            for lattice, part in at_ratio.groupby("lattice"):
                entry[lattice] = {
                    name: _mean_sem(part[name])
                    for name in ("band_center", "band_width", "width_10_90", "vz_mean")
                }
                entry[lattice]["shape"] = (
                    f"{int(part['nx'].iloc[0])} x {int(part['ny'].iloc[0])}"
                    + (f" x {int(part['nz'].iloc[0])}" if lattice == "cubic" else "")
                )
            if {"square", "cubic"} <= entry.keys():
                (cs, es, _), (cc, ec, _) = (
                    entry["square"]["band_center"],
                    entry["cubic"]["band_center"],
                )
                combined = math.hypot(es, ec) if math.isfinite(es) and math.isfinite(ec) else 0.0
                entry["centre_difference"] = cc - cs
                entry["centres_agree"] = abs(cc - cs) <= max(
                    SAME_CENTRE_SE * combined, _half_row(at_ratio)
                )
                out.append(entry)
    return out


def lattice_markdown(rows: Sequence[dict]) -> list[str]:
    lines = [
        "| F2/F1 | square: centre | cubic: centre | difference | same? | square: width | "
        "cubic: width | cubic: vz_mean | sweep |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        sq, cu = r["square"], r["cubic"]
        same = "yes" if r["centres_agree"] else "**no**"
        sweeps = ", ".join(f"`{s}`" for s in r["sweep_file"])
        lines.append(
            f"| {r['wall_ratio']:g} | {_fmt(*sq['band_center'])} | {_fmt(*cu['band_center'])} | "
            f"{r['centre_difference']:+.3f} | {same} | {_fmt(*sq['band_width'])} | "
            f"{_fmt(*cu['band_width'])} | {_fmt(*cu['vz_mean'])} | {sweeps} |"
        )
    return lines


def report_markdown(tables: Tables) -> str:
    """Everything ``bandsweep claims`` writes: the claims table, claim 4 against F0, the band
    shape against an erf, and the width laws."""
    parts = ["### Claims", "", claims_markdown(all_claims(tables)), ""]
    f0 = claim_4_static_friction(tables)
    if f0:
        parts += ["### Claim 4 against the static friction F0 (complete, F2 = 0)", ""]
        parts += [f"- {line}" for line in f0] + [""]
    cells = width_cells_markdown(tables)
    if cells:
        parts += [
            "### Band width in cells against the gap height (10-90 width, F1 = F2)",
            "",
            *cells,
            "",
        ]
    shape = erf_shape(tables)
    if shape:
        parts += [
            "### Band shape (complete model, F1 = F2, paper's values)",
            "",
            f"- erf fit: mean R² = {shape['erf_r2']:.4f}, RMS residual / amplitude = "
            f"{shape['erf_rms_over_amplitude']:.4f} over {shape['n_runs']} runs; erf width "
            f"w = {shape['width_rows']:.2f} rows",
            f"- tanh fit of the same profiles: RMS residual / amplitude = "
            f"{shape['tanh_rms_over_amplitude']:.4f}",
            "",
        ]
    lattices = lattice_comparison(tables)
    if lattices:
        shapes = sorted({f"{r[k]['shape']} ({k})" for r in lattices for k in ("square", "cubic")})
        parts += [
            "### Square against cubic lattice (band centre and erf width in units of the gap)",
            "",
            f"Lattices: {', '.join(shapes)}. vz_mean: the mean z velocity of the interior in "
            "units of the wall speed (sideways drift).",
            "",
            *lattice_markdown(lattices),
            "",
        ]
    from bandsweep import search

    found = search.search_markdown(tables)
    if found:
        parts += ["### Do all the claims hold anywhere? (the claims search)", "", *found, ""]
    failed: list[str] = []
    laws = width_laws(tables, failed)
    if laws or failed:
        parts += ["### Width laws (erf width w in rows, complete model, F1 = F2)", ""]
        for law in laws:
            points = ", ".join(f"{x:g}: {w:.2f}" for x, w in zip(law.xs, law.widths, strict=True))
            parts.append(f"- {law.parameter} (`{law.sweep}`): {law.describe()}; points {points}")
        parts += [f"- {line}" for line in failed]
        parts.append("")
    return "\n".join(parts)


BEGIN, END = "<!-- claims:begin (generated by bandsweep claims) -->", "<!-- claims:end -->"


def embed(markdown: str, document: str) -> str:
    """``document`` with the text between :data:`BEGIN` and :data:`END` replaced."""
    start, stop = document.find(BEGIN), document.find(END)
    if start < 0 or stop < start:
        raise ValueError(f"the document has no '{BEGIN}' ... '{END}' markers")
    return document[: start + len(BEGIN)] + "\n" + markdown + "\n" + document[stop:]

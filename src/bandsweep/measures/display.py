"""How the command line prints numbers: a fixed precision per column, and a value that is not
a measurement (a band at a wall, a width on the fit's bound, no fit) shown as what it is.

The band metrics carry flags: ``band_at_wall`` (``"bottom"``, ``"top"`` or ``""``) and
``fit_on_bound`` with NaN centre and width when the erf fit stopped on a bound,
``band_resolved`` False (a band narrower than a row: NaN width), ``fit_converged``. Tables
written before the first two existed report such fits with the value pinned to the bound (a
centre of ``1.09e-29`` or 1, a width of 10): that is read as the same flags.
"""

from __future__ import annotations

import math
import numbers
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bandsweep.measures.bands import WIDTH_BOUNDS
from bandsweep.measures.metric_specs import DEFAULT_DECIMALS, METRICS

#: Decimals of each metric column, as :data:`bandsweep.measures.metric_specs.METRICS` declares them
#: (its standard error is shown to the same decimals); any other column is shown to
#: :data:`DEFAULT_DECIMALS`.
DECIMALS = {spec.name: spec.decimals for spec in METRICS}
WALL_FLAG = "band_at_wall"
#: Metrics of the erf fit: a band at a wall leaves them undefined, a NaN is "no fit".
FIT_METRICS = ("band_center", "band_width", "band_center_err", "band_width_err")
MISSING = "—"  # no value: no ok run, or a metric that is undefined for this run
NO_FIT = "no fit"
NO_BAND = "no band"  # width on the fit's upper bound: a linear profile, no localised band
BELOW_ROW = "below a row"  # the band is a step between two rows: its width is not resolved
_TOL = 1e-9  # a fitted value within this of a bound is the bound


@dataclass(frozen=True)
class FitState:
    """What a run's erf fit says about its band, from its flags (or its pinned values)."""

    wall: str = ""  # "bottom", "top", "a" (a wall, side not given) or ""
    near: str = ""  # "bottom" or "top": a band close to that wall, the erf's centre on it
    no_band: bool = False  # the width on the fit's upper bound: no localised band
    unresolved: bool = False  # narrower than a row
    failed: bool = False  # the fit did not converge


def wall_side(flag) -> str:
    """``"bottom"``, ``"top"``, ``"a"`` (a wall, side not given) or ``""`` from a flag value."""
    if _missing(flag) or flag is False:
        return ""
    if flag is True:
        return "a"
    text = str(flag).strip().lower()
    if text in ("", "none", "no", "false", "0"):
        return ""
    return text if text in ("bottom", "top") else "a"


def inferred_wall(center) -> str:
    """The wall a centre pinned to the fit's bound stands for (y = 0 bottom, 1 top), or ``""``."""
    center = _as_float(center)
    if math.isnan(center):
        return ""
    if abs(center) <= _TOL:
        return "bottom"
    if abs(center - 1.0) <= _TOL:
        return "top"
    return ""


def fit_state(metrics: Mapping) -> FitState:
    """The :class:`FitState` of one run from its metrics (a runs-table row or
    ``Result.metrics``): the flags where the table has them, else the values on a bound."""
    if WALL_FLAG in metrics:
        wall = wall_side(metrics[WALL_FLAG])
    else:
        wall = inferred_wall(metrics.get("band_center"))
    near = wall_side(metrics.get("band_near_wall"))
    if "fit_on_bound" in metrics:
        no_band = _is_true(metrics["fit_on_bound"]) and not wall and not near
    else:
        width = _as_float(metrics.get("band_width"))
        no_band = abs(width - WIDTH_BOUNDS[1]) <= _TOL * WIDTH_BOUNDS[1]
    unresolved = _is_false(metrics.get("band_resolved"))
    failed = _is_false(metrics.get("fit_converged"))
    return FitState(wall, near if near != "a" else "", no_band, unresolved, failed)


def run_states(runs) -> list[FitState]:
    """The :class:`FitState` of each run of a runs table, in order."""
    return [fit_state(row) for row in runs.to_dict("records")]


def reading(metric: str, value, state: FitState | None = None) -> str:
    """``""`` if ``value`` is a measurement of ``metric``, else what it is, in words."""
    state = state or FitState()
    value = _as_float(value)
    if metric not in FIT_METRICS:
        return MISSING if math.isnan(value) else ""
    if state.wall:
        return "at a wall" if state.wall == "a" else f"at {state.wall} wall"
    if state.near:  # its position is the zero crossing
        return f"near {state.near} wall"
    if state.no_band:
        return NO_BAND
    if state.failed:
        return NO_FIT
    width = metric in ("band_width", "band_width_err")
    if width and (state.unresolved or abs(value - WIDTH_BOUNDS[0]) <= _TOL):
        return BELOW_ROW
    return NO_FIT if math.isnan(value) else ""


def decimals(metric: str) -> int:
    return DECIMALS.get(metric, DEFAULT_DECIMALS)


def fixed(value: float, places: int) -> str:
    """``value`` with ``places`` decimals; never scientific notation, no ``-0.000``."""
    text = f"{value:.{places}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def plus_minus(mean: float, sem: float, places: int) -> str:
    """``mean ± sem`` to the same decimals (just ``mean`` when ``sem`` is NaN); an error that
    is not 0 but rounds to it is ``<0.001`` (at 3 decimals), not ``0.000``."""
    if math.isnan(sem):
        return fixed(mean, places)
    if 1e-12 * max(1.0, abs(mean)) < abs(sem) < 0.5 * 10.0**-places:  # not rounding noise
        return f"{fixed(mean, places)} ± <{fixed(10.0**-places, places)}"
    return f"{fixed(mean, places)} ± {fixed(sem, places)}"


def value_text(metric: str, value, err=None, state: FitState | None = None) -> str:
    """One run's metric as printed: ``0.352 ± 0.012``, or ``at bottom wall``, ``no fit``, ..."""
    label = reading(metric, value, state)
    if label:
        return label
    return plus_minus(float(value), _as_float(err), decimals(metric))


def note(labels: Iterable[str]) -> str:
    """The words for a group whose values are not measurements: ``at bottom wall``, or
    ``at bottom wall (2), no fit (1)`` when they differ."""
    counts = Counter(label for label in labels if label)
    if len(counts) == 1:
        return next(iter(counts))
    return ", ".join(f"{label} ({n})" for label, n in counts.most_common())


def parameter_texts(values: Sequence) -> list[str]:
    """A parameter column: ints as ints, floats to the fewest decimals (at most 6) that show
    every value exactly, the same for the whole column; other values as text."""
    if not all(_is_number(v) for v in values):
        return [str(v) for v in values]
    if all(isinstance(v, numbers.Integral) for v in values):
        return [str(int(v)) for v in values]
    values = [float(v) for v in values]
    for places in range(1, 7):
        if all(abs(float(fixed(v, places)) - v) <= 1e-12 * max(1.0, abs(v)) for v in values):
            return [fixed(v, places) for v in values]
    return [f"{v:.6g}" for v in values]


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _missing(value) -> bool:
    if value is None or value is pd.NA:
        return True
    return isinstance(value, float) and math.isnan(value)


def _is_true(value) -> bool:
    return not _missing(value) and bool(value)


def _is_false(value) -> bool:
    """Explicitly False (a missing flag is not False)."""
    return not _missing(value) and not bool(value)


def _as_float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan

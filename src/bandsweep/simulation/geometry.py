"""The geometries a run can have, each one unit the driver is handed (:func:`bandsweep.simulate`).

A :class:`Geometry` says what a run in it needs beyond the planar profiles every run has: its
boundaries (a builder of :mod:`bandsweep.engine.boundaries`, which the engine selects by
``Params.geometry``), the line fields the kernels accumulate for it, the measures taken when
the run ends, and the parts of a sweep's record they fill. The time loop, the :class:`Result`
and the sweep's task read only these, never the geometry's name: a new geometry is a builder
in ``boundaries.py``, a unit here (in :data:`UNITS`) and its name in ``params.GEOMETRIES``
(docs/architecture.md, "Geometries"; the layer this module sits in is described there too).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bandsweep.engine import boundaries
from bandsweep.engine.params import Params
from bandsweep.measures.metrics import merged

if TYPE_CHECKING:
    from bandsweep.simulation.result import Result

#: The line fields the kernels can accumulate, in the order of their slots
#: (``kernels/step.py``, ``field_row``): the realised x flux and the mass of each line along x,
#: from which the velocity field vx(y, z) = <flux> / <psi>.
LINE_FIELDS = ("flux", "density")
#: The parts of a sweep's record a geometry may fill, each the rows of one stored table
#: (``sweep.write.fields_table``, ``zones_table``); None where a run has none.
RECORD_PARTS = ("fields", "zones")


def _nothing_measured(result: Result) -> tuple[dict, dict]:
    return {}, {}


def _no_records(result: Result) -> dict[str, Any]:
    return {}


def _no_symmetry(params: Params) -> float | None:
    return None


def couette_centre(params: Params) -> float | None:
    """0.5 when the Couette cell is symmetric under a half turn about z (x -> -x, y -> -y),
    which swaps its walls: equal wall forces ``F2 = F1 > 0``, and a density penalty that turns
    with the cell. Every term of the model does (the c1 term is odd in the forces, the
    transport rate depends on |F_R|, the limiters on mass alone, and static friction acts at a
    resting wall, of which there is none) except the printed penalty ``s(d+) + s(d-)`` (eq
    7), which keeps its sign when the half turn swaps d+ and d- (docs/model.md, departure 4),
    so with ``c2 > 0`` that reading is not symmetric. The statistics are symmetric, not each
    run: the band's mean position over runs is 0.5 (measured: 0.50000 +- 0.00007 over 32
    seeds at 32 x 32), and a run whose band sits elsewhere for its whole window has not
    sampled its stationary state."""
    symmetric_penalty = params.penalty == "gradient" or not params.c2
    # equal to a millionth: the centre then moves by about as much, far below any run's error
    equal = params.F2 is not None and math.isclose(params.F2, params.F1, rel_tol=1e-6)
    if params.F1 > 0 and equal and symmetric_penalty:
        return 0.5
    return None


@dataclass(frozen=True)
class Geometry:
    """One geometry, as the run driver, the Result and the sweep's task read it.

    Attributes
    ----------
    name
        Its name in messages (a registered unit's is its ``Params.geometry``).
    boundary
        The boundary builder it runs on (:data:`bandsweep.engine.boundaries.BUILDERS`). The
        engine builds a run's boundaries from ``Params.geometry`` (``initial_state`` and
        ``advance`` take the parameters alone); naming the builder here lets ``simulate``
        refuse a unit handed with the parameters of another geometry (:meth:`check`).
    fields
        The line fields the kernels accumulate for it over the averaging window: ``()`` (none)
        or :data:`LINE_FIELDS` (the kernels accumulate both or neither).
    measure
        ``measure(result) -> (metrics, extra)``, once when the run ends: its own metrics (the
        same names whether the run went well or diverged) and what goes into ``result.extra``.
    absent
        ``absent() -> metrics``: its metrics in a run of another geometry (NaN, flags False),
        so that every run has the same metric columns.
    records
        ``records(result) -> {part: rows}``: the parts of :data:`RECORD_PARTS` a sweep stores
        for the run (the others are None).
    symmetric_centre
        ``symmetric_centre(params) -> y or None``: where the cell's symmetry puts the band,
        for these parameters (the convergence check holds the band to it:
        ``blocks.symmetry_z``); None where it has none.
    """

    name: str
    boundary: Callable[[Params], boundaries.BoundaryData]
    fields: tuple[str, ...] = ()
    measure: Callable[[Result], tuple[dict, dict]] = _nothing_measured
    absent: Callable[[], dict] = dict
    records: Callable[[Result], dict[str, Any]] = _no_records
    symmetric_centre: Callable[[Params], float | None] = _no_symmetry

    def __post_init__(self) -> None:
        if self.fields not in ((), LINE_FIELDS):
            raise ValueError(
                f"fields={self.fields!r} must be () or {LINE_FIELDS!r}: the kernels accumulate "
                "both line fields or neither"
            )

    def check(self, params: Params) -> None:
        """ValueError unless a run with ``params`` can have this geometry: the engine builds
        its boundaries from ``params.geometry``, which must name this unit's builder."""
        if boundaries.BUILDERS[params.geometry] is not self.boundary:
            raise ValueError(
                f"geometry {self.name!r} runs on other boundaries than "
                f"params.geometry={params.geometry!r}"
            )

    def field_shape(self, params: Params) -> tuple[int, ...] | None:
        """The shape of one time block's field sums, (fields, ny, nz); None without fields."""
        if not self.fields:
            return None
        return (len(self.fields), params.ny, params.row_cells // params.nx)

    def field_mean(self, sums: np.ndarray, n_steps: int, params: Params) -> np.ndarray:
        """A block's field means from its sums over ``n_steps`` steps and the nx cells of
        each line along x."""
        return sums / (n_steps * params.nx)

    def run_measures(self, result: Result) -> tuple[dict, dict]:
        """Its :attr:`measure` of ``result``, with the :attr:`absent` metrics of every other
        registered unit, in the order of :data:`UNITS` (that of ``metric_specs.METRICS``)."""
        metrics, extra = self.measure(result)
        parts = [metrics if unit is self else unit.absent() for unit in UNITS.values()]
        if not any(unit is self for unit in UNITS.values()):
            parts.append(metrics)
        return merged(*parts), extra

    def record_parts(self, result: Result) -> dict[str, Any]:
        """Every part of :data:`RECORD_PARTS` of ``result``'s sweep record, None where absent."""
        return dict.fromkeys(RECORD_PARTS) | self.records(result)


def line_field_record(result: Result) -> dict[str, np.ndarray | None] | None:
    """The velocity, density and flux fields (ny, nz, ascending height) of a run with line
    fields, as the fields table stores them; None without."""
    if result.flux_field is None:
        return None
    return {
        "velocity": result.velocity_field,
        "density": result.density_field,
        "flux": result.flux_field,
    }


def _split_measure(result: Result) -> tuple[dict, dict]:
    """The split metrics and, for a run that went well, its zone fits (``extra["zones"]``)."""
    from bandsweep.measures import split_bottom  # deferred: pandas, for import bandsweep

    metrics, zones = split_bottom.run_split_metrics(result)
    return metrics, ({} if zones is None else {"zones": zones})


def _split_absent() -> dict:
    from bandsweep.measures import split_bottom  # deferred: pandas, for import bandsweep

    return split_bottom.outside_metrics()


def _split_records(result: Result) -> dict[str, Any]:
    return {"fields": line_field_record(result), "zones": result.extra.get("zones")}


#: Planar Couette flow between two driven walls: the profiles are all it measures.
COUETTE = Geometry("couette", boundaries.couette, symmetric_centre=couette_centre)
#: The linear split-bottom cell (docs/model.md): line fields, zone fits at each height.
SPLIT_BOTTOM = Geometry(
    "split-bottom",
    boundaries.split_bottom,
    fields=LINE_FIELDS,
    measure=_split_measure,
    absent=_split_absent,
    records=_split_records,
)
#: The units by ``Params.geometry``, in the order of their metrics in ``metric_specs.METRICS``.
UNITS: dict[str, Geometry] = {"couette": COUETTE, "split-bottom": SPLIT_BOTTOM}


def geometry_of(params: Params) -> Geometry:
    """The unit of ``params.geometry``."""
    return UNITS[params.geometry]

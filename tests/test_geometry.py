"""Geometries as units (bandsweep.simulation.geometry, bandsweep.engine.boundaries): the driver,
the Result and the sweep's task read a unit, never a geometry's name, so that a third geometry
needs none of them edited. A toy geometry defined here runs end to end; the two real ones give the
boundaries of the rules they replaced."""

import math
from pathlib import Path

import numpy as np
import pytest

import bandsweep
from bandsweep import Params, simulate
from bandsweep.engine import boundaries
from bandsweep.engine import params as params_module
from bandsweep.engine.state import initial_state
from bandsweep.kernels import arch
from bandsweep.measures.split_bottom import SPLIT_METRICS
from bandsweep.simulation import geometry
from bandsweep.simulation.geometry import COUETTE, SPLIT_BOTTOM, UNITS, Geometry, geometry_of
from bandsweep.sweep.task import failed_record, outcome_record
from bandsweep.sweep.write import fields_table, zones_table

SRC = Path(bandsweep.__file__).parent


def small(**kw) -> Params:
    return Params(**{"nx": 4, "ny": 8, "steps": 300, "warmup": 100, "seed": 5, **kw})


def small_split(**kw) -> Params:
    return Params(
        **{"lattice": "cubic", "geometry": "split-bottom", "nx": 4, "nz": 6, "ny": 8,
           "strip_width": 2, "steps": 200, "warmup": 100, "seed": 3, **kw}
    )  # fmt: skip


# -- a third geometry, defined only here --------------------------------------------------------
def _toy_measure(result):
    """The mass of the whole window's lines, and a word in ``extra``."""
    mass = math.nan if not result.ok else float(np.sum(result.density_field))
    return {"toy_line_mass": mass}, {"toy": "measured"}


def _toy_records(result):
    return {"fields": geometry.line_field_record(result)}


#: The Couette cell with every row recorded as a line field (one line per row on the square
#: lattice) and a measure of its own.
TOY = Geometry(
    "toy", boundaries.couette, fields=geometry.LINE_FIELDS, measure=_toy_measure,
    records=_toy_records,
)  # fmt: skip


def test_a_geometry_defined_outside_the_package_runs_end_to_end():
    params = small()
    result = simulate(params, geometry=TOY)
    assert result.ok and result.geometry is TOY
    # on the square lattice a line along x is a row: the line fields are the profiles
    assert result.density_field.shape == (params.ny, 1)
    np.testing.assert_allclose(result.density_field[:, 0], result.density_profile, rtol=1e-12)
    np.testing.assert_allclose(result.flux_field[:, 0], result.flux_profile, rtol=1e-12)
    assert result.block_flux_field.shape == (len(result.block_rate), params.ny, 1)
    # its measure lands in the metrics, after every registered unit's, and in extra
    assert list(result.metrics)[-1] == "toy_line_mass"
    assert result.metrics["toy_line_mass"] == pytest.approx(float(np.sum(result.density_field)))
    assert all(
        math.isnan(result.metrics[name]) for name in SPLIT_METRICS if name != "reaches_surface"
    )
    assert result.extra["toy"] == "measured"
    # the profiles are those of the Couette cell itself, bit for bit
    plain = simulate(params)
    np.testing.assert_array_equal(result.rate_profile, plain.rate_profile)
    np.testing.assert_array_equal(result.block_density, plain.block_density)
    # the sweep task's record carries its fields, and the fields table takes them
    record = outcome_record("toy-run", result, 0.0)
    assert record["metrics"]["toy_line_mass"] == result.metrics["toy_line_mass"]
    assert record["fields"]["density"] is result.density_field
    np.testing.assert_array_equal(record["fields"]["velocity"], result.velocity_field)
    assert record["zones"] is None
    assert fields_table([record]).num_rows == params.ny
    assert zones_table([record]).num_rows == 0


def test_a_diverged_run_of_a_geometry_keeps_its_field_shapes_and_metric_names():
    # c1 drives the undamped period-2 mode of the printed equations (test_simulate.py)
    params = Params(model="complete-literal", nx=8, ny=8, steps=3000, warmup=100, c1=0.3)
    result = simulate(params, geometry=TOY)
    assert result.status == "diverged"
    assert np.isnan(result.density_field).all() and result.density_field.shape == (8, 1)
    assert math.isnan(result.metrics["toy_line_mass"])


def test_a_geometry_must_run_on_the_boundaries_of_its_params():
    with pytest.raises(ValueError, match="other boundaries"):
        simulate(small(), geometry=SPLIT_BOTTOM)
    with pytest.raises(ValueError, match="both line fields or neither"):
        Geometry("half", boundaries.couette, fields=("flux",))


# -- the registry -------------------------------------------------------------------------------
def test_every_geometry_has_one_unit_and_one_boundary_builder():
    assert tuple(UNITS) == params_module.GEOMETRIES == tuple(boundaries.BUILDERS)
    for name, unit in UNITS.items():
        assert unit.name == name
        assert unit.boundary is boundaries.BUILDERS[name]
    assert geometry_of(small()) is COUETTE
    assert geometry_of(small_split()) is SPLIT_BOTTOM


def test_the_driver_result_and_task_name_no_geometry():
    for path in ("simulation/run.py", "simulation/result.py", "sweep/task.py"):
        text = (SRC / path).read_text().lower()
        for word in ("split", "strip", "couette"):
            assert word not in text, f"{path} names {word!r}"


# -- the existing units: today's results --------------------------------------------------------
def _former_boundary(params):
    """``coefficients.boundary`` as it was before the geometries became units."""
    ny = params.ny
    resting = np.zeros((2, ny, params.row_cells), dtype=np.uint8)
    closed = np.zeros((2, ny), dtype=np.uint8)
    free = np.zeros((2, ny), dtype=np.uint8)
    closed[arch.CLOSED_ABOVE, 1] = 1
    closed[arch.CLOSED_BELOW, ny - 2] = 1
    bottom = np.full((params.row_cells // params.nx, params.nx), -params.F2)
    if params.split_bottom:
        bottom[params.strip.start : params.strip.stop] = params.F1
        free[arch.FREE_ABOVE, 1] = 1
        resting[arch.RESTING_BELOW, ny - 2] = bottom.ravel() == 0
    else:
        resting[arch.RESTING_ABOVE, 1] = params.F1 == 0
        resting[arch.RESTING_BELOW, ny - 2] = params.F2 == 0
    return bottom, (resting, closed, free)


@pytest.mark.parametrize(
    "params",
    [small(), small(F1=0.0), small(F2=0.0), small(lattice="cubic", nz=3, F2=0.0),
     small_split(), small_split(F1=0.0, F2=1.0), small_split(F2=0.5)],
    ids=["couette", "top-rests", "bottom-rests", "cubic", "split", "strip-rests", "both-move"],
)  # fmt: skip
def test_the_boundaries_and_the_initial_state_are_the_former_rules(params):
    data = boundaries.boundary_data(params)
    bottom, rows = _former_boundary(params)
    np.testing.assert_array_equal(data.bottom, bottom)
    for new, old in zip(data.rows, rows, strict=True):
        assert new.dtype == old.dtype
        np.testing.assert_array_equal(new, old)
    state = initial_state(params)
    cells = state.psi.shape[1:]
    np.testing.assert_array_equal(state.force[arch.XP, -1], bottom.reshape(cells))
    if params.split_bottom:
        assert data.top is None
        assert not state.psi[0].any() and not state.force[:, 0].any()
    else:
        np.testing.assert_array_equal(state.force[arch.XP : arch.XM + 1, 0], params.F1)
        np.testing.assert_array_equal(state.rate[0, 0], state.rate[0, 0].flat[0])


def test_a_couette_run_has_the_split_metrics_undefined_and_no_record_parts():
    result = simulate(small())
    assert result.geometry is COUETTE
    assert result.window_fields == {} and result.density_field is None
    assert result.velocity_field is None and result.block_flux_field is None
    assert geometry.line_field_record(result) is None
    for name in SPLIT_METRICS:
        value = result.metrics[name]
        assert value is False if name == "reaches_surface" else math.isnan(value)
    record = outcome_record("run", result, 0.0)
    assert record["fields"] is None and record["zones"] is None
    assert list(record)[-2:] == list(failed_record("run", "x"))[-2:] == ["fields", "zones"]


def test_the_split_unit_is_the_default_of_its_params_and_fills_both_parts():
    params = small_split()
    a, b = simulate(params), simulate(params, geometry=SPLIT_BOTTOM)
    for name in ("velocity_field", "density_field", "flux_field", "block_density_field",
                 "block_flux_field"):  # fmt: skip
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert repr(a.metrics) == repr(b.metrics)
    record = outcome_record("run", a, 0.0)
    assert record["zones"] is a.extra["zones"]
    assert set(record["fields"]) == {"velocity", "density", "flux"}
    np.testing.assert_array_equal(record["fields"]["flux"], a.flux_field)

"""The claims search's design and its sweep files (bandsweep.paper.search)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bandsweep.paper import search
from bandsweep.sweep.parse import load_sweep

SWEEPS = Path(__file__).parents[1] / "sweeps"


def test_the_sweep_files_are_the_ones_the_design_writes():
    for name, text in search.sweep_texts().items():
        assert (SWEEPS / name).read_text() == text, f"sweeps/{name}: run search.write_sweeps()"


def test_the_design_fills_its_box_in_every_axis():
    points = search.design()
    assert len(points) == search.DEFAULT_POINTS
    for name, (low, high, log) in search.AXES.items():
        values = sorted(p[name] for p in points)
        assert low <= values[0] and values[-1] <= high * (1 + 1e-4), name
        # a Sobol design puts a point in each of 8 equal slices of every axis, on its scale
        unit = [
            math.log(v / low) / math.log(high / low) if log else (v - low) / (high - low)
            for v in values
        ]
        slices = {min(int(8 * u), 7) for u in unit}
        assert slices == set(range(8)), name


def test_the_simple_reference_runs_at_every_point_of_the_shared_axes():
    main = load_sweep(SWEEPS / "search-claims.toml")
    simple = load_sweep(SWEEPS / "search-claims-simple.toml")
    assert set(search.SIMPLE_AXES) <= set(search.AXES)
    assert set(search.SIMPLE_AXES) <= set(simple.swept_keys)
    assert set(search.AXES) <= set(main.swept_keys)


def test_the_design_needs_a_power_of_two():
    with pytest.raises(ValueError, match="n_points=48"):
        search.design(48)

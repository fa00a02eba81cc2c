"""What the tables print: fixed decimals per column, and non-measurements in words."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bandsweep.cli.commands import _describe_result
from bandsweep.measures import display as _display
from bandsweep.sweep import summarize
from bandsweep.sweep.definition import swept_parameters


def runs(centers, widths, walls=None, status=None, **columns) -> pd.DataFrame:
    """A runs table of one swept parameter F2_over_F1 with three replicates per point."""
    n = len(centers)
    frame = pd.DataFrame(
        {
            "F2_over_F1": [round(0.25 * (k // 3), 2) for k in range(n)],
            "F2": [round(0.25 * (k // 3), 2) for k in range(n)],
            "F1": 1.0,
            "replicate": [k % 3 for k in range(n)],
            "status": status or ["ok"] * n,
            "band_center": centers,
            "band_width": widths,
            **columns,
        }
    )
    if walls is not None:
        frame["band_at_wall"] = walls
    return frame


def table_text(frame) -> str:
    by = swept_parameters(frame)
    return summarize.format_table(summarize.summary_table(frame, by), by)


def lines(text: str) -> list[str]:
    return text.splitlines()


def test_the_issue_table_a_centre_pinned_to_the_bound_is_at_the_wall():
    # what bandsweep summarize printed: 1.091e-29 ± 8.1e-30 as the band centre for F2 = 0
    frame = runs(
        [1.2e-29, 0.0, 2.1e-29, 0.351, 0.362, 0.357],
        [0.08, 0.05, 0.07, 0.2111, 0.2234, 0.2049],
    )
    text = table_text(frame)
    assert "e-" not in text and "e+" not in text
    first, second = lines(text)[1:3]
    assert "at bottom wall" in first and first.count("at bottom wall") == 2  # centre and width
    assert "0.357 ± 0.003" in second and "0.213 ± 0.005" in second
    assert first.split()[0] == "0.00" and second.split()[0] == "0.25"  # one format per column


def test_the_flag_column_decides_and_nan_is_not_a_number():
    frame = runs(
        [math.nan] * 3 + [0.4, math.nan, 0.5] + [math.nan] * 3,
        [math.nan] * 3 + [0.2, math.nan, 0.3] + [math.nan] * 3,
        walls=["top"] * 3 + ["", "bottom", None] + [""] * 3,
    )
    table = summarize.summary_table(frame)
    assert table["band_center_note"].tolist() == ["at top wall", "at bottom wall", "no fit"]
    assert table["band_center_n"].tolist() == [0, 2, 0]
    assert table["band_center_mean"][1] == pytest.approx(0.45)
    first, second, third = lines(table_text(frame))[1:4]
    assert "at top wall" in first
    assert "0.450 ± 0.050 [2/3]" in second and "no fit" in third
    assert "nan" not in table_text(frame).lower()
    assert "[k/n]" in lines(table_text(frame))[-1]


def test_with_the_flag_a_centre_of_zero_is_a_measurement():
    frame = runs([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], walls=["", "", ""])
    assert "0.000 ± 0.000" in table_text(frame)


def test_old_tables_values_on_the_fit_bounds_and_mixed_reasons():
    upper, lower = _display.WIDTH_BOUNDS[1], _display.WIDTH_BOUNDS[0]
    frame = runs([0.5, 0.5, 0.5, 0.5, 0.5, 0.0], [upper] * 3 + [upper, lower, 0.2])
    first, second = lines(table_text(frame))[1:3]
    # a width on its upper bound is a linear profile: neither centre nor width is measured
    assert first.split()[-4:] == ["no", "band", "no", "band"]
    # 0.5 with a width on the lower bound: a centre, and a width below a row; 0.0: at the wall
    assert "0.500 [1/3]" in second
    table = summarize.summary_table(frame)
    assert table["band_width_n"][1] == 0
    assert set(table["band_width_note"][1].split(", ")) == {
        "no band (1)", "below a row (1)", "at bottom wall (1)"
    }  # fmt: skip


def test_the_flags_of_the_current_metrics():
    nan = math.nan
    frame = runs(
        [nan, nan, nan, 0.41, 0.42, nan, 0.3, 0.31, 0.32],
        [nan, nan, nan, nan, nan, nan, 0.1, 0.11, 0.12],
        walls=[""] * 9,
        fit_on_bound=[True] * 3 + [False] * 6,
        band_resolved=[True] * 3 + [False] * 3 + [True] * 3,
        fit_converged=[True] * 5 + [False] + [True] * 3,
    )
    table = summarize.summary_table(frame)
    assert table["band_center_note"].tolist() == ["no band", "no fit", ""]
    assert table["band_width_note"].tolist() == [
        "no band", "below a row (2), no fit (1)", ""
    ]  # fmt: skip
    first, second, third = lines(table_text(frame))[1:4]
    assert first.count("no band") == 2
    assert "0.415 ± 0.005 [2/3]" in second and "below a row (2), no fit (1)" in second
    assert "0.310 ± 0.006" in third and "0.110 ± 0.006" in third


def test_fixed_decimals_per_column():
    frame = runs(
        [0.41234, 0.40001, 0.4, 0.6, 0.61, 0.6000001],
        [0.2] * 6,
        density_spread=[0.012345, 0.0121, 0.0125, 0.1, 0.1, 0.1],
        zero_crossing=[0.4] * 6,
    )
    first, second = lines(table_text(frame))[1:3]
    assert "0.404 ± 0.004" in first and "0.0123 ± 0.0001" in first
    assert "0.603 ± 0.003" in second and "0.1000 ± 0.0000" in second  # exactly 0
    assert "0.400 ± 0.000" in first  # zero_crossing: the same in every run
    assert _display.plus_minus(0.183, 0.0004, 3) == "0.183 ± <0.001"  # not 0, rounds to it


def test_plots_mark_a_band_at_a_wall(tmp_path, monkeypatch):
    frame = runs([1e-29, 0.0, 1e-30, 0.35, 0.36, 0.37, 1.0, 1.0, 1.0], [0.1] * 9)
    monkeypatch.setattr(summarize, "load", lambda path, failed=False: frame)
    _, table, plots = summarize.summarize(tmp_path, tmp_path / "plots")
    assert table["band_center_note"].tolist() == ["at bottom wall", "", "at top wall"]
    assert [p.name for p in plots] == ["band_vs_F2_over_F1.png"]


def test_no_ok_run_and_failed_runs():
    frame = runs([math.nan] * 3 + [0.4, 0.5, 0.6], [math.nan] * 3 + [0.2] * 3,
                 status=["failed"] * 3 + ["ok", "diverged", "ok"])  # fmt: skip
    first, second = lines(table_text(frame))[1:3]
    assert "0/3" in first and first.split()[-1] == "—"
    assert "2/3" in second and "0.500 ± 0.100" in second  # the diverged run is not averaged


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ([0.0, 0.1, 0.25], ["0.00", "0.10", "0.25"]),
        ([1.0, 2.0], ["1.0", "2.0"]),
        ([np.int64(32), np.int64(64)], ["32", "64"]),
        ([0.003, 0.01], ["0.003", "0.010"]),
        (["square", "cubic"], ["square", "cubic"]),
        ([1e-9, 1.0], ["1e-09", "1"]),
    ],
)
def test_parameter_columns(values, expected):
    assert _display.parameter_texts(values) == expected


def test_fixed_never_prints_minus_zero_or_exponents():
    assert _display.fixed(-1e-30, 3) == "0.000"
    assert _display.fixed(1.091e-29, 3) == "0.000"
    assert _display.plus_minus(0.35, math.nan, 3) == "0.350"


@pytest.mark.parametrize(
    ("flag", "side"),
    [("bottom", "bottom"), ("TOP", "top"), ("", ""), (None, ""), (math.nan, ""), (True, "a"),
     (False, ""), (pd.NA, "")],
)  # fmt: skip
def test_wall_flags(flag, side):
    assert _display.wall_side(flag) == side


class FakeResult:
    def __init__(self, metrics):
        from bandsweep import Params

        self.params = Params(nx=8, ny=8, steps=20, warmup=10)
        self.metrics = metrics
        self.status, self.message, self.runtime, self.steps_done = "ok", "", 0.5, 20


def test_simulate_prints_the_same_way():
    pinned = {"band_center": 1.091e-29, "band_center_err": 8.1e-30, "band_width": 0.05,
              "band_width_err": 0.01, "density_spread": 0.0123456}  # fmt: skip
    text = _describe_result(FakeResult(pinned))
    assert "band centre     at bottom wall" in text and "band width      at bottom wall" in text
    assert "density spread  0.0123" in text and "e-" not in text
    flagged = {**pinned, "band_center": math.nan, "band_at_wall": "top"}
    assert "at top wall" in _describe_result(FakeResult(flagged))
    measured = {**pinned, "band_center": 0.35212, "band_center_err": 0.0123}
    assert "band centre     0.352 ± 0.012" in _describe_result(FakeResult(measured))
    no_fit = {**measured, "band_center": math.nan, "band_width": math.nan}
    assert "band centre     no fit" in _describe_result(FakeResult(no_fit))
    flags = {**measured, "band_at_wall": "", "fit_on_bound": False, "band_resolved": False,
             "band_width": math.nan}  # fmt: skip
    text = _describe_result(FakeResult(flags))
    assert "band centre     0.352 ± 0.012" in text and "band width      below a row" in text
    linear = {**flags, "fit_on_bound": True, "band_center": math.nan}
    assert "band centre     no band" in _describe_result(FakeResult(linear))


def test_a_band_near_a_wall_is_named_not_called_no_band():
    from bandsweep.measures import display as _display

    metrics = {
        "band_center": float("nan"), "band_width": float("nan"), "fit_on_bound": True,
        "band_at_wall": "", "band_near_wall": "bottom", "fit_converged": True,
        "band_resolved": True,
    }  # fmt: skip
    state = _display.fit_state(metrics)
    assert _display.reading("band_center", float("nan"), state) == "near bottom wall"
    metrics["band_near_wall"] = ""  # a linear profile: no band at all
    assert _display.reading("band_center", float("nan"), _display.fit_state(metrics)) == "no band"

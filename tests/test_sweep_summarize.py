"""Summaries over replicates and band plots (synthetic runs tables, no model)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bandsweep.engine.params import Params
from bandsweep.sweep import summarize
from bandsweep.sweep.definition import swept_parameters


def runs_table(**swept) -> pd.DataFrame:
    """Three replicates per point of the given parameter lists (zipped), band centre known
    (inside the gap: a centre of 0 or 1 is the fit's bound, a band at a wall)."""
    rows = []
    n_points = len(next(iter(swept.values())))
    for k in range(n_points):
        for replicate, noise in enumerate((-0.01, 0.0, 0.01)):
            values = {name: swept[name][k] for name in swept if "_over_" not in name}
            params = Params(nx=8, ny=8, steps=20, warmup=10).replace(**values).to_dict()
            ratios = {name: swept[name][k] for name in swept if "_over_" in name}
            rows.append({**params, **ratios, "replicate": replicate, "status": "ok",
                         "band_center": 0.3 + 0.1 * k + noise, "band_width": 0.2})  # fmt: skip
    return pd.DataFrame(rows)


def test_summary_is_mean_and_standard_error_per_point():
    runs = runs_table(sigma=[0.01, 0.02])
    table = summarize.summary_table(runs)
    assert list(table["sigma"]) == [0.01, 0.02]
    assert table["band_center_mean"].tolist() == pytest.approx([0.3, 0.4])
    assert table["band_center_sem"].tolist() == pytest.approx([0.01 / math.sqrt(3)] * 2)
    assert table[["n_runs", "n_ok", "n_failed"]].values.tolist() == [[3, 3, 0], [3, 3, 0]]


def test_failed_and_diverged_runs_are_counted_not_averaged():
    runs = runs_table(sigma=[0.01])
    runs.loc[0, ["status", "band_center"]] = ["failed", np.nan]
    runs.loc[1, ["status", "band_center"]] = ["diverged", 99.0]
    (row,) = summarize.summary_table(runs).to_dict("records")
    assert (row["n_ok"], row["n_diverged"], row["n_failed"]) == (1, 1, 1)
    assert row["band_center_mean"] == pytest.approx(0.31) and math.isnan(row["band_center_sem"])


def test_swept_parameters_prefer_the_ratio_and_skip_tied_plots():
    runs = runs_table(F2=[0.0, 0.5], F2_over_F1=[0.0, 0.5])
    assert swept_parameters(runs) == ["F2_over_F1"]
    tied = runs_table(sigma=[0.01, 0.02], sigma_psi=[0.001, 0.002])
    by = swept_parameters(tied)
    assert by == ["sigma", "sigma_psi"]
    assert summarize.independent_parameters(summarize.summary_table(tied), by) == ["sigma"]


def test_summarize_prints_a_table_and_writes_plots(tmp_path, monkeypatch):
    runs = runs_table(F1=[1.0, 1.0, 2.0, 2.0], F2=[0.5, 1.0, 1.0, 2.0])
    monkeypatch.setattr(summarize, "load", lambda path, **options: runs)
    text, table, plots = summarize.summarize(tmp_path, tmp_path / "plots")
    assert "band_center" in text and "±" in text and "3/3" in text
    assert len(table) == 4
    assert [p.name for p in plots] == ["band_vs_F1.png", "band_vs_F2.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in plots)


def test_single_point_sweep_has_a_row_and_no_plots(tmp_path, monkeypatch):
    runs = runs_table(sigma=[0.01])
    monkeypatch.setattr(summarize, "load", lambda path, **options: runs)
    text, table, plots = summarize.summarize(tmp_path)
    assert len(table) == 1 and plots == [] and "band_center" in text


def test_scatter_is_shown_beside_the_stated_errors_and_disagreements_are_flagged():
    # replicates scatter by sd 0.01 in band_center (-0.01, 0, 0.01); point 0 states 0.01
    # (agrees), point 1 states 0.002 (the scatter is 5x the stated error: flagged)
    runs = runs_table(sigma=[0.01, 0.02])
    runs["band_center_err"] = [0.01] * 3 + [0.002] * 3
    table = summarize.summary_table(runs)
    assert table["band_center_scatter"].tolist() == pytest.approx([0.01, 0.01])
    assert table["band_center_stated"].tolist() == pytest.approx([0.01, 0.002])
    text = summarize.format_table(table, ["sigma"])
    section = text.split("replicates' scatter")[1]
    lines = section.splitlines()
    (agree,) = [line for line in lines if line.strip().startswith("0.01 ")]
    (differ,) = [line for line in lines if line.strip().startswith("0.02 ")]
    assert "0.0100 | 0.0100" in agree and "!" not in agree
    assert "0.0100 | 0.0020 !" in differ
    assert "at 1 of 2 places" in section  # band_center at two points; band_width has no _err


def test_the_scatter_of_a_withheld_error_is_shown_alone():
    # the runs withhold the widths' errors (NaN): the replicates' scatter is then the only
    # error bar, shown beside no stated one and never flagged
    runs = runs_table(sigma=[0.01, 0.02])
    runs["band_center_err"] = 0.01
    runs["band_width"] = [0.20, 0.21, 0.22] * 2
    runs["band_width_err"] = np.nan
    table = summarize.summary_table(runs)
    assert table["band_width_scatter"].tolist() == pytest.approx([0.01, 0.01])
    assert table["band_width_stated"].isna().all()
    section = summarize.format_table(table, ["sigma"]).split("replicates' scatter")[1]
    rows = [line for line in section.splitlines() if line.strip().startswith("0.0")]
    assert len(rows) == 2 and all("0.0100 | —" in row for row in rows)
    assert "!" not in section


def test_no_scatter_section_without_stated_errors():
    runs = runs_table(sigma=[0.01, 0.02])  # a table written before the errors existed
    table = summarize.summary_table(runs)
    assert "band_center_scatter" not in table
    assert "replicates' scatter" not in summarize.format_table(table, ["sigma"])


def test_a_disagreement_that_three_replicates_allow_by_chance_is_not_flagged():
    # sd of 3 replicates over their true sigma lies in [0.16, 1.92] 95 percent of the time: a
    # scatter a fifth of the stated error is chance (not flagged), five times it is not
    runs = runs_table(sigma=[0.01, 0.02])
    runs["band_center_err"] = [0.05] * 3 + [0.002] * 3
    text = summarize.format_table(summarize.summary_table(runs), ["sigma"])
    section = text.split("replicates' scatter")[1]
    (small,) = [line for line in section.splitlines() if line.strip().startswith("0.01 ")]
    assert "0.0100 | 0.0500" in small and "!" not in small
    assert "at 1 of 2 places" in section

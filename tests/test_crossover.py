"""The width crossover's tables and figure (bandsweep.paper.crossover), from a tiny sweep that
crosses the gap at a fixed c1 and at a fixed ny c1 / F1: every number is the tables'."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PIL import Image

from bandsweep.engine.params import Params
from bandsweep.paper import crossover, figures, report
from bandsweep.paper.tables import load_tables, shown_sweep_file
from bandsweep.sweep import spec
from bandsweep.sweep.runner import run_sweep

#: 700 steps after a 100-step warm-up: one flow sample (at step 600) for the limiter shares.
REFERENCE = Params(nx=6, ny=8, steps=700, warmup=100)
CROSSING = """
seed = 11
replicates = 2
[base]
nx = 6
steps = 700
warmup = 100
F1 = 1.0
[grid]
F2_over_F1 = [1.0, 0.0]
[[zip]]
ny = [8, 10, 12, 12]
c1 = [0.03, 0.03, 0.03, 0.02]
"""
#: A sweep of two gaps only: not a crossover.
TWO_GAPS = """
seed = 12
[base]
nx = 6
steps = 700
warmup = 100
F1 = 1.0
F2 = 1.0
[grid]
ny = [8, 10]
"""


def _run(root, name, text):
    path = root / f"{name}.toml"
    path.write_text(text)
    out = root / name
    run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    return out


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    root = tmp_path_factory.mktemp("crossover")
    dirs = [_run(root, "crossing", CROSSING), _run(root, "two-gaps", TWO_GAPS)]
    return load_tables(dirs, reference=REFERENCE)


def _row(lines, *cells):
    """The table line whose leading cells are ``cells``."""
    head = "| " + " | ".join(cells) + " |"
    found = [line for line in lines if line.startswith(head)]
    assert len(found) == 1, (head, lines)
    return [c.strip() for c in found[0].strip("|").split("|")]


def test_only_sweeps_that_cross_three_gaps_enter(tables):
    rows = crossover.crossover_runs(tables)
    assert set(rows["sweep"]) == {"crossing"}
    assert len(rows) == 2 * 2 * 4  # replicates x wall cases x gaps
    np.testing.assert_allclose(rows["scale"], rows["ny"] * rows["c1"] / rows["F1"])


def test_the_width_table_holds_the_runs_means(tables):
    rows = crossover.crossover_runs(tables)
    lines = crossover.width_markdown(rows, tables)
    assert len(lines) == 2 + 4  # header, rule, one line per gap and c1
    g = rows[(rows["ny"] == 10) & np.isclose(rows["F2"], 1.0)]
    cells = _row(lines, "`crossing`", "10", "0.03")
    assert cells[3] == "0.30" and cells[4] == "2"
    assert cells[6].startswith(f"{g['width_10_90'].mean():.3f}")
    assert cells[7].startswith(f"{g['width_10_90_rate'].mean():.3f}")
    assert cells[12].startswith(f"{g['force_line_residual'].mean():.3f}")
    # the flux's moment width from the profiles is the runs' own width_moment, and the
    # rate's is taken the same way from the same table
    assert cells[10].startswith(f"{g['width_moment'].mean():.3f}")
    moments = crossover.rate_moment_widths(tables, g)
    prof = tables.profiles.merge(g[["sweep", "run_id"]], on=["sweep", "run_id"])
    flux = prof.assign(rate=prof["flux"] / prof["density"])  # the flux's profile of record
    again = crossover.rate_moment_widths(dataclasses.replace(tables, profiles=flux), g)
    np.testing.assert_allclose(again.to_numpy(), g["width_moment"].to_numpy(), rtol=1e-12)
    assert cells[11].startswith(f"{moments.mean():.3f}")
    assert cells[14] == "700"  # every run its fixed length


def test_the_wall_decay_is_given_in_rows_gaps_and_model_lengths(tables):
    rows = crossover.crossover_runs(tables)
    lines = crossover.wall_markdown(rows, tables)
    g = rows[(rows["ny"] == 12) & np.isclose(rows["c1"], 0.02) & np.isclose(rows["F2"], 0.0)]
    decay = g["wall_decay_length"].to_numpy(float)
    assert np.isfinite(decay).all()
    lengths = crossover.rate_decay_lengths(tables, g)
    assert np.isfinite(lengths).all()
    cells = _row(lines, "`crossing`", "12", "0.02")
    assert cells[5].startswith(f"{decay.mean():.1f}")
    assert cells[8].startswith(f"{lengths.mean():.1f}")
    # the flux's, computed the same way from the stored profiles, is the runs' metric
    prof = tables.profiles.merge(g[["sweep", "run_id"]], on=["sweep", "run_id"])
    flux = prof.assign(rate=prof["flux"] / prof["density"])
    walls = g.assign(band_at_wall_rate=g["band_at_wall"])
    again = crossover.rate_decay_lengths(dataclasses.replace(tables, profiles=flux), walls)
    np.testing.assert_allclose(again.to_numpy(), decay, rtol=1e-12)
    assert cells[6].startswith(f"{(decay / 11).mean():.3f}")
    assert cells[7].startswith(f"{(decay * 0.02).mean():.3f}")


def test_the_limiter_shares_are_the_profiles(tables):
    rows = crossover.crossover_runs(tables)
    lines = crossover.limiter_markdown(tables, rows)
    assert len(lines) == 2 + 4
    prof = crossover.limiter_rows(tables, rows)
    p = prof[(prof["ny"] == 8) & np.isclose(prof["c1"], 0.03)]
    assert p["run_id"].nunique() == 2 and p["out_limited"].notna().all()
    cells = _row(lines, "`crossing`", "8", "0.03")
    interior = cells[5].split(", ")[0]
    assert interior == f"{p['out_limited'].mean():.3f}"
    assert cells[6].split(", ")[0] == f"{p['in_limited'].mean():.3f}"


def test_report_and_figures_carry_the_crossover(tables, tmp_path):
    text = report.report_markdown(tables)
    assert "### The width crossover" in text and "Where the mass limits bind" in text
    paths = figures.draw_all(tables, tmp_path)
    drawn = tmp_path / "width-limiters.png"
    assert drawn in paths
    with Image.open(drawn) as image:
        assert image.size[0] > 500


def test_tables_without_the_shares_have_no_limiter_table(tables, tmp_path):
    """Parts written before the shares read them as nulls; a frame may lack the columns."""
    rows = crossover.crossover_runs(tables)
    nulls = tables.profiles.assign(out_limited=np.nan, in_limited=np.nan)
    lacking = tables.profiles.drop(columns=["out_limited", "in_limited"])
    for profiles in (nulls, lacking):
        old = dataclasses.replace(tables, profiles=profiles)
        assert crossover.limiter_markdown(old, rows) == []
        assert crossover.limiter_figure(old, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_an_absolute_sweep_file_is_shown_without_the_machines_directories():
    assert shown_sweep_file("sweeps/width-crossover.toml") == "sweeps/width-crossover.toml"
    assert shown_sweep_file("/work/main/sweeps/width-crossover.toml") == (
        "sweeps/width-crossover.toml"
    )
    assert shown_sweep_file("/home/me/study/mine.toml") == "mine.toml"
    assert shown_sweep_file("") == ""

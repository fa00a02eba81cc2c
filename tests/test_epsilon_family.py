"""The small-epsilon family's table (bandsweep.paper.epsilon_family), from a tiny sweep over
c2 x K at a small epsilon: every number is the tables'."""

from __future__ import annotations

import numpy as np
import pytest

from bandsweep.measures.bands import has_band
from bandsweep.paper import epsilon_family, report
from bandsweep.paper.tables import load_tables
from bandsweep.sweep import spec
from bandsweep.sweep.runner import run_sweep

#: The lattice and drive every sweep here shares: a small epsilon, one flow sample (step 600).
BASE = """
[base]
nx = 6
ny = 8
steps = 700
warmup = 100
F1 = 1.0
F2 = 0.0
epsilon = 0.001
"""
FAMILY = "seed = 21\nreplicates = 2\n" + BASE + "[grid]\nc2 = [0.03, 0.1]\nK = [0.03, 0.1]\n"
#: One K only: not a family over c2 x K.
ONE_K = "seed = 22\n" + BASE + "[grid]\nc2 = [0.03, 0.1]\n"
#: Points scattered over c2 and K (as a search design): not a grid.
SCATTERED = "seed = 23\n" + BASE + "[[zip]]\nc2 = [0.03, 0.1, 0.05]\nK = [0.03, 0.1, 0.05]\n"


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    root = tmp_path_factory.mktemp("family")
    dirs = []
    for name, text in (("family", FAMILY), ("one-k", ONE_K), ("scattered", SCATTERED)):
        path = root / f"{name}.toml"
        path.write_text(text)
        run_sweep(spec.load_sweep(path), root / name, jobs=1, quiet=True)
        dirs.append(root / name)
    return load_tables(dirs)


def test_one_line_per_point_of_a_sweep_that_crosses_c2_and_k(tables):
    rows = epsilon_family.family_runs(tables)
    assert set(rows["sweep"]) == {"family"} and len(rows) == 8
    lines = epsilon_family.family_markdown(tables)
    assert len(lines) == 2 + 4


def test_the_numbers_are_the_runs(tables):
    rows = epsilon_family.family_runs(tables)
    lines = epsilon_family.family_markdown(tables)
    g = rows[np.isclose(rows["c2"], 0.1) & np.isclose(rows["K"], 0.03)]
    line = [x for x in lines if x.startswith("| `family` | 0.001 | 0 | 0.1 | 0.03 |")]
    assert len(line) == 1
    cells = [c.strip() for c in line[0].strip("|").split("|")]
    ok = g[g["status"] == "ok"]
    assert cells[5] == f"{len(ok)}/{len(g)}"
    assert cells[6] == f"{ok['reversal_share'].mean():.3f}"
    assert cells[7] == f"{ok['row_coherence'].mean():.3f}"
    assert cells[8] == f"{ok['interior_overshoot'].mean():.2f}"
    assert cells[10] == f"{has_band(g).mean():.2f}"


def test_the_report_carries_the_family(tables):
    assert "### The small-epsilon family" in report.report_markdown(tables)

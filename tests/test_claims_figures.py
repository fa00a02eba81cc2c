"""The claims machinery and the figures, on a tiny sweep's tables (seconds, not minutes).

The verdicts are computed from the tables: changing the tables changes the verdicts.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from bandsweep import load
from bandsweep.cli import main
from bandsweep.engine.params import Params
from bandsweep.measures.bands import has_band
from bandsweep.measures.metrics import SHAPE_METRICS, mass_velocity
from bandsweep.paper import claims, figures, measures, report
from bandsweep.paper import tables as tables_module
from bandsweep.paper.tables import (
    READINGS,
    Tables,
    at_paper_values,
    load_tables,
    reading_of,
    refresh_band_metrics,
)
from bandsweep.sweep import spec
from bandsweep.sweep.runner import run_sweep

LATTICE = {"nx": 8, "ny": 10, "steps": 600, "warmup": 300}
TINY = """
seed = 7
replicates = 2
snapshots = [0, 1, 10, 100, 300, 600]
[base]
nx = 8
ny = 10
steps = 600
warmup = 300
F1 = 1.0
[grid]
F2_over_F1 = [1.0, 0.5, 0.0]
model = ["complete", "simple", "complete-literal"]
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    path = root / "paper-tiny.toml"
    path.write_text(TINY)
    out = root / "paper-tiny"
    run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    return out


@pytest.fixture
def tables(tiny):
    return load_tables([tiny], reference=Params(**LATTICE))


def test_tables_carry_every_run_and_the_sweep(tables):
    assert len(tables.runs) == 18
    assert set(tables.runs["sweep"]) == {"paper-tiny"}
    assert set(tables.snapshots["step"]) == {0, 1, 10, 100, 300, 600}


def test_verdicts_come_from_the_tables(tables):
    results = {c.number: c for c in claims.all_claims(tables)}
    assert len(results) == 9
    for claim in results.values():
        assert [v.reading for v in claim.verdicts] == list(READINGS)
    # the literal model diverges within 600 steps? Either way the verdict follows the status
    literal = tables.runs[tables.runs["model"] == "complete-literal"]
    verdict = results[1].verdict_of("complete-literal")
    if (literal["status"] == "diverged").all():
        assert verdict == "fails: diverges"
    else:
        assert verdict != "fails: diverges"
    # readings without runs are reported as such, never guessed
    assert results[1].verdict_of("penalty=printed") == claims.NO_DATA
    # a centred F1 = F2 band in the complete model of the tiny sweep
    rows = tables.runs[(tables.runs["model"] == "complete") & (tables.runs["wall_ratio"] == 1)]
    centred = abs(rows["band_center"].mean() - 0.5) <= 0.5 / 9
    assert (results[1].verdict_of("complete") == claims.HOLDS) == bool(
        centred and has_band(rows).all()
    )


def test_claim_1_flips_when_the_band_moves(tables):
    runs = tables.runs.copy()
    simple = (runs["model"] == "simple") & (runs["wall_ratio"] == 1.0)
    # a localised, centred band in every simple F1 = F2 run ...
    runs.loc[simple, ["band_center", "width_10_90", "fit_r2"]] = [0.5, 0.2, 0.99]
    runs.loc[simple, ["fit_converged", "fit_on_bound"]] = [True, False]
    banded = Tables(runs, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(banded).verdict_of("simple") == claims.HOLDS
    # ... that moves off centre, or spans half the gap (no band)
    moved = runs.copy()
    moved.loc[simple, "band_center"] = 0.3
    flipped = Tables(moved, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(flipped).verdict_of("simple") == claims.FAILS
    wide = runs.copy()
    wide.loc[simple, "width_10_90"] = 0.5
    flipped = Tables(wide, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(flipped).verdict_of("simple") == claims.FAILS


def test_a_reading_whose_runs_diverged_fails_from_the_status(tables):
    runs = tables.runs.copy()
    runs.loc[runs["model"] == "simple", "status"] = "diverged"
    flipped = Tables(runs, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_2(flipped).verdict_of("simple") == "fails: diverges"


def test_claim_1_tolerance_is_never_below_the_runs_stated_errors(tables):
    runs = tables.runs.copy()
    simple = (runs["model"] == "simple") & (runs["wall_ratio"] == 1.0)
    # replicates that agree exactly, 1.5 rows off centre: off centre on their scatter alone ...
    off = 1.5 / (float(runs.loc[simple, "ny"].iloc[0]) - 1.0)
    runs.loc[simple, ["band_center", "width_10_90", "fit_r2"]] = [0.5 - off, 0.2, 0.99]
    runs.loc[simple, ["fit_converged", "fit_on_bound"]] = [True, False]
    runs.loc[simple, "band_center_err"] = 0.001
    tight = Tables(runs, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(tight).verdict_of("simple") == claims.FAILS
    # ... but each run states an error that covers the distance: within two standard errors
    n = int(simple.sum())
    runs.loc[simple, "band_center_err"] = 0.6 * off * n**0.5
    loose = Tables(runs, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(loose).verdict_of("simple") == claims.HOLDS
    # a withheld error (NaN) in any run leaves the replicates' scatter alone
    runs.loc[runs.index[simple][0], "band_center_err"] = np.nan
    withheld = Tables(runs, tables.profiles, tables.snapshots, tables.reference)
    assert claims.claim_1(withheld).verdict_of("simple") == claims.FAILS


def test_measure_sem_floors_the_scatter_with_the_stated_errors():
    rows = pd.DataFrame({"x": [1.0, 1.0, 1.0, 1.0], "x_err": [0.2, 0.2, 0.2, 0.2]})
    mean, sem, n = measures.measure_sem(rows, "x")
    assert (mean, n) == (1.0, 4) and sem == pytest.approx(0.1)  # sqrt(4 * 0.04) / 4
    rows["x"] = [0.0, 2.0, 0.0, 2.0]  # a scatter larger than the errors wins
    assert measures.measure_sem(rows, "x")[1] == pytest.approx(np.std([0, 2, 0, 2], ddof=1) / 2)
    assert np.isnan(measures.measure_sem(rows[["x"]].iloc[:1], "x")[1])  # one run, no error


def test_claim_5_flips_with_long_lived_agglomerations(tables):
    runs = tables.runs.copy()
    runs["agglomeration_lifetime_p95"] = 10.0
    runs["agglomeration_censored_fraction"] = 0.0
    profiles = tables.profiles.copy()
    profiles["density"] = 0.5  # perfectly uniform
    runs = refresh_band_metrics(runs, profiles)  # the run metrics of these profiles
    brief = Tables(runs, profiles, tables.snapshots, tables.reference)
    assert claims.claim_5(brief).verdict_of("simple") == claims.HOLDS
    runs["agglomeration_lifetime_p95"] = 5000.0
    lasting = Tables(runs, profiles, tables.snapshots, tables.reference)
    assert claims.claim_5(lasting).verdict_of("simple") == claims.FAILS


def test_claim_4_needs_a_resting_mass(tables):
    assert claims.claim_4(tables).verdict_of("complete") != claims.HOLDS
    profiles = tables.profiles.copy()
    runs = tables.runs
    resting = runs[(runs["model"] == "complete") & (runs["wall_ratio"] == 0)]["run_id"]
    at_rest = profiles["run_id"].isin(set(resting)) & profiles["row"].between(1, 4)
    # four rows at rest (realised flux and mean speed), then a jump off the wall
    profiles.loc[at_rest, ["flux", "speed"]] = 0.0
    jump = profiles["run_id"].isin(set(resting)) & (profiles["row"] == 5)
    profiles.loc[jump, ["flux", "speed"]] = 0.3
    runs = refresh_band_metrics(runs, profiles)  # the run metrics of these profiles
    stuck = Tables(runs, profiles, tables.snapshots, tables.reference)
    assert claims.claim_4(stuck).verdict_of("complete") == claims.HOLDS


def test_claims_markdown_has_one_row_per_claim_and_reading(tables):
    text = report.claims_markdown(claims.all_claims(tables))
    assert text.count("\n") == 1 + 9 * len(READINGS)
    embedded = report.embed("NEW", f"intro\n{report.BEGIN}\nOLD\n{report.END}\nend")
    assert "NEW" in embedded and "OLD" not in embedded and embedded.endswith("end")


def test_power_law_fit_recovers_an_exponent():
    x = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    law = measures.fit_power_law(x, 3.0 * x**0.66, 0.01 * x**0.66, "ny")
    assert law.exponent == pytest.approx(0.66, abs=1e-9)
    assert law.prefactor == pytest.approx(3.0)
    assert "fits well" in law.describe()


def test_figures_are_drawn_from_the_tables(tables, tmp_path):
    paths = [
        figures.profile_figure(tables, "paper-tiny", tmp_path / "profiles.png"),
        figures.snapshot_figure(tables, "paper-tiny", "simple", tmp_path / "fig1.png"),
    ]
    for path in paths:
        assert path.stat().st_size < 200_000
        with Image.open(path) as image:
            assert image.size[0] > 400


def test_cli_claims_and_figures_arguments(tiny, tmp_path, capsys):
    doc = tmp_path / "results.md"
    doc.write_text(f"# Results\n{report.BEGIN}\nOLD-TEXT\n{report.END}\n")
    assert main(["claims", str(tiny), "--into", str(doc)]) == 0
    assert "| 1 |" in doc.read_text() and "OLD-TEXT" not in doc.read_text()
    assert main(["figures", str(tmp_path / "nowhere"), "--out", str(tmp_path / "figs")]) == 2
    assert not (tmp_path / "figs").exists()


def test_cli_rejects_what_it_cannot_use(tiny, tmp_path, capsys):
    assert main(["claims", str(tmp_path / "nowhere")]) == 2
    assert "not a sweep directory" in capsys.readouterr().err
    doc = tmp_path / "plain.md"
    doc.write_text("no markers\n")
    assert main(["claims", str(tiny), "--into", str(doc)]) == 2
    assert "no generated block" in capsys.readouterr().err
    assert doc.read_text() == "no markers\n"


def test_a_run_id_in_two_sweeps_is_matched_with_its_own_sweep(tables):
    # the same runs (same run_ids) in a second sweep without snapshots, as happens when two
    # sweep files share a grid point: snapshots evidence must name only the sweep that has them
    other = {"sweep": "other", "sweep_file": "other.toml"}
    runs = pd.concat([tables.runs, tables.runs.assign(**other)], ignore_index=True)
    profiles = pd.concat([tables.profiles, tables.profiles.assign(**other)], ignore_index=True)
    both = Tables(runs, profiles, tables.snapshots, tables.reference)
    verdict = next(v for v in claims.claim_8(both).verdicts if v.reading == "simple")
    assert "other.toml" not in verdict.sweeps
    assert verdict.sweeps


# -- square against cubic lattice -----------------------------------------------------------------
LATTICES = """
seed = 8
replicates = 2
[base]
nx = 6
ny = 8
steps = 400
warmup = 200
F1 = 1.0
[grid]
F2_over_F1 = [1.0, 0.5]
[[zip]]
lattice = ["square", "cubic"]
nz = [1, 3]
"""


@pytest.fixture(scope="module")
def lattices(tmp_path_factory):
    root = tmp_path_factory.mktemp("lattices")
    path = root / "lattices.toml"
    path.write_text(LATTICES)
    out = root / "lattices"
    run_sweep(spec.load_sweep(path), out, jobs=1, quiet=True)
    return load_tables([out])


def test_lattice_comparison_is_computed_from_the_tables(lattices, tmp_path):
    rows = measures.lattice_comparison(lattices)
    assert [r["wall_ratio"] for r in rows] == [0.5, 1.0]
    runs = lattices.runs
    for r in rows:
        for lattice in ("square", "cubic"):
            at = runs[
                (runs["lattice"] == lattice) & np.isclose(runs["wall_ratio"], r["wall_ratio"])
            ]
            mean, _, n = r[lattice]["band_center"]
            assert n == 2 and mean == pytest.approx(at["band_center"].mean())
        assert r["cubic"]["shape"] == "6 x 8 x 3" and r["square"]["shape"] == "6 x 8"
        assert np.isnan(r["square"]["vz_mean"][0]) and np.isfinite(r["cubic"]["vz_mean"][0])
    # the verdict follows the data: move the cubic centres by 0.4 of the gap and they disagree
    moved = lattices.runs.copy()
    cubic = moved["lattice"] == "cubic"
    moved.loc[cubic, "band_center"] = moved.loc[cubic, "band_center"] + 0.4
    shifted = measures.lattice_comparison(
        Tables(moved, lattices.profiles, lattices.snapshots, lattices.reference)
    )
    assert not any(r["centres_agree"] for r in shifted)
    markdown = report.report_markdown(lattices)
    assert "### Square against cubic lattice" in markdown and "6 x 8 x 3 (cubic)" in markdown
    path = figures.lattice_figure(lattices, "lattices", tmp_path / "lattices.png")
    assert Image.open(path).size[0] > 600
    assert "lattices-lattices.png" in {p.name for p in figures.draw_all(lattices, tmp_path)}


def test_tables_without_lattice_columns_are_square(lattices):
    old = lattices.runs.drop(columns=["lattice", "nz", "components"])
    assert not at_paper_values(old).any()  # 6 x 8 is not the paper's 32 x 32
    reference = Params(nx=6, ny=8, steps=400, warmup=200)
    square = lattices.runs["lattice"] == "square"
    np.testing.assert_array_equal(at_paper_values(lattices.runs, reference), square.to_numpy())


def test_reading_of_a_run_names_its_reading():
    run = {
        "model": "complete", "penalty": "printed", "transport": "log1p",
        "static_friction": "hold", "epsilon": 1.0,
    }  # fmt: skip
    assert reading_of(run) == "penalty=printed"
    assert reading_of({**run, "model": "simple", "penalty": "gradient"}) == "simple"
    simple = {**run, "model": "simple"}
    assert reading_of(simple) == "simple"  # the simple model has no penalty (c2 = 0)
    assert reading_of({**run, "penalty": "gradient", "epsilon": 0.01}) == "epsilon=0.01"
    assert reading_of({**run, "penalty": "gradient", "static_friction": "printed"}) == (
        "static=printed"
    )
    assert reading_of({**simple, "transport": "threshold"}) == (
        "model=simple, penalty=printed, transport=threshold, static_friction=hold, epsilon=1.0"
    )


def test_cli_rejects_an_empty_sweep_and_a_missing_output_directory(tiny, tmp_path, capsys):
    empty = tmp_path / "empty"
    (empty / "runs").mkdir(parents=True)
    for command in ("claims", "figures"):
        assert main([command, str(empty)]) == 2
        assert "has no completed runs" in capsys.readouterr().err
    target = tmp_path / "nowhere" / "claims.md"
    assert main(["claims", str(tiny), "--out", str(target)]) == 2
    assert "does not exist" in capsys.readouterr().err and not target.parent.exists()


def test_figure_1_sequences_are_drawn_per_reading(tmp_path):
    text = """
seed = 9
replicates = 1
snapshots = [0, 1, 50, 200]
[base]
nx = 6
ny = 8
steps = 200
warmup = 100
[[zip]]
penalty = ["gradient", "printed"]
"""
    path = tmp_path / "two.toml"
    path.write_text(text)
    run_sweep(spec.load_sweep(path), tmp_path / "two", jobs=1, quiet=True)
    tables = load_tables([tmp_path / "two"])
    names = {p.name for p in figures.draw_all(tables, tmp_path / "figs")}
    assert {"two-complete.png", "two-complete-printed.png"} <= names


def test_width_laws_without_usable_widths_are_empty_and_a_short_fit_raises(tables):
    failures: list[str] = []
    runs = tables.runs.copy()
    runs["band_width_cells"] = float("nan")  # no usable width anywhere: < 3 points per law
    laws = measures.width_laws(
        Tables(runs, tables.profiles, tables.snapshots, tables.reference), failures
    )
    assert laws == [] and failures == []  # nothing to fit is not a failure either
    with pytest.raises(ValueError, match="at least three points"):
        measures.fit_power_law([1.0, 2.0], [1.0, 2.0], [0.1, 0.1], "ny")


def test_band_metrics_are_measured_again_from_the_stored_profiles(tables):
    stale = tables.runs.copy()
    stale["width_10_90"] = 99.0  # as written by a version with another definition
    fresh = refresh_band_metrics(stale, tables.profiles)
    ok = (fresh["status"] == "ok").to_numpy()
    assert not (fresh.loc[ok, "width_10_90"] == 99.0).any()
    np.testing.assert_allclose(  # NaN where a plateau is not on its own side, as loaded
        fresh.loc[ok, "width_10_90"].to_numpy(dtype=float),
        tables.runs.loc[ok, "width_10_90"].to_numpy(dtype=float),
    )
    assert len(fresh) == len(stale)


def test_a_tanh_fit_missing_from_older_parts_is_made_at_load(tables):
    """Parts written before ``tanh_rmse`` hold null: the load fits it; a stored value stays."""
    ok = (tables.runs["status"] == "ok").to_numpy()
    assert np.isfinite(tables.runs.loc[ok, "tanh_rmse"].to_numpy(dtype=float)).any()
    older = tables.runs.assign(tanh_rmse=np.nan)
    fitted = refresh_band_metrics(older, tables.profiles)
    np.testing.assert_allclose(
        fitted.loc[ok, "tanh_rmse"].to_numpy(dtype=float),
        tables.runs.loc[ok, "tanh_rmse"].to_numpy(dtype=float),
        rtol=1e-6,  # an unbounded least-squares fit redone: a rounding apart at most
    )
    marked = tables.runs.assign(tanh_rmse=7.0)
    assert (refresh_band_metrics(marked, tables.profiles)["tanh_rmse"] == 7.0).all()


def test_a_stored_metric_stays_when_another_sweeps_run_is_refitted():
    """Two sweeps hold a run of the same id: one stored its tanh fit, the other's parts predate
    the metric and take a fit at load. The first keeps its own value (it read NaN once the
    load mixed such tables: the fresh values' table filled the metric it had left out)."""
    import pandas as pd

    runs = pd.DataFrame(
        dict(sweep=["new", "old", "other"], run_id=["x", "x", "y"], tanh_rmse=[0.04, np.nan, 0.2],
             width=[1.0, 1.0, 3.0], label=["a", "b", "c"])
    )  # fmt: skip
    values = {
        ("new", "x"): {"width": 1.5},  # tanh_rmse left out: the stored one stands
        ("old", "x"): {"width": np.nan, "tanh_rmse": 0.05, "added": 9.0},  # a NaN replaces
    }
    out = tables_module._with_fresh_metrics(runs, values)
    assert out["tanh_rmse"].tolist() == [0.04, 0.05, 0.2]
    np.testing.assert_array_equal(out["width"].to_numpy(), [1.5, np.nan, 3.0])
    np.testing.assert_array_equal(out["added"].to_numpy(), [np.nan, 9.0, np.nan])
    assert out["added"].dtype == float and out["label"].tolist() == ["a", "b", "c"]
    assert list(out.columns) == [*runs.columns, "added"]


def test_a_failed_fit_is_a_reported_failure_not_an_abort(tables, monkeypatch):
    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(measures, "fit_power_law", singular)  # the width laws
    monkeypatch.setattr(claims, "fit_power_law", singular)  # claim 9
    runs = tables.runs
    complete = runs[(runs["model"] == "complete") & (runs["wall_ratio"] == 1.0)]
    assert len(complete) and not complete["penalty"].ne("gradient").any()
    # three k_f values of a resolved band: a width law to fit, which fails
    law_runs = pd.concat(
        [complete.assign(k_f=k_f, fit_r2=1.0, band_resolved=True, band_width_cells=2.7)
         for k_f in (10.0, 20.0, 40.0)]
    )  # fmt: skip
    law_tables = Tables(law_runs, tables.profiles, tables.snapshots, tables.reference)
    failures: list[str] = []
    assert measures.width_laws(law_tables, failures) == []
    assert len(failures) == 1 and "no fit (SVD did not converge)" in failures[0]
    no_tanh = Tables(tables.runs.assign(tanh_rmse=np.nan), tables.profiles, tables.snapshots,
                     tables.reference)  # fmt: skip  # the runs' tanh fits failed
    shape = measures.erf_shape(no_tanh)
    assert shape["tanh_failed"] == shape["n_runs"] > 0
    text = report.report_markdown(law_tables)  # the whole `bandsweep claims` output
    assert "### Claims" in text and "no fit (SVD did not converge)" in text
    assert f"no tanh fit for {shape['n_runs']} runs" in report.report_markdown(no_tanh)


def test_figures_never_write_outside_the_output_directory(tiny, tmp_path, capsys):
    # a manifest edited by hand (or written before names were checked) names the sweep with a
    # path: the figures still go into --out, under a safe file name
    import json
    import shutil

    copy = tmp_path / "deep" / "er" / "sweep"
    shutil.copytree(tiny, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["sessions"][-1]["sweep_name"] = "../../escape/PWNED"
    (copy / "manifest.json").write_text(json.dumps(manifest))
    figs = tmp_path / "deep" / "er" / "figs"
    assert main(["figures", str(copy), "--out", str(figs)]) == 0
    written = {p for p in tmp_path.rglob("*.png") if p.is_file()}
    assert written and all(p.parent == figs for p in written)
    assert not (tmp_path / "deep" / "escape").exists()
    assert any(p.name.startswith("_.._escape_PWNED") for p in written), sorted(written)


def _full_disk_after_a_few_bytes(monkeypatch, owner, method: str) -> None:
    """``owner.method`` writes a few bytes of its file, then fails as a full disk does."""
    import errno

    def full(self, target, *args, **kwargs):
        pathlib.Path(target).write_bytes(b"\x89PNG")
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(owner, method, full)


@pytest.mark.parametrize("command", ["summarize", "figures"])
def test_a_full_disk_is_one_line_and_leaves_no_truncated_png(
    tiny, tmp_path, capsys, monkeypatch, command
):
    # issue 22, item 14: a traceback, and a truncated band_vs_*.png left in place
    from matplotlib.figure import Figure

    if command == "summarize":
        _full_disk_after_a_few_bytes(monkeypatch, Figure, "savefig")
    else:
        _full_disk_after_a_few_bytes(monkeypatch, Image.Image, "save")
    plots = tmp_path / "plots"
    assert main([command, str(tiny), "--out", str(plots)]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("bandsweep: error: cannot write the") and "No space left" in line
    assert list(plots.iterdir()) == []  # no PNG, whole or truncated, and no temporary
    if command == "summarize":
        assert "band_center" in captured.out  # the table is printed before the plots


def test_the_report_reads_the_measures_the_runs_wrote(tables, tiny):
    written = load(tiny).set_index("run_id")
    ok = written[written["status"] == "ok"]
    fresh = tables.runs.set_index("run_id").loc[ok.index]
    # load_tables measures the stored profiles again through the run's own functions: the
    # columns of a run of this version come back bit for bit
    for name in (*SHAPE_METRICS, "band_width_cells"):
        np.testing.assert_array_equal(fresh[name], ok[name], err_msg=name)
    # what the claims once measured from the profiles at report time is the runs' column
    at_rest = 0
    for rid, group in tables.profiles.groupby("run_id"):
        if rid not in ok.index:
            continue
        v = mass_velocity(group["flux"].to_numpy(), group["density"].to_numpy())
        steepest = bool(np.argmax(np.abs(np.diff(v))) == 0)
        assert bool(ok.loc[rid, "steepest_at_bottom_wall"]) == steepest
        if ok.loc[rid, "F2"] == 0:  # the first interior row's velocity over the top wall's
            assert ok.loc[rid, "wall_step_bottom"] == v[1] / v[-1]
            at_rest += 1
    assert at_rest
    runs = tables.runs
    resting = (runs["model"] == "complete") & (runs["wall_ratio"] == 0)
    held = runs[resting & (runs["status"] == "ok")]["wall_step_bottom"]
    expected = f"first interior row at {measures.fmt(*measures.mean_sem(held), 3)}"
    assert any(expected in line for line in report.claim_4_static_friction(tables))

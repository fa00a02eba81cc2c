"""Verdicts on the paper's claims, judged from the :class:`~bandsweep.paper.tables.Tables`.

Each ``claim_N`` function takes the loaded tables of one or more sweep directories and
returns a :class:`Claim`: one :class:`Verdict` per reading of the model (``READINGS``),
each with its measured evidence and the sweep files it came from. Nothing is hard-coded: the
same function gives another verdict when the tables say otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from bandsweep.measures.agglomeration import SAMPLE_EVERY
from bandsweep.measures.bands import has_band
from bandsweep.paper.measures import (
    at_wall_ratio,
    fit_power_law,
    fmt,
    half_row,
    mean_sem,
    measure_sem,
    organisation,
    phase_grid,
    phase_sweeps,
    sweep_files,
    width_in_cells,
)
from bandsweep.paper.tables import (
    READING_COLUMNS,
    READINGS,
    WALL_CASES,
    Tables,
    at_paper_values,
    reading_mask,
)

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


def _per_reading(
    tables: Tables,
    judge: Callable[[object], tuple[str, str, object]],
    *,
    paper_values: bool = True,
    count_diverged: bool = True,
) -> list[Verdict]:
    """Apply ``judge`` to the ok runs of each of the tables' readings; it returns (verdict,
    evidence, the rows it used). A reading whose runs all diverged fails, from the status
    column."""
    verdicts = []
    runs, reference = tables.runs, tables.reference
    readings = tables.readings or READINGS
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
                    sweep_files(rows),
                )
            )
            continue
        ok = rows[rows["status"] == "ok"]
        verdict, evidence, used = judge(ok)
        if diverged and count_diverged:
            evidence += f"; {diverged}/{len(rows)} runs diverged"
        verdicts.append(Verdict(reading, verdict, evidence, sweep_files(used)))
    return verdicts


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
        rows = at_wall_ratio(ok, 1.0)
        if rows.empty:
            return NO_DATA, "no F1 = F2 runs", rows
        band = has_band(rows)
        mean, sem, n = measure_sem(rows, "band_center")
        # centred: within two standard errors, or half a row (the lattice's resolution)
        tol = max(2 * sem if math.isfinite(sem) else 0.0, half_row(rows))
        centred = band.all() and abs(mean - 0.5) <= tol
        evidence = (
            f"band_center {fmt(mean, sem, n)} (tolerance ±{tol:.3f}); band in "
            f"{int(band.sum())}/{len(rows)} runs"
        )
        return (HOLDS if centred else FAILS), evidence, rows

    return Claim(
        1,
        "F1 = F2: the band forms at the centre.",
        _per_reading(tables, judge),
    )


def claim_2(tables: Tables) -> Claim:
    """The band follows the wall forces, toward the weaker wall as F2/F1 falls."""

    def judge(ok):
        rows = ok
        ratios = sorted(set(np.round(rows["wall_ratio"], 6)))
        if len(ratios) < 3:
            return NO_DATA, "fewer than three wall ratios", rows
        stats = [measure_sem(at_wall_ratio(rows, r), "band_position") for r in ratios]
        means = np.array([m for m, _, _ in stats])
        sems = np.nan_to_num(np.array([s for _, s, _ in stats]))
        # each step up in F2/F1 moves the band up, to within two combined standard errors
        steps_ok = np.diff(means) > -2 * np.hypot(sems[1:], sems[:-1])
        span = means[-1] - means[0]
        moved = span > max(2 * math.hypot(sems[0], sems[-1]), 2 * half_row(rows))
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
        _per_reading(tables, judge),
    )


def claim_3(tables: Tables) -> Claim:
    """Simple model, F2 = 0: the band sits at the stationary wall."""

    def judge(ok):
        rows = at_wall_ratio(ok, 0.0)
        if rows.empty:
            return NO_DATA, "no F2 = 0 runs", rows
        stag, stag_sem, n = mean_sem(rows["stagnant_rows_bottom"])
        step, step_sem, _ = mean_sem(rows["wall_step_bottom"])
        steepest = rows["steepest_at_bottom_wall"].astype(bool)
        # at the wall: no stagnant interior row, and the profile's steepest step is the one
        # between the resting wall row and the first interior row
        at_wall = stag < 0.5 and steepest.all()
        evidence = (
            f"stagnant rows next to the wall {fmt(stag, stag_sem, n, 1)}; first row step "
            f"{fmt(step, step_sem, n, 2)} of the velocity change; steepest step at the wall "
            f"in {int(steepest.sum())}/{len(rows)} runs"
        )
        return (HOLDS if at_wall else FAILS), evidence, rows

    return Claim(
        3,
        "Simple model, F2 = 0: the band sits at the stationary wall.",
        _per_reading(tables, judge),
    )


def claim_4(tables: Tables) -> Claim:
    """Complete model, F2 = 0: band close to the wall but not at it, a large resting mass."""

    def judge(ok):
        rows = at_wall_ratio(ok, 0.0)
        if rows.empty:
            return NO_DATA, "no F2 = 0 runs", rows
        interior = float(rows["ny"].iloc[0]) - 2
        stag, stag_sem, n = mean_sem(rows["stagnant_rows_bottom"])
        steepest = rows["steepest_at_bottom_wall"].astype(bool)
        large = max(math.ceil(LARGE_STAGNANT_SHARE * interior), LARGE_STAGNANT_MIN_ROWS)
        parts = [
            ("a large resting mass", stag >= large),
            ("band off the wall", not steepest.any()),
        ]
        decay = mean_sem(rows["wall_decay_length"]) if "wall_decay_length" in rows else None
        evidence = (
            f"stagnant rows next to the wall {fmt(stag, stag_sem, n, 1)} of {interior:.0f} "
            f"(large: >= {large}); steepest step at the wall in "
            f"{int(steepest.sum())}/{len(rows)} runs"
            + (f"; wall decay length {fmt(*decay, 1)} rows" if decay and decay[2] else "")
        )
        return _combine(parts), evidence, rows

    text = (
        "Complete model, F2 = 0: the band forms close to the stationary wall but not at it, "
        "and a large mass next to that wall does not move."
    )
    return Claim(
        4,
        text,
        _per_reading(tables, judge),
    )


def claim_5(tables: Tables) -> Claim:
    """The density stays uniform; agglomerations (psi > 0.6) appear only briefly."""

    def judge(ok):
        rows = ok
        parts, notes = [], []
        rows = rows[np.isin(np.round(rows["wall_ratio"], 6), list(WALL_CASES.values()))]
        for case, ratio in WALL_CASES.items():
            group = at_wall_ratio(rows, ratio)
            if group.empty:
                continue
            rng = mean_sem(group["density_range"])
            p95 = mean_sem(group["agglomeration_lifetime_p95"])
            cens = mean_sem(group["agglomeration_censored_fraction"])
            frac = mean_sem(group["agglomeration_time_fraction"])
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
        _per_reading(tables, judge),
    )


def claim_6(tables: Tables) -> Claim:
    """The complete model gives a more pronounced band and no agglomerations (than simple)."""
    runs = tables.runs
    base = at_paper_values(runs, tables.reference) & np.isclose(runs["wall_ratio"], 1.0)
    simple = runs[base & reading_mask(runs, "simple") & (runs["status"] == "ok")]
    ref_w = measure_sem(simple, "width_10_90")
    ref_a = mean_sem(simple["agglomeration_time_fraction"])

    def judge(ok):
        rows = at_wall_ratio(ok, 1.0)
        if rows.empty or not ref_w[2]:
            return NO_DATA, "no F1 = F2 runs of this reading and the simple model", rows
        if rows["model"].iloc[0] == "simple":
            evidence = f"width_10_90 {fmt(*ref_w)}, agglomerated fraction {fmt(*ref_a)}"
            return "reference", evidence, rows
        w = measure_sem(rows, "width_10_90")
        a = mean_sem(rows["agglomeration_time_fraction"])
        # more pronounced: narrower by more than two combined errors and by at least one row
        # spacing (a smaller difference is invisible on the lattice)
        margin = max(
            2 * math.hypot(np.nan_to_num(w[1]), np.nan_to_num(ref_w[1])), 2 * half_row(rows)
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
            f"width_10_90 {fmt(*w)} vs simple {ref_w[0]:.3f} (needs < {ref_w[0] - margin:.3f}); "
            f"agglomerated fraction {fmt(*a)} vs simple {ref_a[0]:.3f}"
        )
        return verdict, evidence, rows

    text = "The complete model gives a more pronounced band and no agglomerations."
    return Claim(6, text, _per_reading(tables, judge))


#: A band is "centred" at F1 = F2 when its erf centre is within this of mid-gap (1.5 rows).
CENTRED = 0.05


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
            tables,
            judge,
            paper_values=False,
            count_diverged=False,
        ),
    )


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
        start = mean_sem(first["row_order"])
        end = mean_sem(last["row_order"])
        half = mean_sem(last["plus_share"])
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
            f"the end {fmt(*half, 2)}"
        )
        return _combine(parts), evidence, used

    text = "Figure 1: rows of equal velocity organise until about half move each way."
    return Claim(
        8,
        text,
        _per_reading(tables, judge),
    )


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
            tables,
            judge,
            paper_values=False,
        ),
    )


CLAIMS = (claim_1, claim_2, claim_3, claim_4, claim_5, claim_6, claim_7, claim_8, claim_9)


def all_claims(tables: Tables) -> list[Claim]:
    return [claim(tables) for claim in CLAIMS]

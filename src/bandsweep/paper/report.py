"""Write the markdown of ``bandsweep claims``: the claims table and the tables beside it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bandsweep.paper import search
from bandsweep.paper.claims import Claim, all_claims
from bandsweep.paper.crossover import crossover_markdown
from bandsweep.paper.epsilon_family import family_markdown
from bandsweep.paper.measures import (
    erf_shape,
    fmt,
    lattice_comparison,
    mean_sem,
    width_in_cells,
    width_laws,
)
from bandsweep.paper.split_cell import split_markdown
from bandsweep.paper.tables import READINGS, Tables, at_paper_values, reading_mask


def width_cells_markdown(tables: Tables) -> list[str]:
    """The 10-90 width in cells against ny, one row per reading (F1 = F2, paper's values but
    the gap height and the run length)."""
    runs = tables.runs[tables.runs["status"] == "ok"]
    if "width_10_90_cells" not in runs:
        return []
    base = at_paper_values(runs, tables.reference, free=("ny", "steps", "warmup"))
    table = {r: width_in_cells(runs[base & reading_mask(runs, r)]) for r in READINGS}
    heights = sorted({ny for w in table.values() for ny in w})
    if len(heights) < 3:
        return []
    lines = [
        "| reading | " + " | ".join(f"ny = {h}" for h in heights) + " |",
        "| --- |" + " --- |" * len(heights),
    ]
    for reading, widths in table.items():
        cells = [fmt(*widths[h], digits=1) if h in widths else "—" for h in heights]
        lines.append(f"| {reading} | " + " | ".join(cells) + " |")
    return lines


# -- markdown -------------------------------------------------------------------------------------
def claim_4_static_friction(tables: Tables) -> list[str]:
    """Claim 4 against F0 (complete model, F2 = 0): one line per static-friction rule, slip
    mode and F0 value in the tables; the held row's velocity is the first interior row's, in
    units of the moving wall's (``wall_step_bottom``: the bottom wall is at rest)."""
    runs = tables.runs
    mask = (runs["model"] == "complete").to_numpy() & np.isclose(runs["wall_ratio"], 0.0)
    mask &= at_paper_values(runs, tables.reference, free=("F0", "static_friction", "static_slip"))
    mask &= (runs["penalty"] == "gradient").to_numpy() & (runs["transport"] == "log1p").to_numpy()
    mask &= np.isclose(runs["epsilon"].to_numpy(dtype=float), 1.0)
    rows = runs[mask & (runs["status"] == "ok")]
    lines = []
    keys = ["static_friction", "static_slip", "F0"]
    for (rule, slip, f0), group in rows.groupby(keys, sort=True):
        stag = mean_sem(group["stagnant_rows_bottom"])
        held = mean_sem(group["wall_step_bottom"])
        decay = mean_sem(group["wall_decay_length"]) if "wall_decay_length" in group else None
        lines.append(
            f"static_friction = {rule}, {slip}, F0 = {f0:g}: first interior row at "
            f"{fmt(*held, 3)} of the wall speed, stagnant rows {fmt(*stag, 1)}"
            + (f", wall decay length {fmt(*decay, 1)} rows" if decay else "")
        )
    return lines


def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims table: one row per claim and reading."""
    lines = [
        "| # | claim | reading | verdict | evidence | sweep |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for claim in claims:
        for k, v in enumerate(claim.verdicts):
            text = _cell(claim.text) if k == 0 else ""
            number = str(claim.number) if k == 0 else ""
            sweeps = ", ".join(f"`{s}`" for s in v.sweeps)
            verdict = f"**{_cell(v.verdict)}**"
            evidence = _cell(v.evidence)
            lines.append(
                f"| {number} | {text} | {v.reading} | {verdict} | {evidence} | {sweeps} |"
            )
    return "\n".join(lines)


def _cell(text: str) -> str:
    """Text safe inside a markdown table cell (a bare '|' would end the cell)."""
    return text.replace("|", "\\|")


def lattice_markdown(rows: Sequence[dict]) -> list[str]:
    lines = [
        "| F2/F1 | square: centre | cubic: centre | difference | same? | square: width | "
        "cubic: width | cubic: vz_mean | sweep |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        sq, cu = r["square"], r["cubic"]
        same = "yes" if r["centres_agree"] else "**no**"
        sweeps = ", ".join(f"`{s}`" for s in r["sweep_file"])
        lines.append(
            f"| {r['wall_ratio']:g} | {fmt(*sq['band_center'])} | {fmt(*cu['band_center'])} | "
            f"{r['centre_difference']:+.3f} | {same} | {fmt(*sq['band_width'])} | "
            f"{fmt(*cu['band_width'])} | {fmt(*cu['vz_mean'])} | {sweeps} |"
        )
    return lines


def report_markdown(tables: Tables) -> str:
    """Everything ``bandsweep claims`` writes: the claims table, claim 4 against F0, the band
    shape against an erf, and the width laws."""
    parts = ["### Claims", "", claims_markdown(all_claims(tables)), ""]
    f0 = claim_4_static_friction(tables)
    if f0:
        parts += ["### Claim 4 against the static friction F0 (complete, F2 = 0)", ""]
        parts += [f"- {line}" for line in f0] + [""]
    cells = width_cells_markdown(tables)
    if cells:
        parts += [
            "### Band width in cells against the gap height (10-90 width, F1 = F2)",
            "",
            *cells,
            "",
        ]
    shape = erf_shape(tables)
    if shape:
        parts += [
            "### Band shape (complete model, F1 = F2, paper's values)",
            "",
            f"- erf fit: mean R² = {shape['erf_r2']:.4f}, RMS residual / amplitude = "
            f"{shape['erf_rms_over_amplitude']:.4f} over {shape['n_runs']} runs; erf width "
            f"w = {shape['width_rows']:.2f} rows",
            f"- tanh fit of the same rows: RMS residual / amplitude = "
            f"{shape['tanh_rms_over_amplitude']:.4f}"
            + (f" (no tanh fit for {shape['tanh_failed']} runs)" if shape["tanh_failed"] else ""),
            "",
        ]
    lattices = lattice_comparison(tables)
    if lattices:
        shapes = sorted({f"{r[k]['shape']} ({k})" for r in lattices for k in ("square", "cubic")})
        parts += [
            "### Square against cubic lattice (band centre and erf width in units of the gap)",
            "",
            f"Lattices: {', '.join(shapes)}. vz_mean: the mean z velocity of the interior in "
            "units of the wall speed (sideways drift).",
            "",
            *lattice_markdown(lattices),
            "",
        ]

    found = search.search_markdown(tables)
    if found:
        parts += ["### Do all the claims hold anywhere? (the claims search)", "", *found, ""]

    split = split_markdown(tables)
    if split:
        parts += ["### The split-bottom cell (section 3, reference [6])", "", *split, ""]
    failed: list[str] = []
    laws = width_laws(tables, failed)
    if laws or failed:
        parts += ["### Width laws (erf width w in rows, complete model, F1 = F2)", ""]
        for law in laws:
            points = ", ".join(f"{x:g}: {w:.2f}" for x, w in zip(law.xs, law.widths, strict=True))
            parts.append(f"- {law.parameter} (`{law.sweep}`): {law.describe()}; points {points}")
        parts += [f"- {line}" for line in failed]
        parts.append("")
    family = family_markdown(tables)
    if family:
        parts += [
            "### The small-epsilon family (complete model: chatter, coherence, overshoot and "
            "the band criterion over c2 x K)",
            "",
            *family,
            "",
        ]
    crossover = crossover_markdown(tables)
    if crossover:
        parts += ["### The width crossover (complete model: gaps at fixed c1, and at fixed "
                  "ny c1 / F1)", "", *crossover]  # fmt: skip
    return "\n".join(parts)


BEGIN, END = "<!-- claims:begin (generated by bandsweep claims) -->", "<!-- claims:end -->"


def embed(markdown: str, document: str) -> str:
    """``document`` with the text between :data:`BEGIN` and :data:`END` replaced."""
    start, stop = document.find(BEGIN), document.find(END)
    if start < 0 or stop < start:
        raise ValueError(f"the document has no '{BEGIN}' ... '{END}' markers")
    return document[: start + len(BEGIN)] + "\n" + markdown + "\n" + document[stop:]

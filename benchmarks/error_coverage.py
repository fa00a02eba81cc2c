"""Do the stated errors cover the seed scatter, and does the convergence check see the band?

The two checks of issue 23, as a script (minutes to an hour of simulation: not a test):

* **coverage**: many seeds of one parameter point; for each band measure, the ratio of the
  seeds' standard deviation to the median stated error (1 when the errors are right) and the
  share of seeds within one stated error of the seeds' mean (68 percent for Gaussian errors);
* **convergence**: runs of 2000 to 64000 steps (half of them warm-up) against runs four
  times longer: a run has converged when each of its band centre, band position and 10-90
  width lies within 3 combined seed scatters (its own length's and the longer runs') of the
  longer runs' mean; the table counts how often ``stationary`` agrees.

Usage (2 worker processes; the results are kept in ``--store`` and reused)::

    python benchmarks/error_coverage.py coverage --seeds 32
    python benchmarks/error_coverage.py coverage --seeds 32 --nx 64 --ny 64 --ratios 1 \\
        --steps 80000
    python benchmarks/error_coverage.py convergence --seeds 8
    python benchmarks/error_coverage.py wide --seeds 4
    python benchmarks/error_coverage.py long --nx 64 --ny 64 --steps 5120000 --seed-list 1006 1000

The figures of docs/model.md ("Errors and convergence") came from these runs.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd
from joblib import Parallel, delayed

MEASURES = ("band_center", "band_width", "width_10_90_cells", "band_position")
#: The measures whose ``*_err`` a run withholds (NaN): their within-run error is studied.
WITHHELD = ("band_width", "width_10_90_cells")
COLUMNS = (
    *MEASURES, *(f"{m}_err" for m in MEASURES), *(f"{m}_within_err" for m in WITHHELD),
    "stationary", "drift_z", "symmetry_z", "n_eff", "stationary_from",
)  # fmt: skip


#: Seeds of one point that advance together (``bandsweep.simulate_batch``, each result bit for
#: bit its run alone): one kernel call for several small lattices, and still a few batches per
#: worker, so that a study stopped half way keeps most of what it computed.
BATCH = 4


def _run(points: list[dict]) -> list[dict]:
    from bandsweep import Params, simulate, simulate_batch

    params = [Params(**point) for point in points]
    results = simulate_batch(params) if len(params) > 1 else [simulate(params[0])]
    return [
        point | {k: result.metrics[k] for k in COLUMNS} | {"steps_done": result.steps_done}
        for point, result in zip(points, results, strict=True)
    ]


def _batches(points: list[dict], workers: int = 1) -> list[list[dict]]:
    """``points`` as a sweep hands them to its workers (``sweep.task.jobs_of``, at most
    :data:`BATCH` a job): the seeds of a point together where they can batch, else alone."""
    from bandsweep.sweep.task import jobs_of

    tasks = [(str(k), point, ()) for k, point in enumerate(points)]
    return [
        [points[int(run_id)] for run_id, _, _ in job] for job in jobs_of(tasks, BATCH, workers)
    ]


def runs(points: list[dict], store: Path, jobs: int) -> pd.DataFrame:
    """Every point simulated once: the rows already in ``store`` are reused."""
    done = pd.read_parquet(store) if store.exists() else pd.DataFrame()
    keys = list(points[0])
    have = set(map(tuple, done[keys].itertuples(index=False))) if len(done) else set()
    todo = _batches([p for p in points if tuple(p.values()) not in have], jobs)
    if todo:
        count = sum(map(len, todo))
        print(f"{count} runs to do ({len(points) - count} stored) ...", flush=True)
        # stored after every few batches: a study stopped half way keeps what it computed
        finished = 0
        for start in range(0, len(todo), jobs):
            new = Parallel(n_jobs=jobs)(delayed(_run)(b) for b in todo[start : start + jobs])
            done = pd.concat([done, *map(pd.DataFrame, new)], ignore_index=True)
            done.to_parquet(store)
            finished += sum(map(len, new))
            print(f"  {finished}/{count} runs done", flush=True)
    rows = pd.DataFrame(points).merge(done, on=keys, how="left")
    return rows


def coverage_table(rows: pd.DataFrame, by: list[str]) -> str:
    """Per point and measure: over all seeds, the sd over the median stated error, the robust
    ratio and the share within one error of the mean; then the same over the seeds whose run
    makes a claim (states an error and passes its convergence check, ``stationary``), which
    is what a reader who trusts only such runs relies on."""
    lines = [f"{'point':30s} {'measure':26s} {'n':>3s} {'mean':>9s} {'sd':>9s} "
             f"{'med err':>9s} {'sd/err':>7s} {'rsd/err':>7s} {'within':>7s} {'no err':>6s} "
             f"{'claims':>6s} {'sd/err':>7s} {'within':>7s} {'steps':>7s}"]  # fmt: skip
    for key, part in rows.groupby(by):
        label = ", ".join(f"{b}={v:g}" for b, v in zip(by, np.atleast_1d(key), strict=True))
        stationary = part["stationary"].fillna(False).to_numpy(bool)
        for m in ("band_center", "band_width", "width_10_90_cells", "band_position"):
            values, errors = part[m].to_numpy(float), part[f"{m}_err"].to_numpy(float)
            name = m
            if m in WITHHELD and f"{m}_within_err" in part:
                # withheld by the run (no claim): how far its within-run error is from one;
                # rows stored before the withholding hold it as their *_err
                within = part[f"{m}_within_err"].to_numpy(float)
                errors, name = np.where(np.isfinite(errors), errors, within), f"{m} (within)"
            finite = np.isfinite(values)
            judged = finite & np.isfinite(errors)
            if judged.sum() < 3:
                continue
            v, e = values[finite], errors[judged]
            sd = v.std(ddof=1)
            # the scatter is heavy-tailed (a run in 16 sits in a rarer state of the band):
            # a robust scale beside the standard deviation says how much of a misfit is tails
            robust = 1.4826 * np.median(np.abs(v - np.median(v)))
            within = np.mean(np.abs(values[judged] - v.mean()) <= e)
            claims = judged & stationary
            if claims.sum() >= 3:
                c, ce = values[claims], errors[claims]
                c_ratio = f"{c.std(ddof=1) / np.median(ce):7.2f}"
                c_within = f"{np.mean(np.abs(c - c.mean()) <= ce):7.0%}"
            else:
                c_ratio = c_within = f"{'-':>7s}"
            steps = float(np.median(part["steps_done"]))
            lines.append(
                f"{label:30s} {name:26s} {finite.sum():3d} {v.mean():9.4f} {sd:9.5f} "
                f"{np.median(e):9.5f} {sd / np.median(e):7.2f} {robust / np.median(e):7.2f} "
                f"{within:7.0%} {finite.sum() - judged.sum():6d} {claims.sum():6d} {c_ratio} "
                f"{c_within} {steps:7.0f}"
            )
    return "\n".join(lines)


def converged(run, same: pd.DataFrame, longer: pd.DataFrame, k: float = 3.0) -> bool:
    for m in ("band_center", "band_position", "width_10_90_cells"):
        ref, own = longer[m].dropna(), same[m].dropna()
        if len(ref) < 3 or len(own) < 3 or not math.isfinite(run[m]):
            continue
        if abs(run[m] - ref.mean()) > k * math.hypot(ref.std(ddof=1), own.std(ddof=1)):
            return False
    return True


def labelled(rows: pd.DataFrame) -> pd.DataFrame:
    """The runs that have runs four times longer beside them, with ``converged`` set."""
    out = []
    for (ratio, steps), part in rows.groupby(["F2", "steps"]):
        longer = rows[(rows["F2"] == ratio) & (rows["steps"] == 4 * steps)]
        if longer.empty:
            continue
        part = part.copy()
        part["converged"] = [converged(run, part, longer) for _, run in part.iterrows()]
        out.append(part)
    return pd.concat(out) if out else rows.iloc[:0].assign(converged=[])


def confusion_table(rows: pd.DataFrame) -> str:
    lines = []
    totals = np.zeros(4, dtype=int)  # converged ok, converged flagged, not ok, not flagged
    for (ratio, steps), part in labelled(rows).groupby(["F2", "steps"]):
        counts = np.zeros(4, dtype=int)
        for _, run in part.iterrows():
            conv = bool(run["converged"])
            flag = not bool(run["stationary"])
            counts[(0 if conv else 2) + (1 if flag else 0)] += 1
        totals += counts
        lines.append(
            f"F2/F1={ratio:g} steps={steps:6d}: converged {counts[0] + counts[1]} "
            f"(flagged {counts[1]}), not converged {counts[2] + counts[3]} (caught {counts[3]})"
        )
    conv, unconv = totals[0] + totals[1], totals[2] + totals[3]
    lines.append(
        f"all: converged runs flagged {totals[1]}/{conv} ({totals[1] / max(conv, 1):.0%}); "
        f"not-converged runs caught {totals[3]}/{unconv} ({totals[3] / max(unconv, 1):.0%})"
    )
    return "\n".join(lines)


def threshold_table(rows: pd.DataFrame, limits=(2.5, 3.0, 3.5, 3.6, 3.8, 4.0, 5.0)) -> str:
    """The verdict at other limits than ``DRIFT_Z_MAX``, from each run's stored ``drift_z``
    and ``symmetry_z``: a run is flagged when either reaches the limit or its window could not
    be judged (NaN ``drift_z``), as ``stationary`` is. Every row trades false alarms against
    catches; the issue asks for at most 10 percent of the one and at least 90 of the other."""
    runs = labelled(rows)
    conv = runs["converged"].to_numpy(bool)
    drift = runs["drift_z"].to_numpy(float)
    sym = runs["symmetry_z"].to_numpy(float)
    lines = [
        f"{'limit':>6s} {'tests':18s} {'converged flagged':>20s} {'not converged caught':>22s}"
    ]
    for z in limits:
        for tests, flagged in (
            ("drift", ~(drift < z)),
            ("drift and symmetry", ~(drift < z) | (sym >= z)),
        ):
            fa, caught = int(np.sum(flagged & conv)), int(np.sum(flagged & ~conv))
            lines.append(
                f"{z:6.2f} {tests:18s} {fa:>8d}/{conv.sum():<4d} ({fa / max(conv.sum(), 1):4.0%})"
                f" {caught:>10d}/{(~conv).sum():<4d} ({caught / max((~conv).sum(), 1):4.0%})"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", choices=("coverage", "convergence", "wide", "long"))
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--nx", type=int, default=32)
    parser.add_argument("--ny", type=int, default=32)
    parser.add_argument("--ratios", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument(
        "--max-steps", type=int, default=0,
        help="extend each run until it has converged, up to this many steps (0: fixed length)",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--seed-list", type=int, nargs="+", default=[1006, 1000],
        help="long: the seeds of the long runs (F1 = F2)",
    )  # fmt: skip
    parser.add_argument("--store", type=Path, default=Path("error-coverage.parquet"))
    a = parser.parse_args()
    base = dict(nx=a.nx, ny=a.ny, F1=1.0)
    if a.study == "coverage":
        extend = dict(max_steps=a.max_steps) if a.max_steps else {}
        points = [
            base | dict(F2=r, steps=a.steps, warmup=a.steps // 2, seed=1000 + s) | extend
            for r in a.ratios for s in range(a.seeds)
        ]  # fmt: skip
        by = ["nx", "ny", "F2", "steps", *extend]
        print(coverage_table(runs(points, a.store, a.jobs), by))
    elif a.study == "convergence":
        lengths = (2000, 4000, 8000, 16000, 32000, 64000, 128000, 256000)
        points = [
            base | dict(F2=r, steps=n, warmup=n // 2, seed=2000 + s)
            for n in lengths for r in a.ratios for s in range(a.seeds)
        ]  # fmt: skip
        rows = runs(points, a.store, a.jobs)
        print(confusion_table(rows))
        print(threshold_table(rows))
    elif a.study == "wide":  # the wide gap of issue 18, F1 = F2: the band should sit at 0.5
        points = [
            dict(nx=32, ny=128, F1=1.0, F2=1.0, steps=320000, warmup=160000, seed=4000 + s)
            for s in range(a.seeds)
        ]
        rows = runs(points, a.store, a.jobs)
        print(rows[["seed", "band_center", "band_center_err", "stationary", "drift_z",
                    "symmetry_z", "n_eff"]].to_string(index=False))  # fmt: skip
    else:  # long runs: how slowly the band moves, and what shorter windows see of it
        kwargs = dict(nx=a.nx, ny=a.ny, steps=a.steps, warmup=160000)
        for report in Parallel(n_jobs=min(a.jobs, len(a.seed_list)))(
            delayed(_long)(kwargs | dict(seed=seed)) for seed in a.seed_list
        ):
            print(report)


#: The long study's blocks: fine enough to see a state that lives a few 100000 steps.
LONG_BLOCKS = 1000
#: The window the long study cuts its series into: that of the 320000-step coverage runs.
SHORT_WINDOW = 160000


def _long(point: dict) -> str:
    """One long F1 = F2 run: the band centre's autocorrelation over the whole window against
    what windows of SHORT_WINDOW steps estimate, and those windows' centres (docs/model.md,
    "What a 64 x 64 band does over 5 million steps"). The block series of the band are read
    off the run's metrics call (a Result keeps the blocks' rate and density, not their flux)."""
    from emcee.autocorr import function_1d

    import bandsweep.simulation.result as result_module
    import bandsweep.simulation.run as run_module
    from bandsweep import Params, simulate
    from bandsweep.measures import blocks

    run_module.MAX_BLOCKS = LONG_BLOCKS
    seen: dict = {}
    measure = result_module.run_metrics

    def keep(**inputs):
        seen.update(inputs)
        return measure(**inputs)

    result_module.run_metrics = keep
    result = simulate(Params(F1=1.0, F2=1.0, **point))
    y, block_v = seen["y"][1:-1], seen["block_mass_velocity"][:, 1:-1]
    band = blocks.band_block_series(y, block_v, block_v.mean(axis=0))
    steps = seen["block_steps"]
    window = blocks.common_window(band)
    short = int(SHORT_WINDOW / steps)
    lines = [f"seed {point['seed']}: {result.steps_done} steps, {len(block_v)} blocks"]
    for name in ("band_center", "band_position", "width_10_90"):
        x = np.asarray(band[name], dtype=float)
        err, tau = blocks.correlated_error(x, window)  # as window_metrics has it
        acf = function_1d(x)
        taus = [
            blocks.correlated_error(x[s : s + short])[1]
            for s in range(0, x.size - short + 1, short)
        ]
        lags = " ".join(f"{acf[int(lag / steps)]:.2f}" for lag in (2e4, 1e5, 2e5))
        lines.append(
            f"  {name:14s} mean {x.mean():.4f} +- {err:.5f}, tau {tau * steps:8.0f} steps "
            f"(from {SHORT_WINDOW}-step windows: median {np.median(taus) * steps:.0f}); "
            f"autocorrelation at 20000, 100000, 200000 steps: {lags}"
        )
    x = np.asarray(band["band_center"], dtype=float)
    parts = [x[s : s + short] for s in range(0, x.size - short + 1, short)]
    means = np.array([part.mean() for part in parts])
    errors = np.array([blocks.correlated_error(part)[0] for part in parts])
    lines.append(
        f"  {len(parts)} windows of {SHORT_WINDOW} steps: their centres scatter "
        f"{means.std(ddof=1) / np.nanmedian(errors):.2f} x their median stated error; centres "
        + " ".join(f"{m:.3f}" for m in means)
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()

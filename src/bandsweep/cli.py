"""The ``bandsweep`` command: ``simulate`` one run, run a ``sweep`` file, ``summarize`` a sweep,
draw the paper's ``figures`` and give verdicts on its ``claims`` from sweep results, and
``bench`` this machine.

Exit codes: 0 success, 1 some run of a sweep failed, 2 a usage error (bad option, bad sweep
file: reported in one line, nothing written), 130 interrupted (completed runs are saved).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import textwrap
import warnings
from collections.abc import Sequence
from pathlib import Path

from bandsweep import limits
from bandsweep import params as params_module
from bandsweep._progress import Progress
from bandsweep.params_help import FIELD_HELP

EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 128 + signal.SIGTERM

#: Choices of the Params fields that take one of a few strings.
CHOICES = {
    "model": params_module.MODELS,
    "penalty": params_module.PENALTIES,
    "transport": params_module.TRANSPORTS,
    "lattice": params_module.LATTICES,
    "components": params_module.COMPONENTS,
}
GROUPS = (
    ("lattice and run length", ("lattice", "nx", "ny", "nz", "components", "steps", "warmup")),
    ("model", ("model", "penalty", "transport")),
)

DESCRIPTION = """\
Simulate shear bands in the arch lattice model of dense granular matter (a granular layer
sheared between two walls driven by forces F1 and F2 in opposite directions), and map how the
band moves and widens across parameters."""

EPILOG = """\
examples:
  bandsweep simulate --F1 1 --F2 0.5 --out run.parquet --plot run.png
  bandsweep sweep sweeps/quickstart.toml            # results in results/quickstart/
  bandsweep summarize results/quickstart            # table + plots/band_vs_*.png
  bandsweep figures results/paper-* --out docs/figures  # the paper's figures
  bandsweep claims results/paper-* --into docs/results.md  # verdicts on its claims
  bandsweep bench --sweep sweeps/c1.toml            # speed here, and the sweep's cost
  bandsweep <command> --help                        # the options of one command

exit codes: 0 ok, 1 some run failed, 2 usage error (nothing written), 130 interrupted."""

SWEEP_EPILOG = """\
A sweep file is TOML: a top-level seed and replicates, a [base] table of fixed parameters, a
[grid] table of lists that are crossed, [[zip]] tables of lists that vary together, and ratio
keys such as F2_over_F1 = [0, 0.5, 1] (F2 = ratio * F1). See docs/sweeps.md.

Runs already in DIR are skipped, so re-running after an interruption (Ctrl-C, kill, a crash)
resumes where it stopped; failed runs are retried. --force recomputes everything.

examples:
  bandsweep sweep sweeps/quickstart.toml --jobs 2
  bandsweep sweep sweeps/sigma.toml --out results/sigma-long --quiet
  bandsweep sweep sweeps/c1.toml --scheduler tcp://scheduler-host:8786"""


class _Parser(argparse.ArgumentParser):
    """Reports a usage error in one line (no usage dump), exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"bandsweep: error: {message} (see '{self.prog} --help')\n")


def _paragraph(text: str) -> str:
    return textwrap.fill(text, width=88)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=30)


def _field_option(group, f) -> None:
    from bandsweep.sweep.spec import _kind

    kind = _kind(f)
    help_text = FIELD_HELP.get(f.name, "")
    if f.name == "nz":
        help_text += " (default: nx on the cubic lattice, 1 on the square one)"
    elif f.default is None:
        help_text += " (default: from the model preset)"
    else:
        help_text += f" (default: {f.default})"
    group.add_argument(
        f"--{f.name}",
        type={"int": int, "float": float}.get(kind, str),
        choices=CHOICES.get(f.name),
        default=f.default,
        metavar=None if f.name in CHOICES else kind.upper(),
        help=help_text,
    )


def _add_simulate(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="run one simulation and print its band",
        description=_paragraph(
            "Run one simulation of the arch model and print its shear band: centre "
            "and width of an erf fit to the velocity profile (y = 0 at the F2 wall, 1 at the F1 "
            "wall), and the spread of the density."
        ),
        epilog="examples:\n  bandsweep simulate\n"
        "  bandsweep simulate --model complete --F1 1 --F2 0 --steps 20000 --warmup 10000\n"
        "  bandsweep simulate --sigma 0.02 --out run.parquet --plot run.png",
        formatter_class=_Formatter,
    )
    grouped = {name for _, names in GROUPS for name in names}
    by_name = {f.name: f for f in params_module.fields()}
    for title, names in GROUPS:
        group = parser.add_argument_group(title)
        for name in names:
            if name in by_name:
                _field_option(group, by_name[name])
    physics = parser.add_argument_group("physics and noise")
    for f in params_module.fields():
        if f.name not in grouped:
            _field_option(physics, f)
    output = parser.add_argument_group("output")
    output.add_argument(
        "--out",
        type=_path,
        metavar="RUN.parquet",
        help="write the run's row (and RUN.profiles.parquet) like a sweep does",
    )
    output.add_argument(
        "--plot",
        type=_path,
        metavar="RUN.png",
        help="write a plot of the run (cubic lattice: and its slices to RUN.slices.png)",
    )
    output.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="Numba threads, for lattices of 256 x 256 cells and more (default: 1)",
    )
    output.add_argument(
        "--max-memory",
        type=_positive_float,
        default=limits.DEFAULT_MAX_MEMORY / 1e9,
        metavar="GB",
        help="refuse a run whose estimated memory is above this (default: %(default)g)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    parser.set_defaults(handler=_simulate)


def _add_sweep(subparsers) -> None:
    from bandsweep.sweep.runner import DEFAULT_JOBS, SCHEDULER_ENV

    parser = subparsers.add_parser(
        "sweep",
        help="run a sweep file (resumable)",
        description=_paragraph(
            "Run every run of a sweep file, in parallel, saving results as they complete."
        ),
        epilog=SWEEP_EPILOG,
        formatter_class=_Formatter,
    )
    parser.add_argument("file", type=Path, metavar="FILE.toml", help="the sweep file")
    parser.add_argument(
        "--out",
        type=_path,
        metavar="DIR",
        help="results directory (default: results/<file name without .toml>)",
    )
    parser.add_argument(
        "--jobs",
        type=_positive_int,
        default=DEFAULT_JOBS,
        metavar="N",
        help=f"local worker processes; 1 runs serially (default: {DEFAULT_JOBS})",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help=f"run on a Dask cluster, e.g. tcp://host:8786 (default: "
        f"${SCHEDULER_ENV} if set, else local)",
    )
    parser.add_argument(
        "--worker-timeout",
        type=_positive_float,
        metavar="SECONDS",
        help="Dask: give up after this long without any worker (default: wait, saying so)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="recompute runs already done (each old result stays until its new one is saved)",
    )
    parser.add_argument(
        "--max-memory",
        type=_positive_float,
        default=limits.DEFAULT_MAX_MEMORY / 1e9,
        metavar="GB",
        help="refuse runs whose estimated memory, times the runs at once, is above this "
        "(default: %(default)g)",
    )
    parser.add_argument(
        "--max-runs",
        type=_positive_int,
        default=limits.DEFAULT_MAX_RUNS,
        metavar="N",
        help="refuse a sweep file of more runs than this (default: %(default)d)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    parser.set_defaults(handler=_sweep)


def _add_summarize(subparsers) -> None:
    parser = subparsers.add_parser(
        "summarize",
        help="table and plots of a sweep's results",
        description=_paragraph(
            "Print the metrics of a sweep averaged over replicates (mean ± standard "
            "error) for each value of the swept parameters, and plot band centre and width "
            "against each swept parameter."
        ),
        epilog="example:\n  bandsweep summarize results/quickstart --out figures/",
        formatter_class=_Formatter,
    )
    parser.add_argument("directory", type=Path, metavar="DIR", help="a sweep's results directory")
    parser.add_argument(
        "--out", type=_path, metavar="PLOTDIR", help="where the PNG plots go (default: DIR/plots)"
    )
    parser.set_defaults(handler=_summarize)


def _add_figures(subparsers) -> None:
    parser = subparsers.add_parser(
        "figures",
        help="draw the paper's figures from sweep results",
        description=_paragraph(
            "Draw, from the Parquet tables of sweep directories alone, the paper's figures: "
            "velocity-magnitude and density profiles laid out like Figures 5-7 (for each "
            "sweep with the paper's wall cases), Figure-1-like snapshots (for each sweep with "
            "snapshots), phase diagrams of the band (sweeps crossing c1 x c2 or k_f x sigma), "
            "the width laws and the band shape against an erf."
        ),
        epilog="example:\n  bandsweep figures results/paper-* --out docs/figures",
        formatter_class=_Formatter,
    )
    parser.add_argument("directories", type=Path, nargs="+", metavar="DIR", help="sweep results")
    parser.add_argument(
        "--out", type=Path, default=Path("figures"), metavar="PLOTDIR",
        help="where the PNG files go (default: figures/)",
    )  # fmt: skip
    parser.set_defaults(handler=_figures)


def _add_claims(subparsers) -> None:
    parser = subparsers.add_parser(
        "claims",
        help="verdicts on the paper's claims, as markdown",
        description=_paragraph(
            "Compute, from the tables of sweep directories, a verdict on each of the paper's "
            "claims for each reading of the model, with the measured evidence, and the width "
            "laws; print them as markdown, or write them to a file, or replace the generated "
            "block of a document (between its 'claims:begin' and 'claims:end' markers)."
        ),
        epilog="example:\n  bandsweep claims results/paper-* --into docs/results.md",
        formatter_class=_Formatter,
    )
    parser.add_argument("directories", type=Path, nargs="+", metavar="DIR", help="sweep results")
    target = parser.add_mutually_exclusive_group()
    target.add_argument("--out", type=Path, metavar="FILE.md", help="write the markdown here")
    target.add_argument(
        "--into", type=Path, metavar="DOC.md", help="replace the generated block of DOC.md"
    )
    parser.set_defaults(handler=_claims)


def _path(text: str) -> Path:
    """A path option; an empty one is a mistake, not the current directory."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path: give a file or directory name")
    return Path(text)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text} must be a positive number")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``bandsweep`` argument parser with its three commands."""
    import bandsweep

    parser = _Parser(
        prog="bandsweep", description=DESCRIPTION, epilog=EPILOG, formatter_class=_Formatter
    )
    parser.add_argument(
        "--version", action="version", version=f"bandsweep {bandsweep.__version__}"
    )
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    _add_simulate(subparsers)
    _add_sweep(subparsers)
    _add_summarize(subparsers)
    _add_figures(subparsers)
    _add_claims(subparsers)
    _add_bench(subparsers)
    return parser


# -- commands -------------------------------------------------------------------------------------
class UsageError(Exception):
    """A mistake of the user, reported in one line with exit code 2."""


def _simulate(args: argparse.Namespace) -> int:
    from bandsweep.params import Params
    from bandsweep.run import simulate

    values = {name: getattr(args, name) for name in params_module.field_names()}
    try:
        params = Params(**values)
        limits.check_run_memory(params, args.max_memory * 1e9)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _check_simulate_outputs(args.out, args.plot, params.cubic)
    progress = Progress(params.steps, unit="step", quiet=args.quiet)
    try:
        result = simulate(
            params, threads=args.threads, progress=lambda done, _total: progress.advance_to(done)
        )
    finally:
        progress.close()
    print(_describe_result(result))  # first: a failed write below must not lose the result
    try:
        _write_simulate_outputs(result, args.out, args.plot)
    except OSError as exc:  # a full disk: the outputs are written atomically, none is half-made
        where = f" ({exc.filename})" if exc.filename else ""
        raise UsageError(f"cannot write the run's outputs: {exc.strerror or exc}{where}") from None
    return EXIT_OK


def _check_simulate_outputs(out: Path | None, plot: Path | None, cubic: bool) -> None:
    """Before the run: every output can be written (a failure after it would lose it)."""
    from bandsweep.sweep import store

    targets = []
    if out is not None:
        targets += [("--out", out), ("--out", store.single_profiles_path(out))]
    if plot is not None:
        targets += [("--plot", plot)] + ([("--plot", slices_path(plot))] if cubic else [])
    for option, path in targets:
        if not path.parent.is_dir():
            raise UsageError(f"{option} {path}: directory {path.parent} does not exist")
        if path.is_dir():
            raise UsageError(f"{option} {path} is a directory: give a file name")
        try:
            store.check_target(path)
            store.check_writable(path.parent, option)
        except store.StoreError as exc:
            raise UsageError(str(exc)) from None


def _write_simulate_outputs(result, out: Path | None, plot: Path | None) -> None:
    """Plot first (the likeliest to fail), then the tables: no output is left half-made."""
    import uuid

    from bandsweep.sweep import runner, spec, store

    if plot is not None:
        from bandsweep.plots import plot_run, plot_slices

        figures = [(plot_run, plot)]
        if result.params.cubic:
            figures.append((plot_slices, slices_path(plot)))
        made = []
        try:
            for draw, path in figures:
                tmp = path.with_name(f"{store.TMP_PREFIX}{uuid.uuid4().hex[:8]}-{path.name}")
                made.append(tmp)
                draw(result, tmp)
            for tmp, (_, path) in zip(made, figures, strict=True):
                os.replace(tmp, path)
        finally:
            for tmp in made:
                tmp.unlink(missing_ok=True)
    if out is not None:
        rid = spec.run_id(result.params, 0)
        row = {
            **spec.Run(rid, 0, result.params.seed, result.params).record(),
            **runner.outcome_record(rid, result, result.runtime),
            "completed_at": store.utc_now(),
        }
        provenance = {"command": sys.argv, "versions": store.versions()}
        store.write_single_run(out, row, provenance)


def slices_path(plot: Path) -> Path:
    """Where ``--plot RUN.png`` puts a cubic run's slices: RUN.slices.png."""
    return plot.with_name(f"{plot.stem}.slices{plot.suffix or '.png'}")


def _describe_result(result) -> str:
    p, m = result.params, result.metrics
    status = f"{result.status}: {result.message}" if result.message else result.status
    lines = [f"status          {status}"]
    if "band_center" in m:
        lines.append(
            f"band centre     {_value(m, 'band_center', 'band_center_err')}"
            "   (y: 0 at the F2 wall, 1 at the F1 wall)"
        )
    if "band_width" in m:
        lines.append(f"band width      {_value(m, 'band_width', 'band_width_err')}")
    if "density_spread" in m:
        lines.append(f"density spread  {_value(m, 'density_spread', None)}")
    lines.append(
        f"runtime         {result.runtime:.2f} s  ({result.steps_done} of {p.steps} steps on "
        f"{_lattice_size(p)} cells, model {p.model})"
    )
    return "\n".join(lines)


def _lattice_size(p) -> str:
    """nx x ny, or nx x ny x nz (with the components when planar) on the cubic lattice."""
    if not p.cubic:
        return f"{p.nx} x {p.ny}"
    planar = " (planar)" if p.components == "planar" else ""
    return f"{p.nx} x {p.ny} x {p.nz} cubic{planar}"


def _value(metrics: dict, key: str, err_key: str | None) -> str:
    """A metric to its fixed decimals with its error, or what it is if not a measurement."""
    from bandsweep import _display

    err = metrics.get(err_key) if err_key else None
    return _display.value_text(key, metrics[key], err, _display.fit_state(metrics))


def _sweep(args: argparse.Namespace) -> int:
    from bandsweep.sweep import runner, spec, store

    sweep = _checked(spec.load_sweep, args.file)
    out = args.out or Path("results") / args.file.stem
    scheduler = args.scheduler or os.environ.get(runner.SCHEDULER_ENV) or None
    if scheduler is not None:
        _check_scheduler_address(scheduler)
    jobs = args.jobs
    if scheduler is None and jobs > limits.cores():
        jobs = limits.cores()
        print(
            f"bandsweep: note: --jobs {args.jobs} is more than the {jobs} cores of this "
            f"machine: using {jobs} worker processes",
            file=sys.stderr,
        )
    options = dict(
        jobs=jobs, scheduler=scheduler, force=args.force, quiet=args.quiet,
        worker_timeout=args.worker_timeout, max_memory=args.max_memory * 1e9,
        max_runs=args.max_runs,
    )  # fmt: skip
    previous = signal.signal(signal.SIGTERM, _terminate)  # save the completed runs, as Ctrl-C
    try:
        outcome = runner.run_sweep(sweep, out, **options)
    except (spec.SweepError, store.StoreError, runner.SchedulerError) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:
        how = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(
            f"bandsweep: {how}: the completed runs are saved in {out}; run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
    for run_id, error in list(outcome.errors.items())[:5]:
        print(f"bandsweep: run {run_id} failed: {error}", file=sys.stderr)
    if len(outcome.errors) > 5:
        print(f"bandsweep: ... and {len(outcome.errors) - 5} more failed runs", file=sys.stderr)
    print(outcome.summary())
    return outcome.exit_code


class Terminated(KeyboardInterrupt):
    """SIGTERM: handled as Ctrl-C is (the completed runs are saved, workers are ended)."""


def _terminate(signum, frame):
    raise Terminated


def _check_scheduler_address(address: str) -> None:
    """A Dask scheduler address: ``tcp://host:port`` (or another scheme Dask knows)."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address, strict=False)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r} (Dask knows {', '.join(backends)})")
        if scheme == "inproc":
            raise ValueError("an inproc:// scheduler exists only inside the Python process "
                             "that made it")  # fmt: skip
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise UsageError(
            f"--scheduler {address}: {exc}; give an address such as tcp://host:8786"
        ) from None


def _checked(function, *args):
    from bandsweep.sweep.spec import SweepError

    try:
        return function(*args)
    except SweepError as exc:
        raise UsageError(str(exc)) from None


def _summarize(args: argparse.Namespace) -> int:
    from bandsweep.sweep import store
    from bandsweep.sweep.summarize import summarize

    if not (args.directory / "runs").is_dir():
        raise UsageError(f"{args.directory} is not a sweep directory (no runs/ inside)")
    parts = store.part_files(args.directory / store.RUNS)
    if parts and not any(_is_part(path) for path in parts):
        raise UsageError(
            f"{args.directory}/runs holds no bandsweep part ({len(parts)} Parquet files "
            "without bandsweep's schema metadata)"
        )
    plot_dir = args.out if args.out is not None else args.directory / "plots"
    try:
        store.check_writable(plot_dir, "plot directory")
    except store.StoreError as exc:
        raise UsageError(f"{exc} (choose another with --out)") from None
    text, _, plots = summarize(args.directory, args.out)
    print(text)
    for path in plots:
        print(f"wrote {path}")
    return EXIT_OK


def _is_part(path: Path) -> bool:
    from bandsweep.sweep import store

    try:
        return store.is_part(path)
    except store.DAMAGE_ERRORS:
        return True  # ours, damaged: the loader names it and its runs


def _load_tables(directories: Sequence[Path]):
    from bandsweep.paper.tables import load_tables
    from bandsweep.sweep.store import RUNS, part_files

    for directory in directories:
        if not (directory / RUNS).is_dir():
            raise UsageError(f"{directory} is not a sweep directory (no runs/ inside)")
        if not part_files(directory / RUNS):  # every part holds at least one run
            raise UsageError(f"{directory} has no completed runs yet (run the sweep first)")
    return load_tables(directories)


def _figures(args: argparse.Namespace) -> int:
    from bandsweep.paper.figures import draw_all

    tables = _load_tables(args.directories)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is not a directory")
    paths = draw_all(tables, args.out, progress=lambda path: print(f"wrote {path}", flush=True))
    if not paths:
        raise UsageError("these sweeps have nothing to draw (no wall cases, snapshots or grids)")
    return EXIT_OK


def _claims(args: argparse.Namespace) -> int:
    from bandsweep.paper import report
    from bandsweep.sweep.store import TMP_PREFIX

    tables = _load_tables(args.directories)
    document = None
    if args.into is not None:
        if not args.into.is_file():
            raise UsageError(f"--into {args.into}: no such file")
        document = args.into.read_text(encoding="utf-8")
        if report.BEGIN not in document or report.END not in document:
            raise UsageError(
                f"--into {args.into}: no generated block; add the lines {report.BEGIN!r} and "
                f"{report.END!r} where the claims go"
            )
    if args.out is not None and not args.out.parent.is_dir():
        raise UsageError(f"--out {args.out}: directory {args.out.parent} does not exist")
    markdown = report.report_markdown(tables)
    target = args.into or args.out
    if target is None:
        print(markdown)
        return EXIT_OK
    text = report.embed(markdown, document) if document is not None else markdown + "\n"
    tmp = target.with_name(f"{TMP_PREFIX}{target.name}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"wrote {target}")
    return EXIT_OK


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """bandsweep's own warnings (a damaged or foreign part) as one line each."""
    from bandsweep.sweep.store import StoreWarning

    if issubclass(category, StoreWarning):
        print(f"bandsweep: warning: {message}", file=sys.stderr, flush=True)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


# -- bench: self-contained (parser and handler) ---------------------------------------------------
def _add_bench(subparsers) -> None:
    from bandsweep.sweep.runner import DEFAULT_JOBS

    parser = subparsers.add_parser(
        "bench",
        help="how fast bandsweep runs here, and what a sweep file will cost",
        description=_paragraph(
            "Measure on this machine, in about a minute: the kernel's cell-update rate on both "
            "lattices at a few sizes, a sweep's 1 -> 2 worker speed-up, the CPU features Numba "
            "compiles for, and (on an x86 host with AVX-512) the noise generator and kernel "
            "compiled for AVX2 (NUMBA_CPU_NAME=haswell) against the default; with --sweep, the "
            "wall time of that sweep file's runs. The same code as benchmarks/ (pytest-"
            "benchmark); see docs/performance.md."
        ),
        epilog="examples:\n  bandsweep bench\n  bandsweep bench --sweep sweeps/c1.toml --jobs 2\n"
        "  bandsweep bench --quick            # a few seconds: small lattices only",
        formatter_class=_Formatter,
    )
    parser.add_argument(
        "--sweep", type=Path, metavar="FILE.toml", help="estimate the wall time of this sweep"
    )
    parser.add_argument(
        "--jobs", type=_positive_int, default=DEFAULT_JOBS, metavar="N",
        help=f"workers the estimate is for (default: {DEFAULT_JOBS})",
    )  # fmt: skip
    parser.add_argument(
        "--quick", action="store_true",
        help="small lattices, two rounds each, no worker speed-up or AVX2 comparison",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    from bandsweep import bench
    from bandsweep.sweep import spec

    if args.sweep is not None:
        spec.expand(_checked(spec.load_sweep, args.sweep))  # a bad file fails before timing

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"bandsweep bench: {message}", file=sys.stderr, flush=True)

    report = bench.run_bench(quick=args.quick, sweep=args.sweep, jobs=args.jobs, progress=progress)
    print(bench.format_report(report))
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``bandsweep`` command; returns the exit code.

    Parameters
    ----------
    argv
        The arguments after the program name (default ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return int(exc.code or 0)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return args.handler(args)
    except UsageError as exc:
        print(f"bandsweep: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("bandsweep: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED

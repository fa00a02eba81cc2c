"""The ``bandsweep`` command's parser and entry point (the commands themselves are in
:mod:`bandsweep.cli.commands`): ``simulate`` one run, run a ``sweep`` file, ``summarize`` a
sweep, ``verify`` its parts, draw the paper's ``figures`` and give verdicts on its ``claims``
from sweep results, and ``bench`` this machine.

Exit codes: 0 success, 1 some run of a sweep failed (or a part ``verify`` found bad), 2 a
usage error (bad option, bad sweep file: reported in one line, nothing written), 130
interrupted (completed runs are saved).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
import warnings
from collections.abc import Sequence
from pathlib import Path

from bandsweep._version import __version__
from bandsweep.cli.commands import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    UsageError,
    bench_command,
    claims_command,
    figures_command,
    simulate_command,
    summarize_command,
    sweep_command,
    verify_command,
)
from bandsweep.engine import limits
from bandsweep.engine import params as params_module
from bandsweep.engine.params_help import FIELD_HELP
from bandsweep.sweep.parse import field_kind
from bandsweep.sweep.runner import DEFAULT_BATCH, DEFAULT_JOBS, SCHEDULER_ENV
from bandsweep.sweep.store import StoreWarning

#: Choices of the Params fields that take one of a few strings.
CHOICES = {
    "model": params_module.MODELS,
    "penalty": params_module.PENALTIES,
    "transport": params_module.TRANSPORTS,
    "lattice": params_module.LATTICES,
    "components": params_module.COMPONENTS,
    "static_friction": params_module.STATIC_FRICTIONS,
    "static_slip": params_module.STATIC_SLIPS,
    "geometry": params_module.GEOMETRIES,
    "face_average": params_module.FACE_AVERAGES,
}
GROUPS = (
    (
        "lattice and run length",
        ("lattice", "nx", "ny", "nz", "components", "face_average", "steps", "warmup"),
    ),
    ("geometry", ("geometry", "strip_width")),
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
  bandsweep verify results/quickstart               # every part as written, or exit 1
  bandsweep figures results/paper-* --out docs/figures  # the paper's figures
  bandsweep claims results/paper-* --into docs/results.md  # verdicts on its claims
  bandsweep bench --sweep sweeps/c1.toml            # speed here, and the sweep's cost
  bandsweep <command> --help                        # the options of one command

exit codes: 0 ok, 1 some run failed (verify: some part is bad), 2 usage error (nothing
written), 130 interrupted."""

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


#: The help's words for the defaults that depend on the geometry (``params.GEOMETRY_DEFAULTS``
#: and the split-bottom cell's F2 and strip width, resolved by ``Params``).
GEOMETRY_DEFAULT_HELP = {
    "F2": "1.0; 0 in the split-bottom cell",
    "strip_width": "nz // 2",
    "face_average": "line; plane in the split-bottom cell",
}


def _max_memory_option(group, what: str) -> None:
    """--max-memory GB, the memory check of ``limits`` (simulate and sweep say what it adds)."""
    group.add_argument(
        "--max-memory",
        type=_positive_float,
        default=limits.DEFAULT_MAX_MEMORY / 1e9,
        metavar="GB",
        help=f"{what} (default: %(default)g)",
    )


def _field_option(group, f) -> None:
    kind = field_kind(f)
    help_text = FIELD_HELP.get(f.name, "")
    if f.name == "nz":
        help_text += " (default: nx on the cubic lattice, 1 on the square one)"
    elif f.name in GEOMETRY_DEFAULT_HELP:
        help_text += f" (default: {GEOMETRY_DEFAULT_HELP[f.name]})"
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
        type=_positive_int,
        default=1,
        metavar="N",
        help="Numba threads, for lattices of 256 x 256 cells and more (default: 1)",
    )
    _max_memory_option(output, "refuse a run whose estimated memory is above this")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    parser.set_defaults(handler=simulate_command)


def _add_sweep(subparsers) -> None:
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
        "--run-timeout",
        type=_positive_float,
        default=limits.DEFAULT_RUN_TIMEOUT,
        metavar="SECONDS",
        help="local workers: a run without a result after this long, and after "
        "--run-timeout-factor times its expected time, is recorded as failed and the "
        "sweep goes on (default: %(default)g)",
    )
    parser.add_argument(
        "--run-timeout-factor",
        type=_positive_float,
        default=limits.DEFAULT_RUN_TIMEOUT_FACTOR,
        metavar="X",
        help="the run timeout as a multiple of a run's expected time, from its cells and "
        "steps (default: %(default)g)",
    )
    parser.add_argument(
        "--batch",
        type=_positive_int,
        default=DEFAULT_BATCH,
        metavar="N",
        help="runs that differ only in seed, on lattices at most 64 cells wide, advance up "
        "to N together on a worker, each result bit for bit its own; 1: every run alone "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="recompute runs already done (each old result stays until its new one is saved)",
    )
    _max_memory_option(
        parser, "refuse runs whose estimated memory, times the runs at once, is above this"
    )
    parser.add_argument(
        "--max-runs",
        type=_positive_int,
        default=limits.DEFAULT_MAX_RUNS,
        metavar="N",
        help="refuse a sweep file of more runs than this (default: %(default)d)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    parser.set_defaults(handler=sweep_command)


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
    parser.set_defaults(handler=summarize_command)


def _add_verify(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check every part of a sweep's results, before other tools read them",
        description=_paragraph(
            "Check every Parquet part of a sweep directory: its pages against their "
            "checksums, its schema against the declared one, and its whole file against the "
            "sha256 recorded when it was written (parts.sha256), which covers the footer "
            "(column names, statistics) that the page checksums do not. Prints one line per "
            "bad part and exits 1; exits 0 when every part verifies. pandas, pyarrow, DuckDB "
            "and Polars check none of this."
        ),
        epilog="example:\n  bandsweep verify results/quickstart && duckdb ...",
        formatter_class=_Formatter,
    )
    parser.add_argument("directory", type=Path, metavar="DIR", help="a sweep's results directory")
    parser.set_defaults(handler=verify_command)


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
    parser.set_defaults(handler=figures_command)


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
    parser.set_defaults(handler=claims_command)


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
    parser = _Parser(
        prog="bandsweep", description=DESCRIPTION, epilog=EPILOG, formatter_class=_Formatter
    )
    parser.add_argument("--version", action="version", version=f"bandsweep {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    _add_simulate(subparsers)
    _add_sweep(subparsers)
    _add_summarize(subparsers)
    _add_verify(subparsers)
    _add_figures(subparsers)
    _add_claims(subparsers)
    _add_bench(subparsers)
    return parser


# -- commands -------------------------------------------------------------------------------------
def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """bandsweep's own warnings (a damaged or foreign part) as one line each."""
    if issubclass(category, StoreWarning):
        print(f"bandsweep: warning: {message}", file=sys.stderr, flush=True)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


# -- bench: self-contained (parser and handler) ---------------------------------------------------
def _add_bench(subparsers) -> None:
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
    parser.set_defaults(handler=bench_command)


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

"""What each ``bandsweep`` command does once its arguments are parsed (the parser and the
entry point are in :mod:`bandsweep.cli`), and the exit codes they return.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from bandsweep.cli import bench_report
from bandsweep.engine import limits
from bandsweep.engine.params import Params, field_names
from bandsweep.measures import display
from bandsweep.paper import report
from bandsweep.paper.tables import load_tables
from bandsweep.plots import plot_run, plot_slices
from bandsweep.simulation.run import simulate
from bandsweep.sweep import ledger, runner, spec, store
from bandsweep.sweep.adaptive import spec_of
from bandsweep.sweep.adaptive_plots import write_maps
from bandsweep.sweep.manifest import utc_now, versions
from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    check_target,
    check_writable,
    is_part,
    replacing,
    single_profiles_path,
)
from bandsweep.sweep.progress import Progress
from bandsweep.sweep.summarize import summary, write_plots
from bandsweep.sweep.verify import verify
from bandsweep.sweep.write import write_single_run

EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 128 + signal.SIGTERM


class UsageError(Exception):
    """A mistake of the user, reported in one line with exit code 2."""


def simulate_command(args: argparse.Namespace) -> int:

    values = {name: getattr(args, name) for name in field_names()}
    try:
        params = Params(**values)
        limits.check_run_memory(params, args.max_memory * 1e9)
        limits.check_threads(args.threads, "--threads")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _check_simulate_outputs(args.out, args.plot, params.cubic)
    progress = Progress(params.steps, unit="step", quiet=args.quiet)
    try:
        result = simulate(  # its memory checked above, against --max-memory
            params,
            threads=args.threads,
            progress=lambda done, _total: progress.advance_to(done),
            max_memory=None,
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
    for option, given in (("--out", out), ("--plot", plot)):
        if given is not None and (not given.name or given.is_dir()):  # '.', '/': no file name
            raise UsageError(f"{option} {given} is a directory: give a file name")
    targets = []
    if out is not None:
        targets += [("--out", out), ("--out", single_profiles_path(out))]
    if plot is not None:
        targets += [("--plot", plot)] + ([("--plot", slices_path(plot))] if cubic else [])
    _check_distinct(out, plot, cubic)
    for option, path in targets:
        if not path.parent.is_dir():
            raise UsageError(f"{option} {path}: directory {path.parent} does not exist")
        if path.is_dir():
            raise UsageError(f"{option} {path} is a directory: give a file name")
        try:
            check_target(path)
            check_writable(path.parent, option)
        except store.StoreError as exc:
            raise UsageError(str(exc)) from None


def _check_distinct(out: Path | None, plot: Path | None, cubic: bool) -> None:
    """Two outputs of one run must be two files: one would silently overwrite the other."""
    outputs = []  # (what writes it, the file)
    if out is not None:
        outputs += [(f"--out {out}", out)]
        outputs += [(f"--out {out} (its profiles)", single_profiles_path(out))]
    if plot is not None:
        outputs += [(f"--plot {plot}", plot)]
        if cubic:
            outputs += [(f"--plot {plot} (a cubic run's slices)", slices_path(plot))]
    seen: dict[str, str] = {}
    for what, path in outputs:
        key = os.path.realpath(path)  # the same file through ./, .. or a link
        if key in seen:
            raise UsageError(
                f"{what} and {seen[key]} both write {path}: give each output its own file name"
            )
        seen[key] = what


def _write_simulate_outputs(result, out: Path | None, plot: Path | None) -> None:
    """Plot first (the likeliest to fail), then the tables: no output is left half-made."""
    if plot is not None:
        figures = [(plot_run, plot)]
        if result.params.cubic:
            figures.append((plot_slices, slices_path(plot)))
        with contextlib.ExitStack() as written:  # every figure drawn before any replaces
            for draw, path in figures:
                draw(result, written.enter_context(replacing(path)))
    if out is not None:
        rid = spec.run_id(result.params, 0)
        row = {
            **spec.Run(rid, 0, result.params.seed, result.params).record(),
            **runner.outcome_record(rid, result, result.runtime),
            "completed_at": utc_now(),
        }
        provenance = {"command": sys.argv, "versions": versions()}
        write_single_run(out, row, provenance)


def slices_path(plot: Path) -> Path:
    """Where ``--plot RUN.png`` puts a cubic run's slices: RUN.slices.png."""
    return plot.with_name(f"{plot.stem}.slices{plot.suffix or '.png'}")


def _describe_result(result) -> str:
    p, m = result.params, result.metrics
    status = f"{result.status}: {result.message}" if result.message else result.status
    lines = [f"status          {status}"]
    if p.split_bottom:
        lines += _describe_split(m)
    elif "band_center" in m:
        lines.append(
            f"band centre     {_value(m, 'band_center', 'band_center_err')}"
            "   (y: 0 at the F2 wall, 1 at the F1 wall)"
        )
    if "band_width" in m and not p.split_bottom:
        lines.append(f"band width      {_value(m, 'band_width', 'band_width_err')}")
    if "density_spread" in m:
        lines.append(f"density spread  {_value(m, 'density_spread', None)}")
    lines.append(
        f"runtime         {result.runtime:.2f} s  ({result.steps_done} of {p.steps} steps on "
        f"{_lattice_size(p)} cells, model {p.model})"
    )
    return "\n".join(lines)


def _describe_split(m: dict) -> list[str]:
    """The split-bottom cell's surface zone and plug (``split_bottom.SPLIT_METRICS``)."""

    def number(key: str, err: str | None = None) -> str:
        value = m.get(key, math.nan)
        if not math.isfinite(value):
            return "none"
        e = m.get(err, math.nan) if err else math.nan
        return f"{value:.3f}" + (f" ± {e:.3f}" if math.isfinite(e) else "")

    width = number("surface_width", "surface_width_err")
    return [
        "surface zone    width W "
        + (width if width != "none" else "< 0.5 cell (a step at the split)")
        + f", centre {number('surface_centre', 'surface_centre_err')} cells from the split",
        f"plug            {number('surface_amplitude')} of the strip speed at the surface; "
        + (
            "reaches the surface"
            if m.get("reaches_surface") is True
            else f"closes (dome) at height {number('dome_height')}"
        ),
    ]


def _lattice_size(p) -> str:
    """nx x ny, or nx x ny x nz (with the components when planar) on the cubic lattice."""
    if not p.cubic:
        return f"{p.nx} x {p.ny}"
    planar = " (planar)" if p.components == "planar" else ""
    return f"{p.nx} x {p.ny} x {p.nz} cubic{planar}"


def _value(metrics: dict, key: str, err_key: str | None) -> str:
    """A metric to its fixed decimals with its error, or what it is if not a measurement."""
    err = metrics.get(err_key) if err_key else None
    return display.value_text(key, metrics[key], err, display.fit_state(metrics))


def sweep_command(args: argparse.Namespace) -> int:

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
        max_runs=args.max_runs, run_timeout=args.run_timeout,
        run_timeout_factor=args.run_timeout_factor, batch=args.batch,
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
    try:
        from distributed.comm import parse_address
        from distributed.comm.addressing import parse_host_port
        from distributed.comm.registry import backends
    except ImportError:  # without the cluster extra: one line, not a traceback
        raise UsageError(
            "--scheduler: a Dask scheduler needs dask and distributed: "
            "pip install 'bandsweep[cluster]'"
        ) from None

    try:
        scheme, location = parse_address(address, strict=False)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r} (Dask knows {', '.join(backends)})")
        if scheme == "inproc":
            raise ValueError("an inproc:// scheduler exists only inside the Python process "
                             "that made it")  # fmt: skip
        if scheme in ("tcp", "tls"):
            _, port = parse_host_port(location)
            if not 1 <= int(port) <= 65535:  # Dask would try to connect until its timeout
                raise ValueError(f"port {port} is not a TCP port (1 to 65535)")
    except ValueError as exc:
        raise UsageError(
            f"--scheduler {address}: {exc}; give an address such as tcp://host:8786"
        ) from None


def _checked(function, *args):
    try:
        return function(*args)
    except spec.SweepError as exc:
        raise UsageError(str(exc)) from None


def summarize_command(args: argparse.Namespace) -> int:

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
        check_writable(plot_dir, "plot directory")
    except store.StoreError as exc:
        raise UsageError(f"{exc} (choose another with --out)") from None
    text, table, by = summary(args.directory)
    print(text, flush=True)  # first: plots that cannot be written must not lose the table
    try:
        plots = _adaptive_maps(args.directory, plot_dir)
        plots = write_plots(table, by, plot_dir) if plots is None else plots
    except OSError as exc:
        raise UsageError(_cannot_write("the plots", plot_dir, exc)) from None
    for path in plots:
        print(f"wrote {path}")
    return EXIT_OK


def _adaptive_maps(directory: Path, plot_dir: Path) -> list[Path] | None:
    """The map of an adaptive sweep (in place of the grid's plots), None for a grid sweep."""
    spec = spec_of(directory)
    if spec is None:
        return None

    return write_maps(directory, spec, plot_dir)


def verify_command(args: argparse.Namespace) -> int:

    try:
        verdict = verify(args.directory)
    except store.StoreError as exc:
        raise UsageError(str(exc)) from None
    for line in verdict.bad:
        print(line, flush=True)
    if not verdict.hashed:
        print(
            f"bandsweep: warning: {args.directory} has no {ledger.HASHES} (written by an older "
            "version): the page checksums and schemas were checked, not the footers; the next "
            "'bandsweep sweep' session into it records its parts' hashes",
            file=sys.stderr,
        )
    if verdict.bad:
        print(
            f"bandsweep: {len(verdict.bad)} of {verdict.checked} parts of {args.directory} are "
            "bad: do not read it with other tools; 'bandsweep sweep FILE --out DIR' sets the "
            "damaged ones aside and recomputes their runs",
            file=sys.stderr,
        )
        return EXIT_FAILED_RUNS
    print(f"bandsweep: {verdict.checked} parts of {args.directory} verified")
    return EXIT_OK


def _cannot_write(what: str, where: Path, exc: OSError) -> str:
    """One line for a full disk (or another write error) while writing plots or figures;
    each file is written beside its name and renamed, so none is left half-made."""
    name = f" ({exc.filename})" if exc.filename else ""
    return f"cannot write {what} in {where}: {exc.strerror or exc}{name}"


def _is_part(path: Path) -> bool:
    try:
        return is_part(path)
    except DAMAGE_ERRORS:
        return True  # ours, damaged: the loader names it and its runs


def _load_tables(directories: Sequence[Path]):
    for directory in directories:
        if not (directory / store.RUNS).is_dir():
            raise UsageError(f"{directory} is not a sweep directory (no runs/ inside)")
        if not store.part_files(directory / store.RUNS):  # every part holds at least one run
            raise UsageError(f"{directory} has no completed runs yet (run the sweep first)")
    return load_tables(directories)


def figures_command(args: argparse.Namespace) -> int:
    from bandsweep.paper.figures import draw_all  # deferred: matplotlib

    tables = _load_tables(args.directories)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is not a directory")
    try:
        paths = draw_all(
            tables, args.out, progress=lambda path: print(f"wrote {path}", flush=True)
        )
    except OSError as exc:  # the figures already written stay (each is whole)
        raise UsageError(_cannot_write("the figures", args.out, exc)) from None
    if not paths:
        raise UsageError("these sweeps have nothing to draw (no wall cases, snapshots or grids)")
    return EXIT_OK


def claims_command(args: argparse.Namespace) -> int:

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
    with replacing(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    print(f"wrote {target}")
    return EXIT_OK


def bench_command(args: argparse.Namespace) -> int:

    if args.sweep is not None:
        _checked(spec.expand, _checked(spec.load_sweep, args.sweep))  # fails before timing

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"bandsweep bench: {message}", file=sys.stderr, flush=True)

    report = bench_report.run_bench(
        quick=args.quick, sweep=args.sweep, jobs=args.jobs, progress=progress
    )
    print(bench_report.format_report(report))
    return EXIT_OK

"""The ``bandsweep`` command: its parser (:mod:`.main`), the commands' handlers
(:mod:`.commands`) and ``bandsweep bench`` (:mod:`.bench`, :mod:`.bench_report`)."""

from bandsweep.cli.commands import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from bandsweep.cli.main import build_parser, main

__all__ = ["EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

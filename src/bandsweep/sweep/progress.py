"""Progress of long work: a tqdm bar on a terminal, plain lines on stderr otherwise.

Used for the runs of a sweep and for the steps of one long simulation.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter

#: Without a terminal, a line every tenth of the work or every LOG_SECONDS, whichever first.
LOG_SECONDS = 30.0


class Progress:
    """Count ``total`` units of work (``unit`` names them: "run", "step"); ``quiet`` silences."""

    def __init__(self, total: int, *, unit: str = "run", quiet: bool = False, stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.counts: Counter[str]  # the work done, by status
        self.total, self.unit, self.done, self.counts = total, unit, 0, Counter()
        self.quiet = quiet or total == 0
        self.t0 = self.last_log = time.monotonic()
        self.next_fraction = 0.1
        self.bar = None
        if not self.quiet and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=self.stream, unit=unit, dynamic_ncols=True)

    def update(self, status: str | None = None, n: int = 1) -> None:
        """``n`` more units done; a run's ``status`` (ok, diverged, failed) is counted too."""
        self.done += n
        if status is not None:
            self.counts[status] += n
        if self.quiet:
            return
        if self.bar is not None:
            if self.counts:
                self.bar.set_postfix(self.counts, refresh=False)
            self.bar.update(n)
        elif self._log_due():
            self._log()

    def waiting(self, note: str) -> None:
        """Nothing completed for a while (``note`` says what is in flight): the progress
        line, on a terminal the bar's elapsed time."""
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.refresh()
        else:
            self.last_log = time.monotonic()
            self._log(f"; waiting: {note}")

    def advance_to(self, done: int) -> None:
        """Set the units done so far (for callbacks that report a position)."""
        if done > self.done:
            self.update(n=done - self.done)

    def _log_due(self) -> bool:
        now = time.monotonic()
        if self.done / self.total >= self.next_fraction or now - self.last_log >= LOG_SECONDS:
            self.next_fraction = math.floor(self.done / self.total * 10 + 1) / 10
            self.last_log = now
            return True
        return self.done == self.total

    def _log(self, note: str = "") -> None:
        elapsed = time.monotonic() - self.t0
        rate = self.done / elapsed if elapsed > 0 else math.inf
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        counts = ", ".join(f"{n} {status}" for status, n in sorted(self.counts.items()))
        print(
            f"bandsweep: {self.done}/{self.total} {self.unit}s{f' ({counts})' if counts else ''}, "
            f"{rate:.2f} {self.unit}s/s, elapsed {elapsed:.0f} s, eta {eta:.0f} s{note}",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        """Finish the bar (if any)."""
        if self.bar is not None:
            self.bar.close()

"""Saving results as they complete: the buffer of completed runs, written as a chunk of parts
every so many runs or seconds (a timer thread too), and the error of a write that failed."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bandsweep.sweep import store
from bandsweep.sweep.manifest import utc_now
from bandsweep.sweep.task import failed_record
from bandsweep.sweep.write import Index, SchemaError, write_chunk

#: Flush a chunk after this many completions at most ...
MAX_CHUNK_RUNS = 64
#: ... or when the oldest unwritten result is this old (seconds), whichever comes first.
FLUSH_SECONDS = 30.0
#: Aim for about this many chunks in a sweep: few files, but frequent saves in small sweeps.
TARGET_CHUNKS = 20


@dataclass
class ChunkWriter:
    """Collects completed records and writes them as parts: every ``every`` records or when
    the oldest unwritten one is ``seconds`` old (checked by a timer thread too, so a done run
    never waits for the next one to arrive), and on :meth:`flush`."""

    out: Path
    table_rows: dict[str, dict]  # run_id -> its row of the run table
    extra_columns: Sequence[str]
    provenance: dict
    every: int
    seconds: float
    index: Index | None = None
    buffer: list[dict] = field(default_factory=list)
    oldest: float = 0.0  # monotonic time of the oldest unwritten record
    parts: list[str] = field(default_factory=list)
    error: OSError | None = None  # a failed write (the timer's too); the sweep then stops
    #: (status it arrived with, run_id, error) of results recorded as failures because the
    #: tables do not declare their metrics
    undeclared: list[tuple[str, str, str]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _timer: threading.Thread | None = None

    def add(self, record: dict) -> None:
        """Buffer one completed run (joined with its run-table row); flush when due."""
        row = {**self.table_rows[record["run_id"]], **record, "completed_at": utc_now()}
        with self._lock:
            if not self.buffer:
                self.oldest = time.monotonic()
            self.buffer.append(row)  # first: a failed write still counts it as not saved
            self._raise_error()
            if len(self.buffer) >= self.every or self._due():
                self._write()

    def flush(self) -> None:
        """Write the buffered runs as one chunk."""
        with self._lock:
            self._raise_error()
            self._write()

    def start_timer(self) -> None:
        """Flush a buffer that waits ``seconds`` even when no other result arrives."""
        self._timer = threading.Thread(target=self._tick, name="bandsweep-flush", daemon=True)
        self._timer.start()

    def stop_timer(self) -> None:
        self._stop.set()
        if self._timer is not None:
            self._timer.join()

    def _tick(self) -> None:
        while not self._stop.wait(min(1.0, self.seconds / 4)):
            with self._lock:
                if self.error is None and self.buffer and self._due():
                    try:
                        self._write()
                    except OSError as exc:  # reported by the sweep's own thread
                        self.error = exc

    def _due(self) -> bool:
        return time.monotonic() - self.oldest >= self.seconds

    def _raise_error(self) -> None:
        if self.error is not None:
            raise self.error

    def _write(self) -> None:
        if self.buffer:  # cleared only once written: a failed write can be tried again
            try:
                name = write_chunk(
                    self.out, self.buffer, self.extra_columns, self.provenance,
                    index=self.index,
                )  # fmt: skip
            except SchemaError as exc:
                # results whose metrics the tables do not declare (a worker that imported
                # other code than this process): recorded as failures, so the sweep goes on
                # and the next session computes them again, instead of stopping here
                arrived = [(row["status"], row["run_id"]) for row in self.buffer]
                self.buffer = [_undeclared(row, exc) for row in self.buffer]
                self.undeclared += [
                    (status, rid, row["error"])
                    for (status, rid), row in zip(arrived, self.buffer, strict=True)
                    if status != "failed"
                ]
                name = write_chunk(
                    self.out, self.buffer, self.extra_columns, self.provenance,
                    index=self.index,
                )  # fmt: skip
            if name is not None:
                self.parts.append(name)
            self.buffer = []


def _undeclared(row: dict, exc: Exception) -> dict:
    """A failed record in place of a result the tables cannot hold (its run's identity kept)."""
    if row.get("status") == "failed":
        return row
    failed = failed_record(row["run_id"], f"{exc} (was bandsweep changed during the sweep?)",
                           row.get("runtime"))  # fmt: skip
    return {**row, **failed}


class WriteError(store.StoreError):
    """Results could not be written during a sweep (a full disk, a read-only directory)."""


def chunk_size(n_runs: int) -> int:
    """Runs per chunk: about ``TARGET_CHUNKS`` chunks, between 1 and ``MAX_CHUNK_RUNS`` runs."""
    return min(MAX_CHUNK_RUNS, max(1, math.ceil(n_runs / TARGET_CHUNKS)))

"""Resuming a sweep directory: :func:`reconcile` repairs what a crash left (one row per run,
damaged parts set aside) and says which runs are done."""

from __future__ import annotations

import datetime as dt
import shutil
import sys
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from bandsweep.sweep.parts import (
    _PART,
    DAMAGE_ERRORS,
    QUARANTINE,
    _checked_tables,
    _first_line,
    check_layout,
    held_runs,
    is_part,
    part_files,
    part_name,
    read_part,
    read_parts,
    remove_temporaries,
    write_table_atomic,
)
from bandsweep.sweep.schema import (
    DONE_STATUSES,
    FAILURES,
    PAIRED,
    PARTNERS,
    RUNS,
    STATUS_FAILED,
)
from bandsweep.sweep.write import Entry, Index, drop_rows


def reconcile(out: Path, stream=None) -> Index:
    """Bring a sweep directory back to one row per run, whatever happened before; returns the
    index of the runs table.

    Finishes or undoes what a crash left: hidden temporaries deleted; damaged parts (failed
    checksums, truncated) moved to ``quarantine/`` with their partners, named in a one-line
    warning with the runs they held (they are then not done, and are recomputed); where a run
    has several rows (an interrupted ``--force``, a second writer), the latest is kept; failed
    rows of older versions move to ``failures/``; profiles and snapshots parts keep only the
    runs of their runs part (orphans are deleted).
    """
    stream = sys.stderr if stream is None else stream
    check_layout(out)
    remove_temporaries(out)
    _quarantine_damaged(out, stream)
    index = Index()
    rows: dict[str, list[tuple]] = {}
    tables: dict[str, pa.Table] = {}
    for path, table in _checked_tables(out / RUNS):
        tables[path.name] = table
        index.known_parts.add(path.name)
        index.note_force(table)
        columns = [table[c].to_pylist() for c in ("run_id", "status", "completed_at", "seed")]
        for rid, status, at, seed in zip(*columns, strict=True):
            rows.setdefault(rid, []).append(
                (status in DONE_STATUSES, at or _EPOCH, path.name, seed)
            )
    drops: dict[str, set[str]] = {}
    for rid, candidates in rows.items():
        best = max(candidates)
        for done, _, part, _ in candidates:
            if part != best[2] or not done:
                drops.setdefault(part, set()).add(rid)
        if best[0]:
            index[rid] = Entry(best[2], best[1], best[3])
    for part, run_ids in sorted(drops.items()):
        _move_failed_rows(out, tables[part], run_ids)
        drop_rows(out, part, run_ids)
    _trim_partners(out, index)
    return index


_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


def _move_failed_rows(out: Path, table: pa.Table, run_ids: set[str]) -> None:
    """Failed rows found in a runs part (written by an older version) go to ``failures/``."""
    mask = pc.and_(
        pc.is_in(table["run_id"], value_set=pa.array(sorted(run_ids), pa.string())),
        pc.equal(table["status"], STATUS_FAILED),
    )
    failed = table.filter(mask)
    if failed.num_rows:
        (out / FAILURES).mkdir(exist_ok=True)
        names = failed["run_id"].to_pylist()
        write_table_atomic(failed, out / FAILURES / part_name(names))


def _trim_partners(out: Path, index: Index) -> None:
    """Partner parts (profiles, snapshots, fields, zones) keep only the runs their runs part
    holds."""
    kept: dict[str, set[str]] = {}
    for rid, entry in index.items():
        kept.setdefault(entry.part, set()).add(rid)
    for sub in PARTNERS:
        for path, table in _checked_tables(out / sub, ["run_id"]):
            extra = set(table["run_id"].to_pylist()) - kept.get(path.name, set())
            if not extra:
                continue
            if not kept.get(path.name):
                path.unlink()  # an orphan: its runs part never arrived
                continue
            whole = read_part(path)
            mask = pc.is_in(
                whole["run_id"], value_set=pa.array(sorted(kept[path.name]), pa.string())
            )
            write_table_atomic(whole.filter(mask), path)


def _quarantine_damaged(out: Path, stream) -> None:
    """Move every part that fails its full, checksummed read to ``quarantine/`` (a paired part
    takes its partners along: its runs must be recomputed together)."""
    damaged: dict[str, tuple[Path, str]] = {}
    for sub in (*PAIRED, FAILURES):
        for path in part_files(out / sub):
            try:
                if is_part(path):
                    read_part(path)
            except DAMAGE_ERRORS as exc:
                damaged[f"{sub}/{path.name}"] = (path, _first_line(exc))
    for path, reason in damaged.values():
        held = held_runs(path)
        partners = [out / sub / path.name for sub in PAIRED] if path.parent.name in PAIRED else []
        for victim in dict.fromkeys([path, *partners]):
            if victim.exists():
                target = out / QUARANTINE / victim.parent.name / victim.name
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(victim, target)
        recompute = "recomputed by this session" if path.parent.name in PAIRED else "kept aside"
        print(
            f"bandsweep: warning: {path.relative_to(out)} is damaged ({reason}): moved to "
            f"{QUARANTINE}/; it held {held}, {recompute}",
            file=stream,
            flush=True,
        )


def done_runs(out: Path, exclude_parts: Iterable[str] = ()) -> dict[str, int]:
    """``{run_id: seed}`` of the runs already done (ok or diverged), outside ``exclude_parts``."""
    table = read_parts(Path(out) / RUNS, columns=["run_id", "seed", "status"])
    if table is None:
        return {}
    excluded = set(exclude_parts)
    done = {}
    columns = (table[c].to_pylist() for c in ("run_id", "seed", "status", _PART))
    for rid, seed, status, part in zip(*columns, strict=True):
        if status in DONE_STATUSES and part not in excluded:
            done[rid] = seed
    return done

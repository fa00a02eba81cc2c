"""Resuming a sweep directory: :func:`reconcile` repairs what a crash left (one row per run,
damaged parts set aside) and says which runs are done."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import sys
import tomllib
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from bandsweep.sweep import ledger
from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    METADATA_KEY,
    PART_COLUMN,
    QUARANTINE,
    check_file,
    check_layout,
    checked_tables,
    first_line,
    held_runs,
    part_files,
    part_name,
    read_part,
    read_parts,
    remove_temporaries,
    write_part,
)
from bandsweep.sweep.schema import (
    DONE_STATUSES,
    FAILURES,
    PAIRED,
    PARTNERS,
    PROFILES,
    RUNS,
    SNAPSHOTS,
    STATUS_FAILED,
    STATUS_OK,
)
from bandsweep.sweep.write import Entry, Index, drop_rows


def reconcile(out: Path, stream=None) -> Index:
    """Bring a sweep directory back to one row per run, whatever happened before; returns the
    index of the runs table.

    Finishes or undoes what a crash left: hidden temporaries deleted; damaged parts (failed
    checksums, truncated) moved to ``quarantine/`` with their partners, named in a one-line
    warning with the runs they held (they are then not done, and are recomputed); where a run
    has several rows (an interrupted ``--force``, a second writer), the latest is kept; failed
    rows of older versions move to ``failures/``; partner rows are paired with their runs by
    run_id (:func:`_pair_partners`: a renamed, copied or swapped part loses nothing, orphans
    are deleted); a done run whose profiles or snapshots are missing is not done
    (``index.incomplete``) and is recomputed.
    """
    stream = sys.stderr if stream is None else stream
    check_layout(out)
    remove_temporaries(out)
    _quarantine_damaged(out, stream)
    index = Index()
    rows: dict[str, list[tuple]] = {}
    tables: dict[str, pa.Table] = {}
    for path, table in checked_tables(out / RUNS):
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
        # the runs rows only: their profiles may be the ones of the row kept (a copied part)
        drop_rows(out, part, run_ids, tables=(RUNS,))
    _pair_partners(out, index)
    _note_incomplete(out, index, tables, stream)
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
        write_part(failed, out / FAILURES / part_name(names))


def _pair_partners(out: Path, index: Index) -> None:
    """Partner parts (profiles, snapshots, fields, zones) are paired with the runs parts by
    run_id, never by file name alone: each done run's partner rows end in the partner part
    named as its runs part (moved there when a part was renamed, copied or swapped), the rows
    of runs the runs table does not hold (orphans of a kill between renames) are deleted.

    Rows are copied to where they belong before any is removed from where it was, so a crash
    in between leaves duplicates (removed by the next session), never a lost row.
    """
    for sub in PARTNERS:
        held = {path.name: set(t["run_id"].to_pylist()) for path, t in
                checked_tables(out / sub, ["run_id"])}  # fmt: skip
        keep: dict[str, set[str]] = {}
        moves: dict[str, dict[str, str]] = {}  # {target part: {run_id: source part}}
        for name, run_ids in sorted(held.items()):
            for rid in sorted(run_ids):
                entry = index.get(rid)
                if entry is None:
                    continue  # an orphan: no runs row points to it
                if entry.part == name:
                    keep.setdefault(name, set()).add(rid)
                elif rid not in held.get(entry.part, ()):
                    moves.setdefault(entry.part, {}).setdefault(rid, name)
        for target, sources in sorted(moves.items()):
            _copy_rows(out / sub, target, sources)
            keep.setdefault(target, set()).update(sources)
            held.setdefault(target, set()).update(sources)
        for name, run_ids in sorted(held.items()):
            kept = keep.get(name, set())
            if run_ids <= kept:
                continue
            path = out / sub / name
            if not kept:
                path.unlink()
                continue
            whole = read_part(path)
            mask = pc.is_in(whole["run_id"], value_set=pa.array(sorted(kept), pa.string()))
            write_part(whole.filter(mask), path)


def _copy_rows(directory: Path, target: str, sources: dict[str, str]) -> None:
    """Add to the part ``target`` (made if missing) the rows of each run_id from its source
    part, keeping every row it has."""
    path = directory / target
    pieces = [read_part(path)] if path.exists() else []
    by_source: dict[str, list[str]] = {}
    for rid, source in sources.items():
        by_source.setdefault(source, []).append(rid)
    for source, run_ids in sorted(by_source.items()):
        whole = read_part(directory / source)
        mask = pc.is_in(whole["run_id"], value_set=pa.array(sorted(run_ids), pa.string()))
        pieces.append(whole.filter(mask))
    write_part(pa.concat_tables(pieces, promote_options="permissive"), path)


def _note_incomplete(out: Path, index: Index, tables: dict[str, pa.Table], stream) -> None:
    """Done runs whose profiles, or snapshots their session recorded, are missing (a deleted
    part, ``profiles/`` gone) are not done: the session recomputes them, and says so."""
    profiles = _run_ids(out / PROFILES)
    snapshots = _run_ids(out / SNAPSHOTS)
    missing: dict[str, list[str]] = {}
    for name, table in tables.items():
        recorded = _recorded_snapshots(table)
        columns = (table["run_id"].to_pylist(), table["status"].to_pylist())
        for rid, status in zip(*columns, strict=True):
            entry = index.get(rid)
            if entry is None or entry.part != name:
                continue
            if rid not in profiles:
                missing.setdefault(rid, []).append(PROFILES)
            if recorded and status == STATUS_OK and rid not in snapshots:
                missing.setdefault(rid, []).append(SNAPSHOTS)
    if not missing:
        return
    index.incomplete |= set(missing)
    what = sorted({table for tables_ in missing.values() for table in tables_})
    shown = ", ".join(sorted(missing)[:5]) + (", ..." if len(missing) > 5 else "")
    print(
        f"bandsweep: warning: {len(missing)} done runs have no {' or '.join(what)} in {out} "
        f"({shown}): recomputed by this session",
        file=stream,
        flush=True,
    )


def _run_ids(directory: Path) -> set[str]:
    return {rid for _, t in checked_tables(directory, ["run_id"]) for rid in
            t["run_id"].to_pylist()}  # fmt: skip


def _recorded_snapshots(table: pa.Table) -> bool:
    """Whether the session that wrote a runs part recorded snapshots (the part's provenance
    has ``snapshot_steps``; an older version's has its sweep file's text, with ``snapshots``)."""
    try:
        provenance = json.loads((table.schema.metadata or {}).get(METADATA_KEY, b"{}"))
        if "snapshot_steps" in provenance:
            return bool(provenance["snapshot_steps"])
        text = provenance.get("sweep_text") or ""
        return bool(tomllib.loads(text).get("snapshots"))
    except (ValueError, AttributeError, TypeError):  # not ours to judge: nothing required
        return False


def _quarantine_damaged(out: Path, stream) -> None:
    """Move every part that fails :func:`check_file` (a failed checksum, a truncation, a
    schema or, against the ledger, bytes that are not the ones written) to ``quarantine/`` (a
    paired part takes its partners along: its runs must be recomputed together); then the
    ledger holds the hashes of the parts left, those of an older version's directory too."""
    hashes = ledger.recorded(out)
    damaged: dict[str, tuple[Path, str]] = {}
    present: dict[Path, str] = {}
    for sub in (*PAIRED, FAILURES):
        for path in part_files(out / sub):
            try:
                sha256 = check_file(path, hashes)
            except DAMAGE_ERRORS as exc:
                damaged[f"{sub}/{path.name}"] = (path, first_line(exc))
                continue
            if sha256 is not None:
                present[path] = sha256
    for path, reason in damaged.values():
        _set_aside(out, path, reason, stream)
    if hashes is not None or present:  # a new directory gets its ledger with its first part
        kept = [(p.parent.name, p.name, sha) for p, sha in present.items() if p.exists()]
        ledger.rewrite(out, kept)


def _set_aside(out: Path, path: Path, reason: str, stream) -> None:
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
    columns = (table[c].to_pylist() for c in ("run_id", "seed", "status", PART_COLUMN))
    for rid, seed, status, part in zip(*columns, strict=True):
        if status in DONE_STATUSES and part not in excluded:
            done[rid] = seed
    return done

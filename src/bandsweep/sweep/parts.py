"""Part files on disk: atomic checksummed writes, checked reads through the declared schemas,
the directory lock, and the clean-up of what a killed session left behind."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import re
import uuid
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from bandsweep.sweep import ledger
from bandsweep.sweep.schema import FAILURES, PAIRED, SCHEMAS, former_names, reading_schema

#: Where damaged parts are set aside, one subdirectory per table.
QUARANTINE = "quarantine"
TMP_PREFIX = ".tmp-"
#: Schema metadata key holding the provenance JSON in every part file; a Parquet file without
#: it is not one of bandsweep's parts.
METADATA_KEY = b"bandsweep"
#: Every part is written with CRC checksums on its pages, and every read verifies them: a bit
#: flip or a truncation is an error, never a silently different value.
WRITE_OPTIONS = {"write_page_checksum": True}
READ_OPTIONS = {"page_checksum_verification": True}
#: What pyarrow raises for a damaged file (bad magic, truncated, CRC mismatch, bad thrift).
DAMAGE_ERRORS = (pa.ArrowException, OSError, ValueError, EOFError)
PART_COLUMN = "_part"  # transient column naming the part a row was read from


class StoreError(RuntimeError):
    """A sweep directory that cannot be used as asked (in use, made with another seed,
    not writable, a damaged manifest), or a file that is not one of bandsweep's."""


class StoreWarning(UserWarning):
    """Something in a sweep directory was skipped or set aside (a damaged or foreign part)."""


def check_target(path: Path) -> None:
    """Refuse to replace anything but a regular file (a device, a directory, a FIFO)."""
    if path.exists() and not path.is_file():
        raise StoreError(f"{path} exists and is not a regular file: refusing to replace it")


def temporary_beside(path: Path) -> Path:
    """A hidden name beside ``path``, ``.tmp-<name>-<8 hex>``."""
    return path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A hidden temporary name beside ``path`` to write to, renamed onto ``path`` when the
    block ends and removed if it raises: a reader finds the old file or the whole new one,
    never a part of one. Never replaces a non-regular file."""
    check_target(path)
    tmp = temporary_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def parse_moment(value: Any, what: str) -> dt.datetime | None:
    """A timezone-aware ISO 8601 moment of a manifest or a part's provenance (None stays None);
    ValueError naming ``what`` for anything else."""
    if value is None:
        return None
    try:
        moment = dt.datetime.fromisoformat(value) if isinstance(value, str) else None
    except ValueError:
        moment = None
    if moment is None or moment.tzinfo is None:
        raise ValueError(f"{what} = {json.dumps(value)[:40]} is not an ISO 8601 time with a zone")
    return moment


def write_table_atomic(table: pa.Table, path: Path) -> Path:
    """Write a Parquet file (with page checksums) beside ``path``, flush it to disk, then
    rename it into place (:func:`replacing`)."""
    with replacing(path) as tmp:
        _write_synced(table, tmp)  # the rename must not outlive the data on a power cut
    return path


def write_part(table: pa.Table, path: Path) -> Path:
    """:func:`write_table_atomic` for a part of a sweep directory (``DIR/<table>/<name>``):
    its hash is recorded in the directory's ledger (:mod:`.ledger`) before the rename."""
    tmp = stage_part(table, path)
    try:
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def stage_part(table: pa.Table, path: Path) -> Path:
    """:func:`stage` for a part of a sweep directory, its hash recorded in the ledger."""
    tmp = stage(table, path)
    try:
        ledger.record(path.parent.parent, path.parent.name, path.name, ledger.file_digest(tmp))
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return tmp


def write_json_atomic(data: Any, path: Path) -> Path:
    """Write JSON beside ``path``, then rename it into place (:func:`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return path


def part_name(run_ids: Iterable[str]) -> str:
    """``part-<first run_id>-<uuid>.parquet``; the uuid keeps names unique across sessions."""
    return f"part-{min(run_ids)}-{uuid.uuid4().hex[:12]}.parquet"


def stage(table: pa.Table, path: Path) -> Path:
    """``table`` written, with page checksums and fsync, to a hidden name beside ``path``."""
    check_target(path)
    tmp = temporary_beside(path)
    try:
        _write_synced(table, tmp)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return tmp


def _write_synced(table: pa.Table, path: Path) -> None:
    with open(path, "wb") as fh:
        pq.write_table(table, fh, **WRITE_OPTIONS)
        fh.flush()
        os.fsync(fh.fileno())


def remove_parts(out: Path, names: Iterable[str]) -> None:
    """Delete parts (runs part first, so no run ever points at missing profiles)."""
    for name in names:
        for sub in PAIRED:
            with contextlib.suppress(FileNotFoundError):
                (out / sub / name).unlink()


#: The temporaries bandsweep writes: in a table's directory, a staged part
#: (``.tmp-<part>-<8 hex>``); in the sweep directory itself, the manifest's and a probe's.
_OWN_TEMPORARY = re.compile(re.escape(TMP_PREFIX) + r".+\.parquet-[0-9a-f]{8}")
_OWN_TOP_TEMPORARY = re.compile(
    re.escape(TMP_PREFIX) + r"(manifest\.json|parts\.sha256|probe)-[0-9a-f]{8}"
)


def check_layout(out: Path) -> None:
    """Refuse a sweep directory whose table directories are symbolic links or not directories.

    A session deletes, rewrites and moves files in them: through a link it would do so in
    another directory, among files it never wrote.
    """
    subs = [*PAIRED, FAILURES, QUARANTINE, *(f"{QUARANTINE}/{sub}" for sub in (*PAIRED, FAILURES))]
    for sub in subs:
        path = out / sub
        if path.is_symlink():
            raise StoreError(
                f"{path} is a symbolic link: bandsweep never follows a link out of a results "
                "directory; replace it with a directory (move the files it points to into it)"
            )
        if path.exists() and not path.is_dir():
            raise StoreError(
                f"{path} is not a directory: bandsweep keeps a table there; move it away"
            )


def remove_temporaries(out: Path) -> None:
    """Delete the temporaries a killed session left behind: only hidden partial files of the
    names bandsweep gives them, regular files in the sweep directory's own table directories
    (:func:`check_layout` refuses links first)."""
    for sub, pattern in [(sub, _OWN_TEMPORARY) for sub in (*PAIRED, FAILURES)] + [
        (".", _OWN_TOP_TEMPORARY)
    ]:
        directory = out / sub
        if not directory.is_dir() or (sub != "." and directory.is_symlink()):
            continue
        for entry in directory.iterdir():
            if pattern.fullmatch(entry.name) and entry.is_file() and not entry.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    entry.unlink()


@contextlib.contextmanager
def locked(out: Path):
    """Hold an exclusive lock on a sweep directory for the session's lifetime.

    The lock is ``flock`` on the directory itself, not on a file inside it: no stale or
    deleted file can fake it, and the operating system releases it even on kill -9.
    """
    try:
        import fcntl
    except ImportError:  # no flock (Windows): run unlocked
        out.mkdir(parents=True, exist_ok=True)
        yield
        return
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"{out} is in use by another bandsweep process") from None
        yield
    finally:
        os.close(fd)  # releases the lock


def check_writable(directory: Path, what: str = "output directory") -> None:
    """Refuse a directory that cannot be written (or created) before any work is done.

    A probe file is created and removed: permission bits alone say nothing for root, nor for
    an immutable or read-only file system.
    """
    directory = Path(directory)
    if str(directory) == "":
        raise StoreError(f"the {what} is empty: give a directory")
    existing = directory
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise StoreError(f"{what} {directory}: {existing} is not a directory")
    try:
        with open(existing / f"{TMP_PREFIX}probe-{uuid.uuid4().hex[:8]}", "xb") as fh:
            probe = Path(fh.name)
        probe.unlink(missing_ok=True)  # a session starting there may have removed it
    except OSError as exc:
        raise StoreError(
            f"{what} {directory}: cannot write in {existing} ({exc.strerror or exc})"
        ) from None


def part_files(directory: Path) -> list[Path]:
    """Visible ``*.parquet`` files of a part directory, sorted (hidden and ``_`` files skipped,
    as pyarrow's dataset discovery does)."""
    if not directory.is_dir():
        return []
    return sorted(
        p
        for p in directory.iterdir()
        if p.suffix == ".parquet" and not p.name.startswith((".", "_"))
    )


def read_part(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """One part as it was written, its page checksums verified (raises one of
    :data:`DAMAGE_ERRORS`, also for a part :func:`check_part` finds damaged)."""
    check_part(pq.read_schema(path), SCHEMAS.get(path.parent.name))
    return pq.read_table(path, columns=columns, **READ_OPTIONS)


def check_file(path: Path, hashes: dict[str, set[str]] | None) -> str | None:
    """Check a whole part file as a session's repair and ``bandsweep verify`` do: its pages
    against their checksums, its schema against its table's declared one (:func:`check_part`),
    and, when the sweep directory has a ledger (``hashes``, :func:`.ledger.recorded`), its
    bytes against the hashes recorded when its table's parts were written, which covers the
    footer too. Returns its sha256, or None for a Parquet file that is not bandsweep's; raises
    one of :data:`DAMAGE_ERRORS` for a damaged part."""
    data = pa.py_buffer(path.read_bytes())
    found = pq.read_schema(pa.BufferReader(data))
    if METADATA_KEY not in (found.metadata or {}):
        return None
    check_part(found, SCHEMAS.get(path.parent.name))
    pq.read_table(pa.BufferReader(data), **READ_OPTIONS)
    sha256 = ledger.digest(data)
    if hashes is not None and sha256 not in hashes.get(path.parent.name, ()):
        raise DamagedPart(HASH_MISMATCH)
    return sha256


#: Why a part whose bytes hash to none of the ledger's lines is damaged.
HASH_MISMATCH = (
    f"its bytes are not the ones bandsweep wrote: its sha256 is not in {ledger.HASHES} (a "
    "change the page checksums do not cover, in its footer: its schema or statistics)"
)


#: The columns a session tells runs apart and resumes by: a part of a table that declares one
#: but lacks it (a renamed column) is damaged, as a failed checksum is.
KEY_COLUMNS = ("run_id", "status", "seed")


class DamagedPart(ValueError):
    """A part that reads but cannot be one of bandsweep's as written (one of
    :data:`DAMAGE_ERRORS`)."""


def check_part(found: pa.Schema, declared: pa.Schema | None) -> None:
    """Raise :class:`DamagedPart` for a bandsweep part whose provenance is not a JSON object
    (a flipped bit) or whose ``force_since`` is not a time, or which lacks a key column of
    its ``declared`` schema; a file without bandsweep's metadata is left to the caller."""
    raw = (found.metadata or {}).get(METADATA_KEY)
    if raw is None:
        return
    try:
        provenance = json.loads(raw)
    except (ValueError, RecursionError):
        raise DamagedPart("its provenance (schema metadata) is not valid JSON") from None
    if not isinstance(provenance, dict):
        raise DamagedPart("its provenance (schema metadata) is not a JSON object")
    try:
        parse_moment(provenance.get("force_since"), "its provenance's force_since")
    except ValueError as exc:
        raise DamagedPart(str(exc)) from None
    if declared is not None:
        missing = [c for c in KEY_COLUMNS if c in declared.names and c not in found.names]
        if missing:
            raise DamagedPart(f"no {', '.join(map(repr, missing))} column")
        _check_columns(found, declared)


def _check_columns(found: pa.Schema, declared: pa.Schema) -> None:
    """Raise :class:`DamagedPart` for a schema that no version of bandsweep wrote: a column
    twice, or a declared column of another type (a null column, all nulls in a part of an
    older version, is read as the declared type). A column the table does not declare is an
    older version's, or a ratio key, and is kept; a renamed column (a flipped bit in a name)
    looks the same, and only the part's hash (:mod:`.ledger`) tells them apart."""
    names = found.names
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise DamagedPart(f"its schema has the column {twice[0]!r} twice")
    for f in found:
        at = declared.get_field_index(f.name)
        if at >= 0 and f.type != declared.field(at).type and not pa.types.is_null(f.type):
            raise DamagedPart(
                f"its column {f.name!r} is {f.type}, declared {declared.field(at).type}"
            )


_SCAN_FORMAT = ds.ParquetFileFormat(
    default_fragment_scan_options=ds.ParquetFragmentScanOptions(**READ_OPTIONS)
)


def read_declared(
    source: Path | pa.Buffer, schema: pa.Schema, columns: Sequence[str] | None = None
) -> pa.Table:
    """One part (a file, or its bytes read by :func:`snapshot`) read through its table's
    declared ``schema``, page checksums verified: the declared types, a declared column the
    part lacks (written by an older version) as nulls, and the part's undeclared columns
    (ratio keys, a column of an older version) kept, and a column renamed since it was written
    (:data:`~bandsweep.sweep.schema.FORMER_NAMES`) under its new name; its schema metadata
    (the provenance) is kept too."""
    if isinstance(source, Path):
        found = pq.read_schema(source)
        fragment = _SCAN_FORMAT.make_fragment(str(source), filesystem=pafs.LocalFileSystem())
    else:
        found = pq.read_schema(pa.BufferReader(source))
        fragment = _SCAN_FORMAT.make_fragment(pa.BufferReader(source))
    check_part(found, schema)
    former = former_names(schema, found)  # a part written before a column was renamed
    wanted = None if columns is None else [*columns, *(former[c] for c in columns if c in former)]
    table = fragment.to_table(schema=reading_schema(schema, found), columns=wanted)
    for name, old in former.items():  # the old column's values under the new name
        if name in table.column_names and old in table.column_names:
            at = table.schema.get_field_index(name)
            merged = pc.coalesce(table[name], table[old])  # rows of both versions (a merge)
            table = table.set_column(at, table.schema.field(at), merged).drop_columns([old])
    return table.replace_schema_metadata(found.metadata)


def is_part(path: Path) -> bool:
    """Whether a Parquet file is one of bandsweep's (its schema metadata says so)."""
    return METADATA_KEY in (pq.read_schema(path).metadata or {})


def checked_tables(
    directory: Path, columns: Sequence[str] | None = None, names: Iterable[str] | None = None
) -> Iterator[tuple[Path, pa.Table]]:
    """(path, table) of every readable bandsweep part of ``directory`` (or of those of its
    parts named in ``names``); damaged and foreign files are skipped with a one-line
    :class:`StoreWarning` (a session sets damaged parts aside and recomputes their runs)."""
    paths = part_files(directory)
    if names is not None:
        paths = [directory / name for name in sorted(names) if (directory / name).exists()]
    for path in paths:
        try:
            if not is_part(path):
                warnings.warn(
                    f"{path} is not a bandsweep part (no '{METADATA_KEY.decode()}' schema "
                    "metadata): ignored",
                    StoreWarning,
                    stacklevel=3,
                )
                continue
            declared = SCHEMAS.get(directory.name)
            if declared is None:
                table = read_part(path, columns)
            else:
                table = read_declared(path, declared, columns)
        except DAMAGE_ERRORS as exc:
            warnings.warn(
                f"{path} is damaged ({first_line(exc)}), skipped; it held {held_runs(path)}; "
                "run the sweep again to set it aside and recompute them",
                StoreWarning,
                stacklevel=3,
            )
            continue
        yield path, table


def read_parts(directory: Path, columns: Sequence[str] | None = None) -> pa.Table | None:
    """All readable parts of a directory as one table with a ``_part`` column; None when there
    are none.

    Every part is read through its table's declared schema (:func:`read_declared`): a part of
    an older version without a newer column has nulls there. The parts are read as
    :func:`read_snapshot` reads them: a session writing meanwhile hides no row.
    """
    wanted = None if columns is None else {directory: columns}
    return concat_parts(read_snapshot([directory], wanted)[directory])


def concat_parts(
    parts: Iterable[tuple[Path, pa.Table]], columns: Sequence[str] | None = None
) -> pa.Table | None:
    """Parts as one table (their ``columns``), with a ``_part`` column; None when none."""
    tables = [
        (table if columns is None else table.select(list(columns))).append_column(
            PART_COLUMN, pa.array([path.name] * len(table), pa.string())
        )
        for path, table in parts
    ]
    if not tables:
        return None
    return pa.concat_tables(tables, promote_options="permissive")


#: How many times a reader lists the directories again, reading the parts that changed since
#: the last listing, before it takes what it has (a session renames a chunk's parts
#: microseconds apart, and writes a chunk every few seconds at most).
SNAPSHOT_ROUNDS = 100


def _identity(st: os.stat_result) -> tuple[int, int, int, int]:
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def snapshot(directories: Sequence[Path]) -> list[tuple[Path, pa.Buffer | OSError]]:
    """The bytes of every part file of ``directories``, read so that a session writing
    meanwhile hides no row: the directories are listed again, and every file that is new or
    was replaced since it was read is read too, until a listing finds nothing new. What is
    read then holds every file as it was at that last listing, and may hold, besides, an
    older version of a file replaced meanwhile (a part before a rewrite that removed a run's
    older row), which the loaders' one row per run resolves. A session never removes a row
    before its replacement is in place, so no done run is missed. A file that cannot be read
    gives its error instead of its bytes."""
    Key = tuple[Path, tuple[int, int, int, int] | None]
    seen: dict[Key, pa.Buffer | OSError] = {}
    for _ in range(SNAPSHOT_ROUNDS):
        changed = False
        for directory in directories:
            for path in part_files(directory):
                try:
                    if (path, _identity(path.stat())) in seen:
                        continue
                    with open(path, "rb") as fh:
                        key: Key = (path, _identity(os.fstat(fh.fileno())))
                        data: pa.Buffer | OSError = pa.py_buffer(fh.read())
                except FileNotFoundError:  # removed since the listing: list again
                    changed = True
                    continue
                except OSError as exc:  # a directory named *.parquet, no permission
                    key, data = (path, None), exc
                changed = changed or key not in seen
                seen[key] = data
        if not changed:
            break
    return [(path, data) for (path, _), data in seen.items()]


def read_snapshot(
    directories: Sequence[Path], columns: Mapping[Path, Sequence[str]] | None = None
) -> dict[Path, list[tuple[Path, pa.Table]]]:
    """``{directory: [(path, table)]}`` of every readable bandsweep part of ``directories``
    from one :func:`snapshot`, each read through its table's declared schema and, when its
    sweep directory has a ledger, checked against it (a renamed column or a changed
    statistic), with only its directory's ``columns`` when given; damaged and foreign files
    are skipped with a one-line :class:`StoreWarning`.
    """
    sweeps = {directory.parent for directory in directories}
    before = {sweep: ledger.recorded(sweep) for sweep in sweeps}  # a rewrite may drop lines
    files = snapshot(directories)
    hashes = {sweep: _union(before[sweep], ledger.recorded(sweep)) for sweep in sweeps}
    tables: dict[Path, list[tuple[Path, pa.Table]]] = {directory: [] for directory in directories}
    for path, data in files:
        wanted = None if columns is None else columns.get(path.parent)
        table = _checked_bytes(path, data, hashes[path.parent.parent], wanted)
        if table is not None:
            tables[path.parent].append((path, table))
    return tables


def _union(*ledgers: dict[str, set[str]] | None) -> dict[str, set[str]] | None:
    known = [hashes for hashes in ledgers if hashes is not None]
    if not known:
        return None
    return {
        table: set().union(*(h.get(table, set()) for h in known)) for k in known for table in k
    }


def _checked_bytes(
    path: Path,
    data: pa.Buffer | OSError,
    hashes: dict[str, set[str]] | None,
    columns: Sequence[str] | None = None,
) -> pa.Table | None:
    """One file of a :func:`snapshot` as a checked table, or None (with a warning)."""
    try:
        if isinstance(data, OSError):
            raise data
        found = pq.read_schema(pa.BufferReader(data))
        if METADATA_KEY not in (found.metadata or {}):
            warnings.warn(
                f"{path} is not a bandsweep part (no '{METADATA_KEY.decode()}' schema "
                "metadata): ignored",
                StoreWarning,
                stacklevel=4,
            )
            return None
        declared = SCHEMAS.get(path.parent.name)
        if declared is None:
            table = pq.read_table(pa.BufferReader(data), columns=columns, **READ_OPTIONS)
        else:
            table = read_declared(data, declared, columns)
        if hashes is not None and ledger.digest(data) not in hashes.get(path.parent.name, ()):
            raise DamagedPart(HASH_MISMATCH)
    except DAMAGE_ERRORS as exc:
        warnings.warn(
            f"{path} is damaged ({first_line(exc)}), skipped; it held {held_runs(path)}; "
            "run the sweep again to set it aside and recompute them",
            StoreWarning,
            stacklevel=4,
        )
        return None
    return table


def first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def held_runs(path: Path) -> str:
    """The runs a (possibly damaged) part held, read from it or from its partner parts."""
    out = path.parent.parent
    for candidate in [path] + [out / sub / path.name for sub in PAIRED if sub != path.parent.name]:
        try:
            run_ids = sorted(set(read_part(candidate, ["run_id"])["run_id"].to_pylist()))
        except (*DAMAGE_ERRORS, KeyError):
            continue
        return f"{len(run_ids)} runs: {', '.join(run_ids)}"
    first = path.name.split("-")[1] if path.name.count("-") >= 2 else "?"
    return f"runs from {first} on (their ids are unreadable)"


def single_profiles_path(runs_file: Path) -> Path:
    """Where ``simulate --out run.parquet`` puts the profiles: ``run.profiles.parquet``."""
    return runs_file.with_name(f"{runs_file.stem}.profiles{runs_file.suffix}")


def provenance_of(path: str | Path) -> dict[str, Any]:
    """The provenance stored in a Parquet part's schema metadata."""
    metadata = pq.read_schema(path).metadata or {}
    return json.loads(metadata.get(METADATA_KEY, b"{}"))

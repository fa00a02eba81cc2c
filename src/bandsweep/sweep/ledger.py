"""The sha256 of every part as it was written, in ``DIR/parts.sha256``.

Parquet's page checksums cover the pages' data, not the footer (the schema, the column names,
the statistics that filtered reads skip row groups by): one flipped bit there renames a column
or drops rows from a filtered read, and every page still verifies. A part's whole-file hash is
appended here before the part is renamed into place, so every part a session writes is in the
ledger whatever kills it; a part whose bytes hash to none of its table's lines was changed
after it was written. Lines are ``<sha256 hex>  <table>/<part name>`` (the format of
``sha256sum``); a part is checked by its content, not its name, so a part renamed or copied by
hand still verifies. A session's repair rewrites the ledger with the hashes of the parts
present; a directory without one (written by an older version) has its parts' hashes recorded
by its next session.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import uuid
from collections.abc import Iterable
from pathlib import Path

from bandsweep.sweep.schema import FAILURES, PAIRED

#: The ledger's file name, in the sweep directory itself.
HASHES = "parts.sha256"
_LINE = re.compile(r"([0-9a-f]{64})  ([A-Za-z_]+)/(\S+)")


def digest(data: bytes | memoryview) -> str:
    """The sha256 of a part's bytes, in hex."""
    return hashlib.sha256(data).hexdigest()


def file_digest(path: Path) -> str:
    """The sha256 of a file, in hex."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def record(out: Path, table: str, name: str, sha256: str) -> None:
    """Append one part's hash to the ledger of ``out``, flushed to disk (before the part is
    renamed into place: the rename must not outlive its line on a power cut)."""
    path = Path(out) / HASHES
    if not path.exists():  # the parts already there (an older version's) are the ones written
        rewrite(out, _present(Path(out)))
    with open(path, "ab") as fh:
        if fh.tell() and not _ends_with_newline(path):  # a line torn by a kill stays alone
            fh.write(b"\n")
        fh.write(f"{sha256}  {table}/{name}\n".encode())
        fh.flush()
        os.fsync(fh.fileno())


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) == b"\n"


def _present(out: Path) -> list[tuple[str, str, str]]:
    """(table, name, sha256) of every part file in the table directories of ``out``."""
    return [
        (sub, path.name, file_digest(path))
        for sub in (*PAIRED, FAILURES)
        if (out / sub).is_dir() and not (out / sub).is_symlink()
        for path in sorted((out / sub).glob("*.parquet"))
        if not path.name.startswith((".", "_")) and path.is_file()
    ]


def recorded(out: Path) -> dict[str, set[str]] | None:
    """``{table: {sha256}}`` of the ledger of ``out``; None when there is none (a directory
    of an older version). Lines that do not parse (a torn or damaged line) are skipped: the
    parts they named then fail to verify, and are recomputed rather than trusted."""
    try:
        text = (Path(out) / HASHES).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return None
    hashes: dict[str, set[str]] = {}
    for line in text.splitlines():
        match = _LINE.fullmatch(line.strip())
        if match:
            hashes.setdefault(match[2], set()).add(match[1])
    return hashes


def rewrite(out: Path, entries: Iterable[tuple[str, str, str]]) -> None:
    """Replace the ledger of ``out`` atomically by the lines of ``entries``, (table, part
    name, sha256): a session's repair keeps the hashes of the parts present, no stale ones."""
    path = Path(out) / HASHES
    lines = "".join(f"{sha}  {table}/{name}\n" for table, name, sha in sorted(entries))
    tmp = path.with_name(f".tmp-{HASHES}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(lines)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()

"""``bandsweep verify DIR``: every part of a sweep directory checked as its writer left it,
before the tables are read with other tools (which verify neither the page checksums nor the
footer)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bandsweep.sweep import ledger
from bandsweep.sweep.parts import (
    DAMAGE_ERRORS,
    METADATA_KEY,
    StoreError,
    check_file,
    check_layout,
    first_line,
    part_files,
)
from bandsweep.sweep.schema import FAILURES, PAIRED, RUNS


@dataclass
class Verdict:
    """What :func:`verify` found: the parts checked, one line per bad one, and whether the
    directory has a ledger of hashes (an older version's has none: its parts' footers are
    then not checked)."""

    checked: int = 0
    bad: list[str] = field(default_factory=list)
    hashed: bool = True


def verify(out: str | Path) -> Verdict:
    """Check every part of the sweep directory ``out`` (:func:`~.parts.check_file`: page
    checksums, schema, and its whole-file sha256 against ``parts.sha256``); a Parquet file
    that is not bandsweep's is a bad part too, since other tools read it with the table.

    Raises
    ------
    StoreError
        ``out`` is not a sweep directory, or one of its table directories is a link or a file.
    """
    out = Path(out)
    if not (out / RUNS).is_dir():
        raise StoreError(f"{out} is not a sweep directory (no {RUNS}/ inside)")
    check_layout(out)
    hashes = ledger.recorded(out)
    verdict = Verdict(hashed=hashes is not None)
    for sub in (*PAIRED, FAILURES):
        for path in part_files(out / sub):
            problem = _problem(path, hashes, out)
            verdict.checked += problem != "gone"
            if problem not in (None, "gone"):
                verdict.bad.append(f"{path}: {problem}")
    return verdict


def _problem(path: Path, hashes: dict[str, set[str]] | None, out: Path) -> str | None:
    """What is wrong with one part (None: nothing; "gone": replaced or removed meanwhile)."""
    for fresh in (False, True):  # a session may write meanwhile: its hash is recorded first
        try:
            if check_file(path, ledger.recorded(out) if fresh else hashes) is None:
                return (f"not a bandsweep part (no '{METADATA_KEY.decode()}' schema metadata), "
                        "yet other tools read it as a part of the table")  # fmt: skip
            return None
        except FileNotFoundError:
            return "gone"
        except DAMAGE_ERRORS as exc:
            problem = f"damaged ({first_line(exc)})"
    return problem

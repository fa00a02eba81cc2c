"""Provenance and the manifest: versions and git commit, timestamps, and ``manifest.json``."""

from __future__ import annotations

import datetime as dt
import functools
import json
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from bandsweep._version import __version__
from bandsweep.sweep.parts import StoreError, parse_moment, write_json_atomic

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "bandsweep-sweep/1"


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """``git rev-parse HEAD`` of the package's source tree, or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() or None


def versions() -> dict[str, str | None]:
    """Versions of bandsweep and the libraries that decide its numbers."""
    import emcee
    import numba
    import scipy

    return {
        "bandsweep": __version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,  # the fits (the golden digests hash their output)
        "emcee": emcee.__version__,  # the errors' autocorrelation times
        "pyarrow": pa.__version__,
        "python": sys.version.split()[0],
        "git_commit": git_commit(),
    }


def utc_now() -> dt.datetime:
    """The current time, timezone-aware UTC."""
    return dt.datetime.now(dt.UTC)


def isoformat(moment: dt.datetime | None) -> str | None:
    """ISO 8601 text to the second (None stays None), for the manifest."""
    return None if moment is None else moment.isoformat(timespec="seconds")


def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of a sweep directory (an empty one if there is none yet).

    Raises
    ------
    StoreError
        The manifest is not a readable JSON object (it is never overwritten then: move it
        aside and run again, bandsweep rebuilds what it needs from the parts).
    """
    path = Path(out) / MANIFEST
    if not path.exists():
        return {
            "format": MANIFEST_FORMAT,
            "sessions": [],
            "superseded_parts": [],
            "sweep_files": {},
        }
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        _check_shape(manifest)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        if isinstance(exc, RecursionError):
            reason = "nested too deeply"
        raise StoreError(
            f"{path} is damaged ({reason}): move it aside and run again (the results are "
            "in the parts; a new manifest is started)"
        ) from None
    return manifest


def _check_shape(manifest: Any) -> None:
    """Raise ValueError, naming the key, for a manifest whose keys a session reads are not of
    the shape a session writes (valid JSON edited or damaged by hand)."""
    if not isinstance(manifest, dict):
        raise ValueError(f"a JSON {type(manifest).__name__}, not an object")
    sessions = manifest.setdefault("sessions", [])
    if not isinstance(sessions, list):
        raise ValueError(f"'sessions' = {_short(sessions)} is not a list")
    for n, session in enumerate(sessions):
        if not isinstance(session, dict):
            raise ValueError(f"'sessions'[{n}] = {_short(session)} is not an object")
        if not isinstance(session.get("versions", {}), dict):
            raise ValueError(f"'sessions'[{n}].versions = {_short(session['versions'])} "
                             "is not an object")  # fmt: skip
    superseded = manifest.setdefault("superseded_parts", [])
    if not isinstance(superseded, list) or not all(isinstance(s, str) for s in superseded):
        raise ValueError(f"'superseded_parts' = {_short(superseded)} is not a list of names")
    parse_moment(manifest.get("force_since"), "'force_since'")
    owner = manifest.get("force_sweep")
    if owner is not None and not isinstance(owner, str):
        raise ValueError(f"'force_sweep' = {_short(owner)} is not a sha256")
    texts = manifest.setdefault("sweep_files", {})
    if not isinstance(texts, dict) or not all(isinstance(t, str) for t in texts.values()):
        raise ValueError(f"'sweep_files' = {_short(texts)} is not an object of texts")


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def write_manifest(out: Path, manifest: Mapping[str, Any]) -> None:
    """Replace the manifest of a sweep directory atomically."""
    write_json_atomic(dict(manifest), Path(out) / MANIFEST)

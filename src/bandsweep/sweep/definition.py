"""What a sweep is: its types (:class:`Sweep`, :class:`Axis`, :class:`Run`), and each run's
content-addressed ``run_id`` and the seed derived from it.

A run is identified by :func:`run_id` and seeded by :func:`run_seed`, so results never depend on
the order, the worker or on other points of the grid.
"""

from __future__ import annotations

import difflib
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bandsweep.engine.params import DEFAULT_ERR_TARGET, Params, field_names

if TYPE_CHECKING:
    from bandsweep.sweep.adaptive import AdaptiveSpec

TOP_LEVEL_KEYS = (
    "name", "description", "seed", "replicates", "snapshots", "base", "grid", "zip", "adaptive"
)  # fmt: skip
#: ``A_over_B = r`` sets field A to ``r * B``.
RATIO_SEPARATOR = "_over_"
#: Bumped when the canonical form hashed by :func:`run_id` changes (it changes every run_id).
#: A name, not a module path: it stays "bandsweep.run/1" wherever the code lives.
RUN_ID_SCHEME = "bandsweep.run/1"
RUN_ID_HEX_CHARS = 16
#: Fields left out of a square-lattice run's canonical form (their values are fixed there).
SQUARE_ONLY_DEFAULTS = ("lattice", "nz", "components")
#: Fields that came later, left out of the canonical form at the value that reproduces the
#: physics from before they existed: those run_ids (and result directories) stay valid, and a
#: run at the new default static friction ("hold") gets a run_id of its own.
LATER_FIELDS_OMITTED_AT = {
    "static_friction": "printed",
    "static_slip": "reversible",
    "kappa": 1.0,
    "geometry": "couette",
    "strip_width": 0,
    "face_average": "line",
    "max_steps": 0,
    "err_target": DEFAULT_ERR_TARGET,
}


class SweepError(ValueError):
    """A mistake in a sweep file; the message names the file, the key and the value."""


#: Longest sweep name: figure files add a suffix (``-lattices.png``) within a file system's 255.
MAX_NAME_CHARS = 200


def unsafe_name_reason(name: str) -> str | None:
    """Why ``name`` cannot be a sweep's name, or None if it is a safe file name.

    The name becomes part of file names (``bandsweep figures`` writes ``<name>-profiles.png``),
    so it must stay one file name inside the output directory: no path separator, not ``.`` or
    ``..``, not hidden, no control character, not empty and not too long.
    """
    if not name.strip():
        return "is empty"
    if "/" in name or "\\" in name:
        return "holds a path separator"
    if name.startswith("."):
        return "starts with '.'"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        return "holds a control character"
    if len(name) > MAX_NAME_CHARS:
        return f"is longer than {MAX_NAME_CHARS} characters"
    return None


def safe_name(name: str) -> str:
    """``name`` made a safe file name (see :func:`unsafe_name_reason`): each unsafe character
    becomes ``_``. For names from elsewhere than a checked sweep file (an edited manifest)."""
    cleaned = "".join("_" if c in "/\\" or ord(c) < 32 or ord(c) == 127 else c for c in name)
    cleaned = cleaned.lstrip(".")[:MAX_NAME_CHARS].strip() or "sweep"
    return cleaned


@dataclass(frozen=True)
class Axis:
    """One axis of the cross product: a ``[grid]`` list, or a ``[[zip]]`` group of tied lists."""

    where: str  # "[grid]" or "[[zip]] #2"
    keys: tuple[str, ...]
    points: tuple[tuple[Any, ...], ...]  # one tuple of values (aligned with keys) per point


@dataclass(frozen=True)
class Sweep:
    """A parsed, checked sweep file (before expansion into runs)."""

    path: Path
    text: str
    name: str
    description: str
    root_seed: int
    replicates: int
    base: dict[str, Any]
    axes: tuple[Axis, ...]
    #: Steps at which every run records its vx, vy and psi fields (``snapshots = [...]``).
    snapshot_steps: tuple[int, ...] = ()
    #: The ``[adaptive]`` section: dimensions whose points a learner chooses (None: a grid).
    adaptive: AdaptiveSpec | None = None

    @property
    def sha256(self) -> str:
        """sha256 of the file's text, as recorded in the provenance."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def swept_keys(self) -> tuple[str, ...]:
        """The keys the file varies, as written (ratio keys included)."""
        return tuple(key for axis in self.axes for key in axis.keys)

    @property
    def ratio_keys(self) -> tuple[str, ...]:
        """The ratio keys (``A_over_B``) used anywhere in the file, in order of appearance."""
        keys = [*self.base, *self.swept_keys, *(self.adaptive.keys if self.adaptive else ())]
        return tuple(key for key in keys if RATIO_SEPARATOR in key)


@dataclass(frozen=True)
class Run:
    """One row of the run table: what a run is, before it runs."""

    run_id: str
    replicate: int
    seed: int
    params: Params
    ratios: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        """The row as a flat dict: run_id, replicate, seed, Params fields, ratio columns."""
        values = self.params.to_dict()
        values.pop("seed")
        return {"run_id": self.run_id, "replicate": self.replicate, "seed": self.seed, **values}


# -- run_id and seed ------------------------------------------------------------------------------
def canonical_json(params: Params, replicate: int) -> str:
    """The text hashed into a run_id: resolved Params fields except ``seed``, and the replicate.

    Keys are sorted, floats are written with ``repr`` (shortest round-trip form, so 0.1 and
    0.1000001 differ while 1 and 1.0 of a float field are the same value), ints as ints.
    """
    values = params.to_dict()
    values.pop("seed")
    if values["lattice"] == "square":
        # the lattice fields came after the square lattice's run_ids were fixed: leaving their
        # square values out keeps those run_ids (and resumable result directories) valid
        for name in SQUARE_ONLY_DEFAULTS:
            values.pop(name)
    for name, legacy in LATER_FIELDS_OMITTED_AT.items():
        if values[name] == legacy:
            values.pop(name)
    payload = {"params": values, "replicate": int(replicate), "scheme": RUN_ID_SCHEME}
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(params: Params, replicate: int) -> str:
    """Content address of a run: the first 16 hex digits of sha256(:func:`canonical_json`)."""
    digest = hashlib.sha256(canonical_json(params, replicate).encode()).hexdigest()
    return digest[:RUN_ID_HEX_CHARS]


def run_seed(root_seed: int, run_id: str) -> int:
    """The 64-bit seed of a run, from the sweep's root seed and the run's own identity.

    ``SeedSequence(entropy=root_seed, spawn_key=(high 32 bits, low 32 bits of the run_id))``
    generates two 32-bit words, combined as ``words[0] << 32 | words[1]``. Because the spawn key
    is the run_id, a run keeps its seed whatever the worker, the order, or the other points of
    the grid.
    """
    spawn_key = (int(run_id[:8], 16), int(run_id[8:16], 16))
    words = np.random.SeedSequence(entropy=root_seed, spawn_key=spawn_key).generate_state(
        2, dtype=np.uint32
    )
    return (int(words[0]) << 32) | int(words[1])


def suggest(key: str, candidates) -> str:
    """`` (did you mean 'x'?)`` for the candidate closest to a mistyped ``key``, or ``""``."""
    candidates = list(candidates)
    folded = {c.lower(): c for c in candidates}
    if key.lower() in folded:
        return f" (did you mean {folded[key.lower()]!r}?)"
    close = difflib.get_close_matches(key, candidates, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def swept_parameters(runs) -> list[str]:
    """The parameters a sweep varies: Params columns with more than one value.

    A parameter set through a ratio key (``F2`` from ``F2_over_F1``) is replaced by the ratio
    column, the quantity the sweep file was written in.
    """
    names = [n for n in field_names() if n != "seed" and n in runs and runs[n].nunique() > 1]
    for column in runs.columns:
        target = column.partition(RATIO_SEPARATOR)[0]
        if RATIO_SEPARATOR in column and target in names and runs[column].nunique() > 1:
            names[names.index(target)] = column
    return names

"""Model parameters: one frozen, validated record per simulation.

Every field keeps the paper's symbol where it has one (``F1``, ``k_f``, ``c1`` ...). The
model presets and the readings of ambiguous equations are described in ``docs/model.md``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import dataclass
from typing import Any, cast

from bandsweep.engine.params_help import FIELD_HELP

MODELS = ("complete", "complete-literal", "simple")
PENALTIES = ("gradient", "printed")
TRANSPORTS = ("log1p", "threshold")
LATTICES = ("square", "cubic")
COMPONENTS = ("all", "planar")
STATIC_FRICTIONS = ("hold", "printed")
STATIC_SLIPS = ("reversible", "permanent")
GEOMETRIES = ("couette", "split-bottom")
FACE_AVERAGES = ("line", "plane", "isotropic")
#: Fields whose default depends on the geometry: the split-bottom cell's lines couple across z
#: only with face averages over the face's plane (docs/model.md, departure 12), the Couette
#: cell keeps the results of the paper's 2D rule.
GEOMETRY_DEFAULTS: dict[str, dict[str, str]] = {
    "face_average": {"couette": "line", "split-bottom": "plane"},
}

# Coefficients a preset supplies when the user leaves them unset. The simple model (eqs 2-6)
# has no friction and no density term, and no static friction either: section 4b introduces it
# with the complete model ("in order to take into account the effects of static friction in
# the boundaries ... we propose a new model"). The complete model (eqs 7-11) uses the paper's
# values and F0 = 0.1.
PRESET_DEFAULTS: dict[str, dict[str, float]] = {
    "simple": {"c1": 0.0, "c2": 0.0, "F0": 0.0},
    "complete": {"c1": 0.03, "c2": 0.1, "F0": 0.1},
    "complete-literal": {"c1": 0.03, "c2": 0.1, "F0": 0.1},
}

#: The band position's error an extended run (``max_steps``) must reach, in units of the gap:
#: half a percent, a sixth of a row at ny = 32.
DEFAULT_ERR_TARGET = 0.005

MIN_NX = 3  # j-1 and j+1 must be distinct cells on the periodic axis
MIN_NY = 8  # two glued wall rows plus enough interior rows to fit a band profile
MIN_NZ = 3  # k-1 and k+1 distinct, as for nx (planar cubic lattices may be 1 cell thick)
MAX_CELLS = 1 << 26
MAX_SEED = (1 << 64) - 1
#: Largest kappa: the penalty of a full density step, c2 e^kappa, is already 15 paper wall
#: forces at kappa = 5 (c2 = 0.1), and runs at kappa = 8 and 10 diverge (16 x 16).
MAX_KAPPA = 5.0
#: Smallest wall force F1 or F2 other than 0. A glued wall row moves at K ln(1 + 2 k_f F),
#: computed from 1 + 2 k_f F, which is exactly 1 (the wall at rest, ``wall_speed`` 0 and a
#: run that fails after it has run) once 2 k_f F < 2**-53 = 1.1e-16. At the smallest k_f
#: (1e-3) a force of 1e-12 keeps 2 k_f F at 2e-15, 18 times that; smaller forces are 0.
MIN_WALL_FORCE = 1e-12


class ParamsError(ValueError):
    """A bad Params value; ``field`` names the field it is about (its message starts with
    ``field=value``), so that callers (the CLI, sweep files) point at it without parsing."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def _field_kinds() -> dict[str, str]:
    """'int', 'float' or 'str' per field, from the resolved type hints (``int | None`` is int)."""
    kinds = {}
    for name, hint in typing.get_type_hints(Params).items():
        args = typing.get_args(hint) or (hint,)
        kinds[name] = next((k.__name__ for k in (int, float, str) if k in args), "")
    return kinds


@dataclass(frozen=True)
class Params:
    """Parameters of one run of the arch model.

    Every field's one line of help is in :data:`bandsweep.engine.params_help.FIELD_HELP` (the one
    text the CLI, docs/model.md's parameter table and the list below show), its unit, range
    and the reason for the range in docs/model.md's "Parameters". Forces (F1, F2, F0, sigma,
    c1, c2) are in the unit the walls are driven in.

    ``c1``, ``c2`` and ``F0`` default to the preset's values (0 for ``simple``, which has no
    friction of either kind; 0.03, 0.1 and 0.1 for the complete presets); an explicit value
    overrides the preset. ``nz`` defaults to ``nx`` on the cubic lattice (1 on the square
    one), ``F2`` to 1 (0 in the split-bottom cell: its resting part) and ``strip_width`` to
    ``nz // 2`` in the split-bottom cell (0 otherwise).

    Fields
    """

    lattice: str = "square"
    nx: int = 32
    ny: int = 32
    nz: int | None = None
    components: str = "all"
    face_average: str | None = None
    geometry: str = "couette"
    strip_width: int | None = None
    steps: int = 20000
    warmup: int = 10000
    max_steps: int = 0
    err_target: float = DEFAULT_ERR_TARGET
    model: str = "complete"
    penalty: str = "gradient"
    transport: str = "log1p"
    F1: float = 1.0
    F2: float | None = None
    F0: float | None = None
    static_friction: str = "hold"
    static_slip: str = "reversible"
    sigma: float = 0.01
    sigma_psi: float = 0.01
    K: float = 0.1
    k_f: float = 20.0
    c1: float | None = None
    c2: float | None = None
    alpha: float = 1.0
    beta: float = 1.0
    epsilon: float = 1.0
    kappa: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        # What the caller left for the preset, the lattice or the geometry to fill in: kept
        # apart from the resolved values, so that replace() fills them in again for the new
        # model (scikit-learn's rule: the constructor keeps its inputs). Not a field: it is
        # neither compared nor hashed nor part of to_dict, run ids or tables.
        unset = frozenset(f.name for f in fields() if getattr(self, f.name) is None)
        object.__setattr__(self, "_unset", unset)
        self._check_choices()
        self._resolve_lattice()
        for name, value in PRESET_DEFAULTS[self.model].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        self._coerce_and_check()

    # -- validation -------------------------------------------------------------------------
    def _check_choices(self) -> None:
        for name, allowed in (
            ("model", MODELS),
            ("penalty", PENALTIES),
            ("transport", TRANSPORTS),
            ("lattice", LATTICES),
            ("components", COMPONENTS),
            ("static_friction", STATIC_FRICTIONS),
            ("static_slip", STATIC_SLIPS),
            ("geometry", GEOMETRIES),
            ("face_average", FACE_AVERAGES),
        ):
            value = getattr(self, name)
            if value is None and name in GEOMETRY_DEFAULTS:
                continue  # resolved with the geometry
            if value not in allowed:
                raise ParamsError(
                    name, f"{name}={value!r} is not valid: choose one of {', '.join(allowed)}"
                )

    def _resolve_lattice(self) -> None:
        if self.nz is not None:  # a type error first, before what the value means
            object.__setattr__(self, "nz", _as_int("nz", self.nz))
        if self.lattice == "square":
            if self.nz not in (None, 1):
                raise ParamsError(
                    "nz",
                    f"nz={self.nz!r} applies only to lattice='cubic' (a square lattice has nz=1; "
                    "a sweep that crosses lattices ties nz to lattice in a [[zip]])",
                )
            if self.components != "all":
                raise ParamsError(
                    "components", f"components={self.components!r} applies only to lattice='cubic'"
                )
            if self.face_average not in (None, "line"):
                raise ParamsError(
                    "face_average",
                    f"face_average={self.face_average!r} applies only to lattice='cubic'",
                )
            object.__setattr__(self, "nz", 1)
        elif self.face_average in ("plane", "isotropic") and self.components != "all":
            raise ParamsError(
                "face_average",
                f"face_average={self.face_average!r} needs components='all' (it couples the "
                "square lattice's four faces to the front, back and z faces)",
            )
        elif self.nz is None:
            object.__setattr__(self, "nz", self.nx)
        self._resolve_geometry()

    def _resolve_geometry(self) -> None:
        if self.face_average is None:
            object.__setattr__(
                self, "face_average", GEOMETRY_DEFAULTS["face_average"][self.geometry]
            )
        if self.strip_width is not None:
            object.__setattr__(self, "strip_width", _as_int("strip_width", self.strip_width))
        if self.geometry == "couette":
            if self.strip_width not in (None, 0):
                raise ParamsError(
                    "strip_width",
                    f"strip_width={self.strip_width!r} applies only to geometry='split-bottom'",
                )
            object.__setattr__(self, "strip_width", 0)
            if self.F2 is None:
                object.__setattr__(self, "F2", 1.0)
            return
        if self.lattice != "cubic":
            raise ParamsError(
                "geometry",
                f"geometry={self.geometry!r} needs lattice='cubic' (the split runs across z, "
                f"which the {self.lattice!r} lattice does not have)",
            )
        if self.components != "all":
            raise ParamsError(
                "components",
                f"components={self.components!r} cannot run geometry='split-bottom': the shear "
                "zone crosses z, and 'planar' has no z coupling",
            )
        if self.F2 is None:
            object.__setattr__(self, "F2", 0.0)
        nz, width = cast(int, self.nz), self.strip_width
        if width is None:
            object.__setattr__(self, "strip_width", nz // 2)
        elif not 1 <= width <= nz - 1:
            raise ParamsError(
                "strip_width",
                f"strip_width={width} must be between 1 and nz-1={nz - 1}: the bottom "
                "needs a moving strip and a part at rest",
            )

    def _coerce_and_check(self) -> None:
        for name, kind in FIELD_KINDS.items():
            value = getattr(self, name)
            if kind == "int":
                object.__setattr__(self, name, _as_int(name, value))
            elif kind == "float":
                object.__setattr__(self, name, _as_float(name, value))
        _at_least("nx", self.nx, MIN_NX)
        _at_least("ny", self.ny, MIN_NY)
        if self.lattice == "cubic":
            _at_least("nz", cast(int, self.nz), 1 if self.components == "planar" else MIN_NZ)
        if self.cells > MAX_CELLS:
            raise ParamsError(
                "nx",
                f"nx*ny*nz={self.cells} is too large (at most {MAX_CELLS} cells)"
                if self.lattice == "cubic"
                else f"nx*ny={self.cells} is too large (at most {MAX_CELLS} cells)",
            )
        _at_least("steps", self.steps, 1)
        _at_least("warmup", self.warmup, 0)
        if self.warmup >= self.steps:
            raise ParamsError(
                "warmup",
                f"warmup={self.warmup} must be smaller than steps={self.steps}: "
                "no step would be left to average",
            )
        self._check_extension()
        for name, bounds in RANGES.items():
            _in_range(name, getattr(self, name), *bounds)
        for name in ("F1", "F2"):
            force = cast(float, getattr(self, name))
            if 0 < force < MIN_WALL_FORCE:
                raise ParamsError(
                    name,
                    f"{name}={force!r} must be 0 or at least {MIN_WALL_FORCE:g}: below, the "
                    f"wall's rate K ln(1 + 2 k_f {name}) rounds to 0",
                )
        if self.F1 == 0 and self.F2 == 0:
            raise ParamsError(
                "F1",
                "F1=0 and F2=0: at least one wall must be driven"
                if self.geometry == "couette"
                else "F1=0 and F2=0: the strip (F1) or the rest of the bottom (F2) must be driven",
            )
        if not 0 <= self.seed <= MAX_SEED:
            raise ParamsError("seed", f"seed={self.seed} must be an integer in [0, 2**64 - 1]")
        for name, kind in FIELD_KINDS.items():  # after the checks: their messages say -0.0
            if kind == "float":  # -0.0 is 0.0: one physics, one run_id (no other value changes)
                object.__setattr__(self, name, getattr(self, name) + 0.0)

    def _check_extension(self) -> None:
        if self.max_steps and self.max_steps <= self.steps:
            raise ParamsError(
                "max_steps",
                f"max_steps={self.max_steps} must be 0 (a run of fixed length) or more than "
                f"steps={self.steps} (the length a run may be extended to until it converges)",
            )
        if self.max_steps < 0:
            raise ParamsError("max_steps", f"max_steps={self.max_steps} must be 0 or positive")
        if not self.max_steps and self.err_target != DEFAULT_ERR_TARGET:
            raise ParamsError(
                "err_target",
                f"err_target={self.err_target!r} applies only to a run that may be extended "
                "(max_steps > steps)",
            )

    # -- conversions ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The resolved parameters as a plain dict, in field order."""
        return {f.name: getattr(self, f.name) for f in fields()}

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed, validated and resolved again.

        A field that this record's preset, lattice or geometry filled in (``c1``, ``c2``,
        ``F0``, ``F2``, ``nz``, ``face_average``, ``strip_width`` left unset) is filled in
        again for the new values: ``Params().replace(model="simple")`` has the simple model's
        ``c1 = c2 = F0 = 0``, not the complete model's. A value the caller gave is kept.
        """
        values = self.to_dict()
        for name in getattr(self, "_unset", ()):
            if name not in changes:
                values[name] = None
        return Params(**{**values, **changes})

    @property
    def averaging_steps(self) -> int:
        """Steps averaged in a run of fixed length (the first part of an extended one)."""
        return self.steps - self.warmup

    @property
    def extends(self) -> bool:
        """Whether the run goes on past ``steps`` until it has converged (``max_steps``)."""
        return self.max_steps > 0

    @property
    def longest(self) -> int:
        """The most steps the run can take: ``max_steps`` when it extends, else ``steps``."""
        return max(self.steps, self.max_steps)

    @property
    def cubic(self) -> bool:
        return self.lattice == "cubic"

    @property
    def split_bottom(self) -> bool:
        return self.geometry == "split-bottom"

    @property
    def strip(self) -> range:
        """The lines k of the moving strip (split-bottom: the middle of z; empty otherwise)."""
        # strip_width and nz are resolved by __post_init__
        return strip_lines(cast(int, self.nz), cast(int, self.strip_width))

    @property
    def cells(self) -> int:
        """Cells of the lattice, glued wall rows included."""
        return self.nx * self.ny * cast(int, self.nz)  # nz is resolved by __post_init__

    @property
    def row_cells(self) -> int:
        """Cells of one row across the gap (one value of i): nx, or nx * nz when cubic."""
        return self.nx * cast(int, self.nz)


def fields() -> tuple[dataclasses.Field, ...]:
    """The user-facing fields of :class:`Params`, in order."""
    return tuple(f for f in dataclasses.fields(Params) if f.init)


def field_names() -> tuple[str, ...]:
    return tuple(f.name for f in fields())


def strip_lines(nz: int, strip_width: int) -> range:
    """The lines k of the split-bottom cell's moving strip, in the middle of z:
    ``k0 = (nz - strip_width) // 2 .. k0 + strip_width - 1``."""
    k0 = (nz - strip_width) // 2
    return range(k0, k0 + strip_width)


def _as_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamsError(name, f"{name}={value!r} must be an integer")
    integral = isinstance(value, numbers.Integral)
    if not integral and not (math.isfinite(value) and float(value).is_integer()):
        raise ParamsError(name, f"{name}={value!r} must be an integer")
    return int(cast(typing.SupportsInt, value))  # typeshed's numbers.Real lacks __int__


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParamsError(name, f"{name}={value!r} must be a number")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the doubles, e.g. 10**400
        number = math.inf
    if not math.isfinite(number):
        raise ParamsError(name, f"{name}={_short(value)} must be finite")
    return number


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 24 else f"{text[:12]}...({len(text)} digits)"


#: Physically meaningful range of each float field: (lowest, highest, why). The reasons are
#: those of docs/model.md's Parameters table; a value outside could only overflow, divide by
#: zero or give a band that is not one (a width larger than the gap).
RANGES: dict[str, tuple[float, float, str]] = {
    "F1": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "F2": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "F0": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "sigma": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "sigma_psi": (0.0, 1.0, "at most a cell's capacity per step"),
    "K": (1e-6, 10.0, "mass per step: 0 moves nothing, above 10 many cells per step"),
    "k_f": (1e-3, 1e6, "1/k_f is the force scale f0"),
    "c1": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "c2": (0.0, 1e3, "in units of the paper's F1 = 1"),
    "alpha": (1e-3, 1e3, "only alpha/(alpha+beta) enters"),
    "beta": (1e-3, 1e3, "only beta/(alpha+beta) enters"),
    "epsilon": (1e-6, 1e3, "a regulariser of psi differences, which are at most 1"),
    "err_target": (1e-6, 1.0, "in units of the gap"),
    "kappa": (
        0.0,
        MAX_KAPPA,
        "0 drops the exponential; above 5 c2 e^kappa passes the wall forces and runs diverge",
    ),
}


def _in_range(name: str, value: float, low: float, high: float, why: str) -> None:
    if value < low or (low > 0 and value == 0):
        bound = ">= 0" if low == 0 else f">= {low:g}"
        raise ParamsError(name, f"{name}={value!r} must be {bound} ({why})")
    if value > high:
        raise ParamsError(name, f"{name}={value!r} must be <= {high:g} ({why})")


def _at_least(name: str, value: int, low: int) -> None:
    if value < low:
        raise ParamsError(name, f"{name}={value} must be at least {low}")


#: The kind of each field ('int', 'float', 'str'), from the type hints.
FIELD_KINDS = _field_kinds()


def _field_list() -> str:
    """The docstring's list of fields, from ``FIELD_HELP`` (help text in one place)."""
    import textwrap

    lines = []
    for name in field_names():
        lines.append(f"        {name} : {FIELD_KINDS[name]}")
        lines += textwrap.wrap(FIELD_HELP[name], 84, initial_indent=" " * 12,
                               subsequent_indent=" " * 12)  # fmt: skip
    return "\n".join(lines) + "\n"


Params.__doc__ = (Params.__doc__ or "") + _field_list()

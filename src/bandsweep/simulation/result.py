"""The Result of one run, assembled from its accumulated profiles, series and final state."""

from __future__ import annotations

import itertools
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from bandsweep.engine.coefficients import force_limit, wall_velocity
from bandsweep.engine.params import Params
from bandsweep.engine.state import State, row_positions
from bandsweep.kernels import arch, arch3d
from bandsweep.measures.metrics import mass_velocity, run_metrics

if TYPE_CHECKING:
    from bandsweep.simulation.geometry import Geometry

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"


@dataclass
class Result:
    """Outcome of one run. Profiles are ordered by ascending ``y`` (bottom wall first); fields
    are in lattice order (row 0 is the top wall row)."""

    params: Params
    status: str
    message: str
    steps_done: int
    y: np.ndarray
    #: the requested transport rate of each row (the kernels' vx, time-averaged): what the
    #: forces asked for, before the limiters; the ``*_rate`` metric twins are measured on it.
    #: The profile of record is :attr:`mass_velocity_profile`.
    rate_profile: np.ndarray
    speed_profile: np.ndarray
    density_profile: np.ndarray
    flux_profile: np.ndarray
    force_profile: np.ndarray
    block_rate: np.ndarray  # rate_profile per time block (blocks, ny)
    block_speed: np.ndarray
    block_density: np.ndarray
    series: dict[str, np.ndarray]
    fields: dict[str, np.ndarray]
    metrics: dict[str, Any]
    wall_speed: float
    runtime: float
    extra: dict[str, Any] = field(default_factory=dict)
    #: cubic lattice: the mean z velocity of each row (ascending y), None on the square one
    vz_profile: np.ndarray | None = None
    #: the line fields the run's geometry declared (``Geometry.fields``: "flux", "density"),
    #: the realised x flux and the mass of each line along x averaged over the averaging
    #: window, (ny, nz) with rows by ascending height (row 0 the bottom row); empty without
    window_fields: dict[str, np.ndarray] = field(default_factory=dict)
    #: the same per time block, (blocks, ny, nz)
    block_window_fields: dict[str, np.ndarray] = field(default_factory=dict)
    #: the geometry unit the run had (:mod:`bandsweep.simulation.geometry`)
    geometry: Geometry | None = None
    #: the share of each row's cells whose out-limiter / in-limiter bound, mean over the
    #: flow samples of the window (ascending y; NaN at the glued rows, and in every row
    #: without samples: ``bandsweep.measures.limiters``)
    out_limited_profile: np.ndarray | None = None
    in_limited_profile: np.ndarray | None = None

    @property
    def density_field(self) -> np.ndarray | None:
        """The mass of each line along x, (ny, nz) by ascending height; None without line
        fields."""
        return self.window_fields.get("density")

    @property
    def flux_field(self) -> np.ndarray | None:
        """The realised x flux of each line along x, (ny, nz); None without line fields."""
        return self.window_fields.get("flux")

    @property
    def block_density_field(self) -> np.ndarray | None:
        """:attr:`density_field` per time block, (blocks, ny, nz); None without line fields."""
        return self.block_window_fields.get("density")

    @property
    def block_flux_field(self) -> np.ndarray | None:
        """:attr:`flux_field` per time block, (blocks, ny, nz); None without line fields."""
        return self.block_window_fields.get("flux")

    @property
    def velocity_field(self) -> np.ndarray | None:
        """The velocity field vx(y, z) = <flux> / <psi> of each line along x (ascending
        height; None without line fields), as the profile of record."""
        if self.flux_field is None or self.density_field is None:
            return None
        return mass_velocity(self.flux_field, self.density_field)

    @property
    def mass_velocity_profile(self) -> np.ndarray:
        """The profile of record: the realised mass flux of each row over its mass, <flux> /
        <psi> (the mass-weighted mean velocity of the grains, in cells per step); the band
        metrics are measured on it."""
        return mass_velocity(self.flux_profile, self.density_profile)

    @property
    def velocity_profile(self) -> np.ndarray:
        """Deprecated alias of :attr:`rate_profile` (the requested rate, not the profile of
        record :attr:`mass_velocity_profile`); to be removed in the release after this one."""
        _renamed("velocity_profile", "rate_profile")
        return self.rate_profile

    @property
    def block_velocity(self) -> np.ndarray:
        """Deprecated alias of :attr:`block_rate`; to be removed in the release after this one."""
        _renamed("block_velocity", "block_rate")
        return self.block_rate

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    def profiles_frame(self):
        """The profiles as a pandas DataFrame, one row per lattice row: ``rate`` is the
        requested transport rate, ``mass_velocity`` the profile of record."""
        import pandas as pd

        return pd.DataFrame(
            {
                "y": self.y,
                "rate": self.rate_profile,
                "speed": self.speed_profile,
                "density": self.density_profile,
                "flux": self.flux_profile,
                "force": self.force_profile,
                "out_limited": self._limited("out"),
                "in_limited": self._limited("in"),
                "mass_velocity": self.mass_velocity_profile,
            }
        )

    def _limited(self, which: str) -> np.ndarray:
        """The out- or in-limited share profile, NaN in every row when the run has none (a
        Result built without the time loop's flow sampler)."""
        shares = getattr(self, f"{which}_limited_profile")
        return np.full(self.y.shape, np.nan) if shares is None else shares

    def series_frame(self):
        import pandas as pd

        return pd.DataFrame(self.series)


def build_result(params, state, window, series_chunks, diverged, t0) -> Result:
    """The Result of a run from the time blocks of its averaging ``window``
    (:class:`bandsweep.simulation.run.Window`: profile sums, lattice row order, and the sums of its
    geometry's line fields), its per-step series in chunks and its ``state``."""
    ny = params.ny
    block_prof, block_field = window.block_means()
    sizes = window.sizes
    # lattice row i sits at y = 1 - i/(ny-1): flip rows so that profiles ascend in y
    blocks = block_prof[:, :, ::-1]
    weights = np.asarray(sizes, dtype=float) / window.steps

    def window_mean(blocks: np.ndarray) -> np.ndarray:
        if diverged:
            return np.full(blocks.shape[1:], np.nan)
        return np.tensordot(weights, blocks, axes=1)

    mean = window_mean(blocks)
    field_blocks = None if block_field is None else block_field[:, :, ::-1]
    field_mean = None if field_blocks is None else window_mean(field_blocks)
    names = window.geometry.fields
    series = np.concatenate(series_chunks, axis=1) if series_chunks else np.zeros((3, 0))
    wall_speed = max(abs(wall_velocity(params, params.F1)), abs(wall_velocity(params, params.F2)))
    y = row_positions(ny)
    if diverged:
        status = STATUS_DIVERGED
        message = (
            f"edge forces exceeded {force_limit(params):g} (or became non-finite) at step "
            f"{state.step}; the model '{params.model}' is unstable for these parameters"
        )
    else:
        status, message = STATUS_OK, ""
    metrics = run_metrics(
        y=y,
        mass_velocity_profile=mass_velocity(mean[arch.PROF_FLUX], mean[arch.PROF_PSI]),
        block_mass_velocity=mass_velocity(blocks[:, arch.PROF_FLUX], blocks[:, arch.PROF_PSI]),
        rate_profile=mean[arch.PROF_V],
        speed_profile=mean[arch.PROF_SPEED],
        density_profile=mean[arch.PROF_PSI],
        force_profile=mean[arch.PROF_FORCE],
        noise_speed=params.sigma_psi * math.sqrt(2.0 / math.pi),
        psi=state.psi,
        block_series=_block_series(series, window.start, sizes),
        wall_speed=wall_speed,
        valid=not diverged,
        block_steps=window.block_steps,
        window_start=window.start,
        vz_profile=mean[arch3d.PROF_VZ] if params.cubic else None,
        symmetric_centre=window.geometry.symmetric_centre(params),
    )
    return Result(
        params=params,
        status=status,
        message=message,
        steps_done=state.step,
        y=y,
        rate_profile=mean[arch.PROF_V],
        speed_profile=mean[arch.PROF_SPEED],
        density_profile=mean[arch.PROF_PSI],
        flux_profile=mean[arch.PROF_FLUX],
        force_profile=mean[arch.PROF_FORCE],
        block_rate=blocks[:, arch.PROF_V],
        block_speed=blocks[:, arch.PROF_SPEED],
        block_density=blocks[:, arch.PROF_PSI],
        series={
            "step": np.arange(1, series.shape[1] + 1),
            "mean_speed": series[arch.SERIES_SPEED],
            "psi_spread": series[arch.SERIES_PSI_SPREAD],
            "total_mass": series[arch.SERIES_MASS],
        },
        fields=_fields(state),
        metrics=metrics,
        wall_speed=wall_speed,
        runtime=time.perf_counter() - t0,
        vz_profile=mean[arch3d.PROF_VZ].copy() if params.cubic else None,
        window_fields=_named(names, field_mean),
        block_window_fields=_named(
            names, None if field_blocks is None else field_blocks.swapaxes(0, 1)
        ),
        geometry=window.geometry,
    )


def _named(names: tuple[str, ...], slots: np.ndarray | None) -> dict[str, np.ndarray]:
    """The slots of a field array (fields first) by their names; none without the array."""
    return {} if slots is None else dict(zip(names, slots, strict=True))


def _renamed(old: str, new: str) -> None:
    warnings.warn(
        f"Result.{old} is deprecated, use Result.{new}: it holds the requested transport rate; "
        "the profile of record is Result.mass_velocity_profile",
        DeprecationWarning,
        stacklevel=3,
    )


def _fields(state: State) -> dict[str, np.ndarray]:
    """Final fields: psi, every force component, the rates (cubic: (ny, nz, nx) arrays)."""
    fields = {"psi": state.psi.copy()}
    for c, name in enumerate(arch3d.COMPONENT_NAMES[: state.force.shape[0]]):
        fields[f"force_{name}"] = state.force[c].copy()
    for d, name in enumerate("xyz"[: state.rate.shape[0]]):
        fields[f"v{name}"] = state.rate[d].copy()
    return fields


def _block_series(series: np.ndarray, start: int, sizes: list[int]) -> np.ndarray:
    """Means of (mean speed, psi spread) over each time block of the averaging window, which
    starts after step ``start``; NaN for a block the run did not finish.

    Consecutive blocks of one size are averaged as the rows of one reshaped stretch: NumPy's
    mean along a contiguous row is that of the row alone, bit for bit, and 200 means of
    slices one by one were some milliseconds of a run."""
    window = series[:, start:]
    out = np.full((len(sizes), 2), np.nan)
    b = first = 0
    for n, same in itertools.groupby(sizes):
        k = len(list(same))
        done = max(0, min(k, (window.shape[1] - first) // n)) if n else 0
        stretch = window[:, first : first + done * n]
        for column, row in enumerate((arch.SERIES_SPEED, arch.SERIES_PSI_SPREAD)):
            out[b : b + done, column] = stretch[row].reshape(done, n).mean(axis=1)
        b, first = b + k, first + k * n
    return out

"""The split-bottom cell: the kernels against the NumPy reference (tests/naive.py), which is
written from docs/model.md, "The split-bottom cell".

The boundary conditions checked (the reference's ``initial_state_split``, ``force_update_cubic``
with ``resting``, ``static_friction_split``):

- row ny-1 is the glued bottom: the ``strip_width`` lines k in the middle of z carry +F1 on
  XP and XM and move at K ln(1 + 2 k_f F1), the others -F2 (0: at rest);
- row 0 is the empty space above the free surface: psi 0, forces 0, never updated; row 1's top
  face is closed to mass, its XP and ZU get no c1 term from the empty row, its y penalty has
  only its bond below, and nothing holds it from above;
- static friction (hold or printed, reversible or permanent) acts from below on the cells of
  row ny-2 above the resting part only (F2 = 0).

Every case compares forces, psi, rates, the row profiles and the per-line field (x flux and
mass) after ``STEPS`` steps to 1e-12; the ablations show that each free-surface and
static-friction rule changes the result, so that the agreement is not vacuous.
"""

import numpy as np
import pytest

from bandsweep import Params
from bandsweep.engine.state import initial_state, n_profiles
from bandsweep.engine.stepper import advance
from bandsweep.kernels import arch

import naive
from conftest import KERNEL_ATOL, KERNEL_RTOL, NO_JIT, reference_only, steps

STEPS = steps(40)
CLOSE = dict(rtol=KERNEL_RTOL, atol=KERNEL_ATOL)
F0_COMPLETE = 0.1  # holds part of the resting row's cells; permanent slip releases some
F0_SIMPLE = 0.05  # no penalty kicks: the simple model's forces stay smaller

CASES = {
    "hold-reversible": dict(static_friction="hold", static_slip="reversible"),
    "hold-permanent": dict(static_friction="hold", static_slip="permanent"),
    "printed-reversible": dict(static_friction="printed", static_slip="reversible"),
    "printed-permanent": dict(static_friction="printed", static_slip="permanent"),
    "simple": dict(model="simple", F0=F0_SIMPLE),
    "simple-c1-c2": dict(model="simple", F0=F0_SIMPLE, c1=0.03, c2=0.1),
    "literal": dict(model="complete-literal"),
    "printed-penalty-threshold": dict(penalty="printed", transport="threshold"),
    "both-moving": dict(F2=0.5),  # no static friction anywhere
    "strip-at-rest": dict(F1=0.0, F2=1.0),  # the rest of the bottom drives, -x
    "face-plane": dict(face_average="plane"),
    "simple-face-plane": dict(model="simple", F0=F0_SIMPLE, face_average="plane"),
    "face-isotropic": dict(face_average="isotropic"),
    "simple-face-isotropic": dict(model="simple", F0=F0_SIMPLE, face_average="isotropic"),
}


def split_params(strip_width=3, **kw):
    defaults = dict(
        lattice="cubic", geometry="split-bottom", nx=4, nz=8, ny=8, strip_width=strip_width,
        steps=200, warmup=100, F1=1.0, F0=F0_COMPLETE, sigma=0.05, sigma_psi=0.05, seed=5,
    )  # fmt: skip
    return Params(**{**defaults, **kw})


def kernel_run(params, steps=STEPS):
    state = initial_state(params)
    prof = np.zeros((n_profiles(params), params.ny))
    field = np.zeros((2, params.ny, params.nz))
    _, diverged = advance(state, params, steps, prof=prof, field=field)
    assert not diverged
    return state, prof, field


def max_differences(params, steps=STEPS):
    """{quantity: max |kernel - reference|} after ``steps`` steps."""
    state, prof, field = kernel_run(params, steps)
    force, psi, rate, prof_ref, field_ref = naive.run_split(params, steps)
    return {
        "force": np.abs(state.force - force).max(),
        "psi": np.abs(state.psi - psi).max(),
        "rate": np.abs(state.rate - rate).max(),
        "prof": np.abs(prof[: arch.N_PROF] - prof_ref).max(),
        "field": np.abs(field - field_ref).max(),
    }


# an even strip width as well as an odd one; under NUMBA_DISABLE_JIT the odd one alone, which
# executes the same kernel lines
@pytest.mark.parametrize("strip_width", [3] if NO_JIT else [3, 4])
@pytest.mark.parametrize("case", list(CASES))
def test_kernel_matches_reference_split_bottom(case, strip_width):
    params = split_params(strip_width, **CASES[case])
    state, prof, field = kernel_run(params)
    slip = {}
    force, psi, rate, prof_ref, field_ref = naive.run_split(params, STEPS, slip=slip)
    np.testing.assert_allclose(state.force, force, **CLOSE)
    np.testing.assert_allclose(state.psi, psi, **CLOSE)
    np.testing.assert_allclose(state.rate, rate, **CLOSE)
    np.testing.assert_allclose(prof[: arch.N_PROF], prof_ref, **CLOSE)
    np.testing.assert_allclose(field, field_ref, **CLOSE)
    if params.static_slip == "permanent":
        # where static friction is still engaged, over the resting part (the only cells the
        # rule can act on)
        resting = naive.resting_cells(params)
        rows = {"x": arch.ENGAGED_X_BOTTOM, "z": arch.ENGAGED_Z_BOTTOM}
        for key, mask in slip.items():
            kernel_mask = state.engaged[rows[key[1]]].reshape(params.nz, params.nx) != 0
            np.testing.assert_array_equal(kernel_mask[resting], mask[resting])


def held_counts(params, steps=STEPS):
    """Cells of the resting part the rule acts on at each reference step, per direction."""
    c = naive.Coefficients.from_params(params)
    force, psi, rate = naive.initial_state_split(params)
    resting = naive.resting_cells(params)
    i = params.ny - 2
    slip = {}
    counts = []
    for t in range(steps):
        noise = naive.kernel_noise_cubic(params, t)
        force, psi, _ = naive.step_split(force, psi, rate, c, noise, resting, slip)
        if c.permanent:
            counts.append({key[1]: int((m & resting).sum()) for key, m in slip.items()})
        elif not c.hold:
            counts.append({"x": int(((np.abs(force[naive.XP, i]) < c.F0) & resting).sum())})
        else:
            f = force[:, i]
            d = (f[naive.XP] + f[naive.XF]) + f[naive.XB]
            dz = (f[naive.ZU] + f[naive.ZR]) + f[naive.ZL]
            counts.append(
                {"x": int(((np.abs(d) < c.F0) & resting).sum()),
                 "z": int(((np.abs(dz) < c.F0) & resting).sum())}
            )  # fmt: skip
    return counts, int(resting.sum())


@reference_only
@pytest.mark.parametrize(
    "case", ["hold-reversible", "hold-permanent", "printed-reversible", "printed-permanent"]
)
def test_static_friction_is_exercised(case):
    # the F0 of the comparison above holds some cells of the resting part and not others (and
    # the permanent mode releases cells during the run), so that both branches are compared
    params = split_params(**CASES[case])
    counts, cells = held_counts(params)
    assert cells == params.nx * (params.nz - params.strip_width)
    for direction in counts[0]:
        series = [step[direction] for step in counts]
        assert max(series) > 0, direction
        assert min(series) < cells, direction
        if params.static_slip == "permanent":
            assert series[1] > series[-1], direction


@reference_only
def test_no_static_friction_without_a_resting_part():
    # F2 != 0: the whole bottom moves and nothing holds row ny-2, whatever F0 and the reading
    params = split_params(F2=0.5, F0=10.0)
    assert not naive.resting_cells(params).any()
    reference = naive.run_split(params, 20)
    for reading in ("hold", "printed"):
        for slip in ("reversible", "permanent"):
            other = params.replace(static_friction=reading, static_slip=slip)
            for a, b in zip(reference, naive.run_split(other, 20), strict=True):
                np.testing.assert_array_equal(a, b)


# -- each rule matters: the kernel disagrees with the reference that leaves it out --------------
def _rub_everywhere(monkeypatch):
    # row 1's XP and ZU keep the c1 drag toward the empty row's zero force
    new_force = naive.new_force

    def rubbing(c, *args, rub=None):
        return new_force(c, *args[:7])

    monkeypatch.setattr(naive, "new_force", rubbing)


def _penalty_bond_above(monkeypatch):
    # row 1's y penalty keeps its bond to the empty row (d+ = 0 - psi)
    monkeypatch.setattr(naive, "penalty_y_surface", naive.penalty_y)


def _whole_row_held(monkeypatch):
    # static friction on every cell of row ny-2, over the strip too
    monkeypatch.setattr(naive, "resting_cells", lambda p: np.ones((p.nz, p.nx), dtype=bool))


def _nothing_held(monkeypatch):
    monkeypatch.setattr(naive, "resting_cells", lambda p: np.zeros((p.nz, p.nx), dtype=bool))


ABLATIONS = {
    "c1-from-the-empty-row": _rub_everywhere,
    "penalty-bond-to-the-empty-row": _penalty_bond_above,
    "static-friction-over-the-strip": _whole_row_held,
    "no-static-friction": _nothing_held,
}


@reference_only
@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_each_rule_changes_the_result(ablation, monkeypatch):
    params = split_params(F0=0.3)
    state, _, _ = kernel_run(params)
    ABLATIONS[ablation](monkeypatch)
    force, psi, _, _, _ = naive.run_split(params, STEPS)
    assert np.abs(state.force - force).max() > 1e-6
    assert np.abs(state.psi - psi).max() > 1e-9

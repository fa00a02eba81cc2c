"""Each preset's weights, pinned to the numbers printed in eqs 2-5 and 7-10, on the reference
(tests/naive.py) and on the kernels.

Probe: sigma = c1 = c2 = 0 and one step, so the new force of an edge is a linear function of
the old forces. Setting one input to 1 (the rest 0) reads off its weight; one more probe with
every other input at a random value checks that nothing else enters. The expected numbers are
the paper's, written out here from the equations (docs/model.md, table of neighbours):

- ``simple`` (eqs 2-5): (L1 + L2 + O + T + S) / 5, each of the five terms 1/5;
- ``complete-literal`` (eqs 7-10 as printed): alpha/(2 (alpha+beta)) per line neighbour,
  beta/(alpha+beta) for the opposite edge, 0 for the touching edge and the edge itself;
- ``complete`` (stabilised, departure 2): alpha/(3 (alpha+beta)) per line neighbour and for
  the edge itself, beta/(alpha+beta) opposite, 0 touching.

The cubic lattice uses the same weights on all twelve components, with the four in-plane
neighbours of x on the front/back faces and z on the right/left faces at half the line weight
each (docs/model.md, "The cubic lattice").
"""

import itertools

import numpy as np
import pytest

from bandsweep.engine.params import MODELS, Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.stepper import advance

import naive
from naive import XB, XF, XM, XP, YB, YF, YM, YP, ZD, ZL, ZR, ZU

ALPHA_BETA = [(1.0, 1.0), (2.0, 0.5)]
NX, NY, NZ = 6, 8, 3
CELL = (3, 2)  # (i, j): rows 2-4 and columns 1-3 around it, away from the glued rows
CELL_CUBIC = (3, 1, 2)  # (i, k, j)


def printed_weights(model, alpha, beta):
    """(line neighbour, opposite, touching, itself), as eqs 2-5 / 7-10 print them."""
    if model == "simple":
        return 1 / 5, 1 / 5, 1 / 5, 1 / 5
    if model == "complete-literal":
        return alpha / (2 * (alpha + beta)), beta / (alpha + beta), 0.0, 0.0
    return alpha / (3 * (alpha + beta)), beta / (alpha + beta), 0.0, alpha / (3 * (alpha + beta))


# Neighbours of each edge as offsets from its cell: (component, di, dj) on the square lattice,
# from eqs 2-5 / 7-10 (the paper's indices: F^{x+}_{i,j+-1} along the line, F^{x-}_{i,j}
# opposite, F^{x-}_{i-1,j} touching, ...).
SQUARE = {
    XP: dict(line=[(XP, 0, 1), (XP, 0, -1)], opposite=(XM, 0, 0), touching=(XM, -1, 0)),  # eq 2/7
    XM: dict(line=[(XM, 0, 1), (XM, 0, -1)], opposite=(XP, 0, 0), touching=(XP, 1, 0)),  # eq 3/8
    YP: dict(line=[(YP, 1, 0), (YP, -1, 0)], opposite=(YM, 0, 0), touching=(YM, 0, 1)),  # eq 4/9
    YM: dict(line=[(YM, 1, 0), (YM, -1, 0)], opposite=(YP, 0, 0), touching=(YP, 0, -1)),  # 5/10
}
# Cubic: (component, di, dk, dj), docs/model.md's table; None marks a half-weight plane line.
I_LINE = [(1, 0, 0), (-1, 0, 0)]
J_LINE = [(0, 0, 1), (0, 0, -1)]
K_LINE = [(0, 1, 0), (0, -1, 0)]
CUBIC = {
    XP: (J_LINE, 1.0, XM, (XM, -1, 0, 0)),
    XM: (J_LINE, 1.0, XP, (XP, 1, 0, 0)),
    YP: (I_LINE, 1.0, YM, (YM, 0, 0, 1)),
    YM: (I_LINE, 1.0, YP, (YP, 0, 0, -1)),
    XF: (J_LINE + I_LINE, 0.5, XB, (XB, 0, 1, 0)),
    XB: (J_LINE + I_LINE, 0.5, XF, (XF, 0, -1, 0)),
    YF: (I_LINE, 1.0, YB, (YB, 0, 1, 0)),
    YB: (I_LINE, 1.0, YF, (YF, 0, -1, 0)),
    ZU: (K_LINE, 1.0, ZD, (ZD, -1, 0, 0)),
    ZD: (K_LINE, 1.0, ZU, (ZU, 1, 0, 0)),
    ZR: (K_LINE + I_LINE, 0.5, ZL, (ZL, 0, 0, 1)),
    ZL: (K_LINE + I_LINE, 0.5, ZR, (ZR, 0, 0, -1)),
}


def expected_square(edge, model, alpha, beta):
    """{input index (component, i, j): weight} of the new ``edge`` force of CELL."""
    w_line, w_opp, w_touch, w_self = printed_weights(model, alpha, beta)
    i, j = CELL
    nb = SQUARE[edge]
    out = {(c, i + di, j + dj): w_line for c, di, dj in nb["line"]}
    for (c, di, dj), w in ((nb["opposite"], w_opp), (nb["touching"], w_touch)):
        out[c, i + di, j + dj] = w
    out[edge, i, j] = w_self
    return out


def expected_cubic(comp, model, alpha, beta):
    w_line, w_opp, w_touch, w_self = printed_weights(model, alpha, beta)
    i, k, j = CELL_CUBIC
    line, share, opposite, (tc, di, dk, dj) = CUBIC[comp]
    out = {(comp, i + a, k + b, j + c): share * w_line for a, b, c in line}
    out[opposite, i, k, j] = w_opp
    out[tc, i + di, k + dk, j + dj] = w_touch
    out[comp, i, k, j] = w_self
    return out


def probe_params(model, alpha, beta, **kw):
    return Params(
        nx=NX, ny=NY, model=model, alpha=alpha, beta=beta, c1=0.0, c2=0.0, sigma=0.0,
        sigma_psi=0.0, F1=1.0, F2=1.0, steps=2, warmup=1, **kw,
    )  # fmt: skip


def kernel_step(params, force):
    state = initial_state(params)
    state.force[:, 1:-1] = force[:, 1:-1]
    advance(state, params, 1)
    return state.force


def reference_step(params, force):
    c = naive.Coefficients.from_params(params)
    if params.cubic:
        _, psi, rate = naive.initial_state_cubic(params)
        zero = np.zeros((naive.NDRAW_CUBIC, *psi.shape))
        return naive.step_cubic(force, psi, rate, c, zero)[0]
    _, psi, rate = naive.initial_state(params)
    zero = np.zeros((naive.NDRAW, *psi.shape))
    return naive.step(force, psi, rate, c, zero)[0]


def measured_weights(step, params, target, expected):
    """The weight of each input in ``expected`` on force ``target`` (one unit probe each), and
    the response to every other interior input at once (random values)."""
    initial = naive.initial_state_cubic(params) if params.cubic else naive.initial_state(params)
    walls = initial[0]
    got = {}
    for index in expected:
        force = walls.copy()
        force[index] = 1.0
        got[index] = step(params, force)[target]
    rest = walls.copy()
    rng = np.random.default_rng(7)
    rest[:, 1:-1] = rng.uniform(-1.0, 1.0, rest[:, 1:-1].shape)
    for index in expected:
        rest[index] = 0.0
    return got, step(params, rest)[target]


STEPS = {"kernel": kernel_step, "reference": reference_step}


@pytest.mark.parametrize("which", list(STEPS))
@pytest.mark.parametrize(("alpha", "beta"), ALPHA_BETA)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("edge", list(SQUARE), ids=["x+", "x-", "y+", "y-"])
def test_square_weights_are_the_printed_numbers(edge, model, alpha, beta, which):
    params = probe_params(model, alpha, beta)
    expected = expected_square(edge, model, alpha, beta)
    got, others = measured_weights(STEPS[which], params, (edge, *CELL), expected)
    for index, weight in expected.items():
        assert got[index] == pytest.approx(weight, rel=1e-15, abs=0.0), index
    assert others == 0.0  # nothing else enters eqs 2-5 / 7-10


@pytest.mark.parametrize("which", list(STEPS))
@pytest.mark.parametrize(("alpha", "beta"), ALPHA_BETA)
@pytest.mark.parametrize("model", MODELS)
def test_cubic_weights_are_the_printed_numbers(model, alpha, beta, which):
    params = probe_params(model, alpha, beta, lattice="cubic", nz=NZ)
    for comp in CUBIC:
        expected = expected_cubic(comp, model, alpha, beta)
        got, others = measured_weights(STEPS[which], params, (comp, *CELL_CUBIC), expected)
        for index, weight in expected.items():
            assert got[index] == pytest.approx(weight, rel=1e-15, abs=0.0), (comp, index)
        assert others == 0.0, comp


@pytest.mark.parametrize(("alpha", "beta"), [*ALPHA_BETA, (0.3, 1.7)])
def test_reference_averages_are_the_printed_fractions(alpha, beta):
    # naive.py distributes each denominator over the terms (the kernels' order of summation,
    # see there); on random forces that is the printed fraction to rounding
    rng = np.random.default_rng(1)
    l1, l2, o, t, s = rng.uniform(-1.0, 1.0, (5, 1000))
    c = naive.Coefficients.from_params(probe_params("complete", alpha, beta))
    close = dict(rtol=0, atol=1e-15)
    # eq 2: (F^{x+}_{i,j+1} + F^{x+}_{i,j-1} + F^{x-}_{i,j} + F^{x-}_{i-1,j} + F^{x+}_{i,j}) / 5
    np.testing.assert_allclose(
        naive.simple_average(l1, l2, o, t, s), (l1 + l2 + o + t + s) / 5, **close
    )
    # eq 7: {alpha [(F^{x+}_{i,j+1} + F^{x+}_{i,j-1}) / 2] + beta F^{x-}_{i,j}} / (alpha + beta)
    literal = (alpha * (l1 + l2) / 2 + beta * o) / (alpha + beta)
    np.testing.assert_allclose(naive.literal_average(c, l1, l2, o), literal, **close)
    stabilised = (alpha * (l1 + s + l2) / 3 + beta * o) / (alpha + beta)
    np.testing.assert_allclose(naive.stabilised_average(c, l1, l2, o, s), stabilised, **close)


def test_reference_builds_the_initial_state_of_section_5():
    params = Params(nx=5, ny=8, F1=1.3, F2=0.4, lattice="cubic", nz=3)
    c = naive.Coefficients.from_params(params)
    for force, psi, rate in (naive.initial_state(params.replace(lattice="square", nz=None)),
                             naive.initial_state_cubic(params)):  # fmt: skip
        np.testing.assert_array_equal(psi, 0.5)
        np.testing.assert_array_equal(force[:, 1:-1], 0.0)
        np.testing.assert_array_equal(force[[XP, XM], 0], 1.3)
        np.testing.assert_array_equal(force[[XP, XM], -1], -0.4)
        np.testing.assert_array_equal(force[2:, [0, -1]], 0.0)
        # the glued rows move at the rate of a cell whose two x edges carry the wall force
        np.testing.assert_allclose(rate[0, 0], 0.1 * np.log(1 + 2 * 20.0 * 1.3), rtol=1e-15)
        np.testing.assert_allclose(rate[0, -1], -0.1 * np.log(1 + 2 * 20.0 * 0.4), rtol=1e-15)
        np.testing.assert_array_equal(rate[1:], 0.0)
        np.testing.assert_array_equal(rate[0, 1:-1], 0.0)
    threshold = naive.Coefficients.from_params(params.replace(transport="threshold"))
    assert naive.wall_velocity(threshold, 0.02) == 0.0  # 2 k_f F = 0.8 < 1: below f0
    assert naive.wall_velocity(threshold, -1.0) == pytest.approx(-0.1 * np.log(40.0), rel=1e-15)
    assert naive.wall_velocity(c, 0.0) == 0.0


@pytest.mark.parametrize(
    ("lattice", "transport"), list(itertools.product(["square", "cubic"], ["log1p", "threshold"]))
)
def test_kernel_starts_from_the_reference_initial_state(lattice, transport):
    params = Params(nx=5, ny=8, F1=1.3, F2=0.4, lattice=lattice, transport=transport)
    state = initial_state(params)
    build = naive.initial_state_cubic if params.cubic else naive.initial_state
    force, psi, rate = build(params)
    np.testing.assert_array_equal(state.force, force)
    np.testing.assert_array_equal(state.psi, psi)
    np.testing.assert_array_equal(state.rate, rate)

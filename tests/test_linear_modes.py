"""The linear part of the force update: which modes the presets leave undamped.

With c1 = c2 = 0 and no noise the update F -> F' is linear in the interior edge forces (the
glued wall rows held at zero). Its matrix is built column by column from the reference update
(tests/naive.py, which the kernels match bit for bit) and its spectrum inspected.
"""

import numpy as np
import pytest

from bandsweep.engine.params import Params

import naive

NX, NY = 6, 8


def update_matrix(model):
    params = Params(nx=NX, ny=NY, model=model, c1=0.0, c2=0.0, sigma=0.0, F1=1.0, F2=1.0)
    c = naive.Coefficients.from_params(params)
    c.static_top = c.static_bottom = False
    psi = np.full((NY, NX), 0.5)
    noise = np.zeros((6, NY, NX))
    n = 4 * (NY - 2) * NX
    columns = []
    for k in range(n):
        interior = np.zeros(n)
        interior[k] = 1.0
        force = np.zeros((4, NY, NX))
        force[:, 1:-1] = interior.reshape(4, NY - 2, NX)
        columns.append(naive.force_update(force, psi, c, noise)[:, 1:-1].reshape(-1))
    return np.array(columns).T


def row_uniform_x_modes():
    """Basis of the modes constant along each row with x+ = x- (one per interior row)."""
    basis = []
    for i in range(NY - 2):
        mode = np.zeros((4, NY - 2, NX))
        mode[0, i] = mode[1, i] = 1.0
        basis.append(mode.reshape(-1))
    return np.array(basis).T


def undamped(model, tol=1e-9):
    values, vectors = np.linalg.eig(update_matrix(model))
    keep = np.abs(values) > 1 - tol
    return values[keep], vectors[:, keep]


def test_complete_preset_damps_every_mode_but_the_uniform_ones():
    values, vectors = undamped("complete")
    # eqs 7-10 couple rows only through c1, so each interior row's uniform x force is neutral
    assert len(values) == NY - 2
    np.testing.assert_allclose(values, 1.0, atol=1e-9)
    basis = row_uniform_x_modes()
    projection = basis @ np.linalg.lstsq(basis, vectors.real, rcond=None)[0]
    np.testing.assert_allclose(projection, vectors.real, atol=1e-9)
    # and the spectral radius of the rest is safely below one
    rest = np.sort(np.abs(np.linalg.eigvals(update_matrix("complete"))))[: -(NY - 2)]
    assert rest.max() < 0.999


def test_literal_preset_has_the_undamped_period_two_mode():
    values, _ = undamped("complete-literal")
    assert np.any(np.isclose(values, -1.0, atol=1e-9))
    # the mode alternates along the row and is opposite on the two edges of a cell
    mode = np.zeros((4, NY - 2, NX))
    mode[0, 0] = (-1.0) ** np.arange(NX)
    mode[1, 0] = -mode[0, 0]
    m = update_matrix("complete-literal")
    np.testing.assert_allclose(m @ mode.reshape(-1), -mode.reshape(-1), atol=1e-12)


@pytest.mark.parametrize("model", ["simple"])
def test_simple_model_damps_everything(model):
    # the touching-edge term couples the rows to the walls: nothing survives
    assert np.abs(np.linalg.eigvals(update_matrix(model))).max() < 1 - 1e-6


# -- the cubic lattice ----------------------------------------------------------------------------
NZ = 3


def update_matrix_cubic(model, face_average="line"):
    params = Params(
        lattice="cubic", nx=NX, ny=NY, nz=NZ, model=model, c1=0.0, c2=0.0, sigma=0.0,
        face_average=face_average,
    )  # fmt: skip
    c = naive.Coefficients.from_params(params)
    c.static_top = c.static_bottom = False
    psi = np.full((NY, NZ, NX), 0.5)
    noise = np.zeros((15, NY, NZ, NX))
    shape = (12, NY - 2, NZ, NX)
    n = int(np.prod(shape))
    columns = []
    for k in range(n):
        force = np.zeros((12, NY, NZ, NX))
        force[:, 1:-1] = np.eye(1, n, k).reshape(shape)
        new = naive.force_update_cubic(
            force, psi, c, noise, face_plane=face_average == "plane",
            face_iso=face_average == "isotropic",
        )  # fmt: skip
        columns.append(new[:, 1:-1].reshape(-1))
    return np.array(columns).T, shape


def assert_only_neutral(m, basis):
    """The eigenvalues of ``m`` of modulus 1 are exactly 1, as many as ``basis`` (a list of
    modes) holds, their eigenvectors span it, and every other mode is damped."""
    n_neutral = len(basis)
    values, vectors = np.linalg.eig(m)
    keep = np.abs(values) > 1 - 1e-9
    assert keep.sum() == n_neutral
    np.testing.assert_allclose(values[keep], 1.0, atol=1e-9)
    span = np.array([mode.reshape(-1) for mode in basis]).T
    vecs = vectors[:, keep].real
    projection = span @ np.linalg.lstsq(span, vecs, rcond=None)[0]
    np.testing.assert_allclose(projection, vecs, atol=1e-9)
    assert np.sort(np.abs(values))[:-n_neutral].max() < 0.999


def line_modes(shape, x_faces, z_faces):
    """x uniform on ``x_faces`` along each line (i, k), and z on ``z_faces`` along (i, j)."""
    modes = []
    for i in range(NY - 2):
        for k in range(NZ):
            mode = np.zeros(shape)
            mode[x_faces, i, k, :] = 1.0
            modes.append(mode)
        for j in range(NX):
            mode = np.zeros(shape)
            mode[z_faces, i, :, j] = 1.0
            modes.append(mode)
    return modes


def test_cubic_complete_preset_leaves_only_the_wall_pairs_neutral():
    # the cubic lattice keeps the square lattice's neutral modes in every plane k (XP = XM
    # uniform along a line of j) and adds their z twins (ZU = ZD uniform along a line of k):
    # both are held only through c1 and the walls, as on the square lattice. Every other mode
    # is damped: in particular x on the front/back faces and z on the right/left faces, whose
    # line and touching face would otherwise never leave the row (docs/model.md, "The cubic
    # lattice").
    m, shape = update_matrix_cubic("complete")
    assert_only_neutral(m, line_modes(shape, [0, 1], [8, 9]))


def test_cubic_simple_model_damps_everything():
    m, _ = update_matrix_cubic("simple")
    assert np.abs(np.linalg.eigvals(m)).max() < 1 - 1e-6


def test_cubic_plane_averages_leave_only_the_row_means_neutral():
    # face_average = "plane" (docs/model.md, departure 12): a face averages over its plane, so
    # the neutral pairs of the line rule, XP = XM uniform along one line (i, k) and ZU = ZD
    # along (i, j), mix across the row: only their row means stay neutral (one x and one z
    # mode per row), held through c1 and the walls; everything else, the period-2 mode of
    # departure 2 included, is damped
    m, shape = update_matrix_cubic("complete", face_average="plane")
    row_means = []
    for i in range(NY - 2):
        for pair in ([0, 1], [8, 9]):
            mode = np.zeros(shape)
            mode[pair, i] = 1.0
            row_means.append(mode)
    assert_only_neutral(m, row_means)


def test_cubic_isotropic_averages_leave_only_the_four_face_line_modes_neutral():
    # face_average = "isotropic" (docs/model.md, departure 13): a component's four faces pair
    # with the mean of the other three, so the neutral modes of the line rule widen to all four
    # faces: x equal on XP, XM, XF, XB along one line (i, k), z equal on ZU, ZD, ZR, ZL along
    # one line (i, j); both held through c1 and the walls, as on the square lattice. Everything
    # else, the front and back faces' x included, is damped
    m, shape = update_matrix_cubic("complete", face_average="isotropic")
    assert_only_neutral(m, line_modes(shape, [0, 1, 4, 5], [8, 9, 10, 11]))


def test_cubic_isotropic_simple_model_damps_everything():
    m, _ = update_matrix_cubic("simple", face_average="isotropic")
    assert np.abs(np.linalg.eigvals(m)).max() < 1 - 1e-6

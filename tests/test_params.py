"""Params: defaults, presets, and one clear error per invalid field."""

import dataclasses

import pytest

from bandsweep.engine.params import Params, ParamsError, field_names


def test_defaults_are_the_papers_complete_model():
    p = Params()
    assert (p.model, p.K, p.k_f, p.c1, p.c2, p.alpha, p.beta) == (
        "complete", 0.1, 20.0, 0.03, 0.1, 1.0, 1.0,
    )  # fmt: skip


def test_presets_fill_c1_c2_unless_given():
    assert (Params(model="simple").c1, Params(model="simple").c2) == (0.0, 0.0)
    assert Params(model="simple", c1=0.05).c1 == 0.05
    assert Params(model="simple") == Params(model="simple", c1=0.0, c2=0.0)
    # static friction comes with the complete model (section 4b): none in eqs 2-6
    assert (Params(model="simple").F0, Params().F0) == (0.0, 0.1)
    assert Params(model="simple", F0=0.2).F0 == 0.2


def test_replace_resolves_the_preset_again():
    # Params.replace used to keep the complete preset's c1, c2, F0 in a simple run (issue 20)
    simple = Params().replace(model="simple")
    assert (simple.c1, simple.c2, simple.F0) == (0.0, 0.0, 0.0)
    assert simple == Params(model="simple")
    assert Params(c1=0.05).replace(model="simple").c1 == 0.05  # a value given is kept
    assert Params(model="simple").replace(model="complete") == Params()
    cubic = Params(nx=8).replace(lattice="cubic")
    assert cubic.nz == 8 and cubic == Params(nx=8, lattice="cubic")
    # replacing another field changes no resolved value: run ids stay what they were
    p = Params(model="simple", F2=0.5)
    assert p.replace(seed=7).to_dict() == {**p.to_dict(), "seed": 7}
    assert Params(**p.to_dict()) == p


def test_simulate_with_a_model_override_gets_its_defaults():
    from bandsweep import simulate

    result = simulate(Params(nx=8, ny=8, steps=20, warmup=10), model="simple")
    assert (result.params.c1, result.params.c2, result.params.F0) == (0.0, 0.0, 0.0)


def test_frozen_and_replace_revalidates():
    p = Params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sigma = 1.0  # type: ignore[misc]
    assert p.replace(sigma=0.5).sigma == 0.5
    with pytest.raises(ValueError, match="sigma=-1"):
        p.replace(sigma=-1)


def test_integers_and_floats_are_coerced():
    p = Params(nx=16.0, F1=2, seed=3.0)
    assert type(p.nx) is int and type(p.F1) is float and type(p.seed) is int


BAD = [
    ("nx", 2, "nx=2"),
    ("nx", 3.5, "nx=3.5"),
    ("nx", "32", "nx='32'"),
    ("ny", 4, "ny=4"),
    ("steps", 0, "steps=0"),
    ("warmup", -1, "warmup=-1"),
    ("warmup", 20000, "warmup=20000"),
    ("model", "complet", "model='complet'"),
    ("penalty", "sign", "penalty='sign'"),
    ("transport", "linear", "transport='linear'"),
    ("F1", -1.0, "F1=-1.0"),
    ("F2", float("nan"), "F2=nan"),
    ("F0", -0.1, "F0=-0.1"),
    ("sigma", -0.01, "sigma=-0.01"),
    ("sigma_psi", float("inf"), "sigma_psi=inf"),
    ("K", -0.1, "K=-0.1"),
    ("k_f", 0.0, "k_f=0.0"),
    ("c1", -0.03, "c1=-0.03"),
    ("c2", True, "c2=True"),
    ("alpha", 0.0, "alpha=0.0"),
    ("beta", -1.0, "beta=-1.0"),
    ("epsilon", 0.0, "epsilon=0.0"),
    ("kappa", -0.5, "kappa=-0.5"),
    ("kappa", 6.0, "kappa=6.0"),
    ("static_friction", "equal", "static_friction='equal'"),
    ("static_slip", "once", "static_slip='once'"),
    ("lattice", "hex", "lattice='hex'"),
    ("nz", 4, "nz=4"),  # a square lattice is one cell thick
    ("components", "planar", "components='planar'"),  # cubic only
    ("components", "some", "components='some'"),
    ("seed", -1, "seed=-1"),
    ("seed", 2**64, "seed=18446744073709551616"),
    ("geometry", "ring", "geometry='ring'"),
    ("geometry", "split-bottom", "geometry='split-bottom' needs lattice='cubic'"),  # square
    ("strip_width", 4, "strip_width=4 applies only to geometry='split-bottom'"),
    ("face_average", "plane", "face_average='plane' applies only to lattice='cubic'"),
    ("face_average", "surface", "face_average='surface' is not valid"),
    ("max_steps", 20000, "max_steps=20000 must be 0 (a run of fixed length) or more than"),
    ("max_steps", -5, "max_steps=-5 must be 0"),
    ("err_target", 0.01, "err_target=0.01 applies only to a run that may be extended"),
]


@pytest.mark.parametrize(("field", "value", "message"), BAD, ids=[f"{f}={v!r}" for f, v, _ in BAD])
def test_each_invalid_field_names_itself(field, value, message):
    with pytest.raises(ValueError) as info:
        Params(**{field: value})
    assert str(info.value).startswith(message)


def test_every_field_has_a_bad_value_case():
    assert {f for f, _, _ in BAD} == set(field_names())


SPLIT = dict(lattice="cubic", geometry="split-bottom", nx=8, nz=16)


@pytest.mark.parametrize(
    ("changes", "field", "message"),
    [
        (dict(strip_width=16), "strip_width", "strip_width=16 must be between 1 and nz-1=15"),
        (dict(strip_width=0), "strip_width", "strip_width=0 must be between 1 and nz-1=15"),
        (dict(strip_width=2.5), "strip_width", "strip_width=2.5 must be an integer"),
        (dict(components="planar"), "components", "components='planar' cannot run"),
        (dict(F1=0), "F1", "F1=0 and F2=0: the strip (F1)"),
        (
            dict(geometry="couette", strip_width=None, components="planar", face_average="plane"),
            "face_average",
            "face_average='plane' needs components='all'",
        ),
    ],
)
def test_bad_split_bottom_combinations_name_their_field(changes, field, message):
    with pytest.raises(ParamsError) as info:
        Params(**{**SPLIT, **changes})
    assert info.value.field == field
    assert str(info.value).startswith(message)


def test_split_bottom_defaults_are_the_experiment():
    p = Params(**SPLIT)
    assert (p.strip_width, p.F2, p.strip) == (8, 0.0, range(4, 12))
    assert Params(**SPLIT, strip_width=3).strip == range(6, 9)
    assert Params().F2 == 1.0 and Params().strip_width == 0  # couette: unchanged
    # F2 was left to the geometry: back in the Couette cell it is the Couette default again
    assert Params(**SPLIT).replace(geometry="couette", strip_width=None).F2 == 1.0
    assert Params(**SPLIT, F2=0.0).replace(geometry="couette", strip_width=None).F2 == 0.0


def test_both_walls_at_rest_is_rejected():
    with pytest.raises(ValueError, match="F1=0 and F2=0"):
        Params(F1=0, F2=0)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (dict(nz=2), "nz=2 must be at least 3"),
        (dict(nz=0, components="planar"), "nz=0 must be at least 1"),
        (dict(nz=2.5), "nz=2.5 must be an integer"),
        (dict(nx=4096, ny=4096, nz=8), "nx*ny*nz=134217728 is too large"),
    ],
)
def test_cubic_lattice_errors_name_the_field(changes, message):
    with pytest.raises(ValueError) as info:
        Params(lattice="cubic", **changes)
    assert str(info.value).startswith(message)


def test_cubic_lattice_defaults_to_a_square_cross_section():
    p = Params(lattice="cubic", nx=12)
    assert (p.nz, p.components, p.cells, p.row_cells) == (12, "all", 12 * 32 * 12, 144)
    assert Params(lattice="cubic", nz=1, components="planar").nz == 1
    assert Params().nz == 1 and Params().cells == 32 * 32


#: Values that passed validation and then crashed a run, or ran into absurd results (issue 14,
#: item 5): each must be refused by Params with the field's name.
OUT_OF_RANGE = [
    ("K", 0, "K=0.0 must be >= 1e-06"),  # zero wall speed
    ("K", -0.0, "K=-0.0 must be >= 1e-06"),
    ("K", 1e308, "K=1e+308 must be <= 10"),
    ("k_f", 1e-320, "k_f=1e-320 must be >= 0.001"),  # 1/k_f overflows
    ("sigma_psi", 1e308, "sigma_psi=1e+308 must be <= 1"),
    ("F1", 10**400, "F1=100000000000...(401 digits) must be finite"),  # was OverflowError
    ("F1", 1e308, "F1=1e+308 must be <= 1000"),
    ("alpha", 1e308, "alpha=1e+308 must be <= 1000"),  # a band 10 times the gap
    ("beta", 1e-9, "beta=1e-09 must be >= 0.001"),
    ("epsilon", 1e9, "epsilon=1000000000.0 must be <= 1000"),
]


@pytest.mark.parametrize(("field", "value", "message"), OUT_OF_RANGE)
def test_physically_meaningless_values_are_refused(field, value, message):
    with pytest.raises(ValueError) as info:
        Params(**{field: value})
    assert str(info.value).startswith(message) and "(" in str(info.value)  # with the reason


def test_every_bound_has_its_reason_in_the_model_docs():
    from pathlib import Path

    from bandsweep.engine.params import RANGES

    table = (Path(__file__).parents[1] / "docs" / "model.md").read_text()
    for name, (low, high, _) in RANGES.items():
        (line,) = [row for row in table.splitlines() if row.startswith(f"| `{name}` |")]
        bounds, _, reason = line.strip("|").split("|")[4].strip().partition("]")
        assert tuple(map(float, bounds.strip("[").split(", "))) == (low, high), line
        assert len(reason.strip(" :,|")) >= 5, line  # each bound has its reason (or "as F1")


@pytest.mark.parametrize(("field", "value", "message"), BAD, ids=[f"{f}={v!r}" for f, v, _ in BAD])
def test_each_error_is_a_params_error_that_carries_its_field(field, value, message):
    from bandsweep import ParamsError

    with pytest.raises(ParamsError) as info:
        Params(**{field: value})
    assert info.value.field == field
    assert isinstance(info.value, ValueError)  # callers that catch ValueError still work


def test_field_kinds_come_from_the_type_hints():
    from bandsweep.engine.params import FIELD_KINDS

    assert FIELD_KINDS["nz"] == "int" and FIELD_KINDS["F0"] == "float"  # int | None, float | None
    assert FIELD_KINDS["model"] == "str"
    assert set(FIELD_KINDS) == set(field_names())

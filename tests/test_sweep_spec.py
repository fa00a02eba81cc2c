"""Sweep files: parsing, grid expansion, run_id and seed derivation, error reporting."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bandsweep.engine.params import Params, field_names
from bandsweep.sweep.spec import (
    SweepError,
    canonical_json,
    expand,
    load_sweep,
    parse_sweep,
    run_id,
    run_seed,
    run_table,
)

#: Every field set explicitly, so that the golden values below change only when the hashing
#: (or the set of Params fields) changes, not when a default does.
GOLDEN_PARAMS = dict(
    lattice="square", nx=32, ny=32, nz=1, components="all", steps=6000, warmup=3000,
    model="complete", penalty="gradient", transport="log1p", F1=1.0, F2=1.0, F0=0.1,
    sigma=0.01, sigma_psi=0.01, K=0.1, k_f=20.0, c1=0.03, c2=0.1, alpha=1.0, beta=1.0,
    epsilon=1.0, seed=0, static_friction="printed", static_slip="reversible", kappa=1.0,
    geometry="couette", strip_width=0, face_average="line", max_steps=0, err_target=0.005,
)  # fmt: skip
GOLDEN_JSON = (
    '{"params":{"F0":0.1,"F1":1.0,"F2":1.0,"K":0.1,"alpha":1.0,"beta":1.0,"c1":0.03,'
    '"c2":0.1,"epsilon":1.0,"k_f":20.0,"model":"complete","nx":32,"ny":32,'
    '"penalty":"gradient","sigma":0.01,"sigma_psi":0.01,"steps":6000,"transport":"log1p",'
    '"warmup":3000},"replicate":0,"scheme":"bandsweep.run/1"}'
)
GOLDEN_RUN_ID = "668107f80752fd83"
GOLDEN_SEED = 10882630676437117555  # root seed 20240501

SWEEP = """
seed = 5
replicates = 2
[base]
nx = 8
ny = 8
steps = 80
warmup = 40
F1 = 2.0
[grid]
F2_over_F1 = [0.0, 0.5]
model = ["complete", "simple"]
[[zip]]
sigma = [0.01, 0.02, 0.03]
sigma_psi = [0.005, 0.01, 0.015]
"""


def sweep(text: str = SWEEP, name: str = "s.toml"):
    return parse_sweep(text, name)


# -- run_id and seeds -----------------------------------------------------------------------------
def test_golden_run_id_and_seed():
    params = Params(**GOLDEN_PARAMS)
    assert set(GOLDEN_PARAMS) == set(field_names()), "a Params field was added: update goldens"
    assert canonical_json(params, 0) == GOLDEN_JSON
    assert run_id(params, 0) == GOLDEN_RUN_ID
    assert run_seed(20240501, GOLDEN_RUN_ID) == GOLDEN_SEED


def test_later_fields_keep_old_run_ids_and_new_readings_get_their_own():
    # static friction, its slip mode and kappa came later: at the values that reproduce the
    # physics from before (printed, reversible, 1) they are left out of the canonical form
    old = Params(**GOLDEN_PARAMS)
    assert run_id(old, 0) == GOLDEN_RUN_ID
    split = {"lattice": "cubic", "nz": 8, "geometry": "split-bottom", "strip_width": 4}
    for change in ({"static_friction": "hold"}, {"static_slip": "permanent"}, {"kappa": 0.5},
                   split):  # fmt: skip
        new = old.replace(**change)
        name, value = next(iter(change.items()))
        assert f'"{name}":{json.dumps(value)}' in canonical_json(new, 0)
        assert run_id(new, 0) != GOLDEN_RUN_ID


def test_square_run_ids_predate_the_lattice_fields_and_cubic_ones_carry_them():
    # the golden JSON above has no lattice fields: square run_ids did not change when the
    # cubic lattice came; a cubic run hashes its lattice, nz and components
    square = Params(**GOLDEN_PARAMS)
    cubic = square.replace(lattice="cubic", nz=8)
    text = canonical_json(cubic, 0)
    assert '"lattice":"cubic"' in text and '"nz":8' in text and '"components":"all"' in text
    assert run_id(cubic, 0) != run_id(square, 0)
    assert run_id(cubic, 0) != run_id(cubic.replace(components="planar"), 0)


def test_couette_run_ids_predate_the_geometry_fields_and_split_bottom_ones_carry_them():
    cubic = Params(**GOLDEN_PARAMS).replace(lattice="cubic", nz=8)
    assert '"geometry"' not in canonical_json(cubic, 0)
    assert '"strip_width"' not in canonical_json(cubic, 0)
    split = cubic.replace(geometry="split-bottom", strip_width=3)
    text = canonical_json(split, 0)
    assert '"geometry":"split-bottom"' in text and '"strip_width":3' in text
    assert run_id(split, 0) != run_id(cubic, 0)
    assert run_id(split, 0) != run_id(split.replace(strip_width=4), 0)


def test_run_id_is_content_addressed():
    base = Params(nx=8, ny=8, steps=80, warmup=40)
    assert run_id(base, 0) != run_id(base, 1)
    assert run_id(base, 0) == run_id(base.replace(seed=123), 0), "the seed is not an identity"
    assert run_id(base.replace(sigma=0.1), 0) != run_id(base.replace(sigma=0.1000001), 0)
    assert run_id(base.replace(F1=1), 0) == run_id(base.replace(F1=1.0), 0)
    # c1 left to the preset and c1 given as the preset's value are the same run
    assert run_id(base, 0) == run_id(base.replace(c1=0.03), 0)
    assert len(run_id(base, 0)) == 16 and int(run_id(base, 0), 16) >= 0


def test_a_negative_zero_is_zero_one_run_id():
    # issue 22, item 15: F2 = -0.0 and 0.0 are one physics and got two run ids
    base = Params(nx=8, ny=8, steps=80, warmup=40)
    assert run_id(base.replace(F2=-0.0), 0) == run_id(base.replace(F2=0.0), 0)
    assert str(base.replace(F2=-0.0, F0=-0.0).F2) == "0.0"
    text = "seed = 1\n[base]\nsteps = 20\nwarmup = 10\n[grid]\nF2 = [0.0, -0.0]\n"
    with pytest.raises(SweepError, match="same run"):
        expand(sweep(text))


def test_seed_is_a_64_bit_function_of_root_seed_and_run_id():
    rid = run_id(Params(), 0)
    seeds = {run_seed(root, rid) for root in range(20)}
    assert len(seeds) == 20
    assert all(0 <= s < 2**64 for s in seeds)
    words = np.random.SeedSequence(7, spawn_key=(int(rid[:8], 16), int(rid[8:], 16)))
    high, low = words.generate_state(2, dtype=np.uint32)
    assert run_seed(7, rid) == (int(high) << 32) | int(low)


def test_seeds_do_not_depend_on_order_or_grid_edits():
    before = {run.run_id: run.seed for run in expand(sweep())}
    edited = SWEEP.replace("[0.0, 0.5]", "[0.5, 0.25, 0.0]").replace(
        '["complete", "simple"]', '["simple", "complete"]'
    )
    after = {run.run_id: run.seed for run in expand(sweep(edited))}
    assert len(after) == len(before) * 3 // 2
    assert all(after[rid] == seed for rid, seed in before.items())


# -- expansion ------------------------------------------------------------------------------------
def test_grid_is_crossed_zip_is_tied_and_ratio_computes_the_target():
    runs = expand(sweep())
    assert len(runs) == 2 * 2 * 3 * 2  # F2_over_F1 x model x zip x replicates
    pairs = {(r.params.sigma, r.params.sigma_psi) for r in runs}
    assert pairs == {(0.01, 0.005), (0.02, 0.01), (0.03, 0.015)}
    assert {(r.ratios["F2_over_F1"], r.params.F2) for r in runs} == {(0.0, 0.0), (0.5, 1.0)}
    assert all(r.params.F1 == 2.0 and r.params.seed == r.seed for r in runs)
    assert len({r.run_id for r in runs}) == len(runs)


def test_run_table_columns():
    table = run_table(sweep())
    fields = [name for name in field_names() if name != "seed"]
    assert list(table.columns) == ["run_id", "replicate", "seed", *fields, "F2_over_F1"]
    assert table["seed"].dtype == np.uint64
    assert sorted(table["replicate"].unique()) == [0, 1]
    assert table.loc[table.model == "simple", "c1"].eq(0.0).all()  # the preset, resolved


def test_no_grid_means_one_point_and_default_replicates():
    runs = expand(sweep("seed = 1\n[base]\nnx = 8\nny = 8\nsteps = 20\nwarmup = 10\n"))
    assert len(runs) == 1 and runs[0].replicate == 0


def test_single_zip_table_is_accepted():
    text = "seed = 1\n[base]\nsteps = 20\nwarmup = 10\n[zip]\nF1 = [1, 2]\nF2 = [2, 1]\n"
    assert {(r.params.F1, r.params.F2) for r in expand(sweep(text))} == {(1, 2), (2, 1)}


# -- mistakes -------------------------------------------------------------------------------------
BAD_FILES = {
    "unknown key": ("seed = 1\n[grid]\nsigmaa = [0.1]\n", ["sigmaa", "did you mean 'sigma'"]),
    "wrong case": ("seed = 1\n[base]\nf1 = 2.0\n", ["f1", "did you mean 'F1'"]),
    "unknown top-level key": ("seed = 1\nreplicate = 3\n", ["replicate", "'replicates'"]),
    "wrong type": ('seed = 1\n[base]\nnx = "32"\n', ["[base] nx", "'32'", "integer"]),
    "wrong type in grid": ('seed = 1\n[grid]\nsigma = [0.01, "x"]\n', ["sigma", "'x'"]),
    "out of range": ("seed = 1\n[grid]\nsigma = [0.01, -1.0]\n", ["[grid] sigma", "-1.0"]),
    "bad choice": ('seed = 1\n[grid]\nmodel = ["complete", "compete"]\n', ["model", "compete"]),
    "empty list": ("seed = 1\n[grid]\nk_f = []\n", ["[grid] k_f", "empty"]),
    "lattice too small": ("seed = 1\n[grid]\nny = [16, 6]\n", ["[grid] ny", "6", "at least 8"]),
    "malformed": ("seed = 1\n[grid\nsigma = [1]\n", ["malformed TOML"]),
    # issue 22, item 14: tomllib recursed into them (RecursionError)
    "deep array": ("seed = 1\n[base]\nF1 = " + "[" * 5000 + "]" * 5000, ["nested too deeply"]),
    "deep inline table": ("seed = 1\nx = " + "{a = " * 3000 + "1" + "}" * 3000, ["too deeply"]),
    "seed in base": ("seed = 1\n[base]\nseed = 3\n", ["[base] seed", "root seed"]),
    "missing root seed": ("[base]\nnx = 8\n", ["seed"]),
    "bad root seed": ("seed = -3\n", ["seed = -3"]),
    "bad replicates": ("seed = 1\nreplicates = 0\n", ["replicates = 0"]),
    "list in base": ("seed = 1\n[base]\nF1 = [1, 2]\n", ["[base] F1", "[grid]"]),
    "scalar in grid": ("seed = 1\n[grid]\nF1 = 2\n", ["[grid] F1 = 2", "list"]),
    "set twice": ("seed = 1\n[base]\nF1 = 1\n[grid]\nF1 = [1, 2]\n", ["F1", "[base]", "[grid]"]),
    "zip lengths": ("seed = 1\n[[zip]]\nF1 = [1, 2]\nF2 = [1]\n", ["[[zip]] #1", "F2 has 1"]),
    "repeated value": ("seed = 1\n[grid]\nsigma = [0.01, 0.01]\n", ["same run", "0.01"]),
    "bad ratio field": ("seed = 1\n[grid]\nF2_over_F3 = [1]\n", ["F2_over_F3", "'F3'"]),
    "ratio and target": (
        "seed = 1\n[base]\nF2 = 1\n[grid]\nF2_over_F1 = [1]\n",
        ["F2_over_F1", "sets F2"],
    ),
    "ratio out of range": ("seed = 1\n[grid]\nF2_over_F1 = [-1]\n", ["F2_over_F1 = -1", "F2"]),
    "warmup not below steps": ("seed = 1\n[base]\nsteps = 100\n", ["warmup", "steps"]),
    "name is a path": (
        'seed = 1\nname = "../../../../../tmp/x/PWNED"\n',
        ["name = '../../../../../tmp/x/PWNED'", "path separator"],
    ),
    "name is absolute": ('seed = 1\nname = "/tmp/x/PWNED"\n', ["name = '/tmp/x/PWNED'"]),
    "name is dot-dot": ('seed = 1\nname = ".."\n', ["name = '..'", "starts with '.'"]),
    "name is empty": ('seed = 1\nname = ""\n', ["name = ''", "empty"]),
    "name has a newline": ('seed = 1\nname = "a\\nb"\n', ["name = 'a\\nb'", "control"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_mistakes_name_file_key_and_value(case):
    text, expected = BAD_FILES[case]
    with pytest.raises(SweepError) as info:
        expand(parse_sweep(text, "sweeps/bad.toml"))
    message = str(info.value)
    assert message.startswith("sweeps/bad.toml: ")
    for part in expected:
        assert part in message, f"{part!r} not in {message!r}"
    assert "\n" not in message.strip() or case == "malformed"


def test_every_shipped_sweep_file_parses_and_expands():
    from pathlib import Path

    from bandsweep.sweep.spec import load_sweep

    files = sorted((Path(__file__).parents[1] / "sweeps").glob("*.toml"))
    assert len(files) > 20
    for path in files:
        sweep = load_sweep(path)
        if sweep.adaptive is not None:  # a learner chooses its runs: its corners are valid
            from bandsweep.sweep.adaptive import check_corners

            check_corners(sweep)
        else:
            assert expand(sweep), path


def test_a_sweep_file_above_1_mib_is_refused_without_reading_it_all(tmp_path):
    # issue 22, item 9: `bandsweep sweep /dev/zero` grew to 24 GB; a 50 MB file took 1.1 GB
    from bandsweep.sweep.parse import MAX_FILE_BYTES

    text = "seed = 1\n[base]\nF1 = 1.0\n"
    path = tmp_path / "padded.toml"
    path.write_text(text + "#" * (MAX_FILE_BYTES - len(text) - 1) + "\n")
    assert load_sweep(path).base == {"F1": 1.0}  # 1 MiB exactly: read
    path.write_text(text + "#" * (MAX_FILE_BYTES - len(text)) + "\n")
    sources = [path] + [Path("/dev/zero")] * Path("/dev/zero").exists()
    for source in sources:
        with pytest.raises(SweepError, match=f"^{source}: the sweep file is larger than 1048576"):
            load_sweep(source)
    with pytest.raises(SweepError, match="larger than"):
        parse_sweep(path.read_text(), path)

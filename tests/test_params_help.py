"""Each Params field's help is written once (bandsweep.engine.params_help): the CLI shows it, and
docs/model.md's parameter table says the same, so the two cannot drift apart."""

from pathlib import Path

import pytest

from bandsweep.cli import build_parser
from bandsweep.engine.params import field_names
from bandsweep.engine.params_help import FIELD_HELP

MODEL_MD = Path(__file__).resolve().parents[1] / "docs" / "model.md"


def parameter_table() -> dict[str, str]:
    """field -> its "meaning" cell (code spans unquoted) in docs/model.md's "Parameters"."""
    text = MODEL_MD.read_text(encoding="utf-8").split("\n## Parameters\n", 1)[1]
    rows = {}
    for line in text.splitlines():
        if not line.startswith("| `"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0].strip("`")] = cells[3].replace("`", "")
    return rows


def test_every_field_has_one_help_text():
    assert list(FIELD_HELP) == list(field_names())


@pytest.mark.parametrize("name", list(field_names()))
def test_model_md_says_what_the_cli_says(name):
    assert parameter_table().get(name) == FIELD_HELP[name]


def test_the_cli_shows_the_help_text():
    import argparse

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = {a.dest: a.help for a in commands.choices["simulate"]._actions}
    for name, line in FIELD_HELP.items():
        assert options[name].startswith(line), name

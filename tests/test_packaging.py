"""Packaging: one version, declared imports, py.typed, the extras and the Dask hint."""

import ast
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import bandsweep
from bandsweep import cli

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "bandsweep"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _requirement_names(requirements) -> set[str]:
    """Distribution names of requirement strings, extras of other packages included
    (``dask[distributed]`` declares dask and distributed)."""
    names = set()
    for text in requirements:
        match = re.match(r"\s*([A-Za-z0-9_.-]+)\s*(?:\[([^\]]*)\])?", text)
        names.add(_normal(match.group(1)))
        if match.group(1) != "bandsweep" and match.group(2):
            names |= {_normal(extra) for extra in match.group(2).split(",")}
    return names


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _imported_modules() -> set[str]:
    """Top-level names of every absolute import in the package's source."""
    names = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {alias.name.partition(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.partition(".")[0])
    return names - set(sys.stdlib_module_names) - {"bandsweep", "__future__"}


def test_the_version_comes_from_one_place():
    assert "version" in PYPROJECT["project"]["dynamic"]
    assert "version" not in PYPROJECT["project"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "bandsweep._version.__version__"
    }
    assert importlib.metadata.version("bandsweep") == bandsweep.__version__
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## [{bandsweep.__version__}]" in changelog


def test_every_imported_package_is_declared():
    declared = _requirement_names(PYPROJECT["project"]["dependencies"])
    for requirements in PYPROJECT["project"]["optional-dependencies"].values():
        declared |= _requirement_names(requirements)
    distributions = importlib.metadata.packages_distributions()
    missing = {
        module: distributions.get(module, [module])
        for module in _imported_modules()
        if not {_normal(d) for d in distributions.get(module, [module])} & declared
    }
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"


def test_the_extras():
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"cluster", "xarray", "test", "dev"} <= set(extras)
    assert {"dask", "distributed"} <= _requirement_names(extras["cluster"])
    assert "xarray" in _requirement_names(extras["xarray"])
    # .ci/run's lint step runs from the venv of the README's test command, which installs test
    assert {"ruff", "mypy", "pandas-stubs"} <= _requirement_names(extras["test"])
    # the tests need the cluster and xarray extras, and the core needs neither
    assert any(text.startswith("bandsweep[") and "cluster" in text for text in extras["test"])
    assert any(text.startswith("bandsweep[") and "xarray" in text for text in extras["test"])
    core = _requirement_names(PYPROJECT["project"]["dependencies"])
    assert not {"dask", "distributed", "xarray"} & core


#: Versions with a known vulnerability in what bandsweep does with the package, each excluded
#: by the lower bound: pyarrow 14.0.0 unpickles code from a crafted Parquet file's extension
#: type (CVE-2023-47248, fixed in 14.0.1).
VULNERABLE = {"pyarrow": ["0.14.0", "13.0.0", "14.0.0"]}


def test_the_lower_bounds_exclude_vulnerable_versions():
    from packaging.requirements import Requirement  # a dependency of pytest

    requirements = {
        _normal(r.name): r for r in map(Requirement, PYPROJECT["project"]["dependencies"])
    }
    for name, versions in VULNERABLE.items():
        specifier = requirements[name].specifier
        assert not [v for v in versions if specifier.contains(v)], f"{name}{specifier}"
        assert specifier.contains(importlib.metadata.version(name))


def test_ci_runs_the_lint_step_from_the_test_venv():
    ci = (ROOT / ".ci" / "run").read_text()
    for command in ("ruff check .", "ruff format --check .", "mypy src/bandsweep"):
        assert f"\n.venv/bin/{command}\n" in ci


def test_the_package_ships_py_typed():
    assert (PACKAGE / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["bandsweep"]


TINY = """
seed = 1
[base]
nx = 8
ny = 8
steps = 20
warmup = 10
"""


def test_a_dask_scheduler_without_the_cluster_extra_is_one_clear_line(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    out = tmp_path / "out"
    code = cli.main(["sweep", str(sweep), "--out", str(out), "--scheduler", "tcp://x:8786"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_USAGE
    assert err.count("\n") == 1 and "bandsweep[cluster]" in err, err
    assert not out.exists()

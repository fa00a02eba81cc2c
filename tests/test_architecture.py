"""The package's import graph: layers that import one way, no cycle, deferrals with a reason.

The layers, bottom up (docs/architecture.md): the package's own settings; the kernels, and
apart from them the plots; the engine (parameters, boundaries, state, stepper); the measures
of a run; one run (its driver, geometry, observers and Result); sweeps; the paper's claims and
figures; the command line and the package root. A module imports from its own layer or from below,
never from above. The graph is read from the source (every import, function-local ones included),
so an import hidden in a function body cannot close a loop unseen.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "bandsweep"

#: Module prefix -> layer; the longest matching prefix decides.
LAYERS = {
    "bandsweep._config": -1,  # the package's own settings: Numba's options, the version
    "bandsweep._version": -1,
    "bandsweep.kernels": 0,
    "bandsweep.plots": 0,
    "bandsweep.engine": 1,
    "bandsweep.measures": 2,
    "bandsweep.simulation": 3,
    "bandsweep.sweep": 4,
    "bandsweep.paper": 5,
    "bandsweep.cli": 6,
    "bandsweep": 6,  # the package root: the public API, over every layer
    "bandsweep.__main__": 7,
}
DEFERRED = "# deferred:"


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(SRC).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules


MODULES = _modules()


def _resolve(target: str) -> str | None:
    """The module an import names: ``from a.b import c`` is module a.b.c when that exists."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _imports(path: Path):
    """(imported module, line, function-local?, typing-only?, source text) of each import of a
    bandsweep module in ``path``."""
    tree = ast.parse(path.read_text())
    lines = path.read_text().splitlines()
    typing_only: set[int] = set()
    local: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            typing_only |= {id(n) for b in node.body for n in ast.walk(b)}
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            local |= {id(n) for b in node.body for n in ast.walk(b)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: a relative import (write it absolute)"
            targets = [f"{node.module}.{a.name}" for a in node.names]
        elif _is_dynamic_import(node):
            targets = [node.args[0].value]  # importlib.import_module("bandsweep....")
        else:
            continue
        text = "\n".join(lines[node.lineno - 1 : node.end_lineno])
        for target in targets:
            if target.split(".")[0] == "bandsweep" and (module := _resolve(target)):
                yield module, node.lineno, id(node) in local, id(node) in typing_only, text


def _is_type_checking(test: ast.expr) -> bool:
    """``if TYPE_CHECKING:`` or ``if typing.TYPE_CHECKING:``, exactly (not ``if not ...``)."""
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def _is_dynamic_import(node: ast.AST) -> bool:
    """``importlib.import_module("bandsweep...")`` or ``__import__("bandsweep...")`` with a
    literal name: an import the statement forms do not show."""
    if not (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)):
        return False
    name = ast.unparse(node.func)
    return name in ("importlib.import_module", "import_module", "__import__") and isinstance(
        node.args[0].value, str
    )


def _package(module: str) -> str:
    """The entry of :data:`LAYERS` a module belongs to: the longest prefix that matches."""
    return max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)


def _layer(module: str) -> int:
    return LAYERS[_package(module)]


GRAPH = {
    name: [(m, line, is_local, typing, text) for m, line, is_local, typing, text in
           _imports(path) if m != name]
    for name, path in MODULES.items()
}  # fmt: skip


def test_every_module_has_a_layer():
    # a new top-level module must be placed: bandsweep itself is the root, layer 6
    flat = [m for m in MODULES if m.count(".") == 1 and m not in LAYERS]
    assert not flat, f"modules outside the layers (add them to a layer package): {flat}"


def test_no_import_runs_up_the_layers():
    upward = [
        f"{name}:{line} imports {target} (layer {_layer(name)} -> {_layer(target)})"
        for name, edges in GRAPH.items()
        for target, line, _, _, _ in edges
        if _layer(target) > _layer(name)
    ]
    assert not upward, "\n".join(upward)


def test_no_two_packages_of_a_layer_import_each_other():
    across = [
        f"{name}:{line} imports {target}"
        for name, edges in GRAPH.items()
        for target, line, _, _, _ in edges
        if _layer(target) == _layer(name) and _package(target) != _package(name)
        and _package(name) != "bandsweep"  # the root uses the CLI's layer-mates freely
    ]  # fmt: skip
    assert not across, "\n".join(across)


def _cycles() -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), typing-only
    imports left out: they run no code, so they cannot close an import-time loop."""
    edges = {n: {t for t, _, _, typing, _ in e if not typing} for n, e in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                on_stack.discard(w)
                component.append(w)
            on_stack.discard(v)
            if component:
                found.append(sorted([v, *component]))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_has_no_cycle():
    assert _cycles() == []


def test_a_cycle_is_seen_through_a_function_local_import(monkeypatch):
    # the check itself: two modules that import each other, one of them inside a function
    fake = {
        "bandsweep.engine.a": [("bandsweep.engine.b", 1, False, False, "")],
        "bandsweep.engine.b": [("bandsweep.engine.a", 9, True, False, "")],
    }
    monkeypatch.setattr(f"{__name__}.GRAPH", fake)
    assert _cycles() == [["bandsweep.engine.a", "bandsweep.engine.b"]]


def test_function_local_imports_say_what_they_defer():
    # the one reason to import a bandsweep module inside a function: to defer a heavy library
    # (matplotlib; pandas and pyarrow from `import bandsweep`) that its caller may not need
    silent = [
        f"{name}:{line}: {text.strip()}"
        for name, edges in GRAPH.items()
        for _, line, is_local, typing, text in edges
        if is_local and not typing and DEFERRED not in text
    ]
    assert not silent, "function-local imports without a '# deferred: <library>' reason:\n" + (
        "\n".join(silent)
    )


@pytest.mark.parametrize(
    ("module", "library"),
    [
        ("bandsweep", "matplotlib"),
        ("bandsweep", "pandas"),
        ("bandsweep", "pyarrow"),
        ("bandsweep.cli.main", "matplotlib"),  # every command that draws nothing
    ],
)
def test_the_deferred_libraries_stay_unloaded(module, library):
    # what the deferrals buy, checked in a fresh interpreter
    import subprocess
    import sys

    code = f"import sys, {module}; print({library!r} in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", f"import {module} loads {library}"


def test_the_store_is_the_readers_namespace():
    # writing, resuming and checksums are imported from their own modules
    from bandsweep.sweep import store

    assert sorted(store.__all__) == sorted([
        "FAILURES", "FIELDS", "PROFILES", "RUNS", "SNAPSHOTS", "ZONES", "StoreError",
        "StoreWarning", "load", "load_failures", "load_fields", "load_profiles",
        "load_snapshots", "load_zones", "part_files", "read_manifest",
    ])  # fmt: skip
    public = {n for n in vars(store) if not n.startswith("_")} - {"annotations"}
    assert public == set(store.__all__)


def test_no_module_imports_another_modules_private_names():
    # what one module uses of another is public there; the package's own settings modules
    # (_config, _version) are private to the package, not to a module
    private = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("bandsweep"):
                for alias in node.names:
                    target = f"{node.module}.{alias.name}"
                    is_module = target in MODULES
                    if (
                        alias.name.startswith("_")
                        and alias.name != "__version__"
                        and (
                            not is_module
                            or target not in ("bandsweep._config", "bandsweep._version")
                        )
                    ):
                        private.append(f"{name}:{node.lineno} imports {target}")
    assert not private, "\n".join(private)

"""Count the floating-point operations of one cell update by running the kernels' Python.

Run in a fresh interpreter with ``NUMBA_DISABLE_JIT=1`` (so every kernel is its Python
function): :func:`count` re-executes the sources of ``kernels/mathfn.py``, ``cell.py``,
``rows.py`` and ``step.py`` with every ``+ - * /`` (and ``+=`` ...) routed through a counter
that counts it when an operand is a float, then advances a square (or cubic) lattice by a few
steps at two line lengths. The difference, divided by the added cells and the calls of each
row pass, is the pass's count per cell, an exact integer: per-row and per-call work cancels.

What the vectorised kernel computes on both sides of a select, the count does too: a
conditional expression ``a if c else b`` whose condition is a NumPy bool (a per-cell datum) and
whose branches call no function but ``abs`` evaluates both (``p / out if out > p else 1.0`` is
a divide in every cell); one on a constant of the run (``exp_unit(a) if kappa <= 1.0 else
math.exp(a)``, ``... if plane else ...``) evaluates the branch taken. The noise generator
(``kernels/rng.py``, integer hashing) is not counted.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import subprocess
import sys
from collections import Counter

import numpy as np

MODULES = ("bandsweep.kernels.mathfn", "bandsweep.kernels.cell", "bandsweep.kernels.rows",
           "bandsweep.kernels.step")  # fmt: skip
PASSES = ("bond_row", "force_row", "rate_row", "limiter_row", "psi_row")
#: Arguments the compiled kernel never computes: ``name: (argument, flag)``, the argument is
#: only used when the flag argument is true, and the flag is a constant of the compiled loop
#: (LLVM drops the dead sum).
LAZY = {"in_plane": (1, 2)}
_OPS = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul", ast.Div: "div"}

_counts: Counter = Counter()
_calls: Counter = Counter()
_current = ["outside"]


def _is_float(x) -> bool:
    return isinstance(x, float | np.floating)


def _op(kind, a, b):
    if _is_float(a) or _is_float(b):
        _counts[_current[0], kind] += 1
    if kind == "add":
        return a + b
    if kind == "sub":
        return a - b
    if kind == "mul":
        return a * b
    with np.errstate(all="ignore"):  # a select's other side may divide by 0
        return np.float64(a) / b if _is_float(a) or _is_float(b) else a / b


def _select(cond, both, yes, no):
    if both and isinstance(cond, np.bool_):
        a, b = yes(), no()
        return a if cond else b
    return yes() if cond else no()


def _lazy(function, used, flag, *args):
    args = list(args)
    args[used] = args[used]() if args[flag] else 0.0
    return function(*args)


def _calls_only_abs(node: ast.AST) -> bool:
    return all(
        isinstance(c.func, ast.Name) and c.func.id == "abs"
        for c in ast.walk(node)
        if isinstance(c, ast.Call)
    )


class _Instrument(ast.NodeTransformer):
    def visit_BinOp(self, node):
        self.generic_visit(node)
        kind = _OPS.get(type(node.op))
        if kind is None:
            return node
        return ast.copy_location(
            ast.Call(ast.Name("_op", ast.Load()), [ast.Constant(kind), node.left, node.right], []),
            node,
        )

    def visit_AugAssign(self, node):
        self.generic_visit(node)
        kind = _OPS.get(type(node.op))
        if kind is None:
            return node
        load = ast.fix_missing_locations(_as_load(node.target))
        value = ast.Call(ast.Name("_op", ast.Load()), [ast.Constant(kind), load, node.value], [])
        return ast.copy_location(ast.Assign([node.target], value), node)

    def visit_Call(self, node):
        self.generic_visit(node)
        name = getattr(node.func, "id", None)
        if name not in LAZY or node.keywords:
            return node
        used, flag = LAZY[name]
        args = list(node.args)
        args[used] = ast.Lambda(ast.arguments([], [], None, [], [], None, []), args[used])
        head = [node.func, ast.Constant(used), ast.Constant(flag)]
        call = ast.Call(ast.Name("_lazy", ast.Load()), [*head, *args], [])
        return ast.copy_location(call, node)

    def visit_IfExp(self, node):
        both = _calls_only_abs(node.body) and _calls_only_abs(node.orelse)
        self.generic_visit(node)
        lam = lambda body: ast.Lambda(  # noqa: E731
            ast.arguments([], [], None, [], [], None, []), body
        )
        args = [node.test, ast.Constant(both), lam(node.body), lam(node.orelse)]
        call = ast.Call(ast.Name("_select", ast.Load()), args, [])
        return ast.copy_location(call, node)


def _as_load(target):
    node = ast.parse(ast.unparse(target), mode="eval").body
    return ast.copy_location(node, target)


def _instrument(name: str):
    module = importlib.import_module(name)
    tree = _Instrument().visit(ast.parse(inspect.getsource(module)))
    ast.fix_missing_locations(tree)
    module.__dict__.update(_op=_op, _select=_select, _lazy=_lazy)
    exec(compile(tree, module.__file__, "exec"), module.__dict__)
    return module


def _wrap(rows, name):
    inner = getattr(rows, name)

    def wrapped(*args):
        before, _current[0] = _current[0], name
        _calls[name] += 1
        try:
            return inner(*args)
        finally:
            _current[0] = before

    setattr(rows, name, wrapped)


def _run(params, steps: int) -> tuple[Counter, Counter]:
    from bandsweep.engine.state import initial_state
    from bandsweep.engine.stepper import advance

    state = initial_state(params)
    advance(state, params, 2)  # past the all-zero forces of the initial state
    _counts.clear()
    _calls.clear()
    advance(state, params, steps)
    return Counter(_counts), Counter(_calls)


def count(model: str = "complete", lattice: str = "square", **options) -> dict[str, int]:
    """Flops per cell of each row pass (this process must have NUMBA_DISABLE_JIT=1)."""
    from numba.core import config

    assert config.DISABLE_JIT, "run with NUMBA_DISABLE_JIT=1 (see count_in_subprocess)"
    if not getattr(count, "done", False):
        # in import order, each importing the instrumented functions of the one before
        _instrument(MODULES[0])
        _instrument(MODULES[1])
        rows = _instrument(MODULES[2])
        for name in PASSES:
            _wrap(rows, name)
        _instrument(MODULES[3])
        importlib.reload(importlib.import_module("bandsweep.engine.stepper"))
        count.done = True
    from bandsweep.engine.params import Params

    def params(nx):
        shape = {"nx": nx, "ny": 8}
        if lattice == "cubic":
            shape = {**shape, "lattice": "cubic", "nz": 4}
        return Params(**shape, model=model, steps=10, warmup=1, seed=3, **options)

    small, large = (_run(params(nx), 2) for nx in (8, 16))
    out = {}
    for name in PASSES:
        calls = large[1][name]
        if not calls:
            out[name] = 0
            continue
        assert calls == small[1][name]
        cells = (params(16).cells - params(8).cells) // params(8).ny  # per row
        flops = sum(large[0][name, k] - small[0][name, k] for k in _OPS.values())
        per_cell, rest = divmod(flops, cells * calls)
        assert rest == 0, f"{name}: {flops} flops over {cells * calls} row cells"
        out[name] = per_cell
    return out


def count_in_subprocess(cases: list[dict]) -> list[dict[str, int]]:
    """:func:`count` of each case (keyword arguments) in a fresh Python with the JIT off."""
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); import flopcount; "
        "print(json.dumps([flopcount.count(**c) for c in json.loads(sys.argv[2])]))"
    )
    here = os.path.dirname(os.path.abspath(__file__))
    done = subprocess.run(
        [sys.executable, "-c", code, here, json.dumps(cases)], capture_output=True, text=True,
        env={**os.environ, "NUMBA_DISABLE_JIT": "1"}, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])

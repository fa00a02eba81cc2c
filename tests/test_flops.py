"""The flop count of a cell update (``kernels/flops.py``) is the kernel's: recounted here."""

import ast

import numpy as np
import pytest

import flopcount
from bandsweep.kernels.flops import FLOPS_PER_CELL, FMA_DEPTH, flops_per_cell, fma_chains


def test_the_table_is_what_the_kernel_computes():
    """Any add, subtract, multiply or divide added to or removed from a cell update (cell.py,
    rows.py, mathfn.py) changes a count here: update FLOPS_PER_CELL and its docstring."""
    cases = list(FLOPS_PER_CELL)
    counted = flopcount.count_in_subprocess([{"lattice": lat, "model": m} for lat, m in cases])
    assert dict(zip(cases, counted, strict=True)) == FLOPS_PER_CELL
    assert flops_per_cell() == 226 and flops_per_cell("square", "simple") == 170


def _counted(source, *args):
    tree = flopcount._Instrument().visit(ast.parse(source))
    namespace = {"_op": flopcount._op, "_select": flopcount._select, "_lazy": flopcount._lazy,
                 "in_plane": lambda a, b, plane: 0.5 * (a + b) if plane else a}  # fmt: skip
    exec(compile(ast.fix_missing_locations(tree), "<test>", "exec"), namespace)
    flopcount._counts.clear()
    value = namespace["f"](*args)
    return value, sum(flopcount._counts.values())


def test_the_counter_counts_float_arithmetic_as_the_vector_code_runs_it():
    x, y = np.float64(2.0), np.float64(3.0)
    assert _counted("def f(a, b):\n    return a * b + 1.0 - a / b\n", x, y) == (
        pytest.approx(6.0 + 1.0 - 2.0 / 3.0),
        4,
    )
    assert _counted("def f(a, n):\n    s = 0.0\n    for k in range(n):\n        s += a\n"
                    "    return s\n", x, 3) == (6.0, 3)  # fmt: skip
    assert _counted("def f(a, n):\n    return n * 2 + n\n", x, 3)[1] == 0  # integers
    # a per-cell select computes both sides; a constant of the run only the one taken
    assert _counted("def f(p, q):\n    return p / q if q > p else 1.0\n", x, y)[1] == 1
    assert _counted("def f(p, q):\n    return p / q if q > p else 1.0\n", y, x)[1] == 1
    assert _counted("def f(p, q):\n    return g(p) if q > p else 1.0\ndef g(p):\n"
                    "    return p * p\n", y, x)[1] == 0  # fmt: skip
    # the sum in_plane drops when its plane flag is off is not computed
    assert _counted("def f(a, b):\n    return in_plane(a + b, a + b, False)\n", x, y)[1] == 1


def test_the_fma_peak_kernel_computes_what_it_counts():
    x = np.linspace(0.5, 1.5, 4)
    expected = x.copy()
    for _ in range(3 * FMA_DEPTH):
        expected = expected * 0.5 + 0.25
    fma_chains(3, 0.5, 0.25, x)
    np.testing.assert_allclose(x, expected, rtol=1e-15)

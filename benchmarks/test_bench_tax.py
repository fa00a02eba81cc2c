"""The per-run tax (issue 19, item 3): the share of one 32 x 32 x 20000 ``simulate`` that is not
the kernel advancing the lattice.

``test_run_tax`` times the run and, in the same rounds and process, the bare kernel advancing
a fresh lattice by the same steps in one call, and the parts of the run from timing wrappers
(``bench.run_tax``): the kernel calls, their dispatch, the observers and the result (errors,
convergence, metrics). CPU time of the process (``time.process_time``): the run is one thread,
and on a shared machine the wall clock counts the other processes' time too. The share outside
the kernel is ``tax_share`` = 1 - bare / total (the least of each over the rounds); docs/
performance.md has the figures.
"""

import time
from dataclasses import replace

from bandsweep.cli.bench import run_tax


def test_run_tax(benchmark):
    benchmark.group = "run-tax"
    taxes = []
    benchmark.pedantic(lambda: taxes.append(run_tax(rounds=1, clock=time.process_time)),
                       rounds=5)  # fmt: skip
    tax = replace(min(taxes, key=lambda t: t.total), bare=min(t.bare for t in taxes))
    for name in ("total", "bare", "tax", "tax_share", "kernel", "outside", "share", "dispatch",
                 "observers", "result", "sampling"):  # fmt: skip
        benchmark.extra_info[name] = getattr(tax, name)
    benchmark.extra_info["kernel_calls"] = tax.calls

"""Summarise a pytest-benchmark JSON file against the performance targets.

    pytest benchmarks/ --benchmark-only --benchmark-json=bench.json
    python benchmarks/report.py bench.json

Prints cell updates per second per benchmark, the kernel and NumPy figures side by side (square
lattice at 64^2 and 512^2, cubic at 32^3 and 64^3), the ratios the targets are stated in, and
one line per target with PASS or MISS; exits 1 if a target is missed. A cubic comparison whose
benchmarks are not in the file is listed as MISSING (it does not change the exit status).
"""

from __future__ import annotations

import json
import sys

TARGET_RATE = 25e6  # complete preset, 64 x 64, one core
TARGET_NUMPY_RATIO = 5.0
TARGET_SCALING = 2.0
TARGET_SWEEP_SPEEDUP = 1.8
TARGET_CUBIC_NUMPY_RATIO = 5.0  # cubic kernel against the vectorised NumPy cubic implementation
TARGET_BATCH_RATIO = 1.0  # a batch of 16 runs of 32 x 32 against one 256 x 256, per cell

SQUARE_SIZES = (64, 512)  # test_kernel_same_model / test_numpy_reference
CUBIC_SIZES = (32, 64)  # test_kernel_cubic / test_numpy_reference_cubic, n x n x n


def load(path: str) -> dict[str, dict]:
    with open(path) as fh:
        data = json.load(fh)
    return {b["name"]: b for b in data["benchmarks"]}


def rate(bench: dict) -> float:
    return bench["extra_info"].get("cell_updates_per_s", float("nan"))


def cubic_kernel(b: dict[str, dict], n: int) -> dict | None:
    """The cubic kernel's benchmark at n x n x n (complete preset if parametrised by model)."""
    for name in (f"test_kernel_cubic[{n}]", f"test_kernel_cubic[{n}-complete]"):
        if name in b:
            return b[name]
    return None


def pairs(b: dict[str, dict]) -> list[tuple[str, str, dict | None, dict | None]]:
    """(lattice, size, kernel, NumPy) at the sizes the kernel / NumPy targets are stated at."""
    out = []
    for n in SQUARE_SIZES:
        kernel, numpy = f"test_kernel_same_model[{n}]", f"test_numpy_reference[{n}]"
        out.append(("square", f"{n}x{n}", b.get(kernel), b.get(numpy)))
    for n in CUBIC_SIZES:
        numpy = f"test_numpy_reference_cubic[{n}]"
        out.append(("cubic", f"{n}x{n}x{n}", cubic_kernel(b, n), b.get(numpy)))
    return out


def missing(b: dict[str, dict]) -> list[str]:
    """The cubic kernel / NumPy comparisons that cannot be made from this file."""
    out = []
    for lattice, size, k, p in pairs(b):
        if lattice != "cubic" or (k and p):
            continue
        names = ("test_kernel_cubic", "test_numpy_reference_cubic")
        absent = " or ".join(name for name, x in zip(names, (k, p), strict=True) if not x)
        out.append(f"cubic kernel / NumPy at {size}: no {absent} benchmark")
    return out


def checks(b: dict[str, dict]) -> list[tuple[str, float, float, bool]]:
    out = []
    if "test_kernel[64-complete]" in b:
        r = rate(b["test_kernel[64-complete]"])
        out.append(("complete 64x64 cell updates/s", r, TARGET_RATE, r >= TARGET_RATE))
    for lattice, size, k, p in pairs(b):
        if k and p:
            ratio = rate(k) / rate(p)
            target = TARGET_CUBIC_NUMPY_RATIO if lattice == "cubic" else TARGET_NUMPY_RATIO
            prefix = "cubic kernel / NumPy" if lattice == "cubic" else "kernel / NumPy"
            out.append((f"{prefix} at {size}", ratio, target, ratio >= target))
    rates = [rate(v) for k, v in b.items() if k.startswith("test_kernel[") and "complete" in k]
    if rates:
        spread = max(rates) / min(rates)
        out.append(("best / worst throughput, 32..512", spread, TARGET_SCALING,
                    spread <= TARGET_SCALING))  # fmt: skip
    batch = b.get("test_batch_against_one_large_run")
    if batch:
        ratio = batch["extra_info"]["batch_over_large"]
        out.append(("batch of 16 x 32x32 / one 256x256, per cell", ratio, TARGET_BATCH_RATIO,
                    ratio >= TARGET_BATCH_RATIO))  # fmt: skip
    one, two = b.get("test_sweep_wall_time[1]"), b.get("test_sweep_wall_time[2]")
    if one and two:
        speedup = one["stats"]["min"] / two["stats"]["min"]
        out.append(("sweep of 16 runs, 1 / 2 workers", speedup, TARGET_SWEEP_SPEEDUP,
                    speedup >= TARGET_SWEEP_SPEEDUP))  # fmt: skip
    return out


def main(path: str) -> int:
    b = load(path)
    for name, bench in b.items():
        info = bench["extra_info"]
        figure = (
            f"{rate(bench) / 1e6:8.1f} M cell updates/s" if "cell_updates_per_s" in info else ""
        )
        extra = {
            k: v for k, v in info.items() if k not in ("cells", "steps", "cell_updates_per_s")
        }
        print(f"{name:40s} min {bench['stats']['min']:9.4f} s {figure} {extra or ''}")
    print()
    print("kernel and vectorised NumPy, same model (M cell updates/s):")
    for lattice, size, k, p in pairs(b):
        kernel, numpy = (f"{rate(x) / 1e6:8.2f}" if x else "  absent" for x in (k, p))
        ratio = f"{rate(k) / rate(p):6.2f}x" if k and p else ""
        print(f"  {lattice:6s} {size:>8s}  kernel {kernel}  NumPy {numpy}  {ratio}")
    print()
    failed = False
    for label, value, target, ok in checks(b):
        failed |= not ok
        print(f"{'PASS' if ok else 'MISS'}  {label}: {value:.3g} (target {target:g})")
    for label in missing(b):  # reported, not counted as a miss (as absent 2D benchmarks)
        print(f"MISSING  {label}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "bench.json"))

"""Summarise a pytest-benchmark JSON file against the performance targets.

    pytest benchmarks/ --benchmark-only --benchmark-json=bench.json
    python benchmarks/report.py bench.json

Prints cell updates per second per benchmark, the ratios the targets are stated in, and one
line per target with PASS or MISS; exits 1 if a target is missed.
"""

from __future__ import annotations

import json
import sys

TARGET_RATE = 25e6  # complete preset, 64 x 64, one core
TARGET_NUMPY_RATIO = 5.0
TARGET_SCALING = 2.0
TARGET_SWEEP_SPEEDUP = 1.8


def load(path: str) -> dict[str, dict]:
    with open(path) as fh:
        data = json.load(fh)
    return {b["name"]: b for b in data["benchmarks"]}


def rate(bench: dict) -> float:
    return bench["extra_info"].get("cell_updates_per_s", float("nan"))


def checks(b: dict[str, dict]) -> list[tuple[str, float, float, bool]]:
    out = []
    if "test_kernel[64-complete]" in b:
        r = rate(b["test_kernel[64-complete]"])
        out.append(("complete 64x64 cell updates/s", r, TARGET_RATE, r >= TARGET_RATE))
    for n in (64, 512):
        k, p = b.get(f"test_kernel_same_model[{n}]"), b.get(f"test_numpy_reference[{n}]")
        if k and p:
            ratio = rate(k) / rate(p)
            out.append((f"kernel / NumPy at {n}x{n}", ratio, TARGET_NUMPY_RATIO,
                        ratio >= TARGET_NUMPY_RATIO))  # fmt: skip
    rates = [rate(v) for k, v in b.items() if k.startswith("test_kernel[") and "complete" in k]
    if rates:
        spread = max(rates) / min(rates)
        out.append(("best / worst throughput, 32..512", spread, TARGET_SCALING,
                    spread <= TARGET_SCALING))  # fmt: skip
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
    failed = False
    for label, value, target, ok in checks(b):
        failed |= not ok
        print(f"{'PASS' if ok else 'MISS'}  {label}: {value:.3g} (target {target:g})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "bench.json"))

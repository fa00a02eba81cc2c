"""The independent review's checks of face_average = "isotropic" (docs/model.md, departure 13),
rerun on the current code: the Couette band and force profile beside the line and plane
rules, static friction by a resting wall, the complete-literal preset, and the split-bottom
cell. Small lattices, minutes on two cores::

    python benchmarks/isotropic_check.py
"""

from __future__ import annotations

import numpy as np

from bandsweep import Params, simulate

KEYS = ("band_center", "width_10_90_cells", "interior_overshoot", "density_spread", "vz_mean")


def run(**kw):
    base = dict(lattice="cubic", face_average="isotropic", nx=16, ny=16, nz=8, steps=4000,
                warmup=2000, seed=1)  # fmt: skip
    return simulate(Params(**(base | kw)))


def main() -> None:
    for ratio in (1.0, 0.5):
        for rule in ("line", "plane", "isotropic"):
            r = run(face_average=rule, F2=ratio)
            shown = " ".join(f"{k}={r.metrics[k]:.4g}" for k in KEYS)
            print(f"couette {rule} F2/F1={ratio}: {r.status} {shown}", flush=True)
            print("   force profile", np.round(np.asarray(r.force_profile), 2).tolist())
    for rule in ("line", "isotropic"):
        for f0 in (0.1, 0.2):
            r = run(face_average=rule, nx=10, ny=12, nz=4, F2=0.0, F0=f0, steps=3000, warmup=1000)
            rows = np.round(r.flux_profile / r.wall_speed, 3)[:4].tolist()
            print(f"resting wall {rule} F0={f0}: speed of the rows next to it {rows}", flush=True)
    r = run(model="complete-literal", nx=10, ny=10, nz=4, steps=8000, warmup=4000)
    print(f"complete-literal isotropic: {r.status}", flush=True)
    for rule in ("isotropic", "plane"):
        r = run(geometry="split-bottom", face_average=rule, nx=8, ny=12, nz=16, strip_width=8,
                steps=5000, warmup=2500)  # fmt: skip
        m = r.metrics
        print(f"split-bottom {rule}: surface_rest_speed {m['surface_rest_speed']:.3f}, "
              f"merge_height {m['merge_height']}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

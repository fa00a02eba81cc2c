"""One line of help per Params field: the one text the CLI options and docs/model.md show.

``tests/test_params_help.py`` checks that the "meaning" column of docs/model.md's parameter
table says the same (code spans aside) for every field, and that every field has its line.
"""

from __future__ import annotations

FIELD_HELP = {
    "lattice": "square: cells (i, j), the paper's model; cubic: cells (i, k, j)",
    "nx": "cells along the walls in the driving direction x (periodic axis)",
    "ny": "cells across the gap, both glued wall rows included (at least 8)",
    "nz": "cubic lattice: cells along the second wall direction z (periodic; at least 3, or 1 "
    "with components planar); 1 on the square lattice",
    "components": "cubic lattice: all twelve face components, or planar (the square four, no z "
    "transport)",
    "face_average": "cubic lattice: line (each face's along-line average along the "
    "component's own direction, the 2D rule), plane (over both directions of the face's "
    "plane, halved) or isotropic (the line rule on all four faces of a component, each "
    "face's opposite term the mean of the other three; departure 13)",
    "geometry": "couette: planar Couette flow between the two driven walls; split-bottom: the "
    "split-bottom cell (cubic lattice only), a free surface on top",
    "strip_width": "split-bottom: lines of the moving strip across z, in the middle (1 .. nz-1)",
    "steps": "total time steps",
    "warmup": "steps discarded before the profiles are averaged",
    "max_steps": "0: the run lasts steps; more than steps: the run goes on, doubling its "
    "window, until the band has converged and its position's error is below err_target, or "
    "max_steps is reached",
    "err_target": "the band position's error an extended run must reach (units of the gap; "
    "max_steps > 0 only)",
    "model": "complete: eqs 7-11 stabilised; complete-literal: as printed; simple: eqs 2-6",
    "penalty": "c2 density term: gradient (away from the denser cell) or printed (as printed)",
    "transport": "log1p: K ln(1 + k_f abs(F_R)) (eq 6/11); threshold: K ln(k_f abs(F_R)) "
    "above 1/k_f (eq 1)",
    "F1": "wall force on the top wall (+x); split-bottom: on the moving strip (+x)",
    "F2": "wall force on the bottom wall (-x); split-bottom: on the rest of the bottom (0, the "
    "default there: at rest)",
    "F0": "static-friction threshold at a wall with zero force (complete: 0.1, simple: 0)",
    "static_friction": "hold (no lateral transport below F0, the stated purpose) or printed "
    "(x- := x+)",
    "static_slip": "reversible (checked every step) or permanent (released for good once F0 is "
    "reached)",
    "sigma": "standard deviation of the edge-force noise",
    "sigma_psi": "standard deviation of the transport-rate noise",
    "K": "transport time scale (paper: 0.1)",
    "k_f": "force scale, 1/f0 (paper: 20)",
    "c1": "kinetic friction (paper: 0.03)",
    "c2": "density penalty (paper: 0.1)",
    "alpha": "weight of the along-line average of forces (paper: 1)",
    "beta": "weight of the opposite edge's force (paper: 1)",
    "epsilon": "regulariser of the density penalty's sign; 1 is not small (departure 5)",
    "kappa": "constant in the penalty's exponential, e^(kappa abs(d)) (departure 5)",
    "seed": "seed of the run's noise, an integer in [0, 2**64)",
}

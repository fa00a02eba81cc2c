"""Pack a run's Params into what the kernels read: coefficient and switch vectors (the
boundaries are :mod:`bandsweep.engine.boundaries`)."""

from __future__ import annotations

from typing import cast

import numpy as np

from bandsweep.engine.params import Params
from bandsweep.kernels import arch
from bandsweep.kernels.cell import signed_rate

#: A run is declared diverged when any edge force exceeds this multiple of the largest of the
#: wall forces and the force scale 1/k_f. Stable presets stay within a few wall forces.
FORCE_LIMIT_FACTOR = 100.0


def force_weights(params: Params) -> tuple[float, float, float, float]:
    """Weights (a_line, a_opp, a_touch, a_self) of the generalized force update.

    ``simple`` (eqs 2-5): the plain average of five edges, 1/5 each (the along-line pair counts
    two). ``complete-literal`` (eqs 7-10 as printed): alpha times the along-line mean plus beta
    times the opposite edge, over alpha + beta. ``complete``: the same with the edge itself in
    the along-line mean, (L1 + S + L2)/3, which damps the period-2 mode the printed form leaves
    undamped (docs/model.md).
    """
    if params.model == "simple":
        return 0.2, 0.2, 0.2, 0.2
    total = params.alpha + params.beta
    if params.model == "complete-literal":
        return params.alpha / (2 * total), params.beta / total, 0.0, 0.0
    third = params.alpha / (3 * total)
    return third, params.beta / total, 0.0, third


def kernel_inputs(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """The coefficient and switch vectors the kernels read."""
    coef = np.zeros(arch.N_COEF)
    coef[[arch.A_LINE, arch.A_OPP, arch.A_TOUCH, arch.A_SELF]] = force_weights(params)
    coef[arch.C1] = params.c1
    coef[arch.C2] = params.c2
    coef[arch.EPS] = params.epsilon
    coef[arch.K] = params.K
    coef[arch.KF] = params.k_f
    coef[arch.SIGMA] = params.sigma
    coef[arch.SIGMA_PSI] = params.sigma_psi
    coef[arch.F0] = params.F0
    coef[arch.KAPPA] = params.kappa
    flags = np.zeros(arch.N_FLAGS, dtype=np.int64)
    flags[arch.PENALTY_GRADIENT] = params.penalty == "gradient"
    flags[arch.TRANSPORT_THRESHOLD] = params.transport == "threshold"
    flags[arch.STATIC_HOLD] = params.static_friction == "hold"
    flags[arch.STATIC_PERMANENT] = params.static_slip == "permanent"
    flags[arch.FACE_PLANE] = params.face_average == "plane"
    flags[arch.FACE_ISOTROPIC] = params.face_average == "isotropic"
    return coef, flags


def wall_velocity(params: Params, wall_force: float) -> float:
    """Transport rate of a glued wall row whose x edges both carry ``wall_force``."""
    threshold = params.transport == "threshold"
    return signed_rate(2.0 * wall_force, params.K, params.k_f, threshold)


def force_limit(params: Params) -> float:
    # F0 is a threshold, not a force the lattice carries: it must not move the divergence test
    return FORCE_LIMIT_FACTOR * max(params.F1, cast(float, params.F2), 1.0 / params.k_f)

"""The solver steps of :func:`mpc_muscle.rig.calibrate`: fits, restarts, identifiability.

Restarts: the rig's simulation error has local minima (from +-30 % errors on six parameters at
once, 2 of 8 seeded rigs ended at a 75-79 % fit, 600x the noise floor's cost). A fit whose cost
is above :data:`RESTART_FACTOR` x the cost the sensor noise alone would leave is started again
from seeded random points (log-uniform within +-30 % of the prior, inside the bounds), the
lowest cost kept.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .calibration_intervals import NOISE_FIELDS
from .simulation_error import SimulationError

__all__ = ["RESTART_FACTOR", "diagnose", "noise_floor_cost", "solve", "solve_with_restarts"]

Array = NDArray[np.float64]

#: A fit with a cost above this many times :func:`noise_floor_cost` is started again.
RESTART_FACTOR = 10.0


def noise_floor_cost(prob: SimulationError) -> float:
    """Return the cost the sensor noise alone leaves (prior's noise fields; 0 if unknown)."""
    total = 0.0
    for log, chans in zip(prob.logs, prob.channels, strict=True):
        for ch, w in chans:
            noise, res = (float(getattr(prob.prior, f)) for f in NOISE_FIELDS[ch])
            total += 0.5 * len(log) * w ** 2 * (noise ** 2 + res ** 2 / 12)
    return total


def solve_with_restarts(prob: SimulationError, z: Array, active: list[int], solver: str,
                        max_nfev: int, restarts: int, seed: int) -> Any:
    """Return the lowest-cost :func:`solve` from ``z`` and from random starts.

    Up to ``restarts`` starts (seeded by ``seed``), while the best cost stays above
    :data:`RESTART_FACTOR` x :func:`noise_floor_cost`.
    """
    best = solve(prob, z, active, solver, max_nfev)
    floor = noise_floor_cost(prob)
    rng = np.random.default_rng(seed)
    lo, hi = prob.zlo[active], prob.zhi[active]
    for _ in range(restarts):
        if not (floor > 0 and best.cost > RESTART_FACTOR * floor):
            break
        z1 = z.copy()
        z1[active] = np.clip(rng.uniform(-0.3, 0.3, len(active)), lo, hi)
        res = solve(prob, z1, active, solver, max_nfev)
        if res.cost < best.cost:
            best = res
    return best


def _weakest_direction(J: Array, names: list[str]) -> tuple[float, str]:
    """Return min / max singular value of the column-scaled ``J`` and the weakest direction."""
    norms = np.linalg.norm(J, axis=0)
    _, s, Vt = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), full_matrices=False)
    v = Vt[-1]
    order = [int(i) for i in np.argsort(-np.abs(v)) if abs(v[i]) >= 0.2]
    text = " ".join(f"{v[i]:+.2f} ln {names[i]}" for i in order)
    return float(s[-1] / s[0]), text


def diagnose(prob: SimulationError, z: Array, active: list[int], J: Array,
              max_rel_se: float) -> tuple[Array, tuple[int, str] | None]:
    """Return the standard errors of ``z[active]`` and the worst non-identifiable one."""
    se = np.sqrt(np.maximum(np.diag(prob.covariance(z, J)), 0.0))
    names = [prob.names[c] for c in active]
    x = prob.to_x(z)
    worst: tuple[float, int, str] | None = None
    for j, c in enumerate(active):
        tol = 1e-6 * max(1.0, abs(prob.zhi[c] - prob.zlo[c]))
        rel = se[j] if prob.log_scale[c] else se[j] * prob.scale[c] / max(abs(x[c]), 1e-300)
        if z[c] <= prob.zlo[c] + tol or z[c] >= prob.zhi[c] - tol:
            cand = (math.inf, c, f"at its bound {x[c]:.6g}: the fit pushes it outside the bounds")
        elif rel > max_rel_se:
            cand = (rel, c, f"relative standard error {100 * rel:.0f} % > "
                            f"{100 * max_rel_se:.0f} %")
        else:
            continue
        if worst is None or cand[0] >= worst[0]:
            worst = cand
    if worst is not None and len(active) > 1 and math.isfinite(worst[0]):
        ratio, direction = _weakest_direction(J, names)
        if ratio < 0.05 and prob.names[worst[1]] in direction:
            worst = (worst[0], worst[1], worst[2] + f"; near-collinear, the weakest direction "
                     f"is {direction} (only the combination is identified)")
    return se, None if worst is None else (worst[1], worst[2])


def solve(prob: SimulationError, z: Array, active: list[int], solver: str,
           max_nfev: int) -> Any:
    """Fit ``z[active]`` (the others fixed) with ``least_squares`` and our Jacobian."""
    def embed(za: Array) -> Array:
        zz = z.copy()
        zz[active] = za
        return cast("Array", zz)

    from scipy.optimize import least_squares  # loaded where used (~0.2 s)

    return least_squares(lambda za: prob.residual(embed(za)),
                         z[active], jac=lambda za: prob.jacobian(embed(za), active),
                         bounds=(prob.zlo[active], prob.zhi[active]), method=solver,
                         x_scale=1.0, ftol=1e-8, xtol=1e-8, gtol=1e-8, max_nfev=max_nfev)



"""Which calibration targets pull against each other: the Jacobian at an optimum.

With weighted residuals ``r_i`` and their Jacobian ``J[i, k] = d r_i / d ln x_k``, target
``i``'s share ``r_i^2 / 2`` of the cost has the gradient ``g_i = r_i J_i``. Two targets pull
against each other where their gradients point apart: the cosine of ``g_i`` and ``g_j`` is
below a threshold (-0.5 by default), so the move that brings one closer takes the other away.
A target with a negligible gradient (met, a satisfied finding, or insensitive to every free
parameter: ``|g_i|`` below 1 % of the largest) pulls on nothing, and its cosines are NaN.

At a stationary point of the cost the gradients sum to zero, so every target still pulling
is balanced by others: :meth:`Tension.outside` names, for each target left outside its band
(``|e| > 1``), the parameter it is most sensitive to, the way it wants it moved, and what holds
it (a bound, or the target that moving it would hurt most).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["CONFLICT", "NEGLIGIBLE", "Blocked", "Tension", "jacobian_tension"]

Array = NDArray[np.float64]

#: two targets conflict below this cosine of their cost gradients
CONFLICT = -0.5
#: a gradient below this share of the largest pulls on nothing
NEGLIGIBLE = 0.01


@dataclass(frozen=True)
class Blocked:
    """A target left outside its band, and what holds it there (module docstring).

    Attributes
    ----------
    target : str
    error : float
        Its unweighted residual ``e`` (``|e| > 1``).
    parameter : str
        The free parameter it is most sensitive to (largest ``|J[i, k]|``).
    direction : {"up", "down"}
        The way the target wants that parameter moved.
    held_by : str
        ``"lower bound"`` / ``"upper bound"``, the target hurt most by the move, or ``""``
        (nothing: the search stopped before it was balanced, or the target is insensitive).
    """

    target: str
    error: float
    parameter: str
    direction: str
    held_by: str


@dataclass(frozen=True, eq=False)
class Tension:
    """The Jacobian of the weighted residuals at a point and what it says (module docstring).

    Attributes
    ----------
    targets : tuple of str
        Target names (rows of the arrays).
    parameters : tuple of str
        Free parameters (columns).
    residuals : ndarray, shape (n_targets,)
        Weighted residuals ``r``.
    errors : ndarray, shape (n_targets,)
        Unweighted residuals ``e`` (``|e| <= 1``: within the target's band).
    jacobian : ndarray, shape (n_targets, n_parameters)
        ``d r_i / d ln x_k`` by central differences.
    step : float
        The difference step in ``ln x``.
    evaluations : int
        Target evaluations the differences took.
    at_lower, at_upper : tuple of bool
        Which parameters sit at a bound.
    """

    targets: tuple[str, ...]
    parameters: tuple[str, ...]
    residuals: Array
    errors: Array
    jacobian: Array
    step: float
    evaluations: int
    at_lower: tuple[bool, ...]
    at_upper: tuple[bool, ...]

    @property
    def gradients(self) -> Array:
        """``g_i = r_i J_i``, shape (n_targets, n_parameters)."""
        return self.residuals[:, None] * self.jacobian

    @property
    def cost_gradient(self) -> Array:
        """``d cost / d ln x = 2 sum_i g_i``, shape (n_parameters,): ~0 at an interior optimum."""
        return cast("Array", 2.0 * self.gradients.sum(axis=0))

    @property
    def cosine(self) -> Array:
        """Cosines of the gradients, shape (n_targets, n_targets); NaN for a negligible one."""
        g = self.gradients
        norm = np.linalg.norm(g, axis=1)
        live = norm > NEGLIGIBLE * max(float(norm.max(initial=0.0)), 1e-300)
        c = np.full((g.shape[0], g.shape[0]), np.nan)
        idx = np.nonzero(live)[0]
        if idx.size:
            u = g[idx] / norm[idx, None]
            c[np.ix_(idx, idx)] = np.clip(u @ u.T, -1.0, 1.0)
        return c

    def pairs(self) -> list[tuple[str, str, float]]:
        """Every pair of pulling targets with its cosine, most opposed first."""
        c = self.cosine
        out = [(self.targets[i], self.targets[j], float(c[i, j]))
               for i in range(len(self.targets)) for j in range(i + 1, len(self.targets))
               if np.isfinite(c[i, j])]
        return sorted(out, key=lambda p: p[2])

    def conflicts(self, threshold: float = CONFLICT) -> list[tuple[str, str, float]]:
        """Pairs pulling against each other: cosine below ``threshold``."""
        return [p for p in self.pairs() if p[2] < threshold]

    def outside(self) -> list[Blocked]:
        """Targets outside their band, each with its parameter and what holds it."""
        g, J = self.gradients, self.jacobian
        out = []
        for i, name in enumerate(self.targets):
            if not abs(self.errors[i]) > 1.0:
                continue
            k = int(np.argmax(np.abs(J[i])))
            if J[i, k] == 0.0:
                out.append(Blocked(name, float(self.errors[i]), "", "", ""))
                continue
            d = -np.sign(g[i, k])                      # the way that lowers r_i^2
            direction = "up" if d > 0 else "down"
            if (d > 0 and self.at_upper[k]) or (d < 0 and self.at_lower[k]):
                held = "upper bound" if d > 0 else "lower bound"
            else:
                hurt = g[:, k] * d                       # cost change of each target per move
                hurt[i] = 0.0
                j = int(np.argmax(hurt))
                held = self.targets[j] if hurt[j] > 0.0 else ""
            out.append(Blocked(name, float(self.errors[i]), self.parameters[k], direction,
                               held))
        return out


def jacobian_tension(targets: tuple[str, ...], parameters: tuple[str, ...], residuals: Array,
                     errors: Array, jacobian: Array, *, step: float, evaluations: int,
                     at_lower: tuple[bool, ...], at_upper: tuple[bool, ...]) -> Tension:
    """Build a :class:`Tension`, checking the shapes (ValueError naming the array)."""
    r, e, J = (np.asarray(a, dtype=float) for a in (residuals, errors, jacobian))
    nt, npar = len(targets), len(parameters)
    for name, a, shape in (("residuals", r, (nt,)), ("errors", e, (nt,)),
                           ("jacobian", J, (nt, npar))):
        if a.shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if len(at_lower) != npar or len(at_upper) != npar:
        raise ValueError(f"at_lower / at_upper must have {npar} entries")
    J = np.where(np.isfinite(J), J, 0.0)
    return Tension(tuple(targets), tuple(parameters), r, e, J, float(step), int(evaluations),
                   tuple(at_lower), tuple(at_upper))

"""The condensed MPC quadratic program in parametric form (Eq. 5.46-5.48 with constraints).

For the parameter vector ``p = [T(k+1..k+Hp); x(k); u(k-1); 1]`` (deviations), the moves
``dU`` minimise ``0.5 dU^T P dU + q^T dU`` with ``P = 2 H``, ``q = -G = F_q p`` (Eq. 5.47), and
the unconstrained optimum is ``dU = K p`` (Eq. 5.48). :func:`assemble` builds, once per model:

* the hard-form constraint rows ``c = C_chk p`` of the unconstrained optimum (input bounds over
  the control horizon, optional rate bounds, optional output bounds) -- when they hold, the
  unconstrained optimum is the constrained one (the MPC's fast path);
* the QP in ``z = [dU; s]`` (``s`` the soft output-bound slack, penalised
  ``soft_weight (s^2 + s)``): ``l0 - L_b p <= A_qp z <= u0 - L_b p``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import finite_float, positive_float
from .condensing import Condensed

Array = NDArray[np.float64]

__all__ = ["BIG", "MPCBounds", "MPCQPData", "assemble"]

#: OSQP_INFTY: "no bound"
BIG = 1e30


def _opt(name: str, v: Any, unit: str) -> float | None:
    return None if v is None else finite_float(name, v, unit)


@dataclass(frozen=True)
class MPCBounds:
    """Rate and soft output bounds of an MPC, validated (input bounds are the model's).

    Attributes
    ----------
    du_min, du_max : float or None
        Rate bounds [V per sample], ``du_min <= 0 <= du_max`` (holding must be allowed).
    y_min, y_max : float or None
        Soft output bounds [mm], ``y_min < y_max``.
    soft_weight : float
        Penalty of the slack ``soft_weight (s^2 + s)`` [1/mm^2 and 1/mm], ``> 0``.
    """

    du_min: float | None = None
    du_max: float | None = None
    y_min: float | None = None
    y_max: float | None = None
    soft_weight: float = 1e4

    def __post_init__(self) -> None:
        f = object.__setattr__
        f(self, "du_min", _opt("du_min", self.du_min, "V"))
        f(self, "du_max", _opt("du_max", self.du_max, "V"))
        if self.du_min is not None and self.du_min > 0:
            raise ValueError(f"du_min must be <= 0 [V] (holding the input must be allowed), "
                             f"got {self.du_min:g}")
        if self.du_max is not None and self.du_max < 0:
            raise ValueError(f"du_max must be >= 0 [V], got {self.du_max:g}")
        f(self, "y_min", _opt("y_min", self.y_min, "mm"))
        f(self, "y_max", _opt("y_max", self.y_max, "mm"))
        if self.y_min is not None and self.y_max is not None and not self.y_min < self.y_max:
            raise ValueError("y_min must be < y_max [mm]")
        f(self, "soft_weight", positive_float("soft_weight", self.soft_weight))

    @property
    def has_rate(self) -> bool:
        """True with a rate bound."""
        return self.du_min is not None or self.du_max is not None

    @property
    def has_soft(self) -> bool:
        """True with a soft output bound."""
        return self.y_min is not None or self.y_max is not None

    def rate(self) -> tuple[float | None, float | None] | None:
        """``(du_min, du_max)``, or None without rate bounds."""
        return (self.du_min, self.du_max) if self.has_rate else None

    def output(self, y_op: float) -> tuple[float | None, float | None] | None:
        """Soft output bounds in deviations from ``y_op`` [mm], or None without them."""
        if not self.has_soft:
            return None
        return (None if self.y_min is None else self.y_min - y_op,
                None if self.y_max is None else self.y_max - y_op)


@dataclass(frozen=True)
class MPCQPData:
    """Model-dependent data of the MPC's QP (see the module docs).

    Shapes: ``n_p`` the parameter length, ``nz = Hu (+ 1 with soft bounds)``, ``m`` the QP's
    rows.
    """

    Fq: Array          # (Hu, n_p): q = Fq p
    K: Array           # (Hu, n_p): unconstrained dU = K p
    P: Array           # (Hu, Hu): 2 H
    Cchk: Array        # (rows, n_p): hard-form constraint rows of the unconstrained optimum
    clo: Array         # their lower bounds (with 1e-12 slack)
    chi: Array         # their upper bounds (with 1e-12 slack)
    Pqp: Array         # (nz, nz)
    Aqp: Array         # (m, nz)
    Lb: Array          # (m, n_p)
    l0: Array          # (m,)
    u0: Array          # (m,)
    q_soft: float      # linear weight of the slack
    lo_u: Array        # (Hu,) input bounds in deviations
    hi_u: Array        # (Hu,)


def _error_maps(cd: Condensed, n_p: int, ix: int, iu: int) -> tuple[Array, Array]:
    """Return ``E`` (``eps = E p``, Eq. 5.45) and ``O`` (the free response in p-form).

    ``E = [I, -Psi, -Upsilon, 0]``, shape ``(Hp, n_p)``; ``O = -E`` without the reference part:
    the predicted outputs are ``Theta dU + O p`` [mm].
    """
    Hp = cd.Theta.shape[0]
    E = np.zeros((Hp, n_p))
    E[:, :Hp] = np.eye(Hp)
    E[:, ix:iu] = -cd.Psi
    E[:, iu] = -cd.Upsilon[:, 0]
    O = -E
    O[:, :Hp] = 0.0
    return E, O


def assemble(cd: Condensed, n_p: int, ix: int, iu: int, u_bounds: tuple[float, float],
             du_bounds: tuple[float | None, float | None] | None,
             y_bounds: tuple[float | None, float | None] | None,
             soft_weight: float) -> MPCQPData:
    """Build :class:`MPCQPData` for the condensed model ``cd``.

    Parameters
    ----------
    cd : Condensed
        Prediction and QP matrices (Eq. 5.43-5.47).
    n_p, ix, iu : int
        Parameter length and the positions of ``x(k)`` (``ix .. iu - 1``) and ``u(k-1)``
        (``iu``) in ``p``.
    u_bounds : (float, float)
        Input bounds in deviations from ``u_op`` [V].
    du_bounds : (float or None, float or None) or None
        Rate bounds [V per sample]; None: none.
    y_bounds : (float or None, float or None) or None
        Soft output bounds in deviations from ``y_op`` [mm]; None: none.
    soft_weight : float
        Slack penalty.
    """
    Hp, Hu = cd.Theta.shape
    H = cd.H
    E, O = _error_maps(cd, n_p, ix, iu)
    ThQ = cd.Theta.T * cd.Q  # Theta^T Q, shape (Hu, Hp)
    Fq = -2.0 * ThQ @ E  # q = -G = Fq p
    K = np.linalg.solve(H, ThQ @ E)  # dU_unc = H^-1 G / 2 = K p
    P = 2.0 * H
    L = np.tril(np.ones((Hu, Hu)))
    rows, lo, hi = [], [], []
    eu = np.zeros(n_p)
    eu[iu] = 1.0
    rows.append(L @ K + eu)
    lo.append(np.full(Hu, u_bounds[0]))
    hi.append(np.full(Hu, u_bounds[1]))
    if du_bounds is not None:
        dmin, dmax = du_bounds
        rows.append(K)
        lo.append(np.full(Hu, -BIG if dmin is None else dmin))
        hi.append(np.full(Hu, BIG if dmax is None else dmax))
    ymin = ymax = 0.0
    if y_bounds is not None:
        ymin = -BIG if y_bounds[0] is None else y_bounds[0]
        ymax = BIG if y_bounds[1] is None else y_bounds[1]
        rows.append(cd.Theta @ K + O)
        lo.append(np.full(Hp, ymin))
        hi.append(np.full(Hp, ymax))
    Cchk = np.ascontiguousarray(np.vstack(rows))
    clo = np.concatenate(lo) - 1e-12
    chi = np.concatenate(hi) + 1e-12
    # QP in z = [dU ; s]:  l0 - Lb p <= Aqp z <= u0 - Lb p
    soft = y_bounds is not None
    nz = Hu + (1 if soft else 0)
    Pqp = np.zeros((nz, nz))
    Pqp[:Hu, :Hu] = P
    Aq, Lb, l0, u0 = [np.hstack([L, np.zeros((Hu, nz - Hu))])], [np.tile(eu, (Hu, 1))], \
        [lo[0]], [hi[0]]
    if du_bounds is not None:
        Aq.append(np.hstack([np.eye(Hu), np.zeros((Hu, nz - Hu))]))
        Lb.append(np.zeros((Hu, n_p)))
        l0.append(lo[1])
        u0.append(hi[1])
    q_soft = 0.0
    if soft:
        Pqp[Hu, Hu] = 2.0 * soft_weight
        q_soft = soft_weight
        one = np.ones((Hp, 1))
        Aq += [np.hstack([cd.Theta, one]), np.hstack([cd.Theta, -one]), np.eye(1, nz, Hu)]
        Lb += [O, O, np.zeros((1, n_p))]
        l0 += [np.full(Hp, ymin), np.full(Hp, -BIG), np.zeros(1)]
        u0 += [np.full(Hp, BIG), np.full(Hp, ymax), np.full(1, BIG)]
    return MPCQPData(Fq=Fq, K=K, P=P, Cchk=Cchk, clo=clo, chi=chi, Pqp=Pqp, Aqp=np.vstack(Aq),
                     Lb=np.ascontiguousarray(np.vstack(Lb)), l0=np.concatenate(l0),
                     u0=np.concatenate(u0), q_soft=q_soft, lo_u=lo[0], hi_u=hi[0])

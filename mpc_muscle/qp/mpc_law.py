"""The MPC's control law for one model, frozen: what its Python step and its C export read.

:class:`MPCLaw` holds the parameter layout ``p = [T(k+1..k+Hp); x(k); u(k-1); 1]``
(:class:`ParameterLayout`), the bounds, the one-step predictor ``y(k+1|k) = A0 x + B0 u``, the
condensed matrices (:class:`~mpc_muscle.qp.condensing.Condensed`) and the QP data of
:func:`~mpc_muscle.qp.mpc_qp.assemble` (:class:`~mpc_muscle.qp.mpc_qp.MPCQPData`: the
unconstrained gain ``K``, the fast-path rows ``C_chk``, the QP in ``z = [dU; s]``).

A new model gives a new law (:meth:`MPCLaw.build`, the condensing of Eq. 5.43-5.47,
:meth:`~mpc_muscle.qp.condensing.Condensed.build`);
the adaptive MPC, whose model changes every step, derives it from the step response
(:meth:`MPCLaw.lean`), and what only a QP solve needs is then computed when first read
(``functools.cached_property``: the law's value never changes, only when it is computed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import cast

import numpy as np
from numpy.typing import NDArray

from .condensing import Condensed, StepResponse, check_hessian
from .mpc_qp import BIG, MPCBounds, MPCQPData, assemble
from .problem import QPProblem

__all__ = ["MPCLaw", "ParameterLayout"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ParameterLayout:
    """Layout of the MPC's parameter vector ``p = [T(k+1..k+Hp); x(k); u(k-1); 1]``.

    ``p[:Hp]`` the reference preview (deviations), ``p[ix:iu]`` the ARX-form state ``x(k)``
    (its first ``na`` entries the past outputs), ``p[iu]`` ``u(k-1)`` (deviation),
    ``p[n_p - 1] = 1``.
    """

    Hp: int
    nx: int
    na: int

    @property
    def ix(self) -> int:
        """Index of ``x(k)`` in ``p``."""
        return self.Hp

    @property
    def iu(self) -> int:
        """Index of ``u(k-1)`` in ``p``."""
        return self.Hp + self.nx

    @property
    def n_p(self) -> int:
        """Length of ``p``."""
        return self.Hp + self.nx + 2


def _frozen(a: Array) -> Array:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MPCLaw:
    """The MPC law of one prediction model (frozen; see the module docs).

    Attributes
    ----------
    layout : ParameterLayout
    Hu : int
        Control horizon [samples].
    Q, R : ndarray
        Output and move weights, shapes ``(Hp,)``, ``(Hu,)``.
    u_min, u_max, u_op, y_op : float
        Input bounds [V] and the operating point [V], [mm].
    constrained, has_rate, has_soft : bool
        Bounds enforced at all; rate bounds; soft output bounds.
    A0 : ndarray, shape ``(nx,)``
        First row of the ARX-form ``A`` (read-only); with :attr:`B0` the one-step prediction
        ``y(k+1|k) = A0 x(k) + B0 u(k)`` (deviations).
    B0 : float
    source : Condensed or StepResponse
        What the law was derived from (the full condensing, or a lean rebuild's step
        response).
    base : MPCQPData
        The QP data of the last full build. For a lean law only its model-independent parts
        count (input-bound rows); read :attr:`qp`.
    gain : ndarray or None
        Lean law: the unconstrained gain ``K`` when the rebuild computed it (the fast-path test
        then comes first); None: derived when read.
    input_space : (ndarray, ndarray) or None
        Lean law: the box QP ``(P_v, F_v)`` when the rebuild computed it (the compiled
        rebuild); None: derived by the solver from ``H`` and ``Theta^T Q E``.
    """

    layout: ParameterLayout
    Hu: int
    Q: Array
    R: Array
    u_min: float
    u_max: float
    u_op: float
    y_op: float
    constrained: bool
    has_rate: bool
    has_soft: bool
    A0: Array
    B0: float
    source: Condensed | StepResponse
    base: MPCQPData
    gain: Array | None = None
    input_space: tuple[Array, Array] | None = None

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def build(cls, A: Array, B: Array, C: Array, layout: ParameterLayout, Hu: int, Q: Array,
              R: Array, u_min: float, u_max: float, u_op: float, y_op: float,
              constrained: bool, bounds: MPCBounds) -> MPCLaw:
        """Return the law of ``(A, B, C)`` by the full condensing; ValueError if refused."""
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
            raise ValueError("model: A, B, C must be finite")
        cd = Condensed.build(A, B, C, layout.Hp, Hu, Q, R)
        check_hessian(cd, R)
        d = assemble(cd, layout.n_p, layout.ix, layout.iu, (u_min - u_op, u_max - u_op),
                     bounds.rate(), bounds.output(y_op), bounds.soft_weight)
        return cls(layout, Hu, Q, R, u_min, u_max, u_op, y_op, constrained, bounds.has_rate,
                   bounds.has_soft, _frozen(np.array(A[0], dtype=float)), float(B[0, 0]), cd, d)

    @property
    def full(self) -> bool:
        """True for a law of the full condensing (:meth:`build`), False for a lean one."""
        return self.source.__class__ is Condensed

    def lean(self, sr: StepResponse, A0: Array, B0: float, gain: Array | None = None,
             input_space: tuple[Array, Array] | None = None) -> MPCLaw:
        """Return the law of another model of this design, from its step response ``sr``.

        For designs with input bounds only (the QP rows do not depend on the model).
        """
        return MPCLaw(self.layout, self.Hu, self.Q, self.R, self.u_min, self.u_max, self.u_op,
                      self.y_op, self.constrained, self.has_rate, self.has_soft, A0, B0, sr,
                      self.base, gain, input_space)

    # -- derived (computed once, when first read) -------------------------------------------------
    @cached_property
    def qp(self) -> MPCQPData:
        """The QP data (:class:`~mpc_muscle.qp.mpc_qp.MPCQPData`) of this law."""
        if self.full:
            return self.base
        sr = cast(StepResponse, self.source)
        P = 2.0 * sr.H
        Pqp = self.base.Pqp.copy()
        Pqp[: self.Hu, : self.Hu] = P
        return replace(self.base, Fq=-2.0 * sr.ThQE, K=self.K, P=P, Cchk=self.Cchk, Pqp=Pqp)

    @cached_property
    def condensed(self) -> Condensed:
        """Prediction and QP matrices (Eq. 5.43-5.47)."""
        src = self.source
        if isinstance(src, Condensed):
            return src
        return Condensed(src.Psi, src.S[1:, None], src.Theta, self.Q, self.R, src.H)

    @cached_property
    def K(self) -> Array:
        """Unconstrained law ``dU = K p`` (Eq. 5.48), shape ``(Hu, n_p)``."""
        if self.full:
            return self.base.K
        if self.gain is not None:
            return self.gain
        sr = cast(StepResponse, self.source)
        return cast(Array, np.linalg.solve(sr.H, sr.ThQE))

    @cached_property
    def K0(self) -> Array:
        """First row of :attr:`K`: the move of this step, ``du(k) = K0 p``."""
        return np.ascontiguousarray(self.K[0]) if self.full else self.K[0].copy()

    @cached_property
    def Cchk(self) -> Array:
        """Constraint rows ``c = C_chk p`` of the unconstrained optimum (the fast-path test)."""
        if self.full:
            return self.base.Cchk
        Cchk = np.cumsum(self.K, axis=0)               # L K, L lower-triangular ones
        Cchk[:, self.layout.iu] += 1.0
        return Cchk

    @cached_property
    def disturbance_weights(self) -> Array:
        """``1 - Psi e_y``: how a constant output disturbance enters the predictions."""
        ey = np.zeros(self.layout.nx)
        ey[: self.layout.na] = 1.0
        g: Array = 1.0 - self.condensed.Psi @ ey     # Any or Array by numpy version
        return g

    # -- the law --------------------------------------------------------------------------------
    def unconstrained(self, p: Array, u_prev: float) -> float:
        """Return the unconstrained law's command [V] for ``p``, clipped to the bounds."""
        return min(max(u_prev + float(self.K0.dot(p)) + self.u_op, self.u_min), self.u_max)

    def feasible(self, p: Array) -> bool:
        """Return True when the unconstrained optimum meets every bound (the fast path)."""
        c = self.Cchk @ p
        d = self.base
        return bool((c >= d.clo).all() and (c <= d.chi).all())

    def problem(self, p: Array) -> QPProblem:
        """Return the QP of ``p`` in ``z = [dU; s]`` (``s`` only with output bounds)."""
        d = self.qp
        q = np.full(d.Pqp.shape[0], d.q_soft)
        q[: self.Hu] = d.Fq @ p
        off = d.Lb @ p
        lo, hi = d.l0 - off, d.u0 - off
        lo[d.l0 <= -BIG] = -np.inf
        hi[d.u0 >= BIG] = np.inf
        return QPProblem(P=d.Pqp, q=q, A=d.Aqp, l=lo, u=hi)

"""Model predictive control with multiple coincident points (section 5.6, Eq. 5.39-5.52).

The cost minimised at every step k is

    V(k) = sum_{i=1..Hp} Q_i (y(k+i|k) - r(k+i))^2 + sum_{i=0..Hu-1} R_i du(k+i|k)^2,

``u(k) = u(k-1) + du(k|k)``, the input held after the control horizon, with the predictions of
the condensed form ``Y = Psi x(k) + Upsilon u(k-1) + Theta dU`` (Eq. 5.43-5.45, see
:mod:`mpc_muscle.qp.condensing`), i.e. ``V = const - G^T dU + dU^T H dU`` with
``H = Theta^T Q Theta + R`` and ``G = 2 Theta^T Q eps`` (Eq. 5.46-5.47). The sum starts at
``i = 1``: Eq. 5.39 starts at ``i = 0``, but ``y(k|k)`` does not depend on the moves.

The QP is solved in the move space ``dU`` (OSQP form ``min 0.5 dU^T (2H) dU - G^T dU``).
"""

from __future__ import annotations

import math
import time
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import model_input_bounds, positive_float, positive_int
from ..dynamics.arx import ARXHistory
from ..estimation.disturbance import OutputDisturbanceObserver
from ..qp.backend import EXACT_BOX_SOLVERS, parse_solver
from ..qp.box_active_set import BoxActiveSet
from ..qp.box_warm import WarmBoxQP, input_space_qp
from ..qp.certified import CERTIFY_TOL, CertifiedSolver
from ..qp.condensing import (
    Condensed,
    StepResponse,
    StepResponseCondenser,
    check_hessian,
    weights,
)
from ..qp.mpc_qp import BIG, MPCBounds, assemble
from ..qp.problem import QPProblem
from .base import Controller, StepInfo, measurement_value, model_matrices, reference_into

Array = NDArray[np.float64]

_BIG = BIG  # OSQP_INFTY: "no bound"
_EXACT = EXACT_BOX_SOLVERS
__all__ = ["CERTIFY_TOL", "MPC"]


class MPC(Controller):
    """Condensed-QP MPC on an ARX model (Eq. 5.39-5.52).

    ``V(k) = sum_{i=1..Hp} Q_i (y(k+i|k) - r(k+i))^2 + sum_{i=0..Hu-1} R_i du(k+i|k)^2``,
    ``u(k) = u(k-1) + du(k|k)``, subject to ``u_min <= u(k+j|k) <= u_max`` for ``j < Hu``
    (cumulative sums of dU), optional rate bounds ``du_min <= du(k+j|k) <= du_max`` and optional
    soft output bounds ``y_min - s <= y(k+i|k) <= y_max + s``, ``s >= 0`` with the penalty
    ``soft_weight (s^2 + s)``.

    The controller keeps its own ARX-form state ``[y(k) .. y(k-na+1), u(k-1) ..]`` from the
    measured outputs and its own past commands (before the first step: past outputs y(0), past
    inputs 0 V). With an operating point (``model.y_op``, ``model.u_op``) it works in
    deviations.

    Parameters
    ----------
    model : ARX
        Prediction model (``A``, ``B``, ``C``, ``na``, ``Ts``, optional ``y_op``, ``u_op``).
    Hp : int
        Prediction horizon [samples], ``Hp >= 1``.
    Hu : int, optional
        Control horizon [samples], ``1 <= Hu <= Hp`` (default ``Hp``).
    Q : float or array_like, shape ``(Hp,)``
        Output weights Q(1) .. Q(Hp) [1/mm^2], ``>= 0``, at least one ``> 0`` (a zero removes a
        coincidence point).
    R : float or array_like, shape ``(Hu,)``
        Move weights R(0) .. R(Hu-1) [1/V^2], ``>= 0``.
    u_min, u_max : float
        Input bounds [V], ``u_min < u_max``.
    constrained : bool
        False: the unconstrained law ``dU = H^-1 G / 2`` with the command clipped.
    solver : str
        ``"osqp"`` (stateful OSQP, default), ``"active-set"`` (exact active-set method over a
        lazily built cache of affine laws, input bounds only), ``"explicit"`` (the same with
        all ``3^Hu`` laws built at construction, ``Hu <= 7``), or ``"qpsolvers:<name>"`` /
        ``"<name>"`` for any solver installed for qpsolvers.
    du_min, du_max : float, optional
        Rate bounds [V per sample].
    y_min, y_max : float, optional
        Soft output bounds [mm].
    soft_weight : float
        Penalty of the output-bound slack [1/mm^2 and 1/mm].
    disturbance : bool
        Estimate a constant output disturbance d (``y = G u + d``,
        :class:`~mpc_muscle.estimation.disturbance.OutputDisturbanceObserver`, innovation-gated:
        a spike is flagged ``info.extra["outlier"]`` and does not move d) and use it in the
        predictions, which makes tracking offset-free; default off, as in the thesis.
    disturbance_gain : float
        Fraction of the estimation error the observer removes per step, in (0, 1] (default
        0.2; 1 is deadbeat but amplifies noise by ``1 / (1 - sum a_i)``, 47 for G3).
    solver_settings : dict, optional
        Passed to the backend (OSQP settings, or qpsolvers options).

    Attributes
    ----------
    info : StepInfo
        Diagnostics of the last step (``status``: ``"fast_path"``, ``"solved"``,
        ``"unconstrained"``, ``"fallback"`` or ``"bad_measurement"``).
    condensed : Condensed
        Prediction and QP matrices.
    """

    #: the QP solver of the iterative path (a subclass may substitute, e.g. fault injection)
    #: :meta private:
    certified_solver: type[CertifiedSolver] = CertifiedSolver
    #: compiled kernels for the per-step rebuild and box QP (AdaptiveMPC(compiled=False): off)
    _kernels_on = True

    def __init__(self, model: Any, Hp: int, Hu: int | None = None, Q: ArrayLike = 1.0,
                 R: ArrayLike = 0.1, u_min: float = -10.0, u_max: float = 10.0,
                 constrained: bool = True, solver: str = "osqp", *,
                 du_min: float | None = None, du_max: float | None = None,
                 y_min: float | None = None, y_max: float | None = None,
                 soft_weight: float = 1e4, disturbance: bool = False,
                 disturbance_gain: float = 0.2,
                 solver_settings: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.model = model
        A, B, C, na = model_matrices(model)
        self.Ts = positive_float("model.Ts", getattr(model, "Ts", None), "s")
        self.Hp = positive_int("Hp", Hp)
        self.Hu = self.Hp if Hu is None else positive_int("Hu", Hu, maximum=self.Hp)
        self.Q = weights("Q", Q, self.Hp, need_positive=True)
        self.R = weights("R", R, self.Hu)
        self.u_min, self.u_max = model_input_bounds(model, u_min, u_max)
        self.bounds = MPCBounds(du_min, du_max, y_min, y_max, soft_weight)
        b = self.bounds
        self.du_min, self.du_max, self.y_min, self.y_max = b.du_min, b.du_max, b.y_min, b.y_max
        self.soft_weight = b.soft_weight
        if not isinstance(constrained, (bool, np.bool_)):
            raise ValueError(f"constrained must be True or False, got {constrained!r}")
        self.constrained = bool(constrained)
        self.disturbance = bool(disturbance)
        self._obs = OutputDisturbanceObserver(disturbance_gain)
        self.disturbance_gain = self._obs.gain
        self.solver = solver
        self._solver_name = parse_solver(solver)
        self.solver_settings = dict(solver_settings or {})
        self._has_rate, self._has_soft = b.has_rate, b.has_soft
        if self.constrained and solver in _EXACT:
            if self._has_rate or self._has_soft:
                raise ValueError(f"solver={solver!r} handles input bounds only; use "
                                 "solver='osqp' with rate or output bounds")
            if solver == "explicit" and self.Hu > 7:
                raise ValueError(f"solver='explicit' needs Hu <= 7 (3^Hu regions), got "
                                 f"Hu = {self.Hu}; use solver='active-set'")
        self.y_op = float(getattr(model, "y_op", 0.0) or 0.0)
        self.u_op = float(getattr(model, "u_op", 0.0) or 0.0)
        self.na = na
        self.nx = A.shape[0]
        # parameter vector p = [T(k+1..k+Hp) ; x(k) ; u(k-1) ; 1] in deviations
        self._ix = self.Hp
        self._iu = self.Hp + self.nx
        self.n_p = self.Hp + self.nx + 2
        self._p = np.zeros(self.n_p)
        self._p[-1] = 1.0
        # the ARX-form state x(k) lives inside p, where the QP reads it
        self._hist = ARXHistory(model, out=self._p[self._ix:self._iu])
        self._pT = self._p[: self.Hp]   # the reference preview part of p (a view)
        #: OSQP (or another backend) certified by the duality gap, completed by DAQP
        self._qp: CertifiedSolver | None = None
        self._condenser = StepResponseCondenser(self.Hp, self.Hu, self.Q, self.R, self.n_p,
                                                self._ix, self._iu)
        self._box: BoxActiveSet | None = None
        self._wbox: WarmBoxQP | None = None   # adaptive: box QP rebuilt every step
        self._solver_stale = False
        self._light = False
        self._pending: StepResponse | None = None
        self._pending_K = False
        self._qp_version = 0          # bumped whenever the QP matrices change
        self._build(A, B, C)
        self.reset()

    # -- construction -------------------------------------------------------------------------
    def _build(self, A: Array, B: Array, C: Array) -> None:
        """(Re)build every matrix that depends on the model (also used by update_model)."""
        Hp, Hu, nx, n_p = self.Hp, self.Hu, self.nx, self.n_p
        # validate everything before any state changes: a refused model (an adaptive estimate
        # gone wrong) must leave the controller exactly as it was
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
            raise ValueError("model: A, B, C must be finite")
        cd = Condensed.build(A, B, C, Hp, Hu, self.Q, self.R)
        check_hessian(cd, self.R)
        if self.disturbance:
            self._obs.set_model(float(np.sum(A[0, : self.na])))
        self._solver_stale = False
        self._light = False
        self.condensed = cd
        ey = np.zeros(nx)
        ey[: self.na] = 1.0
        self._wd = 1.0 - cd.Psi @ ey
        self._A0 = np.array(A[0], dtype=float)
        self._B0 = float(B[0, 0])
        d = assemble(cd, n_p, self._ix, self._iu,
                     (self.u_min - self.u_op, self.u_max - self.u_op), self.bounds.rate(),
                     self.bounds.output(self.y_op), self.soft_weight)
        self._Fq, self._K, self._P = d.Fq, d.K, d.P
        self._K0 = np.ascontiguousarray(self._K[0])
        self._Cchk, self._clo, self._chi = d.Cchk, d.clo, d.chi
        self._Pqp, self._Aqp, self._Lb, self._l0, self._u0 = d.Pqp, d.Aqp, d.Lb, d.l0, d.u0
        self._q_soft = d.q_soft
        self._qp_version += 1
        nz = self._nz = d.Pqp.shape[0]
        self._qbuf = np.zeros(nz)
        self._qbuf[Hu:] = self._q_soft
        if not self.constrained:
            return
        if self.solver in _EXACT:
            # v = u(k-1) 1 + L dU (absolute future inputs, deviations): a box QP in v
            Pv, Fv = input_space_qp(self._P, self._Fq, self._iu)
            self._box = BoxActiveSet(Pv, Fv, d.lo_u, d.hi_u,
                                     precompute=self.solver == "explicit")
        else:
            prob = self._problem_now()
            if self._qp is None:
                settings = dict(self.solver_settings)
                if self._solver_name == "osqp":
                    # the slack's weight is ~1e4 times the moves': solve for s sqrt(w)
                    scale = np.ones(nz)
                    if self._has_soft:
                        scale[Hu] = 1.0 / math.sqrt(self.soft_weight)
                    settings["var_scale"] = scale
                self._qp = self.certified_solver(prob, self._solver_name, **settings)
            else:
                self._qp.update(q=prob.q, l=prob.l, u=prob.u, P=prob.P, A=prob.A)

    def _problem_now(self) -> QPProblem:
        self._materialize()
        p = self._p
        q = self._qbuf.copy()
        q[: self.Hu] = self._Fq @ p
        off = self._Lb @ p
        lo, hi = self._l0 - off, self._u0 - off
        lo[self._l0 <= -_BIG] = -np.inf
        hi[self._u0 >= _BIG] = np.inf
        return QPProblem(P=self._Pqp, q=q, A=self._Aqp, l=lo, u=hi)

    def update_model(self, model: Any) -> None:
        """Replace the prediction model (same orders), keeping the controller's history.

        The prediction matrices are rebuilt and the QP is updated in place (OSQP: new ``P``
        and ``A`` values, same pattern). Adaptive MPC, which changes its model every step,
        uses a lean rebuild from the step response where it applies
        (:class:`~mpc_muscle.controllers.adaptive.AdaptiveMPC`).
        """
        A, B, C, na = model_matrices(model)
        if A.shape[0] != self.nx or na != self.na:
            raise ValueError(f"model must have nx = {self.nx} and na = {self.na} like the "
                             f"current one")
        self._rebuild(A, B, C)
        self.model = model

    def _rebuild(self, A: Array, B: Array, C: Array) -> None:
        """Rebuild for a new model (adaptive MPC overrides it with a lean rebuild)."""
        self._build(A, B, C)

    def _materialize(self) -> None:
        """Derive the QP matrices deferred by the last lean rebuild (``_pending``)."""
        if self._pending is None:
            return
        sr = self._pending
        Psi, S, Theta, H, ThQE = sr.Psi, sr.S, sr.Theta, sr.H, sr.ThQE
        self._pending = None
        if self._pending_K:
            self._pending_K = False
            self._set_gain(cast(Array, np.linalg.solve(H, ThQE)))
        self._Fq = -2.0 * ThQE
        self._P = 2.0 * H
        self._Pqp[: self.Hu, : self.Hu] = self._P
        self._qp_version += 1
        self._condensed = Condensed(Psi, S[1:, None], Theta, self.Q, self.R, H)

    def _set_gain(self, K: Array) -> None:
        """Set the unconstrained law ``dU = K p`` and its input-bound rows ``L K p + u(k-1)``."""
        self._K = K
        self._K0 = K[0].copy()
        Cchk = np.cumsum(K, axis=0)                    # L K, L lower-triangular ones
        Cchk[:, self._iu] += 1.0
        self._Cchk = Cchk

    @property
    def condensed(self) -> Condensed:
        """Prediction and QP matrices of the current model (equations 5.43-5.47)."""
        self._materialize()
        return self._condensed

    @condensed.setter
    def condensed(self, value: Condensed) -> None:
        self._pending = None
        self._condensed = value

    def _set_box_data(self, H: Array, ThQE: Array) -> None:
        """Hand the lean rebuild's data to the warm-started box QP (no cache of laws)."""
        if self._wbox is None:
            self._wbox = WarmBoxQP(self.Hu, self._iu, self.u_min - self.u_op,
                                   self.u_max - self.u_op, compiled=self._kernels_on)
        self._wbox.set_data(H, ThQE)
        self._box = None
        self._light = True
        self._solver_stale = False

    def _refresh_solver(self) -> None:
        """Bring the QP solver up to date with the matrices of the last lean rebuild."""
        self._solver_stale = False
        if self.solver in _EXACT:
            if self._pending is not None:
                H, ThQE = self._pending.H, self._pending.ThQE
            else:
                H, ThQE = 0.5 * self._P, -0.5 * self._Fq
            self._set_box_data(H, ThQE)
        elif self._qp is not None:
            self._materialize()
            self._qp.update(P=self._Pqp)

    def last_qp(self) -> QPProblem:
        """Return the QP of the last step, in ``z = [dU ; s]`` (``s`` only with output bounds)."""
        return self._problem_now()

    @property
    def last_u_prev(self) -> float:
        """``u(k-1)`` [V] used by the last step (so ``u(k) = last_u_prev + dU[0]``)."""
        return float(self._p[self._iu]) + self.u_op

    # -- Controller ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the history: the next step assumes the plant at rest at its measurement."""
        self._p[:-1] = 0.0
        self._hist.reset()
        self._u_last = 0.0  # absolute [V]; past inputs are 0 before the first step
        self._obs.reset()
        self.info = StepInfo()
        if self._box is not None:
            self._box.last = self._box.unconstrained
        if self._qp is not None:
            self._qp.warm_start(x=np.zeros(self._nz), y=np.zeros(self._Aqp.shape[0]))

    def _hold(self, status: str) -> float:
        """Hold the last command (clipped), flagged ``status``."""
        self.info = StepInfo(status=status, fallback=True)
        u = min(max(self._u_last, self.u_min), self.u_max)
        self._u_last = u
        return u

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Command u(k) [V] from the measured output y(k) [mm] and the preview r(k+1..) [mm].

        A non-finite measurement holds the last command (flagged ``"bad_measurement"``);
        the missing output is replaced by the model's one-step prediction in the history.
        """
        reference_into(self._pT, r)
        return self._step_on_preview(y)

    def _step_on_preview(self, y: float) -> float:
        """:meth:`step` with the preview already written into ``p`` (validated)."""
        p = self._p
        Hp, ix, iu = self.Hp, self._ix, self._iu
        yv = measurement_value(y)
        bad = not math.isfinite(yv)
        outlier = False
        if bad and not self._hist.started:
            return self._hold("bad_measurement")
        u_prev = self._u_last - self.u_op
        if not self._hist.started:
            yd = yv - self.y_op
            self._hist.start(yd)
            self._obs.reset()
        else:
            if bad or self.disturbance:
                # one-step prediction y(k|k-1) from the history still in p (with the
                # current disturbance estimate: the model runs on y - d)
                y_pred = (float(self._A0.dot(p[ix:iu])) + self._B0 * u_prev
                          + self._obs.offset)
                if bad:
                    yd = y_pred
                else:
                    yd = yv - self.y_op
                    # one spike must not become a disturbance estimate (x 1/(1 - sum a))
                    outlier = not self._obs.update(yd - y_pred)
            else:
                yd = yv - self.y_op
            self._hist.push(yd, u_prev)
        p[iu] = u_prev
        if self.disturbance:
            # Y = Psi (x - d e_y) + ... + d: folded into the reference, T - d (1 - Psi e_y)
            p[:Hp] -= self.y_op
            p[:Hp] -= self._obs.d * self._wd
        elif self.y_op != 0.0:
            p[:Hp] -= self.y_op
        if bad:
            return self._hold("bad_measurement")
        u = self._solve(p, u_prev)
        if u != u:  # NaN from an absurd (huge but finite) measurement: hold
            return self._hold("fallback")
        if outlier:
            self.info.extra["outlier"] = True
        self._u_last = u
        return u

    def _feasible(self, p: Array) -> bool:
        """Return True when the unconstrained optimum meets every bound (the fast path)."""
        c = self._Cchk @ p
        return bool((c >= self._clo).all() and (c <= self._chi).all())

    def _unconstrained(self, p: Array, u_prev: float) -> float:
        """Return the unconstrained law's command [V], clipped to the input bounds."""
        return min(max(u_prev + float(self._K0.dot(p)) + self.u_op, self.u_min), self.u_max)

    def _solve(self, p: Array, u_prev: float) -> float:
        """Move of this step (absolute command [V], clipped); sets :attr:`info`."""
        umin, umax, uop = self.u_min, self.u_max, self.u_op
        if not self.constrained:
            self.info = StepInfo(status="unconstrained")
            return self._unconstrained(p, u_prev)
        if self._solver_stale:
            if self._feasible(p):
                if self._light and self._wbox is not None:
                    self._wbox.forget_active()  # warm start of the next box solve
                self.info = StepInfo(status="fast_path", fast_path=True)
                return self._unconstrained(p, u_prev)
            self._refresh_solver()
        if self._light and self._wbox is not None:
            t0 = time.perf_counter()
            got = self._wbox.solve(p)
            if got is None:  # non-finite data
                return math.nan
            v0, active, it = got
            fast = not active  # the unconstrained optimum was feasible
            self.info = StepInfo(status="fast_path" if fast else "solved", iterations=it,
                                 solve_time=time.perf_counter() - t0, fast_path=fast,
                                 active=active)
            return min(max(v0 + uop, umin), umax)
        box = self._box
        if box is not None:
            t0 = time.perf_counter()
            try:
                v0, reg, it = box.solve_first(p)
            except ValueError:  # non-finite data
                return math.nan
            dt = time.perf_counter() - t0
            fast = not reg.active
            self.info = StepInfo(status="fast_path" if fast else "solved", iterations=it,
                                 solve_time=dt, fast_path=fast, active=reg.active)
            return min(max(v0 + uop, umin), umax)
        if self._feasible(p):
            self.info = StepInfo(status="fast_path", fast_path=True)
            return self._unconstrained(p, u_prev)
        if not np.all(np.isfinite(p)):
            return math.nan
        q = self._qbuf
        q[: self.Hu] = self._Fq @ p
        off = self._Lb @ p
        lo, hi = self._l0 - off, self._u0 - off
        qp = self._qp
        assert qp is not None
        qp.update_vectors(q, lo, hi)
        res = qp.solve()
        sol = res.solution
        extra: dict[str, Any] = {}
        if res.error_bound is not None:
            extra["error_bound"] = res.error_bound
        if res.exact:
            extra["solver_status"] = res.primary.status.value
        if res.ok:
            if res.exact:
                extra["exact_solver"] = "daqp"
            act = () if sol.y is None else tuple(np.flatnonzero(np.abs(sol.y) > 1e-9).tolist())
            self.info = StepInfo(status="solved", iterations=res.iterations,
                                 solve_time=res.solve_time, active=act, extra=extra)
            return min(max(u_prev + float(sol.x[0]) + uop, umin), umax)
        # both solvers failed: the saturated unconstrained move, flagged
        self.info = StepInfo(status="fallback", iterations=res.iterations,
                             solve_time=res.solve_time, fallback=True, extra=extra)
        return self._unconstrained(p, u_prev)

    @property
    def qp_solver(self) -> CertifiedSolver | None:
        """The certified QP solver of the iterative path (None for the exact box solvers)."""
        return self._qp

    @property
    def exact_completions(self) -> int:
        """Steps whose QP the iterative solver did not certify and DAQP solved exactly."""
        return 0 if self._qp is None else self._qp.exact_completions

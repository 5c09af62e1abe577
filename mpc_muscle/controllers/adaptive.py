"""Adaptive MPC: the condensed-QP MPC with its ARX parameters estimated by RLS every step.

Thesis sections 5.5 and 5.6.4: the regression of Eq. 5.36-5.38 (G2 structure,
``phi(k) = [l(k-1), l(k-2), u(k-1), u(k-2)]``) or Eq. 5.53-5.54 (G3 structure,
``phi(k) = [l(k-1), l(k-2), u(k-1)]``) is estimated recursively; each step the prediction matrices
(Psi, Upsilon, Theta of Eq. 5.43) are rebuilt from the estimate and the QP is updated in place.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..dynamics.arx import ARX, ARXHistory
from ..estimation.outliers import InnovationGate
from ..estimation.rls import RLS
from ..qp.box_qp_kernel import compiled_box_qp
from ..qp.certified import CertifiedSolver
from ..qp.condensing import StepResponseCondenser
from ..qp.flat_rebuild_kernel import (
    MODEL_REFUSED,
    PRELUDE_REFUSED,
    FlatLayout,
    compiled_flat_rebuild,
    compiled_preview_check,
    compiled_rebuild_solve,
)
from ..qp.mpc_law import MPCLaw
from ..qp.problem import QPProblem
from .adaptive_step import FlatLawMaker, mpc_class, regressor_index
from .base import MAX_MEASUREMENT, MAX_REFERENCE, Controller, measurement_value, model_matrices
from .mpc_solve import ExactBoxSolve

Array = NDArray[np.float64]

_F64 = np.dtype(np.float64)
#: measurement types the fast step takes as they are (np.float64 is a float subclass)
_PLAIN_FLOATS: tuple[type, ...] = (float, np.float64)
#: the box QP's tolerance (WarmBoxQP.solve's)
_BOX_TOL = 1e-10


def _of_mpc(name: str) -> Any:
    """Return a read-only attribute of the adaptive MPC: the same one of the MPC it steps with."""
    return property(lambda self: getattr(self._mpc, name),
                    doc=f"As :attr:`MPC.{name} <mpc_muscle.controllers.mpc.MPC.{name}>` "
                        f"(of the current estimate where it depends on the model).")


class AdaptiveMPC(Controller):
    """MPC whose model ``theta`` comes from an RLS estimator updated every step.

    At time k, with the measurement l(k), the estimator is updated with the regressor
    ``phi(k-1) = [l(k-1) .. l(k-na), u(k-nk) .. u(k-nk-nb+1)]`` and target l(k) (deviations
    from the model's operating point); the MPC then predicts with ``ARX(theta_hat)``.

    The controller holds an estimator (:attr:`rls`) and an :class:`~mpc_muscle.controllers.
    mpc.MPC` of the same design, which it steps through its public two-part step
    (:meth:`MPC.set_preview <mpc_muscle.controllers.mpc.MPC.set_preview>`, then
    :meth:`MPC.step_preview <mpc_muscle.controllers.mpc.MPC.step_preview>`) and hands the
    frozen :class:`~mpc_muscle.qp.mpc_law.MPCLaw` of each new estimate
    (:meth:`MPC.use_law <mpc_muscle.controllers.mpc.MPC.use_law>`). The MPC's settings and
    read-outs (``Hp``, ``Q``, ``law``, ``condensed``, ``last_qp()``, ``qp_solver`` ...) are
    the adaptive MPC's too; it is not an ``MPC`` subclass.

    Parameters
    ----------
    model : ARX
        Structure (na, nb, nk), ``Ts``, operating point, and the initial estimate theta(0).
    Hp, Hu, Q, R, u_min, u_max, constrained, solver
        As :class:`~mpc_muscle.controllers.mpc.MPC`. Thesis: Ts 0.1 s, Hp = 4 or 5, Q = 1,
        R = 0.1.
    rls : RLS, optional
        The estimator (its ``theta0`` must have ``na + nb`` entries). Default:
        ``RLS(model.theta, P0=1e3, forgetting=0.98, sign_index=na, min_abs=0.1 |b_1|,
        innovation_gate=InnovationGate(k=6, floor=2 mm))``: the input-gain estimate keeps its
        sign and at least a tenth of its nominal magnitude, so the prediction model never loses
        control authority, and a sample far outside the recent one-step errors (on the rig
        0.3 mm median, 1 mm p99) is not learnt from (the thesis used plain / window RLS; see
        docs/thesis-deviations.md).
    compiled : bool
        For the exact box-QP designs (``solver="active-set"`` / ``"explicit"``, input bounds
        only): rebuild and solve with the compiled kernels
        (:mod:`~mpc_muscle.qp.box_qp_kernel`, default); False runs the numpy references for
        the rebuild and the QP (the same commands to rounding; the estimator is ``rls``'s
        choice, see :class:`~mpc_muscle.estimation.rls.RLS`). Ignored without numba.
    du_min, du_max, y_min, y_max, soft_weight, disturbance, disturbance_gain, solver_settings
        As :class:`~mpc_muscle.controllers.mpc.MPC` (the same defaults, held equal in the
        tests).

    Notes
    -----
    ``info.extra["theta"]`` holds the estimate used for the step; a rejected (non-finite)
    sample leaves the estimate unchanged. A sample the estimator's innovation test refuses
    (``info.extra["outlier"] = True``) is replaced by the model's one-step prediction for the
    MPC too, so one spike moves neither the estimate nor the command.
    """

    #: the QP solver of the MPC's iterative path (as :attr:`MPC.certified_solver
    #: <mpc_muscle.controllers.mpc.MPC.certified_solver>`: a subclass may substitute)
    #: :meta private:
    certified_solver: type[CertifiedSolver] = CertifiedSolver

    Hp: int = _of_mpc("Hp")
    Hu: int = _of_mpc("Hu")
    Q: Array = _of_mpc("Q")
    R: Array = _of_mpc("R")
    Ts: float = _of_mpc("Ts")
    u_min: float = _of_mpc("u_min")
    u_max: float = _of_mpc("u_max")
    y_op: float = _of_mpc("y_op")
    u_op: float = _of_mpc("u_op")
    na: int = _of_mpc("na")
    nx: int = _of_mpc("nx")
    n_p: int = _of_mpc("n_p")
    layout = _of_mpc("layout")
    bounds = _of_mpc("bounds")
    constrained: bool = _of_mpc("constrained")
    solver: str = _of_mpc("solver")
    solver_settings: dict[str, Any] = _of_mpc("solver_settings")
    du_min: float | None = _of_mpc("du_min")
    du_max: float | None = _of_mpc("du_max")
    y_min: float | None = _of_mpc("y_min")
    y_max: float | None = _of_mpc("y_max")
    soft_weight: float = _of_mpc("soft_weight")
    disturbance: bool = _of_mpc("disturbance")
    disturbance_gain: float = _of_mpc("disturbance_gain")
    law: MPCLaw = _of_mpc("law")
    condensed = _of_mpc("condensed")
    solve_strategy = _of_mpc("solve_strategy")
    last_parameters: Array = _of_mpc("last_parameters")
    last_u_prev: float = _of_mpc("last_u_prev")
    qp_solver: CertifiedSolver | None = _of_mpc("qp_solver")
    exact_completions: int = _of_mpc("exact_completions")

    def __init__(self, model: ARX, Hp: int, Hu: int | None = None, Q: ArrayLike = 1.0,
                 R: ArrayLike = 0.1, u_min: float = -10.0, u_max: float = 10.0,
                 constrained: bool = True, solver: str = "osqp", *, rls: RLS | None = None,
                 compiled: bool = True, du_min: float | None = None,
                 du_max: float | None = None, y_min: float | None = None,
                 y_max: float | None = None, soft_weight: float = 1e4,
                 disturbance: bool = False, disturbance_gain: float = 0.2,
                 solver_settings: dict[str, Any] | None = None) -> None:
        super().__init__()
        if not isinstance(model, ARX):
            raise ValueError(f"model must be an ARX model, got {type(model).__name__}")
        if rls is None:
            b1 = float(model.theta[model.na])
            rls = RLS(model.theta, P0=1e3, forgetting=0.98, sign_index=model.na,
                      min_abs=0.1 * abs(b1), innovation_gate=InnovationGate(k=6.0, floor=2.0))
        if not isinstance(rls, RLS):
            raise ValueError(f"rls must be an RLS estimator, got {type(rls).__name__}")
        if rls.n_params != model.na + model.nb:
            raise ValueError(f"rls must estimate na + nb = {model.na + model.nb} parameters "
                             f"(the model's theta), got {rls.n_params}")
        self.rls = rls
        self.nominal = model
        self._theta_model: ARX = model       # the model property, built on demand
        self._theta_hat: Array = np.asarray(model.theta, dtype=float).copy()
        self._mpc = mpc = mpc_class(self.certified_solver)(
            model, Hp, Hu, Q, R, u_min, u_max, constrained, solver, du_min=du_min,
            du_max=du_max, y_min=y_min, y_max=y_max, soft_weight=soft_weight,
            disturbance=disturbance, disturbance_gain=disturbance_gain,
            solver_settings=solver_settings)
        compiled = bool(compiled)
        self._compiled = compiled
        strategy = mpc.solve_strategy
        if isinstance(strategy, ExactBoxSolve):
            strategy.compiled = compiled
        lay = mpc.layout
        # the lean rebuild (step response, Cholesky gain) applies to input bounds only
        self._lean = not (mpc.bounds.has_rate or mpc.bounds.has_soft or mpc.disturbance)
        self._R_pos = bool(np.all(mpc.R > 0))
        self._condenser = StepResponseCondenser(mpc.Hp, mpc.Hu, mpc.Q, mpc.R, lay.n_p,
                                                lay.ix, lay.iu)
        # ARX-form matrices of the current estimate, written in place (ARX.fill_matrices)
        self._A_t = np.array(model.A, dtype=float)
        self._B_t = np.array(model.B, dtype=float)
        self._C_t = np.array(model.C, dtype=float)
        # what the rebuild needs, loaded now rather than in a control period: the compiled
        # condensing and LAPACK's Cholesky solve
        self._condenser.prepare(compiled=compiled)
        from scipy.linalg.lapack import dposv

        self._dposv = dposv
        # x(k-1) of the regressor followed by u(k-1): phi(k-1) is a gather of it
        self._xu = np.zeros(model.nx + 1)
        self._phi_index = regressor_index(model)
        self._setup_compiled_rebuild(model, compiled)
        # the step's common case in compiled calls (see _step_fast)
        self._preview_ok: Any = compiled_preview_check() if self._rb is not None else None
        self._fast_ok = self._preview_ok is not None and mpc.can_prepare
        self._restart_estimator()
        self.info = mpc.info

    # -- the MPC's methods --------------------------------------------------------------------
    def build_law(self, A: Array, B: Array, C: Array) -> MPCLaw:
        """As :meth:`MPC.build_law <mpc_muscle.controllers.mpc.MPC.build_law>`."""
        return self._mpc.build_law(A, B, C)

    def use_law(self, law: MPCLaw) -> None:
        """As :meth:`MPC.use_law <mpc_muscle.controllers.mpc.MPC.use_law>`.

        The estimate and :attr:`model` stay as they are (:meth:`update_model` changes both).
        """
        self._mpc.use_law(law)

    def last_qp(self) -> QPProblem:
        """As :meth:`MPC.last_qp <mpc_muscle.controllers.mpc.MPC.last_qp>`."""
        return self._mpc.last_qp()

    def _setup_compiled_rebuild(self, model: ARX, compiled: bool) -> None:
        """Prepare the one-call rebuild (theta -> box QP) where the design allows it."""
        self._rb: Any = None
        mpc = self._mpc
        if not (compiled and isinstance(mpc.solve_strategy, ExactBoxSolve) and self._lean
                and self._R_pos):
            return
        kernels = compiled_box_qp()
        flat = compiled_flat_rebuild()
        rs = compiled_rebuild_solve()
        if kernels is None or flat is None or rs is None:
            return
        self._rs = rs
        self._rb = kernels[1]
        # the step's rebuild: the same compiled parts into one array (the law's matrices
        # made when read), see mpc_muscle/qp/flat_rebuild_kernel.py
        self._flat = flat
        fl = FlatLayout(mpc.Hp, mpc.Hu, mpc.nx, mpc.n_p)
        self._flat_layout = fl
        self._flat_law = FlatLawMaker(mpc, fl)
        tl, lay = model.theta_layout, mpc.layout
        self._rs_iw = np.array([tl.b0_index, tl.na, tl.n_past_u, lay.n_p, lay.ix, lay.iu,
                                mpc.Hu, fl.size, mpc.Hp], dtype=np.int64)
        self._rs_fw = np.array([mpc.y_op, MAX_REFERENCE, MAX_MEASUREMENT, _BOX_TOL])
        self._rb_layout = (np.array(tl.a0_index, dtype=np.int64), tl.b0_index, tl.na,
                           tl.n_past_u)
        self._b_t = np.zeros(mpc.nx)
        self._c_t = np.array(self._C_t[0], dtype=float)
        self._Q_t = np.array(mpc.Q, dtype=float)   # writable (numba: one compiled version)
        self._R_t = np.array(mpc.R, dtype=float)
        self._rs_head = (self._rb_layout[0], self._rs_iw, self._rs_fw, self._c_t, self._Q_t,
                         self._R_t, self._A_t, self._b_t)

    @property
    def compiled(self) -> bool:
        """The ``compiled`` argument: the exact box-QP designs rebuild with compiled kernels."""
        return self._compiled

    @property
    def model(self) -> ARX:
        """The prediction model with the current estimate (built on demand)."""
        if not np.array_equal(self._theta_model.theta, self._theta_hat):
            self._theta_model = self.nominal.with_theta(self._theta_hat)
        return self._theta_model

    @model.setter
    def model(self, value: ARX) -> None:
        self._theta_model = value
        self._theta_hat = np.asarray(value.theta, dtype=float).copy()

    def update_model(self, model: Any) -> None:
        """Replace the prediction model (same orders), by the lean rebuild where it applies."""
        A, B, C, na = model_matrices(model)
        if A.shape[0] != self.nx or na != self.na:
            raise ValueError(f"model must have nx = {self.nx} and na = {self.na} like the "
                             f"current one")
        law = self._lean_law(A, B, C)
        self._mpc.use_law(self._mpc.build_law(A, B, C) if law is None else law)
        self.model = model

    def _lean_law(self, A: Array, B: Array, C: Array) -> MPCLaw | None:
        """Return the law of ``(A, B, C)`` by the lean rebuild, None where it does not apply.

        The same quantities as :meth:`MPC.build_law` (checked equal in the tests), by the
        compiled copy of the condensing
        (:class:`~mpc_muscle.qp.condensing.StepResponseCondenser`) and only what a step needs
        (the QP data derived when read), so that the controller can rebuild every step.
        None for rate or output bounds, a disturbance model, a non-SISO C, a non-finite model
        or a Hessian that is not positive definite.
        """
        if not self._lean or C.shape[0] != 1:
            return None
        if not (np.isfinite(A).all() and np.isfinite(B).all()):
            return None       # build_law refuses it
        sr = self._condenser.condense(A, B, C)
        if sr is None:
            return None
        A0, B0 = np.array(A[0].tolist()), float(B[0, 0])
        mpc = self._mpc
        strategy = mpc.solve_strategy
        if isinstance(strategy, ExactBoxSolve) and strategy.warm_active and self._R_pos:
            # H >= R > 0, and the last step had active bounds: with a new model every step,
            # the box QP warm-started from that active set costs no more than the fast-path
            # test, so the unconstrained gain K is not needed (derived when read).
            # After an unconstrained step the fast-path test comes first.
            return mpc.law.lean(sr, A0, B0)
        # Cholesky solve (LAPACK dposv): K = H^-1 Theta^T Q E; info > 0 means H is not
        # positive definite (possible only with zero move weights)
        _, K, info = self._dposv(sr.H, sr.ThQE, lower=0, overwrite_a=0, overwrite_b=0)
        if info != 0:
            return None
        return mpc.law.lean(sr, A0, B0, gain=K)

    def _set_theta(self, theta: Array) -> None:
        """Control with the model of ``theta`` (ValueError, nothing changed, if refused)."""
        law = self._compiled_law(theta) if self._rb is not None else None
        if law is None:
            m = self.nominal
            A, B = self._A_t, self._B_t
            m.fill_matrices(theta, A, B)
            law = self._lean_law(A, B, self._C_t)
            if law is None:
                model = m.with_theta(theta)
                self._mpc.use_law(self._mpc.build_law(model.A, model.B, model.C))
                self.model = model
                return
        self._mpc.use_law(law)
        self._theta_hat = theta  # a fresh array from RLS.update

    def _compiled_law(self, theta: Array) -> MPCLaw | None:
        """Return the law of ``theta`` in one compiled call; None (nothing changed) if not finite.

        The same matrices as :meth:`_lean_law` (tests/test_adaptive_mpc.py); the box QP is
        always solved (from "all free" after an unconstrained step, which then costs one
        Cholesky solve), so the unconstrained gain is derived only when read.
        """
        a0, b0, na, npu = self._rb_layout
        mpc = self._mpc
        A, lay, fl = self._A_t, mpc.layout, self._flat_layout
        buf, B0, ok = self._flat(theta, a0, b0, na, npu, self._c_t, self._Q_t, self._R_t,
                                 lay.n_p, lay.ix, lay.iu, mpc.Hu, A, self._b_t, fl.size)
        if not ok:
            self.nominal.fill_matrices(self._theta_hat, A, self._B_t)  # back to the last one
            return None
        return self._flat_law(buf, B0)

    def _rebuild_solve(self, theta: Array, y: float, r: Array) -> float | None:
        """Return the MPC's command under the law of ``theta`` by one compiled call, or None.

        :meth:`_set_theta` then the MPC's step, once the warm box QP exists
        (:meth:`StepMPC.solve_rebuilt
        <mpc_muscle.controllers.adaptive_step.StepMPC.solve_rebuilt>`: the MPC's
        bookkeeping, the flat rebuild and the box QP from the last active set, the law made
        when read). A refused estimate takes the route of before from there. None, nothing
        changed, where the call does not apply.
        """
        mpc = self._mpc
        st, value = mpc.solve_rebuilt(self._rs, self._rs_head, theta, y, r, self._flat_law)
        if st == PRELUDE_REFUSED:
            return None
        if st == MODEL_REFUSED:  # refused by the compiled rebuild: the rest of _set_theta
            self.nominal.fill_matrices(self._theta_hat, self._A_t, self._B_t)
            try:
                self._set_theta(theta)
            except ValueError:
                pass  # an estimate with no input gain: keep the previous model
            return mpc.solve_prepared(value)
        self._theta_hat = theta  # a fresh array from RLS.update
        return value

    def reset(self) -> None:
        """Forget the history and restart the estimator from its initial estimate."""
        self._mpc.reset()
        if self.model is not self.nominal:
            self.update_model(self.nominal)
        self._restart_estimator()
        self.info = self._mpc.info

    def _restart_estimator(self) -> None:
        """Restart the estimator from its initial estimate, with empty regressor histories."""
        self.rls.reset()
        # x(k-1) of the regressor (outliers replaced by predictions) and as measured
        nx = self.nominal.nx
        self._hx = ARXHistory(self.nominal, out=self._xu[:nx])
        self._hx_meas = ARXHistory(self.nominal)
        self._u1 = -self.nominal.u_op         # u(k-1), deviation: at rest, 0 V
        self._xu[nx] = self._u1

    def _regressor(self) -> Array:
        """``phi(k-1)`` of Eq. 5.38 / 5.54 from ``x(k-1)`` and ``u(k-1)``.

        :meth:`ARX.regressor <mpc_muscle.dynamics.arx.ARX.regressor>` of ``(x(k-1), u(k-1))``,
        as a gather of ``[x(k-1); u(k-1)]`` (held equal in tests/test_ampc_fast_path.py).
        """
        return self._xu.take(self._phi_index)

    def _step_fast(self, y: float, r: Array) -> float:
        """:meth:`step` of a started controller, a float measurement and a float preview.

        Both checked by the caller (in range, ``r`` long enough): the same operations as the
        general path of :meth:`step` (tests/test_ampc_fast_path.py), with the MPC's bookkeeping,
        the rebuild and the box QP in one compiled call after the estimator (which reads the
        regressor history, never the MPC's): :meth:`_rebuild_solve`, or after a refused sample
        :meth:`StepMPC.prepared_step
        <mpc_muscle.controllers.adaptive_step.StepMPC.prepared_step>`.
        """
        mpc, m, rls = self._mpc, self.nominal, self.rls
        y_meas = yk = y - m.y_op
        theta = rls.update(self._regressor(), yk)
        outlier = False
        u: float | None = None
        if rls.last_update_ok:  # a rejected sample leaves the estimate as it was
            u = self._rebuild_solve(theta, y, r)
            if u is None:
                try:
                    self._set_theta(theta)
                except ValueError:
                    pass  # an estimate with no input gain: keep the previous model
        else:
            status = rls.info.status
            if status == "rejected_outlier":
                # the spike is replaced by the model's value (see step)
                outlier = True
                yk = float(self._regressor() @ self._theta_hat)
                y = yk + m.y_op
            elif status == "outlier_restart":
                self._hx.x[:] = self._hx_meas.x  # a real change: back to the measurements
        if u is None:
            u = mpc.prepared_step(y, r)
        if u is None:   # a replaced spike beyond the measurement range: the general route
            mpc.set_preview(r)
            u = mpc.step_preview(y)
        u1 = self._u1
        self._hx_meas.push(y_meas, u1)
        self._hx.push(yk, u1)
        return self._finish(u, outlier)

    def _finish(self, u: float, outlier: bool) -> float:
        """Keep u(k) for the next regressor and publish the step's info; return ``u`` [V]."""
        self._u1 = u1 = u - self.nominal.u_op
        self._xu[-1] = u1
        self.info = info = self._mpc.info
        info.extra["theta"] = self._theta_hat  # replaced, never mutated, on each update
        if outlier:
            info.extra["outlier"] = True
        return u

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Update the estimate with l(k) = ``y`` [mm], then one MPC step; returns u(k) [V].

        A bad reference raises ValueError before anything changes (the estimate included).
        """
        ty = type(y)
        if (self._fast_ok and ty in _PLAIN_FLOATS and type(r) is np.ndarray
                and r.dtype is _F64 and r.ndim == 1
                and -MAX_MEASUREMENT <= y <= MAX_MEASUREMENT and self._hx.started):
            fl = r.flags
            if fl.c_contiguous and fl.writeable and self._preview_ok(r, self.Hp, MAX_REFERENCE):
                return self._step_fast(float(y), r)
        mpc = self._mpc
        mpc.set_preview(r)   # validated (and taken) before the estimate moves
        m = self.nominal
        yv = measurement_value(y)
        good = math.isfinite(yv)
        yk = yv - m.y_op if good else math.nan
        outlier = False
        started = self._hx.started
        if good and started:
            theta = self.rls.update(self._regressor(), yk)
            if self.rls.last_update_ok:  # a rejected sample leaves the estimate as it was
                try:
                    self._set_theta(theta)
                except ValueError:
                    pass  # an estimate with no input gain: keep the previous model
            elif self.rls.info.status == "rejected_outlier":
                # the spike is replaced by the model's value, for the MPC and the regressor
                # history alike (so the next, clean samples are not judged against it); the
                # measurements are kept aside in case the change turns out to be real
                outlier = True
                yk = float(self._regressor() @ self._theta_hat)
                y = yk + m.y_op
            elif self.rls.info.status == "outlier_restart":
                self._hx.x[:] = self._hx_meas.x  # a real change: back to the measurements
        if not started:
            if not good:
                u = mpc.step_preview(y)
                self.info = mpc.info
                return u
            self._hx.start(yk)        # at rest at the first measurement
            self._hx_meas.start(yk)
            u = mpc.step_preview(y)
        else:
            # history for the next regressor: a missing measurement is replaced by the
            # prediction
            if not good:
                yk = float(self._regressor() @ self._theta_hat)
            u = mpc.step_preview(y)
            self._hx_meas.push(yv - m.y_op if good else yk, self._u1)
            self._hx.push(yk, self._u1)
        return self._finish(u, outlier)

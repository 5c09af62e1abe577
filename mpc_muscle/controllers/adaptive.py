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
from ..qp.backend import EXACT_BOX_SOLVERS
from ..qp.box_qp_kernel import compiled_box_qp
from ..qp.box_warm import WarmBoxQP
from ..qp.condensing import StepResponse
from .base import measurement_value, reference_into
from .mpc import MPC

Array = NDArray[np.float64]


class AdaptiveMPC(MPC):
    """MPC whose model ``theta`` comes from an RLS estimator updated every step.

    At time k, with the measurement l(k), the estimator is updated with the regressor
    ``phi(k-1) = [l(k-1) .. l(k-na), u(k-nk) .. u(k-nk-nb+1)]`` and target l(k) (deviations
    from the model's operating point); the MPC then predicts with ``ARX(theta_hat)``.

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
    **kwargs
        Further :class:`~mpc_muscle.controllers.mpc.MPC` keywords.

    Notes
    -----
    ``info.extra["theta"]`` holds the estimate used for the step; a rejected (non-finite)
    sample leaves the estimate unchanged. A sample the estimator's innovation test refuses
    (``info.extra["outlier"] = True``) is replaced by the model's one-step prediction for the
    MPC too, so one spike moves neither the estimate nor the command.
    """

    def __init__(self, model: ARX, Hp: int, Hu: int | None = None, Q: ArrayLike = 1.0,
                 R: ArrayLike = 0.1, u_min: float = -10.0, u_max: float = 10.0,
                 constrained: bool = True, solver: str = "osqp", *, rls: RLS | None = None,
                 compiled: bool = True, **kwargs: Any) -> None:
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
        self._kernels_on = bool(compiled)
        self.nominal = model
        self._theta_model: ARX = model
        super().__init__(model, Hp, Hu, Q, R, u_min, u_max, constrained, solver, **kwargs)
        # ARX-form matrices of the current estimate, written in place (ARX.fill_matrices)
        self._A_t = np.array(model.A, dtype=float)
        self._B_t = np.array(model.B, dtype=float)
        self._C_t = np.array(model.C, dtype=float)
        self._theta_hat = model.theta.copy()
        # what the rebuild needs, loaded now rather than in a control period: the compiled
        # condensing and LAPACK's Cholesky solve
        self._condenser.prepare(compiled=self._kernels_on)
        from scipy.linalg.lapack import dposv

        self._dposv = dposv
        self._setup_compiled_rebuild(model, compiled)

    def _setup_compiled_rebuild(self, model: ARX, compiled: bool) -> None:
        """Prepare the one-call rebuild (theta -> box QP) where the design allows it."""
        self._rb: Any = None
        if not (compiled and self.constrained and self.solver in EXACT_BOX_SOLVERS
                and not (self._has_rate or self._has_soft or self.disturbance)
                and bool(np.all(self.R > 0))):
            return
        kernels = compiled_box_qp()
        if kernels is None:
            return
        self._rb = kernels[1]
        a0 = np.full(self.nx, -1, dtype=np.int64)
        a0[: model.na] = np.arange(model.na)
        cols, b1_in_B = model._theta_layout
        for col, idx in cols:
            a0[col] = idx
        self._rb_layout = (a0, model.na if b1_in_B else -1, model.na, model.n_past_u)
        self._b_t = np.zeros(self.nx)
        self._c_t = np.array(self._C_t[0], dtype=float)
        self._Q_t = np.array(self.Q, dtype=float)   # writable (numba: one compiled version)
        self._R_t = np.array(self.R, dtype=float)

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

    def _rebuild(self, A: Array, B: Array, C: Array) -> None:
        """Lean rebuild where it applies, else the full one."""
        if not self._fast_rebuild(A, B, C):
            self._build(A, B, C)

    def _fast_rebuild(self, A: Array, B: Array, C: Array) -> bool:
        """Lean rebuild of the model-dependent matrices for input-bound-only designs.

        The same quantities as :meth:`MPC._build` (checked equal in the tests), computed from
        the output step response by recursion instead of the general block condensing
        (:class:`~mpc_muscle.qp.condensing.StepResponseCondenser`), so that the controller can
        rebuild every step. Returns False where it does not apply (rate or
        output bounds, disturbance model, non-SISO C, not positive definite H).
        """
        if self._has_rate or self._has_soft or self.disturbance or C.shape[0] != 1:
            return False
        if not (np.isfinite(A).all() and np.isfinite(B).all()):
            return False      # _build refuses it, before changing anything
        sr = self._condenser.condense(A, B, C)
        if sr is None:
            return False
        H, ThQE = sr.H, sr.ThQE
        A0 = A[0].tolist()
        self._A0 = np.array(A0)
        self._B0 = float(B[0, 0])
        wb = self._wbox
        if (self.constrained and self.solver in EXACT_BOX_SOLVERS and wb is not None
                and wb.had_active and bool(np.all(self.R > 0))):
            # H >= R > 0, and the last step had active bounds: with a new model every step,
            # the box QP warm-started from that active set costs no more than the fast-path
            # test, so the unconstrained gain K is not needed (derived on demand, see
            # _materialize). After an unconstrained step the fast-path test comes first.
            self._pending = sr
            self._pending_K = True
            self._set_box_data(H, ThQE)
            return True
        # Cholesky solve (LAPACK dposv): K = H^-1 Theta^T Q E; info > 0 means H is not
        # positive definite (possible only with zero move weights)
        _, K, info = self._dposv(H, ThQE, lower=0, overwrite_a=0, overwrite_b=0)
        if info != 0:
            return False
        # what only a QP solve (or a reader of .condensed / last_qp()) needs is derived later
        self._pending = sr
        self._pending_K = False
        self._set_gain(K)
        if not self.constrained:
            return True
        # The solver data are refreshed lazily, when a step leaves the fast path: an adaptive
        # controller rebuilds every step but mostly needs no QP.
        self._solver_stale = True
        return True

    def _set_theta(self, theta: np.ndarray) -> None:
        """Rebuild the prediction matrices for ``theta`` and update the QP in place."""
        if self._rb is not None and self._compiled_rebuild(theta):
            return
        m = self.nominal
        A, B = self._A_t, self._B_t
        m.fill_matrices(theta, A, B)
        if not self._fast_rebuild(A, B, self._C_t):
            self.update_model(m.with_theta(theta))
            return
        self._theta_hat = theta  # a fresh array from RLS.update

    def _compiled_rebuild(self, theta: np.ndarray) -> bool:
        """Rebuild for ``theta`` in one compiled call; False (nothing changed) if not finite.

        The same matrices as :meth:`_fast_rebuild` (tests/test_adaptive_mpc.py); the box QP
        is always solved (from "all free" after an unconstrained step, which then costs one
        Cholesky solve), so the unconstrained gain is derived only on demand.
        """
        a0, b0, na, npu = self._rb_layout
        A, b = self._A_t, self._b_t
        Psi, S, Theta, H, ThQE, Pv, Fv, ok = self._rb(
            theta, a0, b0, na, npu, self._c_t, self._Q_t, self._R_t, self.n_p, self._ix,
            self._iu, self.Hu, A, b)
        if not ok:
            self.nominal.fill_matrices(self._theta_hat, A, self._B_t)  # back to the last one
            return False
        self._A0 = A[0].copy()
        self._B0 = float(b[0])
        self._pending = StepResponse(Psi, S, Theta, H, ThQE)
        self._pending_K = True
        wb = self._wbox
        if wb is None:
            wb = self._wbox = WarmBoxQP(self.Hu, self._iu, self.u_min - self.u_op,
                                        self.u_max - self.u_op)
        wb.set_input_space(Pv, Fv)
        self._box = None
        self._light = True
        self._solver_stale = False
        self._theta_hat = theta  # a fresh array from RLS.update
        return True

    def reset(self) -> None:
        """Forget the history and restart the estimator from its initial estimate."""
        super().reset()
        self.rls.reset()
        if getattr(self, "nominal", None) is not None and self.model is not self.nominal:
            self.update_model(self.nominal)
        # x(k-1) of the regressor (outliers replaced by predictions) and as measured
        self._hx = ARXHistory(self.nominal)
        self._hx_meas = ARXHistory(self.nominal)
        self._u1 = -self.nominal.u_op         # u(k-1), deviation: at rest, 0 V

    def _regressor(self) -> np.ndarray:
        """``phi(k-1)`` of Eq. 5.38 / 5.54 from ``x(k-1)`` and ``u(k-1)``."""
        return self.nominal.regressor(self._hx.x, self._u1)

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Update the estimate with l(k) = ``y`` [mm], then one MPC step; returns u(k) [V].

        A bad reference raises ValueError before anything changes (the estimate included).
        """
        reference_into(self._pT, r)   # validated (and written) before the estimate moves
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
                u = self._step_on_preview(y)
                return u
            self._hx.start(yk)        # at rest at the first measurement
            self._hx_meas.start(yk)
            u = self._step_on_preview(y)
        else:
            # history for the next regressor: a missing measurement is replaced by the
            # prediction
            if not good:
                yk = float(self._regressor() @ self._theta_hat)
            u = self._step_on_preview(y)
            self._hx_meas.push(yv - m.y_op if good else yk, self._u1)
            self._hx.push(yk, self._u1)
        self._u1 = u - m.u_op
        self.info.extra["theta"] = self._theta_hat  # replaced, never mutated, on each update
        if outlier:
            self.info.extra["outlier"] = True
        return u

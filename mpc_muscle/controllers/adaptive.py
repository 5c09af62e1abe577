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
from numpy.typing import ArrayLike

from ..dynamics.arx import ARX
from ..estimation.outliers import InnovationGate
from ..estimation.rls import RLS
from .base import measurement_value
from .mpc import MPC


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
                 **kwargs: Any) -> None:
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
        self._theta_model: ARX = model
        super().__init__(model, Hp, Hu, Q, R, u_min, u_max, constrained, solver, **kwargs)
        # where theta enters the ARX-form matrices: A[0, :na] = a, A[0, na + m - 1] = b_j for
        # the past input u(k-m), B[0] = b_1 when nk = 1 (see ARX.A, ARX.B)
        self._A_t = np.array(model.A, dtype=float)
        self._B_t = np.array(model.B, dtype=float)
        self._C_t = np.array(model.C, dtype=float)
        na, nk = model.na, model.nk
        self._b_cols = [(na + m - 1, na + (m + 2 - nk) - 1)
                        for m in range(1, model.n_past_u + 1) if 1 <= m + 2 - nk <= model.nb]
        self._theta_hat = model.theta.copy()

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

    def _set_theta(self, theta: np.ndarray) -> None:
        """Rebuild the prediction matrices for ``theta`` and update the QP in place."""
        m = self.nominal
        A, B = self._A_t, self._B_t
        A[0, : m.na] = theta[: m.na]
        for col, idx in self._b_cols:
            A[0, col] = theta[idx]
        if m.nk == 1:
            B[0, 0] = theta[m.na]
        if not self._fast_rebuild(A, B, self._C_t):
            self.update_model(m.with_theta(theta))
            return
        self._theta_hat = theta  # a fresh array from RLS.update

    def reset(self) -> None:
        """Forget the history and restart the estimator from its initial estimate."""
        super().reset()
        self.rls.reset()
        if getattr(self, "nominal", None) is not None and self.model is not self.nominal:
            self.update_model(self.nominal)
        self._yh: list[float] | None = None   # l(k-1) .. l(k-na), deviations, newest first
        self._yh_meas: list[float] = []      # the same, as measured (outliers included)
        self._uh: list[float] = [0.0] * (self.nominal.nk + self.nominal.nb - 1)

    def _regressor(self) -> np.ndarray:
        m = self.nominal
        assert self._yh is not None
        return np.array(self._yh + self._uh[m.nk - 1: m.nk - 1 + m.nb])

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Update the estimate with l(k) = ``y`` [mm], then one MPC step; returns u(k) [V]."""
        m = self.nominal
        yv = measurement_value(y)
        good = math.isfinite(yv)
        yk = yv - m.y_op if good else math.nan
        outlier = False
        if good and self._yh is not None:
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
                self._yh = list(self._yh_meas)   # a real change: back to the measurements
        if self._yh is None:
            if not good:
                u = super().step(y, r)
                return u
            self._yh = [yk] * m.na  # at rest at the first measurement
            self._yh_meas = list(self._yh)
        # history for the next regressor: a missing measurement is replaced by the prediction
        if not good:
            yk = float(self._regressor() @ self._theta_hat)
        u = super().step(y, r)
        self._yh = [yk] + self._yh[:-1]
        self._yh_meas = [yv - m.y_op if good else yk] + self._yh_meas[:-1]
        self._uh = [u - m.u_op] + self._uh[:-1]
        self.info.extra["theta"] = self._theta_hat  # replaced, never mutated, on each update
        if outlier:
            self.info.extra["outlier"] = True
        return u

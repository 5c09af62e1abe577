"""MPC with one coincident point (section 5.4, Eq. 5.10-5.13).

With the move held over the horizon, the prediction at the coincidence point is
``y(k+Hp|k) = yf(k+Hp|k) + S(Hp) du(k|k)`` (Eq. 5.10), ``yf`` the free response with
``u(k-1)`` held and ``S`` the unit-step response, so that making it meet the reference
trajectory (Eq. 5.12) gives

    du(k|k) = (r(k+Hp|k) - yf(k+Hp|k)) / S(Hp)                                   (5.13)

with the optional exponential reference trajectory of Maciejowski (section 1.2)
``r(k+i|k) = s(k+i) - exp(-i Ts / Tref) (s(k) - y(k))`` (``Tref = 0``: ``r = s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import finite_float, model_input_bounds, positive_float, positive_int
from ..dynamics.arx import ARXHistory
from ..qp.condensing import output_prediction_matrices
from .base import (
    MAX_REFERENCE,
    Controller,
    StepInfo,
    measurement_value,
    model_matrices,
    reference_preview,
)


@dataclass(frozen=True)
class OnePointLaw:
    """The law of Eq. 5.13 for one model, frozen: what the step and the C export read.

    ``du = (r(k+Hp|k) - w [x(k); u(k-1)]) / S`` (deviations), ``r(k+Hp|k) = s(k+Hp)
    - lam (s(k) - y(k))``; ``y(k+1|k) = A0 x(k) + B0 u(k)`` replaces a bad measurement.
    """

    w: NDArray[np.float64]      # free response yf(k+Hp|k) = w @ [x(k) ; u(k-1)]
    S: float                    # step response S(Hp)
    lam: float                  # exp(-Hp Ts / Tref), 0 without a reference trajectory
    A0: NDArray[np.float64]     # first row of the ARX-form A
    B0: float
    na: int
    nx: int


class OneCoincidentMPC(Controller):
    """One-coincident-point MPC: ``du = (r(k+Hp|k) - yf(k+Hp|k)) / S(Hp)`` (Eq. 5.13).

    Parameters
    ----------
    model : ARX
        Prediction model (``A``, ``B``, ``C``, ``na``, ``Ts``, optional ``y_op``, ``u_op``).
    Hp : int
        Coincidence point = prediction horizon [samples], ``Hp >= 1`` (thesis: 4, Table 5.1).
    Tref : float
        Time constant of the exponential reference trajectory [s], ``>= 0`` (0: none).
    u_min, u_max : float
        Saturation of the command [V].

    Notes
    -----
    ``s(k)``, the set-point at the current time, is the first preview value of the previous
    step (``r(k)`` as previewed at k-1); at the first step it is the current preview's first
    value ``r(k+1)``. The command is ``u(k) = sat(u(k-1) + du)``, ``u(k-1)`` the previous
    (saturated) command; the free response holds that command.
    """

    def __init__(self, model: Any, Hp: int, Tref: float = 0.0, u_min: float = -10.0,
                 u_max: float = 10.0) -> None:
        super().__init__()
        A, B, C, na = model_matrices(model)
        self.model = model
        self.Ts = positive_float("model.Ts", getattr(model, "Ts", None), "s")
        self.Hp = positive_int("Hp", Hp)
        self.Tref = finite_float("Tref", Tref, "s", lo=0.0)
        self.u_min, self.u_max = model_input_bounds(model, u_min, u_max)
        Psi, Ups, _ = output_prediction_matrices(A, B, C, self.Hp, 1)
        self.S = float(Ups[-1, 0])  # S(Hp) = C sum_{l<Hp} A^l B
        if abs(self.S) <= 1e-12:
            raise ValueError(f"Hp: the step response S(Hp) is zero at Hp = {self.Hp} "
                             "(input delay longer than the horizon); increase Hp")
        self.lam = math.exp(-self.Hp * self.Ts / self.Tref) if self.Tref > 0 else 0.0
        self.na, self.nx = na, A.shape[0]
        w, A0 = np.concatenate([Psi[-1], Ups[-1]]), np.array(A[0], dtype=float)
        w.setflags(write=False)
        A0.setflags(write=False)
        #: the law (Eq. 5.13), frozen
        self.law = OnePointLaw(w, self.S, self.lam, A0, float(B[0, 0]), na, self.nx)
        self.y_op = float(getattr(model, "y_op", 0.0) or 0.0)
        self.u_op = float(getattr(model, "u_op", 0.0) or 0.0)
        self._z = np.zeros(self.nx + 1)          # [x(k) ; u(k-1)] (deviations)
        self._hist = ARXHistory(model, out=self._z[: self.nx])
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next step assumes the plant at rest at its measurement."""
        self._z[:] = 0.0
        self._hist.reset()
        self._u_last = 0.0
        self._s_now = math.nan
        self._y_pred = 0.0
        self.info = StepInfo()

    def predicted_output(self, du: float) -> float:
        """``y(k+Hp|k) = yf + S du`` for the current history [mm] (Eq. 5.10)."""
        return float(self.law.w @ self._z) + self.S * float(du) + self.y_op

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Command u(k) [V] from y(k) [mm] and the preview r(k+1 .. k+Hp) [mm]."""
        Hp, nx, z, law = self.Hp, self.nx, self._z, self.law
        tr = type(r)
        if tr is float or tr is int:
            s_first = s_end = float(r)  # type: ignore[arg-type]
            if not -MAX_REFERENCE <= s_end <= MAX_REFERENCE:
                reference_preview(r, Hp)  # raises, naming r
        else:
            rp = reference_preview(r, Hp)
            s_first, s_end = float(rp[0]), float(rp[-1])
        yv = measurement_value(y)
        bad = not math.isfinite(yv)
        if bad and not self._hist.started:
            u = min(max(self._u_last, self.u_min), self.u_max)
            self._u_last = u
            self.info = StepInfo(status="bad_measurement", fallback=True)
            return u
        u_prev = self._u_last - self.u_op
        if not self._hist.started:
            yd = yv - self.y_op
            self._hist.start(yd)
        else:
            yd = self._y_pred if bad else yv - self.y_op
            self._hist.push(yd, u_prev)
        z[nx] = u_prev
        s_k = s_first if self._s_now != self._s_now else self._s_now
        self._s_now = s_first
        if bad:
            u = min(max(self._u_last, self.u_min), self.u_max)
            self.info = StepInfo(status="bad_measurement", fallback=True)
        else:
            r_traj = s_end - self.y_op - law.lam * (s_k - self.y_op - yd)
            self._r_traj = r_traj + self.y_op
            du = (r_traj - float(law.w @ z)) / law.S
            u = u_prev + du + self.u_op
            if not (u == u):
                u = min(max(self._u_last, self.u_min), self.u_max)
                self.info = StepInfo(status="fallback", fallback=True)
            else:
                lo, hi = self.u_min, self.u_max
                sat = u < lo or u > hi
                u = min(max(u, lo), hi)
                self.info = StepInfo(status="ok", active=(0,) if sat else ())
        self._u_last = u
        self._y_pred = float(law.A0 @ z[:nx]) + law.B0 * (u - self.u_op)
        return u

    @property
    def reference_trajectory(self) -> float:
        """``r(k+Hp|k)`` of the last step [mm]."""
        return float(getattr(self, "_r_traj", math.nan))

"""Constant output disturbance observer of an ARX model (offset-free MPC).

With ``y = G u + d`` the ARX model runs on ``y - d``, so its one-step prediction is
``y(k|k-1) = a^T x + b u(k-1) + d (1 - sum a_i)`` (``x`` the history of ``y - d``). The
observer

    d += gain / (1 - sum a_i) * (y(k) - y(k|k-1))

removes the fraction ``gain`` of the estimation error per step (1: deadbeat, but it amplifies
measurement noise by ``1 / (1 - sum a_i)``, 47 for the thesis's G3). An innovation far outside
the recent ones (:class:`~mpc_muscle.estimation.outliers.InnovationGate`, 6 sigma, at least
2 mm) is a spike, not a disturbance: it does not move the estimate.
"""

from __future__ import annotations

from .._validate import finite_float
from .outliers import InnovationGate

__all__ = ["OutputDisturbanceObserver"]


class OutputDisturbanceObserver:
    """Innovation-gated estimate of a constant output disturbance ``d`` [mm] (module docs).

    Parameters
    ----------
    gain : float
        Fraction of the error removed per step, in (0, 1].
    k, floor : float
        Outlier test (:class:`~mpc_muscle.estimation.outliers.InnovationGate`): threshold in
        standard deviations, smallest threshold [mm].
    """

    def __init__(self, gain: float, k: float = 6.0, floor: float = 2.0) -> None:
        self.gain = finite_float("disturbance_gain", gain, "-", lo=0.0, hi=1.0, lo_open=True)
        self._gate = InnovationGate(k=k, floor=floor)
        self._one_m_sa = 1.0
        #: the estimate [mm]
        self.d = 0.0

    def set_model(self, sum_a: float) -> None:
        """Use a model with AR coefficient sum ``sum_a`` (``ValueError`` for an integrator)."""
        if abs(1.0 - sum_a) < 1e-6:
            raise ValueError("disturbance: the model has an integrator (sum of AR "
                             "coefficients = 1); a constant output disturbance is not observable")
        self._one_m_sa = 1.0 - sum_a

    @property
    def offset(self) -> float:
        """The disturbance's share of the one-step prediction, ``d (1 - sum a_i)`` [mm]."""
        return self.d * self._one_m_sa

    def update(self, innovation: float) -> bool:
        """Learn from ``y(k) - y(k|k-1)`` [mm]; False (estimate unchanged) for an outlier."""
        if not self._gate.accept(innovation):
            return False
        self.d += self.gain / self._one_m_sa * innovation
        return True

    def reset(self) -> None:
        """Forget the estimate and the innovation statistics."""
        self.d = 0.0
        self._gate.reset()

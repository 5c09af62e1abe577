"""Modified method II (thesis section 6.4, Eq. 6.4-6.6).

Displacement as a polynomial of the net volume from two one-way flowmeters (Fig. 6.12),

    l = d1 q^2 + d2 q + d3,   q = net volume since the natural length [L], l [m]  (Eq. 6.5)

fitted by least squares from a calibration run (thesis: Eq. 6.6). Units (SPEC section 1):
displacement [mm], volume [mL]; the coefficients are in the thesis units, m and L.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import finite_array, finite_float
from .base import EstimateInfo
from .net_volume import NetVolume

__all__ = ["THESIS_COEFFICIENTS", "ModifiedFlowEstimator", "fit_volume_polynomial"]

THESIS_COEFFICIENTS: tuple[float, float, float] = (5.687, -0.2917, 0.0046)
"""Eq. 6.6: ``l = 5.687 q^2 - 0.2917 q + 0.0046`` with ``l`` [m] and ``q`` [L] the net volume
since the natural length (thesis muscle and circuit, Fig. 6.14; not calibrated for the rig)."""


def fit_volume_polynomial(net_volume: ArrayLike, displacement: ArrayLike
                          ) -> tuple[float, float, float]:
    """Least-squares fit of Eq. 6.5, ``l = d1 q^2 + d2 q + d3`` (``numpy.linalg.lstsq``).

    Parameters
    ----------
    net_volume : array, shape (N,)
        Net volume since the natural length [mL] (converted to q [L]).
    displacement : array, shape (N,)
        True displacement during the calibration run (potentiometer) [mm] (converted to [m]).

    Returns
    -------
    (d1, d2, d3) : tuple of float
        Coefficients in the thesis units: ``d1`` [m/L^2], ``d2`` [m/L], ``d3`` [m].
    """
    q = finite_array("net_volume", net_volume, "mL", min_len=3) / 1000.0
    lm = finite_array("displacement", displacement, "mm", min_len=3) / 1000.0
    if q.shape != lm.shape:
        raise ValueError(f"net_volume and displacement must have the same length, got "
                         f"{q.size} and {lm.size}")
    if np.ptp(q) <= 0.0:
        raise ValueError("net_volume must vary during the calibration run [mL]")
    A = np.column_stack([q * q, q, np.ones_like(q)])
    d, *_ = np.linalg.lstsq(A, lm, rcond=None)
    return float(d[0]), float(d[1]), float(d[2])


class ModifiedFlowEstimator:
    """Modified method II (Eq. 6.4-6.6): ``l = 1000 (d1 q^2 + d2 q + d3)`` [mm].

    ``q`` [L] is the net volume ``q1 - q2`` since reset (Eq. 6.5: "the sum of inlet and outlet
    flow", with the outlet counted negative, from the muscle filled with water at its natural
    length), from two one-way meters (Fig. 6.12). The default coefficients are the thesis's
    Eq. 6.6, fitted to the thesis muscle and circuit (about 158 mL for 100 mm, where the rig's
    geometric muscle needs about 101 mL); calibrate with :meth:`calibrate` for another set-up.

    Parameters
    ----------
    coefficients : (d1, d2, d3)
        Eq. 6.5 in thesis units, ``l`` [m] and ``q`` [L].
    meter, tau, lag_compensation, use_outlet, pulse_ml :
        As :class:`NetVolume`.
    volume_range : (float, float), optional
        Net-volume range of the calibration [mL]; outside it ``info.status`` is
        ``"extrapolated"`` (the estimate is still returned).
    """

    def __init__(self, coefficients: Sequence[float] = THESIS_COEFFICIENTS, *,
                 meter: str = "pulse", tau: float = 0.5, lag_compensation: bool = True,
                 use_outlet: bool = True, pulse_ml: tuple[float, float] | None = None,
                 volume_range: tuple[float, float] | None = None) -> None:
        d = finite_array("coefficients", coefficients, "m/L^2, m/L, m")
        if d.shape != (3,):
            raise ValueError(f"coefficients must be (d1, d2, d3), got {d.size} values")
        self.coefficients = (float(d[0]), float(d[1]), float(d[2]))
        if volume_range is not None:
            lo = finite_float("volume_range[0]", volume_range[0], "mL")
            hi = finite_float("volume_range[1]", volume_range[1], "mL", lo=lo)
            volume_range = (lo, hi)
        self.volume_range = volume_range
        self.net = NetVolume(meter, tau=tau, lag_compensation=lag_compensation,
                             use_outlet=use_outlet, pulse_ml=pulse_ml)
        self.reset()

    @classmethod
    def calibrate(cls, measurements: Sequence[Any], displacement: ArrayLike, *,
                  meter: str = "pulse", tau: float = 0.5, lag_compensation: bool = True,
                  use_outlet: bool = True, pulse_ml: tuple[float, float] | None = None
                  ) -> ModifiedFlowEstimator:
        """Fit Eq. 6.5 to a calibration run that started at rest.

        Parameters
        ----------
        measurements : sequence of Measurement, length N
            The run's readings from its reset on (the flowmeters as in use later).
        displacement : array, shape (N,)
            True displacement at the same samples, e.g. the potentiometer [mm].
        meter, tau, lag_compensation, use_outlet, pulse_ml :
            As :class:`NetVolume`; the same processing is used when estimating.

        Returns
        -------
        ModifiedFlowEstimator
            With the fitted coefficients and the calibrated volume range.
        """
        nv = NetVolume(meter, tau=tau, lag_compensation=lag_compensation, use_outlet=use_outlet,
                       pulse_ml=pulse_ml)
        q = np.array([nv.update(m) for m in measurements])
        d = fit_volume_polynomial(q, displacement)
        return cls(d, meter=meter, tau=tau, lag_compensation=lag_compensation,
                   use_outlet=use_outlet, pulse_ml=pulse_ml,
                   volume_range=(float(q.min()), float(q.max())))

    def reset(self) -> None:
        """Zero net volume: the estimate is ``1000 d3`` [mm]."""
        self.net.reset()
        self.displacement = 1000.0 * self.coefficients[2]
        self.info = EstimateInfo(net_volume=0.0)

    def update(self, measurement: Any) -> float:
        """Displacement estimate l [mm] after ``measurement`` (finite; see :attr:`info`)."""
        dV = self.net.update(measurement)
        if not self.net.ok:
            self.info = EstimateInfo(status="bad_input", net_volume=dV)
            return self.displacement
        d1, d2, d3 = self.coefficients
        q = dV / 1000.0
        self.displacement = 1000.0 * (d1 * q * q + d2 * q + d3)
        status = "ok"
        if self.volume_range is not None and not (
                self.volume_range[0] <= dV <= self.volume_range[1]):
            status = "extrapolated"
        self.info = EstimateInfo(status=status, net_volume=dV)
        return self.displacement

"""Displacement from a flex sensor round the muscle: method I (thesis section 6.2).

The sensor's signal is about linear in the muscle diameter (Fig. 6.2). With a calibration
``v = a + c D`` the diameter gives the braid angle, the length and the contraction rate:

    D = (v - a) / c,   psi = asin(D n pi / b),   L = b cos(psi)        (Eq. 4.1)
    eta = (L0 - L) / L0,   l = L0 - L                                     (Eq. 3.2)

Calibration as a user would do it: record the flex signal during a calibration run in which
the displacement is measured (potentiometer), convert that displacement to the geometric
diameter ``D = sqrt(b^2 - (L0 - l)^2) / (n pi)`` (Eq. 4.1) and fit ``v = a + c D`` by least
squares (:meth:`FlexCalibration.fit`). Fitting against the geometric diameter, not a caliper
reading of the outer diameter (17 mm at L0 for Table 6.2 against 14.59 mm geometric), keeps
the chain consistent with Eq. 4.1.

The sensor drifts (slipping and torsion under repeated expansion, section 6.2.2; a random walk
in the rig): nothing in the signal tells the drift from a change of diameter, so the error grows
with time until the sensor is recalibrated.

Units: signal [V], diameter and length [mm], displacement [mm], contraction rate [-].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import finite_array, finite_float
from ..muscle import REFERENCE_GEOMETRY, MuscleGeometry, diameter_from_length
from ..muscle.geometry import checked_geometry
from .base import EstimateInfo

__all__ = ["FlexCalibration", "FlexDisplacementEstimator"]


@dataclass(frozen=True)
class FlexCalibration:
    """Linear flex-sensor calibration ``v = offset + gain D`` (Fig. 6.2).

    Parameters
    ----------
    gain : float
        Slope [V/mm], non-zero.
    offset : float
        Signal at ``D = 0`` (extrapolated) [V].
    rms_residual : float
        Root-mean-square fit residual of the calibration [V] (0 when not fitted).
    """

    gain: float
    offset: float
    rms_residual: float = 0.0

    def __post_init__(self) -> None:
        g = finite_float("gain", self.gain, "V/mm")
        if g == 0.0:
            raise ValueError("gain must be non-zero [V/mm], got 0")
        object.__setattr__(self, "gain", g)
        object.__setattr__(self, "offset", finite_float("offset", self.offset, "V"))
        object.__setattr__(self, "rms_residual",
                           finite_float("rms_residual", self.rms_residual, "V", lo=0.0))

    @classmethod
    def fit(cls, signal: ArrayLike, diameter: ArrayLike) -> FlexCalibration:
        """Least squares ``v = offset + gain D`` (``numpy.linalg.lstsq``).

        Parameters
        ----------
        signal : array, shape (N,)
            Flex signal [V].
        diameter : array, shape (N,)
            Diameter at the same samples [mm]; must vary.
        """
        v = finite_array("signal", signal, "V", min_len=2)
        D = finite_array("diameter", diameter, "mm", min_len=2)
        if v.shape != D.shape:
            raise ValueError(f"signal and diameter must have the same length, got {v.size} "
                             f"and {D.size}")
        if np.ptp(D) <= 0.0:
            raise ValueError("diameter must vary during the calibration [mm]")
        A = np.column_stack([np.ones_like(D), D])
        (a, c), *_ = np.linalg.lstsq(A, v, rcond=None)
        res = v - (a + c * D)
        return cls(gain=float(c), offset=float(a), rms_residual=float(np.sqrt(np.mean(res**2))))

    @classmethod
    def from_displacement(cls, signal: ArrayLike, displacement: ArrayLike,
                          geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> FlexCalibration:
        """Fit against the geometric diameter of a measured displacement (Eq. 4.1).

        Parameters
        ----------
        signal : array, shape (N,)
            Flex signal [V].
        displacement : array, shape (N,)
            Measured displacement l (potentiometer) [mm], within ``[L0 - b, L0]``.
        geometry : MuscleGeometry
            Braid geometry.
        """
        g = checked_geometry(geometry)
        lm = finite_array("displacement", displacement, "mm", min_len=2)
        L = np.clip(g.L0 - lm, 0.0, g.b)
        return cls.fit(signal, np.asarray(diameter_from_length(L, g)))

    def diameter(self, signal: float) -> float:
        """Diameter [mm] for a signal [V]: ``(v - offset) / gain``."""
        return (signal - self.offset) / self.gain


class FlexDisplacementEstimator:
    """Method I: flex signal -> diameter -> braid angle -> length -> displacement (Eq. 4.1, 3.2).

    Parameters
    ----------
    calibration : FlexCalibration
        Signal-to-diameter calibration.
    geometry : MuscleGeometry
        Braid geometry (Table 6.2 default).

    Notes
    -----
    Diameters outside the monotone branch ``b / sqrt(3) < L <= b``, i.e. outside
    ``[0, D(b / sqrt(3))]`` (``D(b / sqrt(3)) = b sqrt(2/3) / (n pi)`` = 28.59 mm for Table 6.2),
    are clipped to its ends and flagged ``"clipped_low"`` (D < 0, L = b) or ``"clipped_high"``
    (L = b / sqrt(3)). A NaN signal holds the last estimate (``"bad_input"``).
    """

    def __init__(self, calibration: FlexCalibration,
                 geometry: MuscleGeometry = REFERENCE_GEOMETRY) -> None:
        if not isinstance(calibration, FlexCalibration):
            raise ValueError(f"calibration must be a FlexCalibration, got "
                             f"{type(calibration).__name__}")
        self.calibration = calibration
        self.geometry = g = checked_geometry(geometry)
        self.D_max = g.b * math.sqrt(2.0 / 3.0) / (g.n * math.pi)  # D at psi_max, Eq. 4.9
        self.reset()

    def reset(self) -> None:
        """No history (the estimator is memoryless; the last value is held on bad input)."""
        self.displacement = 0.0
        self.contraction_rate = 0.0
        self.info = EstimateInfo(length=self.geometry.L0)

    def update(self, measurement: Any) -> float:
        """Return the displacement estimate l [mm] from ``measurement.flex`` [V].

        The estimate is finite; see :attr:`info`.
        """
        g = self.geometry
        v = float(getattr(measurement, "flex", math.nan))
        if not math.isfinite(v):
            self.info = EstimateInfo(status="bad_input", length=g.L0 - self.displacement)
            return self.displacement
        D = self.calibration.diameter(v)
        status = "ok"
        if D < 0.0:
            D, status = 0.0, "clipped_low"
        elif D > self.D_max:
            D, status = self.D_max, "clipped_high"
        psi = math.asin(min(D * g.n * math.pi / g.b, 1.0))  # Eq. 4.1
        L = g.b * math.cos(psi)
        self.displacement = g.L0 - L
        self.contraction_rate = (g.L0 - L) / g.L0  # Eq. 3.2
        self.info = EstimateInfo(status=status, clipped=status != "ok", length=L, diameter=D)
        return self.displacement

"""Displacement from flowmeters, method II (thesis section 6.3, Eq. 6.1-6.3).

Water is incompressible, so the volume that entered the muscle tells its length:

    dV = integral (q_in - q_out) dt                                    (Eq. 6.1)
    V(L) = L (b^2 - L^2) / (4 pi n^2) = V(L0) + dV,   l = L0 - L          (Eq. 6.2, 6.3)

solved for ``L`` on the monotone branch ``b / sqrt(3) < L <= b``. V(L) and its inverse are the
muscle module's (:mod:`mpc_muscle.muscle.volumes`); the net volume and what the flowmeter readings
mean are in :mod:`~mpc_muscle.estimation.net_volume`.

This module also re-exports, for older imports, what it used to hold: modified method II
(:mod:`~mpc_muscle.estimation.modified_flow`), the estimator protocol and offline replay
(:mod:`~mpc_muscle.estimation.base`). Closed loops on an estimate are
``mpc_muscle.simulate(plant, controller, reference, duration, estimator=...)``.

Units (SPEC section 1): displacement and length [mm], volume [mL], flow [L/min], pressure [MPa],
time [s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import finite_array, finite_float
from ..muscle import (
    REFERENCE_GEOMETRY,
    MuscleGeometry,
    length_from_volume_ml,
    thick_wall_volume_ml,
    zero_force_length,
)
from ..muscle.geometry import checked_geometry
from .base import DisplacementEstimator, EstimateInfo, estimate_series
from .modified_flow import THESIS_COEFFICIENTS, ModifiedFlowEstimator, fit_volume_polynomial
from .net_volume import METERS as METERS  # re-exported for older imports
from .net_volume import NetVolume

__all__ = [
    "THESIS_COEFFICIENTS",
    "DisplacementEstimator",
    "EstimateInfo",
    "FlowDisplacementEstimator",
    "ModifiedFlowEstimator",
    "NetVolume",
    "estimate_series",
    "fit_volume_polynomial",
    "length_from_volume",
    "volume_from_length",
]


volume_from_length = thick_wall_volume_ml
"""V(L) of Eq. 4.4 / 4.12 in mL (Eq. 6.2): :func:`mpc_muscle.muscle.thick_wall_volume_ml`
(``L`` [mm] -> ``V`` [mL], 90.24 mL at L0 for Table 6.2)."""

length_from_volume = length_from_volume_ml
"""Invert V(L) on the monotone branch (Eq. 6.3): :func:`mpc_muscle.muscle.length_from_volume_ml`
(``V`` [mL] -> ``(L [mm], flag)``, flag 0 on the branch, -1 / +1 clipped below / above)."""


# ---------------------------------------------------------------------------------------------
# method II

class FlowDisplacementEstimator:
    """Method II (Eq. 6.1-6.3): ``V(L0 - l) = V(l_init) + dV - C (p - p0)``, solved for ``l``.

    Parameters
    ----------
    geometry : MuscleGeometry
        Muscle geometry (Table 6.2 default). ``V(L0)`` comes from the same geometry.
    meter, tau, lag_compensation, use_outlet, pulse_ml :
        Flowmeter type and processing, see :class:`NetVolume`.
    l_init : float
        Displacement at reset [mm] (default 0: the natural length, as the thesis assumes; a
        hanging load stretches the resting muscle a little, which then shows as a bias).
    compliance : float
        Compliance of the circuit between the meters and the muscle [mL/MPa], ``>= 0``
        (default 0, as the thesis). When positive, ``C (p - p0)`` of the measured pressure is
        taken off the net volume (water stored in hoses, not in the muscle).
    pressure_range : (float, float), optional
        Pressures [MPa] the calibration run covered (set by :meth:`calibrate` whenever it
        fits the compliance, also when the fit keeps it at 0); a reading beyond it by more than
        a tenth of its span gives ``info.status == "extrapolated"`` (the estimate is still
        returned: the fitted volume relation is a guess there).
    """

    def __init__(self, geometry: MuscleGeometry = REFERENCE_GEOMETRY, *, meter: str = "pulse",
                 tau: float = 0.5, lag_compensation: bool = True, use_outlet: bool = True,
                 pulse_ml: tuple[float, float] | None = None, l_init: float = 0.0,
                 compliance: float = 0.0,
                 pressure_range: tuple[float, float] | None = None) -> None:
        self.geometry = g = checked_geometry(geometry)
        if pressure_range is not None:
            lo = finite_float("pressure_range[0]", pressure_range[0], "MPa")
            hi = finite_float("pressure_range[1]", pressure_range[1], "MPa", lo=lo)
            pressure_range = (lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        self._p_ok = pressure_range
        self.l_init = finite_float("l_init", l_init, "mm", lo=g.L0 - g.b,
                                   hi=g.L0 - zero_force_length(g), hi_open=True)
        self.compliance = finite_float("compliance", compliance, "mL/MPa", lo=0.0)
        self.net = NetVolume(meter, tau=tau, lag_compensation=lag_compensation,
                             use_outlet=use_outlet, pulse_ml=pulse_ml)
        # Eq. 6.2 uses the measured D0; V(L0) from the same geometry (SPEC section 7)
        self.V_init = float(volume_from_length(g.L0 - self.l_init, g))
        self.reset()

    @classmethod
    def calibrate(cls, measurements: Sequence[Any], displacement: ArrayLike,
                  geometry: MuscleGeometry = REFERENCE_GEOMETRY, *, meter: str = "pulse",
                  tau: float = 0.5, lag_compensation: bool = True, use_outlet: bool = True,
                  pulse_ml: tuple[float, float] | None = None,
                  fit_compliance: bool = True) -> FlowDisplacementEstimator:
        """Fit the rest volume and the circuit compliance from a calibration run.

        The geometry stays that of Eq. 6.2; only what it leaves out is fitted by linear least
        squares: ``dV(k) = V(L0 - l(k)) - V_init + C (p(k) - p(0))`` with ``dV`` the net volume
        of the meters, ``l`` the true displacement and ``p`` the measured pressure, unknowns
        ``V_init`` (gives ``l_init``, the rest displacement under the load) and ``C >= 0``.

        Parameters
        ----------
        measurements : sequence of Measurement, length N
            A calibration run from its reset on (the same flowmeters as in use later).
        displacement : array, shape (N,)
            True displacement at the same samples, e.g. the potentiometer [mm].
        geometry : MuscleGeometry
            Muscle geometry.
        meter, tau, lag_compensation, use_outlet, pulse_ml :
            As :class:`NetVolume`.
        fit_compliance : bool
            Fit ``C``; ``False`` fits only the rest volume (``C = 0``).

        Returns
        -------
        FlowDisplacementEstimator
        """
        g = checked_geometry(geometry)
        lm = finite_array("displacement", displacement, "mm", min_len=2)
        if len(measurements) != lm.size:
            raise ValueError(f"measurements and displacement must have the same length, got "
                             f"{len(measurements)} and {lm.size}")
        nv = NetVolume(meter, tau=tau, lag_compensation=lag_compensation, use_outlet=use_outlet,
                       pulse_ml=pulse_ml)
        q = np.array([nv.update(m) for m in measurements])
        L_lo = zero_force_length(g)
        V = np.asarray(volume_from_length(np.clip(g.L0 - lm, L_lo, g.b), g))
        p = np.array([float(getattr(m, "pressure", math.nan)) for m in measurements])
        if fit_compliance and not np.all(np.isfinite(p)):
            raise ValueError("fit_compliance needs finite pressure readings [MPa]")
        y = q - V
        if fit_compliance:
            A = np.column_stack([-np.ones_like(q), p - p[0]])
            (V_init, C), *_ = np.linalg.lstsq(A, y, rcond=None)
            if C < 0.0:  # not physical: refit without it
                C = 0.0
                V_init = float(-np.mean(y))
        else:
            V_init, C = float(-np.mean(y)), 0.0
        L_init, _ = length_from_volume(float(V_init), g)
        l_init = min(max(g.L0 - float(L_init), g.L0 - g.b), g.L0 - L_lo - 1e-9)
        return cls(g, meter=meter, tau=tau, lag_compensation=lag_compensation,
                   use_outlet=use_outlet, pulse_ml=pulse_ml, l_init=l_init,
                   compliance=float(C),
                   # the calibration's pressures bound where the fit holds, whether or not
                   # its compliance term came out positive (a loaded run can fit C < 0 -> 0)
                   pressure_range=(float(p.min()), float(p.max())) if fit_compliance else None)

    def reset(self) -> None:
        """Back to the initial displacement ``l_init`` with zero net volume."""
        self.net.reset()
        self._p0: float | None = None
        self.displacement = self.l_init
        self.info = EstimateInfo(net_volume=0.0, length=self.geometry.L0 - self.l_init)

    def update(self, measurement: Any) -> float:
        """Displacement estimate l [mm] after ``measurement`` (finite; see :attr:`info`)."""
        dV = self.net.update(measurement)
        if not self.net.ok:
            self.info = EstimateInfo(status="bad_input", net_volume=dV,
                                     length=self.geometry.L0 - self.displacement)
            return self.displacement
        outside = False
        if self.compliance > 0.0 or self._p_ok is not None:
            p = float(getattr(measurement, "pressure", math.nan))
            if math.isfinite(p):
                if self._p0 is None:
                    self._p0 = p
                dV -= self.compliance * (p - self._p0)
                outside = self._p_ok is not None and not self._p_ok[0] <= p <= self._p_ok[1]
        L, flag = length_from_volume(self.V_init + dV, self.geometry)
        self.displacement = self.geometry.L0 - float(L)
        status = {0: "extrapolated" if outside else "ok", -1: "clipped_low",
                  1: "clipped_high"}[int(flag)]
        self.info = EstimateInfo(status=status, clipped=flag != 0, net_volume=dV, length=float(L))
        return self.displacement


"""Displacement from flowmeters: method II and modified method II (thesis section 6.3, 6.4).

Water is incompressible, so the volume that entered the muscle tells its length:

    dV = integral (q_in - q_out) dt                                    (Eq. 6.1)
    V(L) = L (b^2 - L^2) / (4 pi n^2) = V(L0) + dV,   l = L0 - L          (Eq. 6.2, 6.3)

solved for ``L`` on the monotone branch ``b / sqrt(3) < L <= b`` (method II), or

    l = d1 q^2 + d2 q + d3,   q = net volume since the natural length [L], l [m]  (Eq. 6.4-6.6)

fitted by least squares from a calibration run (modified method II).

Every estimator here and in :mod:`mpc_muscle.estimation.flex` has ``reset()`` and
``update(measurement) -> displacement [mm]``; the returned value is always finite, and
``info`` (:class:`EstimateInfo`) says when the input was bad or the result was clipped. They read
only the sensor readings of a :class:`~mpc_muscle.rig.measurement.Measurement`, never the true
state, so they can close a loop in place of the potentiometer (:func:`run_closed_loop`).

What a flowmeter reading means (the rig's sensors, SPEC section 7), and what is done about it:

* **pulse** (FM1 NDV10-STD1, 1.12 mL/pulse in; FM2, 2.78 mL/pulse out; Fig. 6.12):
  ``volume_in`` / ``volume_out`` are whole pulses times the pulse constant, counted since reset.
  The counters are cumulative, so the quantisation does not accumulate: the net volume is wrong by
  less than one pulse of each meter (-2.78 .. +1.12 mL, about -2.8 .. +1.1 mm at L0). Flow below
  the minimum (0.5 L/min) does not turn the impeller and is lost for good: it accumulates.
  The flow readings ``flow_in`` / ``flow_out`` are gate averages of the counts (late by half a
  gate); they are integrated only when the counters are absent (NaN).
* **lag** (two FD-M10AY, Table 6.1): the reading is the flow through a first-order lag of the
  datasheet response time ``tau`` (0.5 s), shown as 0 below 0.5 L/min. For a first-order lag
  ``integral q dt = integral y dt + tau y``, so the volume is the integrated reading plus
  ``tau`` times the reading (lag compensation, on by default). While the reading is cut to 0 the
  hidden lag output is modelled as decaying with ``tau`` (the flow assumed stopped): this counts
  the tail of ``tau * q_min`` (4.2 mL) that the cut-off hides after every flow pulse, which would
  otherwise accumulate. A true flow that stays below the minimum is invisible and accumulates.
* both kinds measure one direction only. Method II of the thesis had only the inlet meter
  (``use_outlet=False``): then only the contraction phase is observable; every outflow is missed
  and the estimate can only grow. Nothing in the readings shows the missed outflow, so this is
  documented here, not flagged.

Units (SPEC section 1): displacement and length [mm], volume [mL], flow [L/min], pressure [MPa],
time [s]; the thesis coefficients of Eq. 6.6 are in m and L.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .._validate import finite_array, finite_float
from ..muscle import (
    REFERENCE_GEOMETRY,
    MuscleGeometry,
    thick_wall_volume,
    volume_ml,
    zero_force_length,
)

__all__ = [
    "THESIS_COEFFICIENTS",
    "ClosedLoopRun",
    "DisplacementEstimator",
    "EstimateInfo",
    "FlowDisplacementEstimator",
    "ModifiedFlowEstimator",
    "NetVolume",
    "estimate_series",
    "fit_volume_polynomial",
    "length_from_volume",
    "run_closed_loop",
    "volume_from_length",
]

THESIS_COEFFICIENTS: tuple[float, float, float] = (5.687, -0.2917, 0.0046)
"""Eq. 6.6: ``l = 5.687 q^2 - 0.2917 q + 0.0046`` with ``l`` [m] and ``q`` [L] the net volume
since the natural length (thesis muscle and circuit, Fig. 6.14; not calibrated for the rig)."""

METERS = ("pulse", "lag")
_ML_PER_LMIN_S = 1000.0 / 60.0  # 1 L/min for 1 s = 16.67 mL


@dataclass(frozen=True)
class EstimateInfo:
    """Diagnostics of one estimator update.

    Attributes
    ----------
    status : str
        ``"ok"``; ``"bad_input"`` (a needed reading was NaN or infinite: the last estimate is
        held); ``"clipped_low"`` / ``"clipped_high"`` (the volume or diameter lay outside the
        monotone branch and the length was clipped to ``b`` / ``b / sqrt(3)``);
        ``"extrapolated"`` (modified method II outside the calibrated volume range).
    clipped : bool
        True when the estimate was clipped to the branch.
    net_volume : float
        Net volume since reset used for the estimate [mL] (NaN for the flex sensor).
    length : float
        Estimated muscle length L [mm].
    diameter : float
        Estimated diameter D [mm] (method I; NaN otherwise).
    """

    status: str = "ok"
    clipped: bool = False
    net_volume: float = math.nan
    length: float = math.nan
    diameter: float = math.nan


class DisplacementEstimator(Protocol):
    """What :func:`run_closed_loop` needs: ``reset()`` and ``update(measurement) -> l [mm]``."""

    info: EstimateInfo

    def reset(self) -> None:
        """Forget all history (the muscle is assumed at rest at its initial displacement)."""

    def update(self, measurement: Any) -> float:
        """Displacement estimate l [mm] from one measurement (always finite)."""


# ---------------------------------------------------------------------------------------------
# geometry: V(L) and its inverse on the monotone branch (Eq. 4.4, 6.2, 6.3)

def _check_geometry(geometry: Any) -> MuscleGeometry:
    if not isinstance(geometry, MuscleGeometry):
        raise ValueError(f"geometry must be a MuscleGeometry, got {type(geometry).__name__}")
    return geometry


def volume_from_length(L: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                       ) -> float | NDArray[np.float64]:
    """Eq. 4.4 / 4.12: ``V(L) = pi L (D - 2 t_k)^2 / 4`` with ``D = sqrt(b^2 - L^2) / (n pi)``.

    Equals ``L (b^2 - L^2) / (4 pi n^2)`` for ``t_k = 0``; 90.24 mL at L0 for Table 6.2.

    Parameters
    ----------
    L : float or array, any shape
        Muscle length [mm], in ``[0, b]``.
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    float or array, shape of ``L``
        Volume [mL].
    """
    g = _check_geometry(geometry)
    if g.t_k == 0.0:  # the closed form of Eq. 4.4, as the rig uses
        v = np.asarray(volume_ml(L, g), dtype=float)
    else:
        v = np.asarray(thick_wall_volume(L, g), dtype=float) / 1000.0
    return float(v) if v.ndim == 0 else v


def _branch(g: MuscleGeometry) -> tuple[float, float]:
    """(lower end of the monotone branch [mm], volume there [mL])."""
    L_lo = zero_force_length(g)
    return L_lo, float(volume_from_length(L_lo, g))


def length_from_volume(V: ArrayLike, geometry: MuscleGeometry = REFERENCE_GEOMETRY
                       ) -> tuple[float | NDArray[np.float64], int | NDArray[np.int8]]:
    """Invert ``V(L)`` (Eq. 4.4) on the monotone branch ``b / sqrt(3) < L <= b`` (Eq. 6.3).

    For ``t_k = 0`` the cubic ``L^3 - b^2 L + 4 pi n^2 V = 0`` is solved in closed form (its
    largest real root, trigonometric method) and polished by two Newton steps; for ``t_k > 0``
    the thick-wall volume of Eq. 4.12 is inverted with ``brentq``. Volumes outside
    ``[0, V(b / sqrt(3))]`` have no length on the branch: the length is clipped to the branch end
    and the flag says so (never NaN).

    Parameters
    ----------
    V : float or array, any shape
        Muscle volume [mL] (finite).
    geometry : MuscleGeometry
        Braid geometry.

    Returns
    -------
    L : float or array, shape of ``V``
        Length [mm] in ``[L_lo, b]``, ``L_lo = b / sqrt(3)`` for ``t_k = 0``.
    flag : int or int8 array, shape of ``V``
        0 on the branch; -1 volume below 0 (clipped to ``L = b``, or for ``t_k > 0`` to the
        length where the inner diameter vanishes); +1 volume above the maximum ``V(L_lo)``
        (clipped to ``L = L_lo``).

    Notes
    -----
    ``dV/dL = 0`` at ``L_lo``, so near the fold a volume error ``dV`` gives a length error of
    order ``sqrt(dV / (3 L_lo / (4 pi n^2)))``: the round trip is exact to 1e-9 mm from about
    0.01 mm above the fold and to about 1e-5 mm at the fold itself.
    """
    g = _check_geometry(geometry)
    Va = np.asarray(V, dtype=float)
    if not np.all(np.isfinite(Va)):
        raise ValueError(f"V must be finite [mL], got {V!r}")
    L_lo, V_hi = _branch(g)
    flag = np.where(Va < 0.0, -1, np.where(Va > V_hi, 1, 0)).astype(np.int8)
    Vc = np.clip(Va, 0.0, V_hi) * 1000.0  # mm^3
    if g.t_k == 0.0:
        k = 4.0 * math.pi * g.n**2
        b2 = g.b * g.b
        r = 2.0 * g.b / math.sqrt(3.0)
        # largest root of L^3 - b^2 L + k V = 0: L = r cos(acos(-k V / (2 (b/sqrt3)^3)) / 3)
        arg = np.clip(-k * Vc / (2.0 * (g.b / math.sqrt(3.0)) ** 3), -1.0, 1.0)
        L = r * np.cos(np.arccos(arg) / 3.0)
        for _ in range(2):  # Newton polish: f = L^3 - b^2 L + k V, f' = 3 L^2 - b^2
            fp = 3.0 * L * L - b2
            step = np.where(np.abs(fp) > 1e-6 * b2, (L**3 - b2 * L + k * Vc)
                            / np.where(fp == 0.0, 1.0, fp), 0.0)
            L = np.clip(L - step, L_lo, g.b)
        L_hi = g.b
    else:
        # the inner diameter D - 2 t_k vanishes at L_hi < b: the physical end of the branch
        L_hi = math.sqrt(g.b**2 - (2.0 * g.t_k * g.n * math.pi) ** 2)
        L = np.empty_like(Vc)
        for idx in np.ndindex(Vc.shape):
            v = float(Vc[idx])
            if v >= V_hi * 1000.0:
                L[idx] = L_lo
            elif v <= 0.0:
                L[idx] = L_hi
            else:
                L[idx] = brentq(lambda x, v=v: float(thick_wall_volume(x, g)) - v, L_lo, L_hi,
                                xtol=1e-13, rtol=4 * np.finfo(float).eps)
    L = np.where(flag == -1, L_hi, np.where(flag == 1, L_lo, L))
    if L.ndim == 0:
        return float(L), int(flag)
    return L, flag


# ---------------------------------------------------------------------------------------------
# Eq. 6.1: net volume from one-way flowmeters

class NetVolume:
    """Eq. 6.1, ``dV = integral (q_in - q_out) dt``, from the flowmeter readings only [mL].

    See the module docstring for what the readings of each meter type mean.

    Parameters
    ----------
    meter : {"pulse", "lag"}
        ``"pulse"``: counting meters (``VirtualRig(flowmeters="fig6.12")``): the cumulative
        counters ``volume_in`` / ``volume_out`` are used (the flow readings are integrated only if
        the counters are NaN). ``"lag"``: analog meters with a first-order response
        (``flowmeters="fd-m10ay"``): the flow readings are integrated (rectangle rule over the
        measured time step) and, with ``lag_compensation``, corrected by ``tau`` times the
        modelled lag output.
    tau : float
        Response time constant of the lag meters [s], ``> 0`` (Table 6.1: 0.5 s).
    lag_compensation : bool
        Invert the first-order lag (``meter="lag"`` only).
    use_outlet : bool
        Subtract the outlet meter (modified method II, Fig. 6.12). ``False`` is the thesis's
        method II with one inlet meter: only the contraction phase is observable.
    pulse_ml : (float, float), optional
        Pulse constants of the inlet and outlet meters [mL/pulse] (``meter="pulse"``; FM1
        1.12, Table 6.3; FM2 2.78, assumed). When given, half a pulse is added to each counter
        once it has counted: the uncounted remainder lies in ``[0, pulse)``, so the midpoint
        halves the worst quantisation error and removes its bias.
    """

    def __init__(self, meter: str = "pulse", *, tau: float = 0.5, lag_compensation: bool = True,
                 use_outlet: bool = True, pulse_ml: tuple[float, float] | None = None) -> None:
        if meter not in METERS:
            raise ValueError(f"meter must be one of {METERS}, got {meter!r}")
        self.meter = meter
        self.tau = finite_float("tau", tau, "s", lo=0.0, lo_open=True)
        self.lag_compensation = bool(lag_compensation)
        self.use_outlet = bool(use_outlet)
        if pulse_ml is not None:
            pulse_ml = (finite_float("pulse_ml[0]", pulse_ml[0], "mL/pulse", lo=0.0),
                        finite_float("pulse_ml[1]", pulse_ml[1], "mL/pulse", lo=0.0))
        self.pulse_ml = pulse_ml
        self.reset()

    def reset(self) -> None:
        """Zero volume; the next update's time is the start of the integral."""
        self._t: float | None = None
        self._int = [0.0, 0.0]  # integrated (modelled) lag output, in / out [mL]
        self._y = [0.0, 0.0]  # modelled lag output [L/min]
        self._from_flow = [0.0, 0.0]  # pulse meters without counters: integrated readings
        self.value = 0.0
        self.ok = True

    def _lag(self, i: int, r: float, dt: float) -> float:
        """Volume through meter ``i`` [mL] from its lagged reading ``r`` [L/min]."""
        if r > 0.0:
            y = r
        else:  # cut off below q_min: the hidden lag output decays with tau (flow assumed 0)
            y = self._y[i] * math.exp(-dt / self.tau) if self.lag_compensation else 0.0
        # rectangle rule with the new value, as a DAQ integrating the reading would
        self._int[i] += y * dt * _ML_PER_LMIN_S
        self._y[i] = y
        comp = self.tau * y * _ML_PER_LMIN_S if self.lag_compensation else 0.0
        return self._int[i] + comp

    def update(self, m: Any) -> float:
        """Net volume since reset [mL] after measurement ``m``; holds the last value on bad input.

        ``self.ok`` is False when a needed reading was not finite.
        """
        t = float(getattr(m, "t", math.nan))
        dt = 0.0 if self._t is None or not math.isfinite(t) else max(t - self._t, 0.0)
        if math.isfinite(t):
            self._t = t
        n = 2 if self.use_outlet else 1
        vols = [0.0, 0.0]
        ok = True
        for i, (vname, qname) in enumerate((("volume_in", "flow_in"),
                                            ("volume_out", "flow_out"))[:n]):
            v = float(getattr(m, vname, math.nan))
            q = float(getattr(m, qname, math.nan))
            if self.meter == "pulse":
                if math.isfinite(v):
                    vols[i] = v
                    if self.pulse_ml is not None and v > 0.0:
                        vols[i] += 0.5 * self.pulse_ml[i]
                elif math.isfinite(q):
                    self._from_flow[i] += max(q, 0.0) * dt * _ML_PER_LMIN_S
                    vols[i] = self._from_flow[i]
                else:
                    ok = False
            else:
                if math.isfinite(q):
                    vols[i] = self._lag(i, max(q, 0.0), dt)
                else:
                    ok = False
        self.ok = ok
        if ok:
            self.value = vols[0] - vols[1]
        return self.value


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
    """

    def __init__(self, geometry: MuscleGeometry = REFERENCE_GEOMETRY, *, meter: str = "pulse",
                 tau: float = 0.5, lag_compensation: bool = True, use_outlet: bool = True,
                 pulse_ml: tuple[float, float] | None = None, l_init: float = 0.0,
                 compliance: float = 0.0) -> None:
        self.geometry = g = _check_geometry(geometry)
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
        g = _check_geometry(geometry)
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
                   compliance=float(C))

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
        if self.compliance > 0.0:
            p = float(getattr(measurement, "pressure", math.nan))
            if math.isfinite(p):
                if self._p0 is None:
                    self._p0 = p
                dV -= self.compliance * (p - self._p0)
        L, flag = length_from_volume(self.V_init + dV, self.geometry)
        self.displacement = self.geometry.L0 - float(L)
        status = {0: "ok", -1: "clipped_low", 1: "clipped_high"}[int(flag)]
        self.info = EstimateInfo(status=status, clipped=flag != 0, net_volume=dV, length=float(L))
        return self.displacement


# ---------------------------------------------------------------------------------------------
# modified method II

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


# ---------------------------------------------------------------------------------------------
# offline replay and closed loops on an estimate (sensorless control, Fig. 6.11, 6.17, 6.18)

def estimate_series(estimator: DisplacementEstimator, measurements: Sequence[Any]
                    ) -> NDArray[np.float64]:
    """Reset ``estimator`` and feed it ``measurements``; returns the estimates, shape (N,) [mm].

    The estimators are causal, so this equals running them online in the same loop.
    """
    estimator.reset()
    return np.array([estimator.update(m) for m in measurements], dtype=float)


@dataclass
class ClosedLoopRun:
    """Record of :func:`run_closed_loop`; arrays of shape (N + 1,), sample 0 is the reset.

    Attributes
    ----------
    t : array
        Time [s].
    reference : array
        Reference r(k) [mm] (the controller at sample k was given r(k+1)).
    estimate : array
        Estimator output l_hat(k) [mm] (NaN when no estimator was run).
    displacement : array
        True displacement l(k) from ``plant.state`` [mm] (the potentiometer when the plant has no
        ``state``).
    potentiometer : array
        Potentiometer reading [mm].
    command : array
        Command applied from k to k+1 [V] (NaN at the last sample).
    status : list of str
        ``estimator.info.status`` per sample.
    measurements : list of Measurement
        The plant's readings (for replaying other estimators with :func:`estimate_series`).
    """

    t: NDArray[np.float64]
    reference: NDArray[np.float64]
    estimate: NDArray[np.float64]
    displacement: NDArray[np.float64]
    potentiometer: NDArray[np.float64]
    command: NDArray[np.float64]
    status: list[str] = field(default_factory=list)
    measurements: list[Any] = field(default_factory=list)

    def window(self, t_from: float = 0.0) -> NDArray[np.bool_]:
        """Boolean mask of the samples with ``t >= t_from``."""
        return self.t >= t_from - 1e-9

    def metrics(self, t_from: float = 0.0) -> dict[str, float]:
        """Errors over ``t >= t_from`` [mm]: estimation (estimate - true) and tracking
        (reference - true): ``est_mean_abs``, ``est_max_abs``, ``track_mean_abs``,
        ``track_max_abs``, ``track_final`` (mean of reference - true over the last second)."""
        w = self.window(t_from)
        e = self.estimate[w] - self.displacement[w]
        tr = self.reference[w] - self.displacement[w]
        last = self.t >= self.t[-1] - 1.0
        return {"est_mean_abs": float(np.mean(np.abs(e))), "est_max_abs": float(np.max(np.abs(e))),
                "track_mean_abs": float(np.mean(np.abs(tr))),
                "track_max_abs": float(np.max(np.abs(tr))),
                "track_final": float(np.mean(self.reference[last] - self.displacement[last]))}


def _reference_fn(reference: float | Callable[[float], float] | ArrayLike, Ts: float
                  ) -> Callable[[int], float]:
    if callable(reference):
        return lambda k: float(reference(k * Ts))
    r = np.asarray(reference, dtype=float)
    if r.ndim == 0:
        c = finite_float("reference", float(r), "mm")
        return lambda k: c
    r = finite_array("reference", r, "mm", min_len=1)
    return lambda k: float(r[min(k, r.size - 1)])


def run_closed_loop(plant: Any, controller: Any, reference: float | Callable[[float], float]
                    | ArrayLike, duration: float, *,
                    estimator: DisplacementEstimator | None = None,
                    feedback: str = "estimate", preview: int = 1) -> ClosedLoopRun:
    """Closed loop in which the controller sees the displacement estimate (sensorless control).

    Each sample k: ``l_hat(k) = estimator.update(measurement(k))``, ``u = controller.step(y,
    [r(k+1) .. r(k+preview)])`` with ``y = l_hat(k)`` (``feedback="estimate"``) or the
    potentiometer (``feedback="potentiometer"``, e.g. a calibration run; the estimator, if any, is
    still run and logged), then ``measurement(k+1) = plant.step(u)``. The plant and the
    controller are reset first.

    Parameters
    ----------
    plant : VirtualRig or any plant with ``reset() -> Measurement``, ``step(u) -> Measurement``,
        ``Ts`` and (optionally) ``state.displacement``.
    controller : Controller
        Any controller with ``reset()`` and ``step(y, r) -> u``.
    reference : float, callable or array
        Reference displacement [mm]: a constant, ``r(t)`` of time [s], or samples ``r(k)``
        (extended with the last value).
    duration : float
        Simulated time [s], ``> 0``; ``round(duration / Ts)`` steps.
    estimator : DisplacementEstimator, optional
        Reset and updated every sample; required for ``feedback="estimate"``.
    feedback : {"estimate", "potentiometer"}
        Signal fed back to the controller.
    preview : int
        Length of the reference preview handed to the controller (1 for PI).

    Returns
    -------
    ClosedLoopRun
    """
    if feedback not in ("estimate", "potentiometer"):
        raise ValueError(f"feedback must be 'estimate' or 'potentiometer', got {feedback!r}")
    if feedback == "estimate" and estimator is None:
        raise ValueError("feedback='estimate' needs an estimator")
    Ts = float(plant.Ts)
    n = int(round(finite_float("duration", duration, "s", lo=0.0, lo_open=True) / Ts))
    H = int(preview)
    if H < 1:
        raise ValueError(f"preview must be >= 1 samples, got {preview!r}")
    rfun = _reference_fn(reference, Ts)
    t = np.empty(n + 1)
    ref = np.empty(n + 1)
    est = np.full(n + 1, np.nan)
    true = np.empty(n + 1)
    pot = np.empty(n + 1)
    cmd = np.full(n + 1, np.nan)
    status: list[str] = []
    meas: list[Any] = []
    controller.reset()
    m = plant.reset()
    if estimator is not None:
        estimator.reset()
    has_state = hasattr(plant, "state")
    for k in range(n + 1):
        meas.append(m)
        t[k] = m.t
        ref[k] = rfun(k)
        pot[k] = m.displacement
        true[k] = plant.state.displacement if has_state else m.displacement
        if estimator is not None:
            est[k] = estimator.update(m)
            status.append(estimator.info.status)
        if k == n:
            break
        y = est[k] if feedback == "estimate" else m.displacement
        r = [rfun(k + j) for j in range(1, H + 1)]
        u = controller.step(y, r[0] if H == 1 else r)
        cmd[k] = float(getattr(u, "voltage", u))
        m = plant.step(u)
    return ClosedLoopRun(t=t, reference=ref, estimate=est, displacement=true, potentiometer=pot,
                         command=cmd, status=status, measurements=meas)

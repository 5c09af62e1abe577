"""The virtual rig: a physically based simulated tap-water McKibben set-up (SPEC section 8).

Fig. 3.3 / 6.12 of the thesis: tap supply -> PV1 -> muscle -> PV2 -> drain, a hanging load,
potentiometer, pressure sensor, flowmeters FM1 (in) and FM2 (out), flex sensor, load cell.
Coordinates: displacement ``l = L0 - L`` [mm] (positive = contraction), velocity ``v = dl/dt``
[mm/s], load position ``y`` [mm] and velocity ``v_y`` (upwards, in the frame of ``l``; the
hanger stretch is ``l - y``), forces [N] positive upwards (contracting). The model, per
integration substep ``dt``:

* water is incompressible; the hoses, fittings and trapped air give an effective compliance
  ``C``, so the stored fluid volume is ``V_f = V(L) + C p`` and
  ``dp/dt = (q_in - q_out - dV/dt) / C`` (the rig integrates ``dV_f/dt = q_in - q_out``, which
  conserves volume to rounding, and takes ``p = (V_f - V(L)) / C``);
* ``V(L)`` and ``-dV/dL``, Eq. 4.4 / 4.12 (:func:`mpc_muscle.muscle.volume_and_area`);
* orifice flows ``q = Cd A x sqrt(2 dp / rho)`` with sign through PV1 (``dp = p_s - p``) and PV2
  (``dp = p``), openings with a first-order lag (:mod:`mpc_muscle.rig.valves`);
* force balance ``M dv/dt = p S(L) - F_rubber(l) - T - F_wire - c v - F_fric - F_stop`` with
  ``S = -dV/dL`` (Eq. 4.8/4.11), a linear rubber restoring force (stiffer when stretched beyond
  L0), the potentiometer wire tension, Bouc-Wen friction ``F_fric = (f0 + f1 p) w / w_max``
  (Wen form, n = 1, ``w`` driven by the displacement increment, :func:`~mpc_muscle.dynamics.
  boucwen.increment`) and end stops;
* the load ``m`` on its hanger (hook, cable, weight stack), ``m dv_y/dt = T - m g`` with the
  tension ``T = k_h (l - y) + c_h (v - v_y)``: the load can sway (frequency and damping:
  :func:`mpc_muscle.rig.load.load_mode`); at rest ``T = m g``, so the static equilibria are
  those of a rigid load. No load DOF and ``T = 0`` without load (``m = 0``, or isometric);
* the stiff terms (orifice slope over ``C``, hydraulic spring ``S^2 / C``, stops, damping) are
  integrated linearly implicitly, the rest explicitly, with a fixed ``dt <= dt_max``; the
  hanger's spring explicitly (symplectic Euler: no numerical damping of the sway) unless it is
  stiff for ``dt`` (``omega dt > 0.5``, a load of grams), then linearly implicitly.

Sensor noise is the only randomness (``np.random.default_rng(seed)``); the physics is
deterministic. Parameters: ``models/virtual-rig.toml``, read by :mod:`mpc_muscle.rig.parameters`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from .._validate import finite_float, positive_float
from ..dynamics.boucwen import increment
from ..muscle import G, volume_and_area, volume_ml
from .load import hanger_coefficient, rest_displacement
from .measurement import Measurement
from .parameters import RIG_FILE as RIG_FILE  # re-exported for old imports
from .parameters import RigParameters
from .sensors import (
    FlexSensor,
    LagFlowmeter,
    LoadCell,
    NoiseStream,
    Potentiometer,
    PressureSensor,
    PulseFlowmeter,
)
from .state import RigState
from .valves import OnOffValves, ProportionalValves, orifice_conductance

__all__ = ["RigParameters", "RigState", "VirtualRig", "VALVES", "MODES", "FLOWMETERS"]

VALVES = ("proportional", "onoff")
MODES = ("valve", "pressure")
FLOWMETERS = ("fig6.12", "fd-m10ay")


class VirtualRig:
    """Simulated thesis rig behind the plant interface ``reset``, ``step``, ``state``.

    ``step(command)`` applies the command from t(k) to t(k+1) = t(k) + Ts and returns the
    :class:`Measurement` at t(k+1); ``reset`` returns the measurement at t = 0 (rest at 0 MPa).

    Parameters
    ----------
    load_kg : float
        Hanging load m [kg], ``>= 0`` (the thesis used 0, 3.5, 5, 7, 10 kg), on its hanger.
    Ts : float
        Sample period [s], ``> 0`` (0.01 and 0.1 s in the thesis). The physics runs with
        ``ceil(Ts / dt_max)`` equal substeps per sample.
    valves : {"proportional", "onoff"}
        ``"proportional"``: command = voltage u [V] saturated to [-10, 10] (+ opens PV1, - opens
        PV2; a ``ValveMode`` counts as its voltage). ``"onoff"``: command = ``ValveMode`` (or its
        name, or a voltage: >= 5 V Supply, <= -5 V Discharge, else Keep); Keep closes both valves
        and so holds the water volume.
    supply_pressure : float
        Tap pressure p_s [MPa], in (0, 1] (0.25-0.3 MPa in the thesis, section 3.3.1).
    seed : int
        Seed of the sensor noise.
    mode : {"valve", "pressure"}
        ``"pressure"``: the command is a muscle pressure [MPa] (clipped to [0, p_s]) held by an
        ideal regulator with lag ``tau_regulator`` (for the static and hysteresis tests of
        sections 3.3.5 and 4.6, where the thesis set pressures with the valves).
    isometric_length : float, optional
        Clamp the muscle at this length [mm] (isometric tests, section 3.3.2); the load cell
        then reads the tension in ``Measurement.force``. The hanging load and wire are absent.
    flowmeters : {"fig6.12", "fd-m10ay"}
        ``"fig6.12"``: FM1 (pulse, 1.12 mL/pulse) on the inlet, FM2 (pulse) on the outlet;
        ``"fd-m10ay"``: two FD-M10AY (0.5 s response, 0.5 L/min minimum).
    params : RigParameters, optional
        Physical parameters (default: ``models/virtual-rig.toml``).

    Raises
    ------
    ValueError
        A parameter outside its range (the message names it, its unit and the range).
    """

    def __init__(self, load_kg: float = 0.0, Ts: float = 0.1, valves: str = "proportional",
                 supply_pressure: float = 0.27, seed: int = 0, *, mode: str = "valve",
                 isometric_length: float | None = None, flowmeters: str = "fig6.12",
                 params: RigParameters | None = None) -> None:
        self.load_kg = finite_float("load_kg", load_kg, "kg", lo=0.0)
        self.Ts = positive_float("Ts", Ts, "s")
        self.supply_pressure = finite_float("supply_pressure", supply_pressure, "MPa", lo=0.0,
                                            hi=1.0, lo_open=True)
        if valves not in VALVES:
            raise ValueError(f"valves must be one of {VALVES}, got {valves!r}")
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if flowmeters not in FLOWMETERS:
            raise ValueError(f"flowmeters must be one of {FLOWMETERS}, got {flowmeters!r}")
        if params is None:
            params = RigParameters.load()
        if not isinstance(params, RigParameters):
            raise ValueError(f"params must be a RigParameters, got {type(params).__name__}")
        self.valves_kind = valves
        self.mode = mode
        self.flowmeters = flowmeters
        self.params = P = params
        self.geometry = P.geometry
        if isometric_length is not None:
            isometric_length = finite_float(
                "isometric_length", isometric_length, "mm", lo=P.L0 - P.l_max, hi=P.L0 - P.l_min)
        self.isometric_length = isometric_length
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        self.seed = seed
        self.n_sub = max(1, math.ceil(self.Ts / P.dt_max - 1e-9))
        self.dt = self.Ts / self.n_sub
        if valves == "proportional":
            self.valves: ProportionalValves = ProportionalValves(P.tau_proportional, P.dead_band)
            area1, area2 = P.supply_area, P.discharge_area
        else:
            self.valves = OnOffValves(P.tau_onoff)
            area1 = area2 = P.onoff_area
        self._K1 = orifice_conductance(P.cd, area1, P.density)
        self._K2 = orifice_conductance(P.cd, area2, P.density)
        self._av = self.valves.lag_factor(self.dt)
        self._areg = -math.expm1(-self.dt / P.tau_regulator)
        self._C = P.compliance * 1000.0  # mm^3/MPa
        self._load_terms()
        self._wmax = P.bw_A / (P.bw_beta + P.bw_gamma)
        # sensors
        self.potentiometer = Potentiometer(P.pot_noise, P.pot_resolution)
        self.pressure_sensor = PressureSensor(P.pressure_noise, P.pressure_resolution)
        self.load_cell = LoadCell(P.loadcell_noise, P.loadcell_resolution)
        self._D_ref = self.geometry.D_geometric0  # Eq. 4.1 at L0
        self.flex_sensor = FlexSensor(P.flex_gain, P.flex_offset, self._D_ref, P.flex_noise,
                                      P.flex_drift, self.Ts)
        self.flowmeter_in: PulseFlowmeter | LagFlowmeter
        self.flowmeter_out: PulseFlowmeter | LagFlowmeter
        if flowmeters == "fig6.12":
            self.flowmeter_in = PulseFlowmeter(P.fm1_pulse, P.fm_q_min, P.fm_gate, self.Ts)
            self.flowmeter_out = PulseFlowmeter(P.fm2_pulse, P.fm_q_min, P.fm_gate, self.Ts)
        else:
            lag = (P.fd_tau, P.fd_q_min, P.fd_q_max, P.fd_noise, self.Ts)
            self.flowmeter_in, self.flowmeter_out = LagFlowmeter(*lag), LagFlowmeter(*lag)
        self.reset(seed)

    def _load_terms(self) -> None:
        """Set the weights, masses and hanger terms of the current load (for ``_advance``)."""
        P = self.params
        iso = self.isometric_length is not None
        self._weight = 0.0 if iso else self.load_kg * G + P.wire_tension  # static, all weights
        self._mL = 0.0 if iso else self.load_kg  # mass of the load DOF (0: none)
        if self._mL > 0.0:
            self._mass, self._W_end = P.moving_mass, P.wire_tension
            self._hc = hanger_coefficient(P, self._mL, self.dt)
        else:
            self._mass = P.moving_mass + self.load_kg  # load 0: exactly the rig without load
            self._W_end, self._hc = self._weight, 0.0

    def _rest_displacement(self) -> float:
        """Return the static rest [mm] at 0 MPa, w = 0: the rubber carries the load and wire."""
        if self.isometric_length is not None:
            return self.geometry.L0 - self.isometric_length
        return rest_displacement(self.params, self._weight)

    # ------------------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> Measurement:
        """Back to rest (0 MPa, valves closed, static equilibrium); returns the t = 0 measurement.

        Parameters
        ----------
        seed : int, optional
            New sensor-noise seed (default: the stored one, so a reset repeats the run).
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int):
                raise ValueError(f"seed must be an int, got {seed!r}")
            self.seed = seed
        self._noise = NoiseStream(self.seed)
        self._k = 0
        self._l = self._rest_displacement()
        self._v = 0.0
        # the load hangs at rest, the hanger stretched by m g / k_h
        self._y = self._l - self._mL * G / self.params.hanger_stiffness
        self._vy = 0.0
        self._w = 0.0
        self._x1 = self._x2 = 0.0
        self._x1c = self._x2c = 0.0
        V, _ = volume_and_area(self.geometry.L0 - self._l, self.geometry)
        self._Vf = V  # p = 0
        self._p = 0.0
        self._p_cmd = 0.0
        self._net = self._vol1 = self._vol2 = 0.0
        for s in (self.flowmeter_in, self.flowmeter_out, self.flex_sensor):
            s.reset()
        self._last = self._measure(0.0, 0.0, advance=False)
        return self._last

    @property
    def t(self) -> float:
        """Time of the latest sample [s]."""
        return self._k * self.Ts

    @property
    def state(self) -> RigState:
        """True values at the latest sample (see :class:`RigState`)."""
        L = self.geometry.L0 - self._l
        p = self._p
        if self._mL > 0.0:
            y, vy = self._y, self._vy
            T = (self.params.hanger_stiffness * (self._l - y)
                 + self.params.hanger_damping * (self._v - vy))
        else:
            y, vy, T = self._l, self._v, 0.0
        return RigState(
            t=self.t, displacement=self._l, length=L, volume=float(volume_ml(L, self.geometry)),
            pressure=p, velocity=self._v, w=self._w, friction=self._friction(p, self._w),
            pv1=self._x1, pv2=self._x2, net_inflow=self._net / 1000.0,
            inflow=self._vol1 / 1000.0, outflow=self._vol2 / 1000.0,
            stored_volume=self._Vf / 1000.0, force=self._tension(), load_displacement=y,
            load_velocity=vy, hanger_tension=T)

    def _friction(self, p: float, w: float) -> float:
        P = self.params
        return (P.friction_f0 + P.friction_f1 * max(p, 0.0)) * w / self._wmax

    def _rubber(self, l: float) -> float:
        P = self.params
        return P.k_contract * l if l >= 0.0 else P.k_stretch * l

    def _tension(self) -> float:
        """Muscle pull minus rubber restoring force at the lower end [N]."""
        _, S = volume_and_area(self.geometry.L0 - self._l, self.geometry)
        return self._p * S - self._rubber(self._l)

    def measure(self) -> Measurement:
        """Return the latest measurement (sensors are sampled once per step; no time advance)."""
        return self._last

    def _measure(self, fwd1: float, fwd2: float, advance: bool = True) -> Measurement:
        nz = self._noise
        if advance:
            q_in, v_in = self.flowmeter_in.update(fwd1, nz)
            q_out, v_out = self.flowmeter_out.update(fwd2, nz)
        else:
            q_in = q_out = v_in = v_out = 0.0
        L = self.geometry.L0 - self._l
        g = self.geometry
        D = math.sqrt(max(g.b * g.b - L * L, 0.0)) / (g.n * math.pi)  # Eq. 4.1
        force = (self.load_cell.read(self._tension(), nz)
                 if self.isometric_length is not None else math.nan)
        return Measurement(
            t=self.t, displacement=self.potentiometer.read(self._l, nz),
            pressure=self.pressure_sensor.read(self._p, nz), flow_in=q_in, flow_out=q_out,
            flex=self.flex_sensor.read(D, nz, advance), force=force,
            volume_in=v_in, volume_out=v_out)

    # ------------------------------------------------------------------------------------------

    def step(self, command: Any) -> Measurement:
        """Apply ``command`` for one sample period Ts and return the measurement at t + Ts.

        Parameters
        ----------
        command : float or ValveMode
            ``mode="valve"``: valve voltage [V] (proportional) or ``ValveMode`` (On/Off, see the
            class docstring). ``mode="pressure"``: muscle pressure [MPa], clipped to [0, p_s].

        Returns
        -------
        Measurement
            Sensor readings at the new time.

        Raises
        ------
        ValueError
            Non-finite or unrecognised command.
        """
        if self.mode == "pressure":
            try:
                pc = float(command)
            except (TypeError, ValueError):
                raise ValueError(f"command must be a pressure [MPa], got {command!r}") from None
            if not math.isfinite(pc):
                raise ValueError(f"command must be a finite pressure [MPa], got {command!r}")
            self._p_cmd = min(max(pc, 0.0), self.supply_pressure)
        else:
            self._x1c, self._x2c = self.valves.targets(command)
        f1, f2 = self._advance()
        self._k += 1
        self._last = self._measure(f1, f2)
        return self._last

    def _advance(self) -> tuple[float, float]:  # noqa: C901
        # One function on purpose: the rig's inlined hot loop (state kept in locals);
        # splitting it into helpers costs speed.
        """Integrate one sample period; return the forward volumes through PV1, PV2 [mm^3]."""
        P = self.params
        g = self.geometry
        b2, npi, tk2, L0 = g.b * g.b, g.n * math.pi, 2.0 * g.t_k, g.L0
        dt, C, ps = self.dt, self._C, self.supply_pressure
        K1, K2, dpl = self._K1, self._K2, P.dp_laminar
        av, areg = self._av, self._areg
        x1, x2, x1c, x2c = self._x1, self._x2, self._x1c, self._x2c
        l, v, w, Vf, p = self._l, self._v, self._w, self._Vf, self._p
        net = self._net
        fwd1 = fwd2 = sum1 = sum2 = 0.0
        pcmd = self._p_cmd
        pressure_mode = self.mode == "pressure"
        iso = self.isometric_length is not None
        a = 1000.0 / self._mass  # N/kg -> mm/s^2
        dta = dt * a  # the same rounding as dt * a * x
        W = self._W_end
        loaded = self._mL > 0.0
        y, vy = self._y, self._vy
        if loaded:
            dtaL, WL = dt * 1000.0 / self._mL, self._mL * G
            khg, e2 = P.hanger_stiffness, dtaL * self._hc
            qh = 1.0 / (1.0 + e2)
            g1 = dta * self._hc * qh
            c0 = 1.0 + g1
        kc, ks, c = P.k_contract, P.k_stretch, P.damping
        lmax, lmin, kst, cst = P.l_max, P.l_min, P.k_stop, P.c_stop
        f0, f1, inv_wmax = P.friction_f0, P.friction_f1, 1.0 / self._wmax
        A, beta, gamma = P.bw_A, P.bw_beta, P.bw_gamma
        sqrt = math.sqrt
        for _ in range(self.n_sub):
            # geometry at the start of the substep: muscle.volume_and_area (Eq. 4.12) inlined
            # for speed; tests/test_rig.py holds this copy to the muscle module
            L = L0 - l
            s = sqrt(b2 - L * L)
            di = s / npi - tk2
            V = 0.785398163397448 * L * di * di
            S = -0.785398163397448 * di * (di - 2.0 * L * L / (npi * s))
            if pressure_mode:
                p += (pcmd - p) * areg  # ideal regulator; it supplies whatever flow is needed
                Vnew = V + C * p
                dV = Vnew - Vf
                Vf = Vnew
                net += dV
                if dV > 0.0:
                    fwd1 += dV
                else:
                    fwd2 -= dV
                kh = 0.0
            else:
                x1 += (x1c - x1) * av
                x2 += (x2c - x2) * av
                # a closing valve seats (closes fully) once the lag brings it to 1 % open
                if x1 < 0.01 and x1c == 0.0:
                    x1 = 0.0
                if x2 < 0.01 and x2c == 0.0:
                    x2 = 0.0
                p = (Vf - V) / C
                q = gs = 0.0
                q1 = q2 = 0.0
                if x1 > 0.0:
                    d = ps - p
                    ad = abs(d) + dpl
                    r = sqrt(ad)
                    k1 = K1 * x1
                    q1 = k1 * d / r
                    gs = k1 * (0.5 * abs(d) + dpl) / (ad * r)
                if x2 > 0.0:
                    ad = abs(p) + dpl
                    r = sqrt(ad)
                    k2 = K2 * x2
                    q2 = k2 * p / r
                    gs += k2 * (0.5 * abs(p) + dpl) / (ad * r)
                if gs > 0.0:
                    # linearly implicit in p: q(p + dp) ~ q(p) - gs dp, dp = dV / C
                    fac = dt / (1.0 + dt * gs / C)
                    d1 = q1 * fac
                    d2 = q2 * fac
                    q = d1 - d2
                    Vf += q
                    net += q
                    sum1 += d1
                    sum2 += d2
                    if d1 > 0.0:
                        fwd1 += d1
                    if d2 > 0.0:
                        fwd2 += d2
                    p = (Vf - V) / C
                kh = S * S / C  # hydraulic spring of the closed volume [N/mm]
            if iso:
                continue
            # force balance (upwards = contracting), explicit part
            F = p * S - W - (f0 + f1 * (p if p > 0.0 else 0.0)) * w * inv_wmax
            if l >= 0.0:
                F -= kc * l
                k = kh + kc
            else:
                F -= ks * l
                k = kh + ks
            cc = c
            if l > lmax:
                F -= kst * (l - lmax)
                k += kst
                cc += cst
            elif l < lmin:
                F += kst * (lmin - l)
                k += kst
                cc += cst
            if loaded:
                # two DOF, linearly implicit in the hanger's damping (and stiffness if stiff):
                # M dv = dt (F - T' - cc v' - k dt v'), m dv_y = dt (T' - m g), with
                # T' = k_h (l - y) + hc (v' - v_y'); v_y' eliminated (qh, g1, c0 above)
                T = khg * (l - y)
                r2 = vy + dtaL * (T - WL)
                v = (v + dta * (F - T) + g1 * r2) / (c0 + dta * (cc + dt * k))
                vy = (r2 + e2 * v) * qh
                y += dt * vy
            else:
                # linearly implicit in damping and stiffness: M dv = dt (F - cc v' - k dt v')
                v = (v + dta * F) / (1.0 + dta * (cc + dt * k))
            dl = dt * v
            l += dl
            w += increment(w, dl, A, beta, gamma, 1)
        if not iso:
            # V(L) where the last substep ended (each substep recomputes p from V at its top)
            L = L0 - l
            s = sqrt(b2 - L * L)
            di = s / npi - tk2
            V = 0.785398163397448 * L * di * di
            if pressure_mode:
                Vnew = V + C * p
                dV = Vnew - Vf
                Vf = Vnew
                net += dV
                if dV > 0.0:
                    fwd1 += dV
                else:
                    fwd2 -= dV
            else:
                p = (Vf - V) / C  # consistent with the new length (V_f unchanged by the motion)
        self._x1, self._x2 = x1, x2
        self._l, self._v, self._w, self._Vf, self._p = l, v, w, Vf, p
        self._y, self._vy = y, vy
        self._net = net
        if pressure_mode:  # the regulator's flow: in when positive, out when negative
            sum1, sum2 = fwd1, fwd2
        self._vol1 += sum1
        self._vol2 += sum2
        return fwd1, fwd2

    def set_load(self, load_kg: float) -> None:
        """Change the hanging load m [kg] from now on, without a reset (a load step).

        The state (displacement, velocity, pressure, friction) is kept; the new weight and
        mass act from the next :meth:`step`. The hanger keeps its stretch (continuous tension),
        so the new load sways: hung on the unloaded hanger (from ``load_kg = 0``) it is released
        at the muscle end's position and velocity and falls up to ``2 m g / k_h``. ``0``
        removes the load DOF. Isometric mode: recorded, no effect (no hanging load).

        Raises
        ------
        ValueError
            ``load_kg`` not finite or negative.
        """
        self.load_kg = finite_float("load_kg", load_kg, "kg", lo=0.0)
        if self._mL == 0.0:  # the unloaded hanger moves with the muscle end, unstretched
            self._y, self._vy = self._l, self._v
        self._load_terms()

    def with_params(self, **changes: float) -> VirtualRig:
        """Return a new rig, same settings, some parameters changed (``dataclasses.replace``)."""
        return VirtualRig(self.load_kg, self.Ts, self.valves_kind, self.supply_pressure,
                          self.seed, mode=self.mode, isometric_length=self.isometric_length,
                          flowmeters=self.flowmeters, params=replace(self.params, **changes))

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
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .._validate import finite_float, one_of, within
from ..muscle import G, volume_and_area, volume_ml
from . import physics as _ph
from .load import hanger_coefficient, rest_displacement, rubber_force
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
    quantise,
)
from .state import RigState
from .valves import OnOffValves, ProportionalValves, orifice_conductance

__all__ = [
    "FLOWMETERS",
    "MODES",
    "PHYSICS",
    "TS_RANGE",
    "VALVES",
    "RigParameters",
    "RigState",
    "VirtualRig",
]

VALVES = ("proportional", "onoff")
#: physics kernels: "auto" (compiled when numba imports), "compiled", "python" (reference)
PHYSICS = ("auto", "compiled", "python")
MODES = ("valve", "pressure")
FLOWMETERS = ("fig6.12", "fd-m10ay")


#: the sampling periods the rig accepts [s]: it integrates substeps of at most ``dt_max``
#: (1 ms), and above 1 s a period is far slower than the muscle (a few Hz): a unit slip
TS_RANGE = (1e-3, 1.0)


def _checked_load(load_kg: Any, params: RigParameters, supply_pressure: float) -> float:
    """``load_kg`` [kg] within 0 .. the muscle's blocking force at ``supply_pressure``."""
    return within("load_kg", load_kg, "kg", 0.0, params.blocking_load(supply_pressure),
                  "the muscle's blocking force at supply pressure", slip="grams")


def _state_field(index: int, doc: str) -> Any:
    """Return a float attribute kept in the rig's state vector ``_s`` (the kernel's state)."""
    def get(self: VirtualRig) -> float:
        return float(self._s[index])

    def set(self: VirtualRig, value: float) -> None:
        self._s[index] = value

    return property(get, set, doc=doc)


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
    physics : {"auto", "compiled", "python"}
        The substep kernel (:mod:`mpc_muscle.rig.physics`): ``"compiled"`` by numba (10x
        faster; compiled once per machine, ~2 s, then cached), ``"python"`` the interpreted
        reference (the same source), ``"auto"`` compiled when numba imports, else the reference
        after one warning. ``rig.physics`` says which runs.

    Raises
    ------
    ValueError
        A parameter outside its range (the message names it, its unit and the range).
    """

    _x1 = _state_field(_ph.S_X1, "PV1 opening [-]")
    _x2 = _state_field(_ph.S_X2, "PV2 opening [-]")
    _x1c = _state_field(_ph.S_X1C, "PV1 target opening [-]")
    _x2c = _state_field(_ph.S_X2C, "PV2 target opening [-]")
    _l = _state_field(_ph.S_L, "displacement [mm]")
    _v = _state_field(_ph.S_V, "velocity [mm/s]")
    _w = _state_field(_ph.S_W, "Bouc-Wen friction state [mm]")
    _Vf = _state_field(_ph.S_VF, "stored fluid volume [mm^3]")
    _p = _state_field(_ph.S_P, "pressure [MPa]")
    _y = _state_field(_ph.S_Y, "load position [mm]")
    _vy = _state_field(_ph.S_VY, "load velocity [mm/s]")
    _net = _state_field(_ph.S_NET, "net inflow [mm^3]")
    _vol1 = _state_field(_ph.S_VOL1, "volume through PV1 [mm^3]")
    _vol2 = _state_field(_ph.S_VOL2, "volume through PV2 [mm^3]")
    _p_cmd = _state_field(_ph.S_PCMD, "pressure command [MPa]")

    def __init__(self, load_kg: float = 0.0, Ts: float = 0.1, valves: str = "proportional",
                 supply_pressure: float = 0.27, seed: int = 0, *, mode: str = "valve",
                 isometric_length: float | None = None, flowmeters: str = "fig6.12",
                 params: RigParameters | None = None, physics: str = "auto") -> None:
        a = self.check_arguments(load_kg, Ts, valves, supply_pressure, seed, mode=mode,
                                 isometric_length=isometric_length, flowmeters=flowmeters,
                                 params=params, physics=physics)
        self.load_kg, self.Ts, self.supply_pressure = a["load_kg"], a["Ts"], a["supply_pressure"]
        self.valves_kind = valves
        self.mode = mode
        self.flowmeters = flowmeters
        self.params = P = a["params"]
        self.geometry = P.geometry
        self.isometric_length = a["isometric_length"]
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
        # the proportional valves' own orifice in series with their lines (0: not modelled);
        # the On/Off valves' onoff_area is their whole path
        self._Kv = (orifice_conductance(P.cd, P.valve_area, P.density)
                    if valves == "proportional" and P.valve_area > 0.0 else 0.0)
        self._av = self.valves.lag_factor(self.dt)
        self._areg = -math.expm1(-self.dt / P.tau_regulator)
        self._C = P.compliance * 1000.0  # mm^3/MPa
        self._wmax = P.bw_A / (P.bw_beta + P.bw_gamma)
        kernel = None if physics == "python" else _ph.compiled_advance()
        if kernel is None and physics == "compiled":
            raise ValueError("physics='compiled' needs numba (pip install numba)")
        self.physics = "python" if kernel is None else "compiled"
        self._kernel = _ph.advance if kernel is None else kernel
        self._s = np.zeros(_ph.NS)
        self._load_terms()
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

    @staticmethod
    def check_arguments(load_kg: float = 0.0, Ts: float = 0.1, valves: str = "proportional",
                        supply_pressure: float = 0.27, seed: int = 0, *, mode: str = "valve",
                        isometric_length: float | None = None, flowmeters: str = "fig6.12",
                        params: RigParameters | None = None, physics: str = "auto"
                        ) -> dict[str, Any]:
        """Check the arguments of ``VirtualRig(...)`` without building a rig (cheap).

        The ranges: ``load_kg`` within 0 .. the muscle's blocking force at the supply pressure
        (:meth:`RigParameters.blocking_load`, ~38.6 kg for the shipped rig at 0.27 MPa),
        ``Ts`` within :data:`TS_RANGE` (1 ms .. 1 s), ``supply_pressure`` in (0, 1] MPa. A
        value that fits the range in grams or milliseconds says so. Returns the checked
        ``load_kg``, ``Ts``, ``supply_pressure`` (floats), ``isometric_length`` and
        ``params`` (the shipped parameters when None).
        """
        one_of("physics", physics, PHYSICS)
        one_of("valves", valves, VALVES)
        one_of("mode", mode, MODES)
        one_of("flowmeters", flowmeters, FLOWMETERS)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        if params is None:
            params = RigParameters.load()
        if not isinstance(params, RigParameters):
            raise ValueError(f"params must be a RigParameters, got {type(params).__name__}")
        P = params
        ps = finite_float("supply_pressure", supply_pressure, "MPa", lo=0.0, hi=1.0,
                          lo_open=True)
        lo, hi = TS_RANGE
        period = within("Ts", Ts, "s", lo, hi, f"the rig integrates {P.dt_max * 1e3:g} ms "
                        "substeps", slip="milliseconds")
        load = _checked_load(load_kg, P, ps)
        if isometric_length is not None:
            isometric_length = finite_float(
                "isometric_length", isometric_length, "mm", lo=P.L0 - P.l_max, hi=P.L0 - P.l_min)
        return {"load_kg": load, "Ts": period, "supply_pressure": ps,
                "isometric_length": isometric_length, "params": P}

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
        # the potentiometer's wire on the load reads the load's position, offset by the hanger's
        # static stretch so that it reads the muscle end's displacement when the load hangs still
        self._pot_on_load = self._mL > 0.0 and P.pot_on_load > 0.0
        self._y_rest_offset = self._mL * G / P.hanger_stiffness if self._mL > 0.0 else 0.0
        self._c = self._constants()

    def _constants(self) -> NDArray[np.float64]:
        """Return the constants vector of :func:`mpc_muscle.rig.physics.advance`."""
        P, g, dt = self.params, self.geometry, self.dt
        c = np.zeros(_ph.NC)
        c[[_ph.C_B2, _ph.C_NPI, _ph.C_TK2, _ph.C_L0]] = (g.b * g.b, g.n * math.pi,
                                                         2.0 * g.t_k, g.L0)
        c[[_ph.C_DT, _ph.C_C, _ph.C_PS]] = dt, self._C, self.supply_pressure
        c[[_ph.C_K1, _ph.C_K2, _ph.C_DPL]] = self._K1, self._K2, P.dp_laminar
        c[[_ph.C_K1V, _ph.C_K2V]] = self._Kv, self._Kv
        c[[_ph.C_AV, _ph.C_AREG]] = self._av, self._areg
        c[_ph.C_DTA] = dt * (1000.0 / self._mass)  # N/kg -> mm/s^2
        c[_ph.C_W] = self._W_end
        if self._mL > 0.0:
            dtaL = dt * 1000.0 / self._mL
            e2 = dtaL * self._hc
            qh = 1.0 / (1.0 + e2)
            g1 = c[_ph.C_DTA] * self._hc * qh
            c[[_ph.C_LOADED, _ph.C_DTAL, _ph.C_WL, _ph.C_KHG]] = (1.0, dtaL, self._mL * G,
                                                                 P.hanger_stiffness)
            c[[_ph.C_E2, _ph.C_QH, _ph.C_G1, _ph.C_C0]] = e2, qh, g1, 1.0 + g1
        c[[_ph.C_KC, _ph.C_KS, _ph.C_DAMP]] = P.k_contract, P.k_stretch, P.damping
        c[[_ph.C_LMAX, _ph.C_LMIN, _ph.C_KST, _ph.C_CST]] = P.l_max, P.l_min, P.k_stop, P.c_stop
        c[[_ph.C_F0, _ph.C_F1, _ph.C_INV_WMAX]] = P.friction_f0, P.friction_f1, 1.0 / self._wmax
        c[[_ph.C_A, _ph.C_BETA, _ph.C_GAMMA]] = P.bw_A, P.bw_beta, P.bw_gamma
        c[_ph.C_PRESSURE_MODE] = float(self.mode == "pressure")
        c[_ph.C_ISO] = float(self.isometric_length is not None)
        return c

    def _rest_displacement(self) -> float:
        """Return the static rest [mm] at 0 MPa, w = 0: the rubber carries the load and wire."""
        if self.isometric_length is not None:
            return cast("float", self.geometry.L0 - self.isometric_length)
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
        self._s = np.zeros(_ph.NS)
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
        return cast("float", self._k * self.Ts)

    @property
    def true_displacement(self) -> float:
        """True displacement at the latest sample [mm], ``state.displacement``.

        Read without building the whole :class:`RigState` (what a closed loop scores each sample).
        """
        return float(self._s[_ph.S_L])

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
        return cast("float", (P.friction_f0 + P.friction_f1 * max(p, 0.0)) * w / self._wmax)

    def _rubber(self, l: float) -> float:
        return rubber_force(self.params, l)

    def _tension(self) -> float:
        """Muscle pull minus rubber restoring force at the lower end [N]."""
        _, S = volume_and_area(self.geometry.L0 - self._l, self.geometry)
        return cast("float", self._p * S - self._rubber(self._l))

    def measure(self) -> Measurement:
        """Return the latest measurement (sensors are sampled once per step; no time advance)."""
        return self._last

    def _measure(self, fwd1: float, fwd2: float, advance: bool = True) -> Measurement:
        # hot path: the sensor models' reads inlined (sensors.py holds them; the order of the
        # noise draws is theirs: flowmeters, load cell, potentiometer, pressure, flex)
        nz = self._noise
        if advance:
            q_in, v_in = self.flowmeter_in.update(fwd1, nz)
            q_out, v_out = self.flowmeter_out.update(fwd2, nz)
        else:
            q_in = q_out = v_in = v_out = 0.0
        s, g = self._s, self.geometry
        l, p = float(s[_ph.S_L]), float(s[_ph.S_P])
        L = g.L0 - l
        D = math.sqrt(max(g.b * g.b - L * L, 0.0)) / (g.n * math.pi)  # Eq. 4.1
        force = (self.load_cell.read(self._tension(), nz)
                 if self.isometric_length is not None else math.nan)
        pot, ps = self.potentiometer, self.pressure_sensor
        if self._pot_on_load:  # the wire on the load: its position, hanger stretch at rest out
            l = float(s[_ph.S_Y]) + self._y_rest_offset
        y = quantise(l + pot.noise * nz.normal(), pot.resolution)
        pm = quantise(p + ps.noise * nz.normal(), ps.resolution)
        return Measurement.make(self._k * self.Ts, y, pm, q_in, q_out,
                                self.flex_sensor.read(D, nz, advance), force, v_in, v_out)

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
            s = self._s
            s[_ph.S_X1C], s[_ph.S_X2C] = self.valves.targets(command)
        f1, f2 = self._kernel(self._s, self._c, self.n_sub)
        self._k += 1
        self._last = self._measure(f1, f2)
        return self._last

    def _advance(self) -> tuple[float, float]:
        """Integrate one sample period; return the forward volumes through PV1, PV2 [mm^3]."""
        return self._kernel(self._s, self._c, self.n_sub)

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
            ``load_kg`` not finite, negative or beyond what the muscle lifts (see
            :meth:`check_arguments`).
        """
        self.load_kg = _checked_load(load_kg, self.params, self.supply_pressure)
        if self._mL == 0.0:  # the unloaded hanger moves with the muscle end, unstretched
            self._y, self._vy = self._l, self._v
        self._load_terms()

    def with_params(self, **changes: float) -> VirtualRig:
        """Return a new rig, same settings, some parameters changed (``dataclasses.replace``)."""
        return VirtualRig(self.load_kg, self.Ts, self.valves_kind, self.supply_pressure,
                          self.seed, mode=self.mode, isometric_length=self.isometric_length,
                          flowmeters=self.flowmeters, params=replace(self.params, **changes))

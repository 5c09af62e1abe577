"""Sensor models of the virtual rig (thesis Tables 3.2-3.4, 6.1, 6.3, 6.4; SPEC section 7).

Every sensor is sampled once per rig sample period ``Ts`` and draws its noise from one shared
:class:`NoiseStream` (``numpy.random.default_rng(seed)``, drawn in blocks), so a run is
reproducible for a seed. Units: displacement [mm], pressure [MPa], flow [L/min], volume [mL],
force [N], flex signal [V], time [s]. Internally the rig hands flow meters the *volume* that
passed through their line during the sample [mm^3] (forward direction only: the meters are
one-way).
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import finite_float, positive_float

__all__ = ["FlexSensor", "LagFlowmeter", "LoadCell", "NoiseStream", "Potentiometer",
           "PressureSensor", "PulseFlowmeter", "quantise"]

_MM3_PER_ML = 1000.0
_LMIN_PER_MM3S = 60.0 / 1.0e6


class NoiseStream:
    """Standard normal samples from ``np.random.default_rng(seed)``, drawn in blocks for speed."""

    def __init__(self, seed: int | None, block: int = 4096) -> None:
        self._rng = np.random.default_rng(seed)
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def normal(self) -> float:
        """One N(0, 1) sample."""
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = 0
        x = self._buf[self._i]
        self._i += 1
        return x


def quantise(x: float, resolution: float) -> float:
    """``x`` rounded to a multiple of ``resolution`` (no rounding when ``resolution == 0``)."""
    return round(x / resolution) * resolution if resolution > 0.0 else x


class Potentiometer:
    """Wire potentiometer (SR1A-62, Table 3.4): displacement + white noise, then ADC quantisation.

    Parameters
    ----------
    noise : float
        Standard deviation of the electrical noise [mm], ``>= 0``.
    resolution : float
        Quantisation step of the reading [mm], ``>= 0``.
    """

    def __init__(self, noise: float, resolution: float) -> None:
        self.noise = finite_float("potentiometer noise", noise, "mm", lo=0.0)
        self.resolution = finite_float("potentiometer resolution", resolution, "mm", lo=0.0)

    def read(self, displacement: float, noise: NoiseStream) -> float:
        """Return the reading [mm] of the true displacement [mm]."""
        return quantise(displacement + self.noise * noise.normal(), self.resolution)


class PressureSensor(Potentiometer):
    """Pressure sensor (PVL10KD, Table 3.2, 1 MPa rated): pressure + noise, quantised [MPa]."""

    def __init__(self, noise: float, resolution: float) -> None:
        self.noise = finite_float("pressure sensor noise", noise, "MPa", lo=0.0)
        self.resolution = finite_float("pressure sensor resolution", resolution, "MPa", lo=0.0)


class LoadCell(Potentiometer):
    """Load cell (LUX-B-2KN, Table 3.3) for the isometric mode: force + noise, quantised [N]."""

    def __init__(self, noise: float, resolution: float) -> None:
        self.noise = finite_float("load cell noise", noise, "N", lo=0.0)
        self.resolution = finite_float("load cell resolution", resolution, "N", lo=0.0)


class PulseFlowmeter:
    """One-way pulse-output flowmeter (FM1: NDV10-STD1, Table 6.3, 1.12 mL/pulse; FM2: OF10ZAT).

    The impeller turns only forward and only above ``q_min``: per sample, forward volume whose
    sample-mean flow is below ``q_min`` is not registered. The registered volume is counted in
    whole pulses of ``pulse_ml``; the flow reading is the counted volume over a gate of the last
    ``gate_time`` (rounded to whole samples), so it lags by about half the gate and is quantised
    to ``pulse_ml / gate_time``.

    Parameters
    ----------
    pulse_ml : float
        Pulse constant [mL/pulse], ``> 0``.
    q_min : float
        Minimum measurable flow [L/min], ``>= 0``.
    gate_time : float
        Counting window of the flow reading [s], ``> 0``.
    Ts : float
        Sample period [s], ``> 0``.
    """

    def __init__(self, pulse_ml: float, q_min: float, gate_time: float, Ts: float) -> None:
        self.pulse_ml = positive_float("pulse_ml", pulse_ml, "mL/pulse")
        self.q_min = finite_float("q_min", q_min, "L/min", lo=0.0)
        gate_time = positive_float("gate_time", gate_time, "s")
        self.Ts = positive_float("Ts", Ts, "s")
        self.n_gate = max(1, round(gate_time / self.Ts))
        self.reset()

    @property
    def gate_time(self) -> float:
        """Counting window actually used [s] (a whole number of samples)."""
        return self.n_gate * self.Ts

    def reset(self) -> None:
        """No pulses counted."""
        self._acc = 0.0  # registered volume [mm^3]
        self.pulses = 0
        # pulse counts of the last n_gate samples, a ring: _head is the oldest
        self._hist: list[int] = [0] * self.n_gate
        self._head = 0
        # the same products update() evaluated each call, computed once (bit-identical)
        self._pulse_mm3 = self.pulse_ml * _MM3_PER_ML
        self._gate = self.gate_time

    def update(self, forward_volume: float, noise: NoiseStream) -> tuple[float, float]:
        """Register ``forward_volume`` [mm^3] of one sample; return (flow [L/min], volume [mL]).

        ``volume`` is the cumulative counted volume ``pulses * pulse_ml``.
        """
        if forward_volume / self.Ts * _LMIN_PER_MM3S >= max(self.q_min, 1e-12):
            self._acc += forward_volume
        pulses = self.pulses = int(self._acc // self._pulse_mm3)
        h, i = self._hist, self._head
        old = h[i]
        h[i] = pulses
        self._head = i + 1 if i + 1 < self.n_gate else 0
        flow = (pulses - old) * self.pulse_ml / self._gate * 60.0 / 1000.0
        return flow, pulses * self.pulse_ml


class LagFlowmeter:
    """One-way analog flowmeter with a response lag (FD-M10AY, Table 6.1).

    The reading is the sample-mean forward flow through a first-order lag of time constant
    ``tau`` (Table 6.1: response time 0.5 s), plus noise; readings below ``q_min`` (0.5 L/min)
    show 0, readings are clipped at ``q_max`` (10 L/min). The volume output is the integral of the
    reading (what a DAQ would integrate).

    Parameters
    ----------
    tau : float
        Response time constant [s], ``> 0``.
    q_min, q_max : float
        Minimum measurable / maximum rated flow [L/min], ``0 <= q_min < q_max``.
    noise : float
        Noise standard deviation of a non-zero reading [L/min], ``>= 0``.
    Ts : float
        Sample period [s], ``> 0``.
    """

    def __init__(self, tau: float, q_min: float, q_max: float, noise: float, Ts: float) -> None:
        self.tau = positive_float("tau", tau, "s")
        self.q_min = finite_float("q_min", q_min, "L/min", lo=0.0)
        self.q_max = finite_float("q_max", q_max, "L/min", lo=self.q_min, lo_open=True)
        self.noise = finite_float("flowmeter noise", noise, "L/min", lo=0.0)
        self.Ts = positive_float("Ts", Ts, "s")
        self._a = -math.expm1(-self.Ts / self.tau)
        self.reset()

    def reset(self) -> None:
        """Lag state and integral to zero."""
        self._y = 0.0
        self._vol = 0.0

    def update(self, forward_volume: float, noise: NoiseStream) -> tuple[float, float]:
        """Register ``forward_volume`` [mm^3] of one sample; return (flow [L/min], volume [mL])."""
        q = forward_volume / self.Ts * _LMIN_PER_MM3S
        self._y += (q - self._y) * self._a
        r = self._y + self.noise * noise.normal()
        r = 0.0 if r < self.q_min else min(r, self.q_max)
        self._vol += r * self.Ts / 60.0 * 1000.0
        return r, self._vol


class FlexSensor:
    """Flex sensor wrapped round the muscle (Fig. 6.1, 6.2): signal linear in the diameter.

    ``v = offset + gain (D - D_ref) + drift + noise``, ``D`` the geometric diameter [mm]
    (Eq. 4.1), the drift a random walk (the thesis blames slipping and torsion under repeated
    expansion for the loss of accuracy, section 6.2.2).

    Parameters
    ----------
    gain : float
        Calibration slope [V/mm], ``> 0``.
    offset : float
        Signal at ``D_ref`` [V].
    D_ref : float
        Reference diameter [mm] (the geometric diameter at L0).
    noise : float
        White noise standard deviation [V], ``>= 0``.
    drift : float
        Random-walk intensity [V / sqrt(s)], ``>= 0``.
    Ts : float
        Sample period [s], ``> 0``.
    """

    def __init__(self, gain: float, offset: float, D_ref: float, noise: float, drift: float,
                 Ts: float) -> None:
        self.gain = positive_float("flex gain", gain, "V/mm")
        self.offset = finite_float("flex offset", offset, "V")
        self.D_ref = positive_float("D_ref", D_ref, "mm")
        self.noise = finite_float("flex noise", noise, "V", lo=0.0)
        self.drift = finite_float("flex drift", drift, "V/sqrt(s)", lo=0.0)
        self._sd = self.drift * math.sqrt(positive_float("Ts", Ts, "s"))
        self.reset()

    def reset(self) -> None:
        """Drift back to zero."""
        self.drift_value = 0.0

    def read(self, diameter: float, noise: NoiseStream, advance: bool = True) -> float:
        """Signal [V] for the geometric diameter [mm]; ``advance`` moves the drift one sample."""
        if advance:
            self.drift_value += self._sd * noise.normal()
        return (self.offset + self.gain * (diameter - self.D_ref) + self.drift_value
                + self.noise * noise.normal())

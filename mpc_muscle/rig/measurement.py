"""What a plant returns each sample: the sensor readings (SPEC section 11)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Measurement:
    """Sensor readings at time t.

    Attributes
    ----------
    t : float
        Time [s].
    displacement : float
        Potentiometer displacement l (contraction from natural length) [mm].
    pressure : float
        Muscle gauge pressure [MPa] (NaN when the plant has no pressure sensor).
    flow_in, flow_out : float
        Inlet / outlet flowmeter readings [L/min] (NaN when absent).
    flex : float
        Flex-sensor signal [V] (NaN when absent).
    force : float
        Load-cell force in isometric mode [N] (NaN when absent).
    volume_in, volume_out : float
        Cumulative volume counted by the inlet / outlet flowmeter since reset [mL] (pulse count
        times the pulse constant, or the integral of an analog reading; NaN when absent).
    """

    t: float
    displacement: float
    pressure: float = math.nan
    flow_in: float = math.nan
    flow_out: float = math.nan
    flex: float = math.nan
    force: float = math.nan
    volume_in: float = math.nan
    volume_out: float = math.nan

    @classmethod
    def make(cls, t: float, displacement: float, pressure: float, flow_in: float,
             flow_out: float, flex: float, force: float, volume_in: float,
             volume_out: float) -> Measurement:
        """Return ``Measurement(t, displacement, ...)``, all fields positional, built fast.

        The same frozen object as the constructor gives, for plants that build one every
        sample (the dataclass constructor of a frozen class costs ~1.5 us, this ~0.4 us).
        """
        m = object.__new__(cls)
        d = m.__dict__  # a frozen dataclass is still filled through its __dict__ here
        d["t"], d["displacement"], d["pressure"] = t, displacement, pressure
        d["flow_in"], d["flow_out"], d["flex"], d["force"] = flow_in, flow_out, flex, force
        d["volume_in"], d["volume_out"] = volume_in, volume_out
        return m

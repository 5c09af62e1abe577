"""Discrete PI control with saturation and anti-windup (thesis section 5.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from numpy.typing import ArrayLike

from .._validate import finite_float, input_bounds, one_of, positive_float
from .base import Controller, StepInfo, measurement_value, reference_first

__all__ = ["ANTI_WINDUP", "PI", "PILaw"]

ANTI_WINDUP = ("clamp", "backcalc", "none")


@dataclass(frozen=True)
class PILaw:
    """The PI law of :class:`PI`, frozen: what its step computes and its C export renders.

    Attributes
    ----------
    kp : float
        Proportional gain [V/mm].
    ki : float
        Integral gain [V/(mm s)].
    Ts : float
        Sampling period [s].
    u_min, u_max : float
        Command bounds [V].
    anti_windup : {"clamp", "backcalc", "none"}
    """

    kp: float
    ki: float
    Ts: float
    u_min: float
    u_max: float
    anti_windup: str

    def command(self, integral: float, e: float) -> tuple[float, float, bool]:
        """``(integral, u_sat, saturated)`` after the error ``e`` [mm] from ``integral`` [mm s].

        ``u = Kp e + Ki (integral + Ts e)`` saturated to the bounds, with the anti-windup rule;
        the exported C repeats these operations in this order.
        """
        new = integral + self.Ts * e
        u = self.kp * e + self.ki * new
        u_sat = min(max(u, self.u_min), self.u_max)
        saturated = u_sat != u
        if self.anti_windup == "clamp":
            if saturated and (u - u_sat) * e > 0:
                new = integral  # do not integrate further into saturation
                u = self.kp * e + self.ki * new
                u_sat = min(max(u, self.u_min), self.u_max)
        elif self.anti_windup == "backcalc" and saturated and self.ki > 0:
            new += (u_sat - u) / self.ki
        return new, float(u_sat), saturated


class PI(Controller):
    """PI controller ``u(k) = Kp e(k) + Ki Ts sum_{j<=k} e(j)``, ``e(k) = r(k+1) - y(k)``.

    The error uses the first preview value ``r(k+1)`` (the reference the command acts towards);
    the command is saturated to ``[u_min, u_max]``.

    Parameters
    ----------
    kp : float
        Proportional gain [V/mm], ``>= 0``. Thesis (Ts = 0.01 s): 0.65; under 3.5 kg: 1.363.
    ki : float
        Integral gain [V/(mm s)], ``>= 0``. Thesis: 12.12; under 3.5 kg: 0.431.
    Ts : float
        Sampling period [s].
    u_min, u_max : float
        Command bounds [V].
    anti_windup : {"clamp", "backcalc", "none"}
        ``"clamp"`` (default): the integrator stops while the command is saturated and the error
        would drive it further; ``"backcalc"``: the integrator is corrected by
        ``(u_sat - u) / Kp`` (tracking time constant Ts); ``"none"``.

    Attributes
    ----------
    law : PILaw
        The frozen law (gains, period, bounds, anti-windup) the step and the C export use;
        ``kp``, ``ki`` and ``anti_windup`` read it; ``Ts``, ``u_min``, ``u_max`` are its values.
    """

    def __init__(self, kp: float, ki: float, Ts: float, u_min: float = -10.0,
                 u_max: float = 10.0, anti_windup: str = "clamp") -> None:
        super().__init__()
        lo, hi = input_bounds(u_min, u_max)
        one_of("anti_windup", anti_windup, ANTI_WINDUP)
        self.law = PILaw(finite_float("kp", kp, "V/mm", lo=0.0),
                         finite_float("ki", ki, "V/(mm s)", lo=0.0),
                         positive_float("Ts", Ts, "s"), lo, hi, anti_windup)
        # the Controller interface's attributes, copies of the law's
        self.Ts, self.u_min, self.u_max = self.law.Ts, lo, hi
        self.reset()

    @property
    def kp(self) -> float:
        """Proportional gain [V/mm]."""
        return self.law.kp

    @property
    def ki(self) -> float:
        """Integral gain [V/(mm s)]."""
        return self.law.ki

    @property
    def anti_windup(self) -> str:
        """Anti-windup rule: ``"clamp"``, ``"backcalc"`` or ``"none"``."""
        return self.law.anti_windup

    def reset(self) -> None:
        """Forget all history: integral 0 mm s, command 0 V; the next ``step`` is the first."""
        self._integral = 0.0  # Ts * sum e [mm s]
        self._u = 0.0
        self.info = StepInfo()

    def step(self, y: float, r: ArrayLike | float) -> float:
        """Command [V] for measurement ``y`` = l(k) [mm] and reference preview ``r`` [mm]."""
        ref = reference_first(r)
        yv = measurement_value(y)
        if not math.isfinite(yv):
            # hold the last command, integrator frozen
            self.info = StepInfo(status="bad_measurement", fallback=True)
            return self._u
        e = ref - yv
        integral, u_sat, saturated = self.law.command(self._integral, e)
        self._integral = integral
        self._u = u_sat
        self.info = StepInfo(status="ok", active=(0,) if saturated else (),
                             extra={"integral": integral, "error": e})
        return self._u

    def __repr__(self) -> str:
        return f"PI(kp={self.kp:g}, ki={self.ki:g}, Ts={self.Ts:g})"



"""Discrete PI control with saturation and anti-windup (thesis section 5.2)."""

from __future__ import annotations

import math

from numpy.typing import ArrayLike

from .._validate import finite_float, input_bounds, positive_float
from .base import Controller, StepInfo, measurement_value, reference_first

ANTI_WINDUP = ("clamp", "backcalc", "none")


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
    """

    def __init__(self, kp: float, ki: float, Ts: float, u_min: float = -10.0,
                 u_max: float = 10.0, anti_windup: str = "clamp") -> None:
        super().__init__()
        self.kp = finite_float("kp", kp, "V/mm", lo=0.0)
        self.ki = finite_float("ki", ki, "V/(mm s)", lo=0.0)
        self.Ts = positive_float("Ts", Ts, "s")
        self.u_min, self.u_max = input_bounds(u_min, u_max)
        if anti_windup not in ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP}, got {anti_windup!r}")
        self.anti_windup = anti_windup
        self.reset()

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
        integral = self._integral + self.Ts * e
        u = self.kp * e + self.ki * integral
        u_sat = min(max(u, self.u_min), self.u_max)
        saturated = u_sat != u
        if self.anti_windup == "clamp":
            if saturated and (u - u_sat) * e > 0:
                integral = self._integral  # do not integrate further into saturation
                u = self.kp * e + self.ki * integral
                u_sat = min(max(u, self.u_min), self.u_max)
        elif self.anti_windup == "backcalc" and saturated and self.ki > 0:
            integral += (u_sat - u) / self.ki
        self._integral = integral
        self._u = float(u_sat)
        self.info = StepInfo(status="ok", active=(0,) if saturated else (),
                             extra={"integral": integral, "error": e})
        return self._u

    def __repr__(self) -> str:
        return f"PI(kp={self.kp:g}, ki={self.ki:g}, Ts={self.Ts:g})"



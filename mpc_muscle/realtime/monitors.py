"""Plausibility checks of the real-time loop: measurements, frozen sensors, saturated commands.

* :class:`MeasurementCheck` -- missing / stale (taken before the period it is read in, or a
  repeated sample time) / non-finite / out-of-range / jump (faster than ``max_rate``) / stuck
  (a frozen value with fresh time stamps).
  Stuck: the reading is bit-identical for ``stuck_samples`` periods while the valves were
  driven (``|u| >= stuck_command``, beyond the 0.3 V dead band) in at least half of them (an
  On/Off controller alternates Supply / Keep), away from the end stops, and
  the controller's model predicts at least ``stuck_motion`` of motion from the commands
  applied meanwhile (without a model: 9 mm per volt-second of net drive, the rig's rate).
  A live analog sensor is never bit-identical for long
  (the rig's potentiometer: 0.1 mm noise, 0.05 mm steps); a frozen DAQ is.
* :class:`SaturationMonitor` -- the command sits at one of its bounds for ``timeout`` seconds
  while the tracking error grows by more than ``margin``: the loop is not in control (a
  diverged adaptive estimate, a reversed sensor, a stuck valve).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from ..metrics import valve_mode_of

__all__ = ["MeasurementCheck", "SaturationMonitor", "command_value", "control_step",
           "default_stuck_samples", "motion_arx", "preview", "sample_period"]

#: motion per volt-second when the controller has no model [mm / (V s)]: the rig contracts at
#: about 90 mm/s at 10 V (10 V step, no load)
INTEGRATOR_GAIN = 9.0


def command_value(u: Any, u_min: float, u_max: float) -> tuple[float, str] | str:
    """``(voltage, mode name)`` of a valid command, or the reason it is invalid."""
    from ..valve_mode import ValveMode

    if isinstance(u, ValveMode):
        return u.voltage, u.name
    if isinstance(u, bool) or not isinstance(u, (int, float, np.integer, np.floating)):
        return f"not a command: {u!r}"
    try:
        v = float(u)
    except OverflowError:
        return f"command {u!r} beyond the float range"
    if not math.isfinite(v):
        return f"non-finite command {v!r}"
    if not u_min <= v <= u_max:
        return f"command {v:g} V outside [{u_min:g}, {u_max:g}] V"
    return v, valve_mode_of(v).name


def preview(reference: Any, k: int, H: int, Ts: float) -> tuple[Any, str, str]:
    """``(r, fault kind, detail)``: the preview ``r(t_{k+1}) .. r(t_{k+H})`` [mm], shape ``(H,)``.

    Any exception of the reference, or anything but ``H`` finite values, is a
    ``"reference_error"`` (``r`` None).
    """
    try:
        r = np.asarray(reference((k + 1 + np.arange(H)) * Ts), dtype=float)
        if r.shape != (H,) or not np.all(np.isfinite(r)):
            return None, "reference_error", f"reference gave {r!r}, not {H} finite values [mm]"
    except Exception as exc:
        return None, "reference_error", f"{type(exc).__name__}: {exc}"
    return r, "", ""


def control_step(controller: Any, y: float, r: Any, u_min: float, u_max: float
                 ) -> tuple[Any, str, str]:
    """Call ``controller.step(y, r)``: ``(command, fault kind, detail)``, kind '' if good.

    An exception, ``info.fallback`` or a command that is not a finite voltage within
    ``[u_min, u_max]`` [V] (or a ``ValveMode``) is a fault.
    """
    try:
        u = controller.step(y, r)
    except Exception as exc:  # any controller failure must end in the safe state
        return None, "controller_exception", f"{type(exc).__name__}: {exc}"
    info = getattr(controller, "info", None)
    if info is not None and getattr(info, "fallback", False):
        return u, "solver_fallback", f"controller status {getattr(info, 'status', '?')}"
    cv = command_value(u, u_min, u_max)
    if isinstance(cv, str):
        return u, "bad_command", cv
    return u, "", ""


def sample_period(origin: Any, m: Any, t0: float, Ts: float) -> int | None:
    """Return the loop period a sample was taken in, or None when unknown.

    ``origin``: the device's ``sample_time_origin`` (clock time [s] of ``m.t = 0``); ``t0``
    the loop's start [s]; ``Ts`` [s].
    """
    t = getattr(m, "t", None)
    if origin is None or t is None:
        return None
    try:
        x = (float(origin) + float(t) - t0) / Ts
    except (TypeError, ValueError):
        return None
    # 1e-6 of a period: the stamp k Ts of period k must not round to k - 1
    return math.floor(x + 1e-6) if math.isfinite(x) else None


def default_stuck_samples(Ts: float) -> int:
    """Periods of identical readings that make a frozen sensor: 0.5 s, at least 8.

    Eight: a muscle held still at its pressure limit (full valve, 7 kg) reads the same
    quantised value five times in a row now and then (0.1 mm noise, 0.05 mm steps); 2-3 false
    alarms per 45,000 periods in the fault campaign with five, none with eight.
    """
    return max(8, math.ceil(0.5 / Ts - 1e-9))


def motion_arx(controller: Any) -> Any:
    """Return the ARX model a controller predicts with, if any (for the stuck test)."""
    m = getattr(controller, "nominal", None) or getattr(controller, "model", None)
    m = getattr(m, "arx", m)
    return m if all(hasattr(m, a) for a in ("A", "B", "u_op")) else None


class MeasurementCheck:
    """Per-period checks of the displacement read by the loop (module docs).

    Parameters
    ----------
    Ts : float
        Period [s].
    y_range : (float, float)
        Plausible displacement [mm].
    max_rate : float or None
        Largest plausible speed [mm/s]; None disables the jump test.
    stuck_samples : int or None
        Identical readings that make a stuck sensor (``>= 2``); None disables the test.
    stuck_command : float
        Command magnitude that counts as driving the valves [V].
    stuck_motion : float
        Motion [mm] the model must predict for a stuck verdict (when it has a model).
    end_stops : (float, float) or None
        Displacements of the mechanical end stops [mm]; readings within 2 mm of one are
        never called stuck (the muscle rests there).
    motion_model : ARX or None
        Model predicting the motion caused by the applied commands.
    """

    def __init__(self, Ts: float, y_range: tuple[float, float], max_rate: float | None,
                 stuck_samples: int | None, stuck_command: float, stuck_motion: float,
                 end_stops: tuple[float, float] | None, motion_model: Any) -> None:
        self.Ts = Ts
        self.y_range = y_range
        self.max_rate = max_rate
        self.stuck_samples = stuck_samples
        self.stuck_command = stuck_command
        self.stuck_motion = stuck_motion
        self.end_stops = end_stops
        self.model = motion_model
        self.reset()

    def reset(self) -> None:
        """Forget the history (start of a run)."""
        self.last_t: Any = None
        self.last_y = math.nan
        self.last_good_y: float | None = None
        self.last_good_k = 0
        self._same = 0
        self._frozen: float | None = None     # the value a stuck verdict was given for
        n = self.stuck_samples or 1
        self._applied: deque[float] = deque(maxlen=n)

    def applied(self, v: float) -> None:
        """Record the voltage applied in the period just finished [V]."""
        self._applied.append(v)

    def check(self, m: Any, k: int, sample_k: int | None = None) -> tuple[float, str, str]:
        """``(y, fault kind, detail)`` for the measurement of period ``k``; kind '' if good.

        ``sample_k``: the period the sample was taken in, if known; an earlier one than ``k``
        makes it ``"stale"`` (older than one period), whatever its value.
        """
        from ..controllers.base import measurement_value

        if m is None:
            return math.nan, "missing", "read() returned None"
        y_raw = getattr(m, "displacement", m)
        y = measurement_value(y_raw)
        if sample_k is not None and sample_k < k:
            return y, "stale", (f"sample of period {sample_k} read in period {k}: "
                                f"{k - sample_k} period(s) old")
        if not math.isfinite(y):
            return y, "nonfinite", f"displacement {y_raw!r} [mm] is not a finite number"
        lo, hi = self.y_range
        if not lo <= y <= hi:
            return y, "out_of_range", f"displacement {y:g} mm outside [{lo:g}, {hi:g}] mm"
        t = getattr(m, "t", None)
        if t is not None and self.last_t is not None and t == self.last_t:
            return y, "stale", f"sample time {t!r} s repeated"
        if self.max_rate is not None and self.last_good_y is not None:
            gap = max(1, k - self.last_good_k)
            lim = self.max_rate * self.Ts * gap
            if abs(y - self.last_good_y) > lim:
                return y, "jump", (f"displacement changed {y - self.last_good_y:+g} mm in "
                                   f"{gap} period(s), limit {lim:g} mm")
        if self._frozen is not None:
            if y == self._frozen:   # still the frozen value: not good, whatever the valves do
                return y, "stuck", f"displacement still frozen at {y:g} mm"
            self._frozen = None
        if self.stuck_samples is not None:
            self._same = self._same + 1 if y == self.last_y else 0
            n = self.stuck_samples
            if (self._same >= n - 1 and self._driven_fraction(n - 1) >= 0.5
                    and self._stuck_plausible(y)):
                count, self._frozen, self._same = self._same + 1, y, 0
                return y, "stuck", (f"displacement {y:g} mm bit-identical for {count} "
                                    "samples while the valves were driven")
        return y, "", ""

    def _driven_fraction(self, n: int) -> float:
        """Share of the last ``n`` periods in which the valves were driven."""
        last = list(self._applied)[-n:]
        if not last:
            return 0.0
        return sum(abs(v) >= self.stuck_command for v in last) / len(last)

    def _stuck_plausible(self, y: float) -> bool:
        """Away from the end stops, and the model predicts motion."""
        if self.end_stops is not None and min(abs(y - e) for e in self.end_stops) <= 2.0:
            return False
        if self.model is None:
            # near an integrator with the valves closed (SPEC section 2): motion ~ the net
            # drive; a relay chattering Supply / Discharge keeps the muscle still
            net = abs(sum(self._applied)) * self.Ts
            return INTEGRATOR_GAIN * net >= self.stuck_motion
        A = np.asarray(self.model.A, dtype=float)
        B = np.asarray(self.model.B, dtype=float).ravel()
        x = np.zeros(A.shape[0])
        for v in self._applied:                       # forced response from rest
            x = A @ x + B * (v - float(self.model.u_op))
        return abs(float(x[0])) >= self.stuck_motion

    def accept(self, y: float, k: int, t: Any, kind: str) -> None:
        """Update the history after the verdict on period ``k``'s sample."""
        if t is not None:
            self.last_t = t
        if not kind or kind in ("jump", "stuck"):
            self.last_y = y
        if not kind:
            self.last_good_y, self.last_good_k = y, k


class SaturationMonitor:
    """Fault when the command stays at a bound for ``timeout`` s while the error grows.

    Parameters
    ----------
    Ts : float
        Period [s].
    timeout : float
        Saturated time that is suspicious [s].
    margin : float
        Growth of ``|r - y|`` over that time that makes it a fault [mm].
    u_min, u_max : float
        Command bounds [V].
    """

    def __init__(self, Ts: float, timeout: float, margin: float, u_min: float,
                 u_max: float) -> None:
        self.n = max(1, math.ceil(timeout / Ts - 1e-9))
        self.timeout, self.margin = timeout, margin
        self.u_min, self.u_max = u_min, u_max
        self.reset()

    def reset(self) -> None:
        """Forget the current saturated stretch."""
        self._side = 0
        self._count = 0
        self._e0 = 0.0

    def update(self, v: float, error: float) -> str:
        """Feed the command applied [V] and the error ``r - y`` [mm] of this period.

        Returns a fault detail ('' when fine).
        """
        side = 1 if v >= self.u_max - 1e-9 else -1 if v <= self.u_min + 1e-9 else 0
        if side == 0 or not math.isfinite(error):
            self.reset()
            return ""
        if side != self._side:
            self._side, self._count, self._e0 = side, 0, abs(error)
        self._count += 1
        if self._count >= self.n and abs(error) > self._e0 + self.margin:
            e0 = self._e0
            self.reset()
            return (f"command at its {'upper' if side > 0 else 'lower'} bound for "
                    f"{self.timeout:g} s while |r - y| grew from {e0:.3g} to "
                    f"{abs(error):.3g} mm")
        return ""

"""Run and fit metrics, one home for each: valve metrics (Table 5.4) and the fit % of a model.

* :data:`VALVE_DEAD_BAND` and :func:`valve_mode_of` -- a proportional command beyond the
  valves' dead band (+-0.3 V when the plant does not say; ``simulate`` passes the plant's own,
  e.g. the virtual rig's ``dead_band``) opens PV1 (Supply) or PV2 (Discharge), otherwise both
  valves stay closed (Keep).
* :func:`supply_time`, :func:`switches` -- the Table 5.4 metrics of a mode sequence: total
  Supply ("On") time [s] and number of valve switchings.
* :func:`fit_percent` -- the NRMSE fit of MATLAB ``compare``,
  ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%].
* :data:`METRICS` -- the one table of the closed-loop metrics of
  :meth:`mpc_muscle.sim.Run.metrics` (a :class:`Metric` each: key, label, unit, description,
  which way is better, how it is shown); :func:`metric` looks one up, :func:`metric_keys`
  selects keys by group. The CLI, the sweep, the compare tables and the report read their
  names, units and labels from it.

This module sits in the bottom layer (it imports only the valve modes, the validation helpers and
the exceptions), so controllers, identification, simulation and the real-time monitors can all
import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Literal

import numpy as np
from numpy.typing import ArrayLike

from ._validate import finite_float, one_of
from .exceptions import IdentificationError
from .valve_mode import ValveMode

__all__ = ["METRICS", "METRIC_GROUPS", "VALVE_DEAD_BAND", "Metric", "fit_percent", "metric",
           "metric_keys", "supply_time", "switches", "valve_mode_of"]

#: A command beyond this magnitude opens a valve when the plant states no dead band [V].
VALVE_DEAD_BAND = 0.3

#: groups of :data:`METRICS`: tracking errors, valve use (Table 5.4), the controller's wall
#: time on this machine (differs between otherwise identical runs), solver diagnostics
METRIC_GROUPS = ("error", "valve", "timing", "diagnostic")


@dataclass(frozen=True)
class Metric:
    """One closed-loop metric of :meth:`mpc_muscle.sim.Run.metrics`, as every front end names it.

    Attributes
    ----------
    key : str
        Key in ``Run.metrics()`` and column of the compare / sweep CSV, e.g. ``"rms_error"``.
    label : str
        Short human label, e.g. ``"RMS e"``.
    unit : str
        Unit of the value as computed, e.g. ``"mm"``, ``"s"``; ``""`` for a count.
    description : str
        What it measures, one or two sentences.
    group : str
        One of :data:`METRIC_GROUPS`.
    better : {"lower", "higher"}
        Which way is better (all of today's metrics: lower).
    scale : float
        Shown value = ``scale * value`` in :attr:`shown_unit` (1e3 for seconds shown in ms).
    shown_unit : str
        Unit the value is shown in (default: :attr:`unit`).
    fmt : str
        Format spec of the shown value in tables, e.g. ``".2f"``.
    """

    key: str
    label: str
    unit: str
    description: str
    group: str
    better: Literal["lower", "higher"] = "lower"
    scale: float = 1.0
    shown_unit: str = ""
    fmt: str = ".2f"

    def __post_init__(self) -> None:
        one_of("group", self.group, METRIC_GROUPS)
        one_of("better", self.better, ("lower", "higher"))
        finite_float("scale", self.scale, "-", lo=0.0, lo_open=True)
        if not self.shown_unit:
            object.__setattr__(self, "shown_unit", self.unit)

    @property
    def header(self) -> str:
        """``"label [shown unit]"`` (the label alone for a count), e.g. ``"RMS e [mm]"``."""
        return f"{self.label} [{self.shown_unit}]" if self.shown_unit else self.label

    def show(self, value: float) -> str:
        """``value`` (in :attr:`unit`) scaled and formatted as tables show it (no unit).

        A count (``fmt`` ``"d"``) is shown as an integer; a value that is not finite as
        ``"n/a"``.
        """
        v = float(value)
        if not np.isfinite(v):
            return "n/a"
        return format(int(v), "d") if self.fmt == "d" else format(self.scale * v, self.fmt)


#: every metric of :meth:`mpc_muscle.sim.Run.metrics`, in its order
METRICS: tuple[Metric, ...] = (
    Metric("mean_abs_error", "mean |e|", "mm",
           "mean of |e(k)| = |r(k) - l(k)| over t >= skip, r the reference and l the true "
           "displacement of the rig (not the noisy measurement)", "error"),
    Metric("max_abs_error", "max |e|", "mm", "largest |e(k)| over t >= skip", "error"),
    Metric("rms_error", "RMS e", "mm", "root mean square of e(k) over t >= skip", "error"),
    Metric("supply_time", "Supply time", "s",
           "time with the supply valve open (Supply mode) over t >= skip, a measure of the "
           "water used (Table 5.4); a proportional command counts as Supply beyond the "
           "plant's dead band (+0.3 V when it states none)", "valve", fmt=".1f"),
    Metric("switches", "switches", "",
           "number of valve-mode changes (Supply / Keep / Discharge) over t >= skip "
           "(Table 5.4)", "valve", fmt="d"),
    Metric("step_time_median", "step time median", "s",
           "median wall time of one controller.step() call on this machine", "timing",
           scale=1e3, shown_unit="ms", fmt=".3f"),
    Metric("step_time_p99", "step time p99", "s",
           "99th percentile of the wall time of controller.step() on this machine", "timing",
           scale=1e3, shown_unit="ms", fmt=".3f"),
    Metric("fallbacks", "fallbacks", "",
           "number of steps over t >= skip whose command was the controller's safe fallback "
           "(a solver failure or a rejected measurement)", "diagnostic", fmt="d"),
)
_BY_KEY = {m.key: m for m in METRICS}


def metric(key: str) -> Metric:
    """Return the :class:`Metric` called ``key``; ``ValueError`` naming the keys otherwise."""
    return _BY_KEY[one_of("metric", key, _BY_KEY)]


def metric_keys(*groups: str) -> tuple[str, ...]:
    """Keys of :data:`METRICS` in ``groups`` (of :data:`METRIC_GROUPS`; all when none given)."""
    for g in groups:
        one_of("metric group", g, METRIC_GROUPS)
    return tuple(m.key for m in METRICS if not groups or m.group in groups)


def valve_mode_of(command: Any, dead_band: float = VALVE_DEAD_BAND) -> ValveMode:
    """Valve mode of a command: a :class:`ValveMode` itself, else by the dead band.

    Parameters
    ----------
    command : ValveMode or float
        A mode, or a proportional-valve command [V]: above ``+dead_band`` Supply, below
        ``-dead_band`` Discharge, otherwise Keep.
    dead_band : float
        The valves' dead band [V], ``>= 0`` (default :data:`VALVE_DEAD_BAND`).
    """
    if isinstance(command, ValveMode):
        return command
    v = float(command)
    if v > dead_band:
        return ValveMode.SUPPLY
    if v < -dead_band:
        return ValveMode.DISCHARGE
    return ValveMode.KEEP


def supply_time(modes: Iterable[Any], Ts: float) -> float:
    """Total Supply ("On") time of a mode sequence [s] (Table 5.4).

    Parameters
    ----------
    modes : iterable of ValveMode (or mode names / +10, -10, 0 V), shape ``(N,)``
        Mode applied in each sample interval.
    Ts : float
        Sampling period [s].
    """
    Ts = finite_float("Ts", Ts, "s", lo=0.0, lo_open=True)
    return Ts * sum(1 for m in modes if ValveMode.coerce(m) is ValveMode.SUPPLY)


def switches(modes: Iterable[Any], initial: Any = None) -> int:
    """Count the valve switchings (changes of mode between consecutive samples).

    Parameters
    ----------
    modes : iterable of ValveMode (or mode names / +10, -10, 0 V), shape ``(N,)``
    initial : ValveMode, optional
        Mode before the first sample; a change from it counts as a switch (default: not counted).
    """
    prev = None if initial is None else ValveMode.coerce(initial)
    n = 0
    for m in modes:
        mode = ValveMode.coerce(m)
        if prev is not None and mode is not prev:
            n += 1
        prev = mode
    return n


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%] (NRMSE fit, MATLAB ``compare``).

    100 % is a perfect fit, 0 % is no better than the mean, and it can be negative.

    Parameters
    ----------
    y, yhat : array_like, shape ``(N,)``
        Measured and predicted (or simulated) outputs, same unit, ``N >= 2``.

    Raises
    ------
    IdentificationError
        (a ``ValueError``) when the shapes differ or are not ``(N,)`` with ``N >= 2``, or when
        ``y`` is constant (the fit is undefined).
    """
    a = np.asarray(y, dtype=float)
    b = np.asarray(yhat, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise IdentificationError(f"fit_percent: y and yhat must be 1-D arrays of the same "
                                  f"length >= 2, got {a.shape} and {b.shape}")
    den = float(np.linalg.norm(a - a.mean()))
    if den == 0.0:
        raise IdentificationError("fit_percent: y is constant, the fit is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(a - b)) / den)

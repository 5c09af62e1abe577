"""Run and fit metrics, one home for each: valve metrics (Table 5.4) and the fit % of a model.

* :data:`VALVE_DEAD_BAND` and :func:`valve_mode_of` -- a proportional command beyond the
  valves' dead band (+-0.3 V when the plant does not say; ``simulate`` passes the plant's own,
  e.g. the virtual rig's ``dead_band``) opens PV1 (Supply) or PV2 (Discharge), otherwise both
  valves stay closed (Keep).
* :func:`supply_time`, :func:`switches` -- the Table 5.4 metrics of a mode sequence: total
  Supply ("On") time [s] and number of valve switchings.
* :func:`fit_percent` -- the NRMSE fit of MATLAB ``compare``,
  ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%].

This module sits in the bottom layer (it imports only the valve modes, the validation helpers and
the exceptions), so controllers, identification, simulation and the real-time monitors can all
import it.
"""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np
from numpy.typing import ArrayLike

from ._validate import finite_float
from .exceptions import IdentificationError
from .valve_mode import ValveMode

__all__ = ["VALVE_DEAD_BAND", "fit_percent", "supply_time", "switches", "valve_mode_of"]

#: A command beyond this magnitude opens a valve when the plant states no dead band [V].
VALVE_DEAD_BAND = 0.3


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

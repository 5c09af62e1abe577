"""Valves of the virtual rig: 2/2 proportional valves PV1 (supply), PV2 (discharge), On/Off pair.

Fig. 3.3: two normally closed 2/2 proportional valves (KFPV300, Table 3.1) make a 3/3 valve; a
command ``u`` in [-10, 10] V opens PV1 for ``u > 0`` (muscle <- tap) and PV2 for ``u < 0``
(muscle -> drain). Each valve's opening ``x`` in [0, 1] follows its target with a first-order lag
``tau``; the flow through it is the orifice law (sharp-edged, with a smooth laminar core so that
the derivative stays finite at ``dp = 0``)::

    q = K x dp / sqrt(|dp| + dp_lam),    K = Cd A sqrt(2 / rho)

which is ``Cd A x sqrt(2 dp / rho)`` with sign for ``|dp| >> dp_lam``. Units: opening [-],
pressure [MPa], area [mm^2], density [kg/m^3], flow [mm^3/s] internally (1 L/min = 16 666.7
mm^3/s), command [V].
"""

from __future__ import annotations

import math
from typing import Any

from .._validate import finite_float, positive_float
from ..valve_mode import ValveMode

__all__ = [
    "MM3S_PER_LMIN",
    "OnOffValves",
    "ProportionalValves",
    "orifice_conductance",
    "orifice_flow",
]

MM3S_PER_LMIN: float = 1.0e6 / 60.0
"""1 L/min in mm^3/s."""


def orifice_conductance(cd: float, area: float, rho: float = 1000.0) -> float:
    """``K = Cd A sqrt(2 / rho)`` in mm^3/s per sqrt(MPa).

    Parameters
    ----------
    cd : float
        Discharge coefficient [-], in (0, 1].
    area : float
        Fully open flow area [mm^2], ``> 0``.
    rho : float
        Water density [kg/m^3], ``> 0``.

    Returns
    -------
    float
        Conductance [mm^3/s / sqrt(MPa)]: ``sqrt(2 * 1e6 Pa / rho)`` m/s = ``1e3 sqrt(2e6 / rho)``
        mm/s per sqrt(MPa), times ``Cd A``.
    """
    cd = finite_float("cd", cd, "-", lo=0.0, hi=1.0, lo_open=True)
    area = positive_float("area", area, "mm^2")
    rho = positive_float("rho", rho, "kg/m^3")
    return cd * area * 1.0e3 * math.sqrt(2.0e6 / rho)


def orifice_flow(K: float, dp: float, dp_lam: float) -> tuple[float, float]:
    """Orifice flow ``q = K dp / sqrt(|dp| + dp_lam)`` and its slope ``dq/d(dp)``.

    Parameters
    ----------
    K : float
        Conductance times opening, ``Cd A x sqrt(2 / rho)`` [mm^3/s / sqrt(MPa)], ``>= 0``.
    dp : float
        Upstream minus downstream pressure [MPa] (the sign gives the flow direction).
    dp_lam : float
        Laminar-core pressure [MPa], ``> 0``: below it the law becomes linear,
        ``q ~ K dp / sqrt(dp_lam)``.

    Returns
    -------
    q : float
        Flow from upstream to downstream [mm^3/s].
    g : float
        ``dq/d(dp) = K (|dp| / 2 + dp_lam) / (|dp| + dp_lam)^1.5 > 0`` [mm^3/s/MPa] (used by the
        linearly implicit pressure update).
    """
    a = abs(dp) + dp_lam
    r = math.sqrt(a)
    return K * dp / r, K * (0.5 * abs(dp) + dp_lam) / (a * r)


def _voltage(value: Any, command: Any, accepted: str) -> float:
    """``value`` as a finite voltage [V]; ``ValueError`` naming ``command`` and what is accepted."""
    try:
        u = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"command must be {accepted}, got {command!r}") from None
    if not math.isfinite(u):
        raise ValueError(f"command must be finite [V], got {command!r}")
    return u


class ProportionalValves:
    """PV1 / PV2 pair (KFPV300, Table 3.1) driven by one voltage ``u`` [V].

    ``u`` is saturated to [-10, 10] V. Openings: ``x1 = (u - u_db) / (10 - u_db)`` for
    ``u > u_db`` (PV1), ``x2 = (-u - u_db) / (10 - u_db)`` for ``u < -u_db`` (PV2), both closed in
    the dead band ``|u| <= u_db``.

    Parameters
    ----------
    tau : float
        Time constant of the opening's first-order lag [s], ``> 0``.
    dead_band : float
        Dead band ``u_db`` [V], in [0, 10).
    """

    kind = "proportional"

    def __init__(self, tau: float, dead_band: float = 0.0) -> None:
        self.tau = positive_float("tau", tau, "s")
        self.dead_band = finite_float("dead_band", dead_band, "V", lo=0.0, hi=10.0, hi_open=True)

    def targets(self, command: Any) -> tuple[float, float]:
        """Target openings ``(x1, x2)`` [-] for a voltage [V] or a ``ValveMode`` (its voltage)."""
        u = _voltage(getattr(command, "voltage", command), command, "a voltage [V] or a ValveMode")
        u = min(max(u, -10.0), 10.0)
        db = self.dead_band
        if u > db:
            return (u - db) / (10.0 - db), 0.0
        if u < -db:
            return 0.0, (-u - db) / (10.0 - db)
        return 0.0, 0.0

    def lag_factor(self, dt: float) -> float:
        """Exact first-order-lag update factor ``1 - exp(-dt / tau)`` for a step ``dt`` [s]."""
        return -math.expm1(-dt / self.tau)


class OnOffValves(ProportionalValves):
    """On/Off pair (Table 5.5): Supply (PV1 open), Discharge (PV2 open), Keep (both closed).

    Commands: a ``ValveMode``, a mode name (``"supply"``), or a voltage read as a relay driver
    would: ``u >= 5 V`` Supply, ``u <= -5 V`` Discharge, otherwise Keep (so +10 / -10 / 0 V are
    the three modes, as ``ValveMode.voltage``).

    Parameters
    ----------
    tau : float
        Switching time constant of the opening [s], ``> 0``.
    """

    kind = "onoff"

    def __init__(self, tau: float) -> None:
        super().__init__(tau, 0.0)

    def targets(self, command: Any) -> tuple[float, float]:
        """Target openings ``(x1, x2)``, each 0 or 1."""
        if isinstance(command, (ValveMode, str)):
            return _OPENINGS[ValveMode.coerce(command)]
        u = _voltage(command, command, "a ValveMode, a mode name or a voltage [V]")
        # the relay driver: >= 5 V Supply (PV1 open), <= -5 V Discharge (PV2), else Keep
        return (1.0 if u >= 5.0 else 0.0), (1.0 if u <= -5.0 else 0.0)


#: target openings (PV1, PV2) of each mode (Table 5.5)
_OPENINGS = {ValveMode.SUPPLY: (1.0, 0.0), ValveMode.DISCHARGE: (0.0, 1.0),
             ValveMode.KEEP: (0.0, 0.0)}

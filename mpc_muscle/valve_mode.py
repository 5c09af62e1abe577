"""Valve modes of the On/Off valve pair PV1 (supply) and PV2 (discharge), Table 5.5.

This module sits at the bottom of the layer stack so that plants (``rig``) can recognise a mode
without importing the controllers.

| mode      | PV1 | PV2 | equivalent command u [V] |
| --------- | --- | --- | ------------------------ |
| SUPPLY    | on  | off | +10                      |
| DISCHARGE | off | on  | -10                      |
| KEEP      | off | off | 0 (both closed)          |
"""

from __future__ import annotations

import enum
from typing import Any

from ._validate import one_of


class ValveMode(enum.Enum):
    """Valve mode of the On/Off pair (Table 5.5).

    Attributes
    ----------
    voltage : float
        Equivalent proportional-valve command [V]: +10 (Supply), -10 (Discharge), 0 (Keep).
    pv1, pv2 : bool
        Whether the supply valve PV1 / discharge valve PV2 is open.
    """

    SUPPLY = "supply"
    DISCHARGE = "discharge"
    KEEP = "keep"

    @property
    def voltage(self) -> float:
        """Equivalent command [V]."""
        return _VOLTAGE[self]

    @property
    def pv1(self) -> bool:
        """PV1 (supply valve) open."""
        return self is ValveMode.SUPPLY

    @property
    def pv2(self) -> bool:
        """PV2 (discharge valve) open."""
        return self is ValveMode.DISCHARGE

    def __float__(self) -> float:
        return self.voltage

    @classmethod
    def coerce(cls, value: Any) -> ValveMode:
        """Return a mode from a ``ValveMode``, its name/value (``"supply"``) or voltage [V].

        The voltage is +10/-10/0 V. Raises ``ValueError`` for anything else.
        """
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            m = _BY_NAME.get(value) or _BY_NAME.get(value.strip().lower())
            if m is None:       # one_of raises: the name is none of the three
                m = _BY_NAME[one_of("mode", value, ("supply", "discharge", "keep"))]
            return m
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"mode must be a ValveMode, a mode name or +10/-10/0 V, "
                             f"got {value!r}") from None
        for m, mv in _VOLTAGE.items():
            if v == mv:
                return m
        raise ValueError(f"mode voltage must be +10, -10 or 0 V, got {value!r}")


_VOLTAGE = {ValveMode.SUPPLY: 10.0, ValveMode.DISCHARGE: -10.0, ValveMode.KEEP: 0.0}
#: names and values (any case as written by runs: "SUPPLY", "supply") -> mode
_BY_NAME = {k: m for m in ValveMode for k in (m.value, m.name, m.name.lower())}

"""Conventional On/Off relays around the reference (section 5.8, Table 5.5 modes).

* two-state: Supply below the lower threshold ``r - below``, Discharge above the upper one
  ``r + above``, the previous mode in between (hysteresis);
* three-state: Supply below, Discharge above, Keep (both valves closed) inside the band.

Displacements in mm, times in s.
"""

from __future__ import annotations

import math

from numpy.typing import ArrayLike

from ..._validate import finite_float
from ...valve_mode import ValveMode
from ..base import Controller, StepInfo, measurement_value, reference_preview

__all__ = ["RelayOnOff"]


class RelayOnOff(Controller):
    """Conventional On/Off relay around the reference (section 5.8).

    With ``e = r(k+1) - l(k)`` [mm] and ``band = (below, above)``:

    * two-state (default): Supply when ``l < r - below``, Discharge when ``l > r + above``, else
      the previous mode (hysteresis between the lower and upper thresholds; at the first step
      inside the band: Supply if ``e >= 0`` else Discharge);
    * ``three_state=True``: Supply below, Discharge above, Keep inside the band.

    Parameters
    ----------
    band : float or (float, float)
        Half-width of the band [mm] (``>= 0``), or ``(below, above)`` distances of the lower and
        upper thresholds from the reference [mm].
    three_state : bool
        Keep inside the band instead of the previous mode.
    Ts : float
        Sampling period [s] (for logging only).

    ``step(y, r)`` returns a :class:`ValveMode`; a non-finite measurement returns ``KEEP`` (safe
    state) and is flagged in :attr:`info`.
    """

    def __init__(self, band: float | tuple[float, float] = 1.0, *, three_state: bool = False,
                 Ts: float = 0.1) -> None:
        super().__init__()
        if isinstance(band, (tuple, list)):
            if len(band) != 2:
                raise ValueError(f"band must be a number or (below, above) [mm], got {band!r}")
            below, above = band
        else:
            below = above = band
        self.below = finite_float("band", below, "mm", lo=0.0)
        self.above = finite_float("band", above, "mm", lo=0.0)
        self.three_state = bool(three_state)
        self.Ts = finite_float("Ts", Ts, "s", lo=0.0, lo_open=True)
        self.reset()

    def reset(self) -> None:
        """Forget the previous mode; the next ``step`` is treated as the first one."""
        self._prev: ValveMode | None = None
        self.info = StepInfo()

    def step(self, y: float, r: ArrayLike | float) -> ValveMode:
        """Mode applied from k to k+1 given l(k) [mm] and the preview r(k+1 ..) [mm]."""
        ref = float(reference_preview(r, 1)[0])
        yv = measurement_value(y)
        if not math.isfinite(yv):
            self._prev = ValveMode.KEEP
            self.info = StepInfo(status="bad_measurement", fallback=True,
                                 extra={"mode": ValveMode.KEEP})
            return ValveMode.KEEP
        l = yv
        if l < ref - self.below:
            mode = ValveMode.SUPPLY
        elif l > ref + self.above:
            mode = ValveMode.DISCHARGE
        elif self.three_state:
            mode = ValveMode.KEEP
        elif self._prev in (ValveMode.SUPPLY, ValveMode.DISCHARGE):
            mode = self._prev
        else:
            mode = ValveMode.SUPPLY if ref - l >= 0 else ValveMode.DISCHARGE
        self._prev = mode
        self.info = StepInfo(status="ok", extra={"mode": mode, "error": ref - l})
        return mode

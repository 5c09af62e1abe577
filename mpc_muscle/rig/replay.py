"""A recorded log played back, open loop, behind the plant interface (SPEC section 11).

``ReplayPlant(log)`` returns the logged readings sample by sample: ``reset()`` the reading at
``t[0]``, the k-th ``step(command)`` the reading at ``t[k]``. The command it is given does not
act on anything; it is recorded, and :meth:`ReplayPlant.command_residual` compares it with the
logged one. Replaying a log through :func:`mpc_muscle.sim.simulate` runs an estimator or a
controller offline on real data exactly as it would have run on the rig (the loop is open: the
controller's outputs do not change the readings).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..ident.logs import Log, read_log
from .measurement import Measurement

__all__ = ["ReplayPlant"]

_READINGS = ("pressure", "flow_in", "flow_out")


class ReplayPlant:
    """Play a log back sample by sample: ``reset(seed) -> Measurement``, ``step(u) -> Measurement``.

    Parameters
    ----------
    log : Log, Run or path-like
        The recording (anything :func:`~mpc_muscle.ident.logs.read_log` reads); it needs a
        ``displacement`` channel [mm]; ``pressure`` [MPa] and ``flow_in`` / ``flow_out``
        [L/min] are replayed when present (NaN otherwise).
    channels, Ts : optional
        Passed to :func:`~mpc_muscle.ident.logs.read_log` for a file.

    Attributes
    ----------
    Ts : float
        Sample period of the log [s].
    duration : float
        Longest simulation the log allows, ``(N - 1) Ts`` [s] for ``N`` samples.
    load_kg, valves, supply_pressure, mode, flowmeters
        The rig settings recorded in ``log.meta`` (None when unknown), so that a run of the
        replay describes the rig it came from.

    Notes
    -----
    The plant has no ``state``: the true displacement is not known, so a simulation records
    the logged (measured) one as the true value. Stepping past the last sample raises
    ``ValueError``.
    """

    def __init__(self, log: Any, *, channels: dict[str, str | None] | None = None,
                 Ts: float | None = None) -> None:
        self.log: Log = read_log(log, channels=channels, Ts=Ts)
        self._y = self.log.channel("displacement")
        nan = np.full(len(self.log), math.nan)
        self._readings = {k: self.log.channels.get(k, nan) for k in _READINGS}
        self._logged_u = self.log.channels.get("command", nan)
        self.Ts = float(self.log.Ts)
        meta = self.log.meta
        self.load_kg: float | None = meta.get("load_kg")
        self.valves: str | None = meta.get("valves")
        self.supply_pressure: float | None = meta.get("supply_pressure")
        self.mode: str | None = meta.get("mode")
        self.flowmeters: str | None = meta.get("flowmeters")
        self._k = 0
        self._u: list[float] = []

    def __len__(self) -> int:
        """Return the number of logged samples."""
        return len(self.log)

    @property
    def duration(self) -> float:
        """Longest simulation the log allows, ``(N - 1) Ts`` [s]."""
        return (len(self.log) - 1) * self.Ts

    @property
    def k(self) -> int:
        """Index of the current sample (0 after reset)."""
        return self._k

    def _measure(self) -> Measurement:
        k = self._k
        r = self._readings
        return Measurement(t=k * self.Ts, displacement=float(self._y[k]),
                           pressure=float(r["pressure"][k]), flow_in=float(r["flow_in"][k]),
                           flow_out=float(r["flow_out"][k]))

    def reset(self, seed: int | None = None) -> Measurement:
        """Go back to the first sample; return its reading (``seed`` is ignored: no noise)."""
        self._k = 0
        self._u = []
        return self._measure()

    def measure(self) -> Measurement:
        """Return the current reading without advancing."""
        return self._measure()

    def step(self, command: Any) -> Measurement:
        """Record ``command`` (a voltage [V] or a ``ValveMode``) and return the next reading.

        Raises
        ------
        ValueError
            A non-finite command, or a step past the end of the log.
        """
        u = float(getattr(command, "voltage", command))
        if not math.isfinite(u):
            raise ValueError(f"command must be finite [V], got {command!r}")
        if self._k + 1 >= len(self.log):
            raise ValueError(f"replay of log {self.log.source!r}: stepped past its end (sample "
                             f"{self._k + 1} of {len(self.log)}, t = {self._k * self.Ts:g} s); "
                             f"a replay lasts at most duration = {self.duration:g} s")
        self._u.append(u)
        self._k += 1
        return self._measure()

    @property
    def commands(self) -> NDArray[np.float64]:
        """Commands given since reset [V], shape ``(k,)``."""
        return np.array(self._u, dtype=float)

    def command_residual(self) -> NDArray[np.float64]:
        """Return the commands given minus the logged ones [V], shape ``(k,)``.

        NaN where the log has no ``command`` channel; zero when the controller reproduces the
        recorded run.
        """
        residual: NDArray[np.float64] = self.commands - self._logged_u[: len(self._u)]
        return residual

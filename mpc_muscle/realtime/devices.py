"""The I/O protocol of the real-time loop, and the virtual rig as a device (in-process).

Protocol (duck-typed, :class:`IODevice`): ``read() -> Measurement | None``, ``write(command)``,
``safe_state()`` (both valves closed: 0 V / ``ValveMode.KEEP``; must never fail); optional
``start(t0)`` (called once with the loop's time origin), ``close()``, ``y_range`` and
``end_stops`` [mm], and ``sample_time_origin`` (the clock time [s] at which a measurement's
``t`` is 0, or None when its stamps are on another time base): with it the loop refuses a
sample taken before the period it is read in (a ``"stale"`` fault). A device that knows it has
no fresh sample raises :class:`StaleMeasurement` from ``read()``.

Threading contract: the loop serialises every call to the device under one lock, which its
watchdog thread takes too, so a device never sees two calls at once and needs no locking of
its own for the loop (:class:`RigIO` locks anyway, for other users).

Safety contract: the loop commands the safe state on any fault within the period, and a
watchdog thread at the write deadline; neither can act while the loop's whole process is
stopped. The guarantee that survives that belongs in the device: a command is valid only for
the period it arrives in, and a device that receives no new command by the end of that period
goes to the safe state by itself (:class:`RigIO` here, :class:`~mpc_muscle.realtime.server.
RigServer` in its own process; a DAQ driver uses a hardware watchdog timer for this).
"""

from __future__ import annotations

import math
import threading
from typing import Any, Protocol, runtime_checkable

from .._validate import positive_float, positive_int
from ..rig.measurement import Measurement
from ..valve_mode import ValveMode
from .clocks import MonotonicClock

__all__ = ["DEFAULT_Y_RANGE", "CommandHold", "IODevice", "RigIO", "StaleMeasurement"]

#: default plausible displacement range [mm] (the Table 6.2 muscle moves in about -15 .. 189 mm)
DEFAULT_Y_RANGE = (-50.0, 250.0)


class StaleMeasurement(OSError):
    """The device has no sample younger than one period (a late reply, a stalled device).

    The loop records it as a ``"stale"`` fault, never as a measurement.
    """


@runtime_checkable
class IODevice(Protocol):
    """What the loop drives: a DAQ / valve driver, or :class:`RigIO`.

    ``read()`` returns the newest :class:`Measurement` (``None`` when no sample is available);
    ``write(command)`` applies a valve command (voltage [V] or :class:`ValveMode`) -- for the
    current period only, on a device with its own deadline; ``safe_state()`` closes both valves
    (0 V / Keep) and must never fail. Calls are never concurrent (module docs).
    """

    def read(self) -> Measurement | None:
        """Return the newest :class:`Measurement` (displacement [mm]); ``None`` if there is none."""
        ...

    def write(self, command: Any) -> None:
        """Apply ``command`` (voltage [V] or ``ValveMode``) for the current period."""
        ...

    def safe_state(self) -> None:
        """Close both valves (0 V / ``ValveMode.KEEP``); must never fail."""
        ...


class CommandHold:
    """The device-side deadline: the command each plant period runs with.

    A command held for period ``k`` is valid for ``deadline_periods`` periods, counting ``k``
    (None: until the next one); a period after that with no new command runs in the safe
    state (``expired`` counts those periods).

    Parameters
    ----------
    safe : float or ValveMode
        The safe command (0 V / ``ValveMode.KEEP``).
    deadline_periods : int or None
        Periods a command stays valid.
    """

    def __init__(self, safe: Any, deadline_periods: int | None) -> None:
        self.safe = safe
        self.deadline_periods = deadline_periods
        self.expired = 0
        self.reset()

    def reset(self) -> None:
        """Hold the safe state (``expired`` keeps counting)."""
        self.command: Any = self.safe
        self._valid_until: int | None = None   # last period the held command may act on
        self._lapsed = False                   # the command expired, none since

    def hold(self, command: Any, k: int) -> None:
        """Hold ``command`` (voltage [V] or ``ValveMode``), the command for period ``k``."""
        self.command = command
        self._valid_until = (None if self.deadline_periods is None
                             else k + self.deadline_periods - 1)
        self._lapsed = False

    def late(self, k: int, j: int) -> bool:
        """Whether a command for period ``k`` arriving in period ``j`` is past its validity."""
        return self.deadline_periods is not None and k + self.deadline_periods - 1 < j

    def step(self, j: int) -> Any:
        """Return the command plant period ``j`` runs with (the safe one once it expired)."""
        if self._valid_until is not None and j > self._valid_until:
            self.command = self.safe                 # the device's own deadline
            self._valid_until = None
            self._lapsed = True
        self.expired += self._lapsed
        return self.command


class RigIO:
    """A :class:`~mpc_muscle.rig.plant.VirtualRig` as an I/O device that advances with the clock.

    Any plant with ``Ts``, ``reset``, ``step``, ``measure`` will do.

    The plant's sample j covers clock time ``[t0 + j Ts, t0 + (j+1) Ts)``. Whenever the device
    is used (``read``, ``write``, ``safe_state``) it first integrates every period that has
    ended since the last use, each with the command held at that moment (zero-order hold). A
    command written during period j therefore acts on period j; one written after the period
    ended (an overrun) is too late for it, and the plant has run that period on the old
    command. ``read()`` returns the measurement at the start of the current period.

    Device-side deadline: a command is valid for ``deadline_periods`` periods, counting the
    one it was written in (default 1). A period in which no write (or ``safe_state``) arrived
    after the last command expired is run in the safe state by the device itself, whatever
    the loop's process is doing: a stalled interpreter (SIGSTOP, swapping, an extension holding
    the GIL) cannot leave the valves open.

    Parameters
    ----------
    plant : VirtualRig
        The plant; it is reset by :meth:`start`.
    clock : MonotonicClock or SimulatedClock
        The loop's clock (share it with :class:`RealtimeLoop`).
    seed : int, optional
        Passed to ``plant.reset``.
    deadline_periods : int or None
        Periods a written command stays valid (``>= 1``); None: until the next write (no
        device-side deadline).

    Attributes
    ----------
    safe_command : float or ValveMode
        ``ValveMode.KEEP`` for On/Off valves, 0.0 V otherwise (both valves closed).
    y_range : (float, float)
        Plausible displacement range [mm]: the rig's end stops -/+ 10 mm.
    """

    def __init__(self, plant: Any, clock: Any = None, *, seed: int | None = None,
                 deadline_periods: int | None = 1) -> None:
        self.plant = plant
        self.deadline_periods = (None if deadline_periods is None
                                 else positive_int("deadline_periods", deadline_periods))
        self.Ts = positive_float("plant.Ts", getattr(plant, "Ts", None), "s")
        self.clock = clock if clock is not None else MonotonicClock()
        self.seed = seed
        onoff = getattr(plant, "valves_kind", "proportional") == "onoff"
        self.safe_command: Any = ValveMode.KEEP if onoff else 0.0
        params = getattr(plant, "params", None)
        if params is not None and hasattr(params, "l_min"):
            self.y_range = (float(params.l_min) - 10.0, float(params.l_max) + 10.0)
            self.end_stops: tuple[float, float] | None = (float(params.l_min),
                                                          float(params.l_max))
        else:
            self.y_range = DEFAULT_Y_RANGE
            self.end_stops = None
        self._lock = threading.RLock()
        self._hold = CommandHold(self.safe_command, self.deadline_periods)
        self._t0: float | None = None
        self._j = 0
        self._last: Measurement | None = None
        #: number of writes and safe-state commands (diagnostics)
        self.writes = 0
        self.safe_writes = 0
        #: the command each plant period actually ran with (diagnostics), in order
        self.applied: list[Any] = []

    def start(self, t0: float) -> None:
        """Reset the plant to rest (valves closed) with its sample 0 at clock time ``t0``."""
        with self._lock:
            self._t0 = float(t0)
            self._j = 0
            self._hold.reset()
            self.applied = []
            self._last = (self.plant.reset(self.seed) if self.seed is not None
                          else self.plant.reset())

    def _catch_up(self) -> None:
        if self._t0 is None:
            self.start(self.clock.now())
        assert self._t0 is not None
        # 1e-9 of a period guards the boundary against rounding of t0 + k Ts
        j = math.floor((self.clock.now() - self._t0) / self.Ts + 1e-9)
        while self._j < j:
            cmd = self._hold.step(self._j)
            self.applied.append(cmd)
            self._last = self.plant.step(cmd)
            self._j += 1

    def read(self) -> Measurement | None:
        """Return the plant's measurement at the start of the current period."""
        with self._lock:
            self._catch_up()
            return self._last

    def write(self, command: Any) -> None:
        """Hold ``command`` (voltage [V] or ``ValveMode``) from now on."""
        with self._lock:
            self._catch_up()
            self._hold.hold(command, self._j)
            self.writes += 1

    def safe_state(self) -> None:
        """Close both valves (0 V / ``ValveMode.KEEP``) from now on."""
        with self._lock:
            self._catch_up()
            self._hold.reset()
            self.safe_writes += 1

    @property
    def sample_time_origin(self) -> float | None:
        """Clock time [s] of the plant's sample 0 (``t = 0``), None before :meth:`start`."""
        return self._t0

    @property
    def command(self) -> Any:
        """The command currently held."""
        return self._hold.command

    @property
    def expired_periods(self) -> int:
        """Periods the device ran in the safe state because the command had expired."""
        return self._hold.expired

    @property
    def period(self) -> int:
        """Index j of the plant sample the device has reached."""
        return self._j

"""Real-time use (SPEC section 10): clocks, the I/O protocol and devices, the fixed-rate loop.

* :mod:`~.clocks` -- the :class:`Clock` protocol, :class:`MonotonicClock` (wall clock, watchdog
  thread), :class:`SimulatedClock`.
* :mod:`~.devices` -- the :class:`IODevice` protocol (threading and safety contracts),
  :class:`RigIO` (the virtual rig as an in-process device with its own deadline),
  :class:`StaleMeasurement`.
* :mod:`~.server` -- :class:`RigServer` / :class:`RemoteRigIO`: the virtual rig in its own
  process, enforcing the device-side deadline however the loop's interpreter is stalled; a
  sequence-numbered pipe protocol (late replies discarded, late writes dropped); the server
  ends with its parent.
* :mod:`~.signals` -- SIGTERM / SIGINT end a run like Ctrl-C (:class:`LoopInterrupted`).
* :mod:`~.monitors` -- measurement checks (frozen sensor included) and the saturation monitor.
* :mod:`~.config` -- the loop's settings, validated once: :class:`LoopConfig`, its
  :class:`FaultPolicy`, and the :class:`LoopController` protocol.
* :mod:`~.loop` -- :class:`RealtimeLoop`, :func:`run_realtime`.
* :mod:`~.record` -- the run record :class:`RealtimeRun` (deadline statistics), :class:`FaultEvent`,
  the JSON-lines log.
"""

from .clocks import Clock, MonotonicClock, SimulatedClock
from .config import FaultPolicy, LoopConfig, LoopController
from .devices import DEFAULT_Y_RANGE, IODevice, RigIO, StaleMeasurement
from .loop import ON_FAULT, RealtimeLoop, run_realtime
from .record import FAULT_KINDS, FaultEvent, RealtimeRun
from .server import RemoteRigIO, RigServer
from .signals import LoopInterrupted

__all__ = ["DEFAULT_Y_RANGE", "FAULT_KINDS", "ON_FAULT", "Clock", "FaultEvent", "FaultPolicy",
           "IODevice", "LoopConfig", "LoopController", "LoopInterrupted", "MonotonicClock",
           "RealtimeLoop", "RealtimeRun", "RemoteRigIO", "RigIO", "RigServer", "SimulatedClock",
           "StaleMeasurement", "run_realtime"]

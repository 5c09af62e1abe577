"""Fault injection for the campaign: what goes wrong, when, and the wrappers that do it.

Each injected kind (:data:`INJECTED_KINDS`) lasts one period unless :data:`WINDOW` says more,
and is detected by the loop faults of :data:`DETECTED_BY` -- or, for ``spike_in_range``, by the
controller's own innovation test (``info.extra["outlier"]``). Kinds in :data:`MUST_DETECT`
must put the rig in the safe state; the others (an in-range spike, a frozen value while the
valves are idle) may pass undetected when they are harmless, and are counted both ways.
``late_sample`` is a late reply: the sample of :data:`LATE_PERIODS` periods ago with its own
time stamp (the loop must call it ``"stale"``). Besides the schedule, each run's log fills the
disk once (:class:`FullDisk`, kind :data:`LOG_FULL`: a ``log_error`` fault, the run goes on
and returns its whole record).
"""

from __future__ import annotations

import errno
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any, cast

import numpy as np

from ..controllers import MPC, AdaptiveMPC
from ..qp.certified import CertifiedSolver
from ..qp.solution import QPSolution, QPStatus
from ..realtime import RigIO, SimulatedClock
from ..rig import Measurement, VirtualRig
from ..valve_mode import ValveMode

__all__ = ["DETECTED_BY", "INJECTED_KINDS", "LOG_FULL", "MUST_DETECT", "FaultyController",
           "FaultyIO", "FaultyReference", "FullDisk", "RecordingPlant", "exact_disabled",
           "fault_schedule", "log_failure_period", "windows"]

#: injected kinds: measurement side, device and reference, controller side, process
INJECTED_KINDS = ("nan", "inf", "-inf", "missing", "spike", "jump", "stuck", "late_sample",
                  "spike_in_range", "frozen", "read_error", "write_error", "reference_error",
                  "exception", "nan_command", "bound_command", "overrun", "stall", "gil_hold")
#: loop fault kinds that count as detecting each injected kind
DETECTED_BY: dict[str, frozenset[str]] = {
    "nan": frozenset({"nonfinite"}), "inf": frozenset({"nonfinite"}),
    "-inf": frozenset({"nonfinite"}), "missing": frozenset({"missing"}),
    "spike": frozenset({"out_of_range"}), "jump": frozenset({"jump"}),
    "stuck": frozenset({"stale"}), "late_sample": frozenset({"stale"}),
    "spike_in_range": frozenset({"jump"}),
    "frozen": frozenset({"stuck"}), "read_error": frozenset({"read_error"}),
    "write_error": frozenset({"write_error"}), "reference_error": frozenset({"reference_error"}),
    "exception": frozenset({"controller_exception"}),
    "nan_command": frozenset({"bad_command"}), "bound_command": frozenset({"bad_command"}),
    "overrun": frozenset({"overrun"}), "stall": frozenset({"overrun"}),
    "gil_hold": frozenset({"overrun"}),
}
MUST_DETECT = frozenset(INJECTED_KINDS) - {"spike_in_range", "frozen"}
#: periods a kind lasts ("frozen": a frozen value with fresh time stamps for 1 s)
WINDOW: dict[str, Callable[[float], int]] = {
    "stuck": lambda Ts: 3, "frozen": lambda Ts: max(10, math.ceil(1.0 / Ts))}
#: an in-range spike [mm] (below the 500 mm/s jump limit at Ts = 0.1 s); the sign alternates
SPIKE_IN_RANGE = 35.0
#: a process stall [s] (the whole interpreter stops: SIGSTOP, swapping)
STALL = 0.15
#: controller computation of an "overrun" / GIL hold [periods]
OVERRUN_PERIODS = 1.5
#: age of a "late_sample" [periods]
LATE_PERIODS = 3
#: the log's disk fills up (once per run, at :func:`log_failure_period`)
LOG_FULL = "log_full"


def exact_disabled(cls: type) -> type:
    """``cls`` with its exact second QP solver failing too: a forced double solver failure.

    Instances count ``injected_failures``: steps on which OSQP did not deliver and the (now
    failing) exact solve was tried, i.e. the solver failures the loop must then catch.
    """

    class FailingExact(CertifiedSolver):
        def exact(self, q: Any, l: Any, u: Any) -> QPSolution:
            self.injected_failures = getattr(self, "injected_failures", 0) + 1
            return QPSolution(QPStatus.FAILED, 0, 0.0, np.full(q.size, np.nan))

    def injected(self: Any) -> int:
        return int(getattr(self.qp_solver, "injected_failures", 0))

    return type(f"{cls.__name__}NoExact", (cls,), {"certified_solver": FailingExact,
                                                    "injected_failures": property(injected)})


MPCNoExact = exact_disabled(MPC)
AdaptiveMPCNoExact = exact_disabled(AdaptiveMPC)


class RecordingPlant:
    """Wraps a plant; records every command it applies and checks it (finite, in bounds)."""

    def __init__(self, plant: VirtualRig, u_min: float = -10.0, u_max: float = 10.0) -> None:
        self.plant = plant
        self.Ts = plant.Ts
        self.valves_kind = plant.valves_kind
        self.params = plant.params
        self.u_min, self.u_max = u_min, u_max
        self.applied: list[Any] = []
        self.out_of_bounds = 0
        self.nonfinite = 0
        self.load_schedule: dict[int, float] = {}

    def reset(self, seed: int | None = None) -> Any:
        """Forget the applied commands and reset the plant; return its first ``Measurement``.

        ``seed`` is passed to ``plant.reset`` (sensor noise).
        """
        self.applied = []
        return self.plant.reset(seed)

    def step(self, command: Any) -> Any:
        """Apply ``command`` (voltage [V] or ``ValveMode``) for one period ``Ts`` [s].

        The load scheduled for this period (``load_schedule``, [kg]) is set first; the
        command is recorded, and a voltage is counted when it is not finite or outside
        ``[u_min, u_max]`` [V]. Returns the plant's next ``Measurement`` (displacement [mm]).
        """
        j = len(self.applied)
        if j in self.load_schedule:
            self.plant.set_load(self.load_schedule[j])
        self.applied.append(command)
        if not isinstance(command, ValveMode):
            try:
                v = float(command)
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                self.nonfinite += 1
            elif not self.u_min <= v <= self.u_max:
                self.out_of_bounds += 1
        return self.plant.step(command)

    @property
    def state(self) -> Any:
        """The wrapped plant's true state (``state.displacement`` [mm])."""
        return self.plant.state

    def is_safe(self, j: int) -> bool:
        """Whether the command applied over period ``j`` was the safe state (0 V / Keep)."""
        c = self.applied[j]
        return c is ValveMode.KEEP or (not isinstance(c, ValveMode) and float(c) == 0.0)

    def driven(self, j: int) -> bool:
        """Whether the valves were open (beyond the 0.3 V dead band) over period ``j``."""
        c = self.applied[j]
        v = c.voltage if isinstance(c, ValveMode) else float(c)
        return abs(v) > 0.3


class FaultyIO:
    """Wraps an I/O device: corrupts, fails or stalls it in the scheduled periods.

    In the periods of ``schedule`` it corrupts ``read()``, fails ``write()`` or stalls the
    process.
    """

    def __init__(self, io: RigIO, schedule: dict[int, str]) -> None:
        self.io = io
        self.schedule = schedule
        self.Ts = io.Ts
        self.clock = io.clock
        self.y_range = io.y_range
        self.end_stops = io.end_stops
        self._t0 = 0.0
        self._last: Any = None
        self._frozen: float | None = None
        self._sign = 1.0
        self._history: deque[Any] = deque(maxlen=LATE_PERIODS + 1)   # the last reads

    @property
    def sample_time_origin(self) -> float | None:
        """The wrapped device's: clock time [s] of ``measurement.t = 0``."""
        return self.io.sample_time_origin

    def period(self) -> int:
        """Return the index of the current period on the clock, ``floor((now - t0) / Ts)``."""
        return math.floor((self.clock.now() - self._t0) / self.Ts + 1e-9)

    def start(self, t0: float) -> None:
        """Start the wrapped device with its period 0 at clock time ``t0`` [s]."""
        self._t0 = t0
        self.io.start(t0)

    def read(self) -> Any:
        """Return the device's ``Measurement`` (displacement [mm]), corrupted as scheduled.

        ``None`` for ``"missing"``; ``OSError`` for ``"read_error"``; a ``"stall"`` stops the
        simulated process for :data:`STALL` [s] before the reading is returned.
        """
        # RigIO.read() starts the device if it has not been, so it returns a Measurement
        m = cast(Measurement, self.io.read())
        kind = self.schedule.get(self.period(), "")
        self._history.append(m)
        if kind == "late_sample":
            return self._history[0]                 # a late reply: then's sample and stamp
        if kind != "stuck":
            self._last = m
        if kind != "frozen":
            self._frozen = None
        if kind in ("nan", "inf", "-inf"):
            return replace(m, displacement=float(kind))
        if kind == "missing":
            return None
        if kind == "spike":
            return replace(m, displacement=m.displacement + 1e4)
        if kind == "jump":
            return replace(m, displacement=m.displacement - 60.0)
        if kind == "stuck":
            return self._last                       # the same sample, the same time stamp
        if kind == "spike_in_range":
            self._sign = -self._sign
            return replace(m, displacement=m.displacement + self._sign * SPIKE_IN_RANGE)
        if kind == "frozen":                        # fresh time stamps, a frozen value
            if self._frozen is None:
                self._frozen = m.displacement
            return replace(m, displacement=self._frozen)
        if kind == "read_error":
            raise OSError("injected DAQ read error")
        if kind == "stall" and isinstance(self.clock, SimulatedClock):
            self.clock.stall(STALL)                 # the whole process stops
        return m

    def write(self, command: Any) -> None:
        """Write ``command`` (voltage [V] or ``ValveMode``); ``OSError`` when scheduled."""
        if self.schedule.get(self.period(), "") == "write_error":
            raise OSError("injected DAQ write error")
        self.io.write(command)

    def safe_state(self) -> None:
        """Command the safe state (0 V / ``ValveMode.KEEP``) on the wrapped device."""
        self.io.safe_state()


class FullDisk:
    """A log file whose disk is full from period ``fail_at`` on (``OSError`` ENOSPC).

    Lines before that are counted (``lines``) and dropped; the period is the device's
    (``io.period()``).
    """

    def __init__(self, io: FaultyIO, fail_at: int | None) -> None:
        self.io, self.fail_at = io, fail_at
        self.lines = 0

    def write(self, text: str) -> int:
        """Take one log line; ``OSError`` (no space left) from period ``fail_at`` on."""
        if self.fail_at is not None and self.io.period() >= self.fail_at:
            raise OSError(errno.ENOSPC, "No space left on device (injected)")
        self.lines += 1
        return len(text)

    def flush(self) -> None:
        """Nothing to flush (the lines are not kept)."""


class FaultyReference:
    """Wraps a reference r(t); raises in the scheduled periods."""

    def __init__(self, reference: Any, io: FaultyIO, schedule: dict[int, str]) -> None:
        self.reference, self.io, self.schedule = reference, io, schedule

    def __call__(self, t: Any) -> Any:
        """Return r(t) [mm] for times ``t`` [s] (any shape); ``KeyError`` when scheduled."""
        if self.schedule.get(self.io.period(), "") == "reference_error":
            raise KeyError("injected reference failure: no such table entry")
        return self.reference(t)


class FaultyController:
    """Wraps a controller; misbehaves in the scheduled periods and records its outliers.

    In the periods of ``schedule`` it raises, returns a bad command, is slow or holds the GIL;
    ``outliers`` records the periods its own outlier test fired.
    """

    def __init__(self, inner: Any, schedule: dict[int, str], io: FaultyIO,
                 clock: Any) -> None:
        self.inner = inner
        self.schedule = schedule
        self.io = io
        self.clock = clock
        self._raised = -1
        self.outliers: set[int] = set()
        for name in ("Ts", "u_min", "u_max", "Hp", "horizon", "model", "nominal"):
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))

    @property
    def info(self) -> Any:
        """The wrapped controller's ``info`` (``status``, ``fallback``, ``extra``)."""
        return self.inner.info

    def reset(self) -> None:
        """Reset the wrapped controller."""
        self.inner.reset()

    def step(self, y: float, r: Any) -> Any:
        """Return the command [V] (or ``ValveMode``) for ``y`` [mm] and preview ``r`` [mm].

        ``r`` has shape ``(H,)``. In a scheduled period: ``"exception"`` raises
        ``RuntimeError`` (once per period, so a retry can succeed), ``"nan_command"`` returns
        NaN, ``"bound_command"`` 1000 V, ``"overrun"`` / ``"gil_hold"`` take
        :data:`OVERRUN_PERIODS` periods (the latter with every other thread stopped).
        """
        j = self.io.period()
        kind = self.schedule.get(j, "")
        if kind == "exception" and self._raised != j:  # one-shot: a retry can succeed
            self._raised = j
            raise RuntimeError("injected controller exception")
        u = self.inner.step(y, r)
        if getattr(self.inner.info, "extra", {}).get("outlier"):
            self.outliers.add(j)
        if kind == "nan_command":
            return math.nan
        if kind == "bound_command":
            return 1e3
        if kind in ("overrun", "gil_hold"):
            dt = OVERRUN_PERIODS * self.inner.Ts
            if not isinstance(self.clock, SimulatedClock):
                time.sleep(dt)
            elif kind == "overrun":
                self.clock.advance(dt)     # slow, the watchdog thread still runs
            else:
                self.clock.stall(dt)       # holds the GIL: no other thread runs
        return u


def fault_schedule(steps: int, Ts: float, kinds: tuple[str, ...] = INJECTED_KINDS,
                   spacing: int | None = None) -> dict[int, str]:
    """Periods -> injected kind, cycling through ``kinds`` from 10 % of the run.

    After each window come ``spacing`` clean periods (default 25, at least 0.25 s: enough to
    detect, go safe and recover).
    """
    sp = spacing or max(25, round(0.25 / Ts))
    out: dict[int, str] = {}
    j, i = max(10, steps // 10), 0
    while True:
        kind = kinds[i % len(kinds)]
        n = WINDOW[kind](Ts) if kind in WINDOW else 1
        if j + n >= steps - 5:
            break
        for d in range(n):
            out[j + d] = kind
        j += n + sp
        i += 1
    return out


def log_failure_period(steps: int, schedule: dict[int, str], margin: int = 8) -> int | None:
    """Return the period, near 80 % of the run, at which the log's disk fills up.

    The first from there with no scheduled fault within ``margin`` periods (its log_error
    fault stays apart from the others); None when there is none.
    """
    for j in range(int(0.8 * steps), steps - margin):
        if not any(d in schedule for d in range(j - margin, j + margin + 1)):
            return j
    return None


def windows(schedule: dict[int, str]) -> list[tuple[int, int, str]]:
    """``(first, last, kind)`` of each contiguous fault window."""
    out: list[tuple[int, int, str]] = []
    for j in sorted(schedule):
        if out and out[-1][1] == j - 1 and out[-1][2] == schedule[j]:
            out[-1] = (out[-1][0], j, out[-1][2])
        else:
            out.append((j, j, schedule[j]))
    return out

"""Fixed-rate real-time loop, the I/O protocol and the fault policy (SPEC section 10).

The loop runs on absolute deadlines ``t_k = t0 + k Ts`` of a monotonic clock (never
``t_{k-1} + Ts``, so the schedule cannot drift over long runs). Each period it

1. sleeps until ``t_k`` and records the lateness of the wake-up (jitter),
2. ``io.read()`` -> :class:`~mpc_muscle.rig.measurement.Measurement` (or ``None``),
3. validates the measurement, calls ``controller.step(y, r)``, validates the command,
4. ``io.write(command)`` -- or ``io.safe_state()`` on any fault,
5. appends one JSON line to the log and flushes it (a crash loses at most that line).

I/O protocol (duck-typed, see :class:`IODevice`): ``read() -> Measurement | None``,
``write(command)``, ``safe_state()`` (both valves closed: 0 V / ``ValveMode.KEEP``); optional
``start(t0)`` (called once with the loop's time origin) and ``close()``. :class:`RigIO` makes a
:class:`~mpc_muscle.rig.plant.VirtualRig` such a device that advances with the clock, so a slow
controller really misses deadlines.

Faults and reasons (``FAULT_KINDS``), detected in the period they occur in:

* ``"read_error"`` (``read()`` raised), ``"missing"`` (``None``), ``"nonfinite"`` (NaN / inf
  displacement), ``"out_of_range"`` (outside ``y_range``), ``"jump"`` (faster than
  ``max_rate``: a spike), ``"stale"`` (the same sample time as the previous read: a frozen
  DAQ), ``"stuck"`` (optional: ``stuck_samples`` bit-identical readings while the valves are
  driven);
* ``"controller_exception"``, ``"solver_fallback"`` (``controller.info.fallback``: the solver
  failed and the controller fell back), ``"bad_command"`` (non-finite, out of bounds, or not a
  command at all);
* ``"overrun"``: the command was not ready by the write deadline ``t_k + budget Ts``; the
  stale command is discarded. On a real clock a watchdog thread commands the safe state at that
  deadline even while the controller is still computing (a Python-level hang is preempted; an
  extension holding the GIL delays it).

Fault policy (``on_fault``). Every policy commands the safe state in the period of the fault:

* ``"hold-last"`` (default): the safe state is written every period while the fault lasts
  and during the recovery window; the controller is not called then (it keeps its state from
  its last good step).
* ``"retry"``: after commanding the safe state, retry once within the same period (while the
  write deadline has not passed): re-read the measurement (measurement faults) or ``reset()``
  the controller and call it again (controller exception / solver fallback / bad command). If
  the retry succeeds its command is written in this period; otherwise as ``"hold-last"``.
* ``"stop"``: the safe state is written and the loop ends (``RealtimeRun.stopped`` and
  ``stop_reason`` are set). The device is left in the safe state.

Recovery (``"hold-last"`` / ``"retry"``): the fault has cleared after ``recover_after``
consecutive good measurements; in the period of the last of them the controller is reset
(``reset_on_recover=True``, default: its memory of past commands no longer matches the safe
state actually applied, and the reset makes it start "at rest at the current measurement, past
inputs 0", which is what the safe state left) and its command is written again.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ._validate import finite_float, positive_float, positive_int
from .rig.measurement import Measurement
from .valve_mode import ValveMode

__all__ = [
    "FAULT_KINDS",
    "ON_FAULT",
    "FaultEvent",
    "IODevice",
    "MonotonicClock",
    "RealtimeLoop",
    "RealtimeRun",
    "RigIO",
    "SimulatedClock",
    "run_realtime",
]

ON_FAULT = ("hold-last", "retry", "stop")
FAULT_KINDS = ("read_error", "missing", "nonfinite", "out_of_range", "jump", "stale", "stuck",
               "controller_exception", "solver_fallback", "bad_command", "overrun")
_MEASUREMENT_FAULTS = frozenset(FAULT_KINDS[:7])
#: default plausible displacement range [mm] (the Table 6.2 muscle moves in about -15 .. 189 mm)
DEFAULT_Y_RANGE = (-50.0, 250.0)


@runtime_checkable
class IODevice(Protocol):
    """What the loop drives: a DAQ / valve driver, or :class:`RigIO`.

    ``read()`` returns the newest :class:`Measurement` (``None`` when no sample is available);
    ``write(command)`` applies a valve command (voltage [V] or :class:`ValveMode`) until the
    next write; ``safe_state()`` closes both valves (0 V / Keep) and must never fail.
    """

    def read(self) -> Measurement | None: ...

    def write(self, command: Any) -> None: ...

    def safe_state(self) -> None: ...


# ----------------------------------------------------------------------------------------------
# clocks


class MonotonicClock:
    """Wall clock on ``time.perf_counter`` (monotonic, highest resolution) with a watchdog.

    ``sleep_until`` sleeps with ``time.sleep`` up to ``spin`` seconds before the deadline and
    spins (yielding) for the rest, which keeps the wake-up jitter well below a millisecond
    without a busy core. ``arm(t, fn)`` calls ``fn()`` from a watchdog thread at time ``t``
    unless ``disarm()`` comes first.
    """

    def __init__(self, spin: float = 0.0005) -> None:
        self.spin = finite_float("spin", spin, "s", lo=0.0)
        self._cv = threading.Condition()
        self._alarm: tuple[float, Callable[[], None]] | None = None
        self._thread: threading.Thread | None = None
        self._closed = False

    def now(self) -> float:
        """Seconds on the monotonic clock."""
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        """Return at (or just after) clock time ``t`` [s]."""
        while True:
            dt = t - time.perf_counter()
            if dt <= 0.0:
                return
            if dt > self.spin:
                time.sleep(dt - self.spin)
            else:
                time.sleep(0)

    def arm(self, t: float, fn: Callable[[], None]) -> None:
        """Call ``fn()`` from the watchdog thread at clock time ``t`` unless disarmed."""
        with self._cv:
            if self._thread is None or not self._thread.is_alive():
                self._closed = False
                self._thread = threading.Thread(target=self._watch, name="mpc-muscle-watchdog",
                                                daemon=True)
                self._thread.start()
            self._alarm = (t, fn)
            self._cv.notify()

    def disarm(self) -> None:
        with self._cv:
            self._alarm = None

    def close(self) -> None:
        """Stop the watchdog thread."""
        with self._cv:
            self._closed = True
            self._alarm = None
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None

    def _watch(self) -> None:
        with self._cv:
            while not self._closed:
                if self._alarm is None:
                    self._cv.wait()
                    continue
                t, fn = self._alarm
                dt = t - time.perf_counter()
                if dt > 0.0:
                    self._cv.wait(dt)
                    continue
                self._alarm = None
                fn()  # the loop's callback takes its own lock; it never calls back into us


class SimulatedClock:
    """A fake clock for fast, deterministic runs: time moves only by ``sleep_until``/``advance``.

    ``advance(dt)`` stands for computation time (e.g. a slow controller); an armed watchdog
    alarm fires when the time passes it, exactly as on a real clock.
    """

    def __init__(self, t0: float = 0.0) -> None:
        self._t = finite_float("t0", t0, "s")
        self._alarm: tuple[float, Callable[[], None]] | None = None

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass (``>= 0``)."""
        dt = finite_float("dt", dt, "s", lo=0.0)
        target = self._t + dt
        if self._alarm is not None and self._alarm[0] <= target:
            t, fn = self._alarm
            self._alarm = None
            self._t = max(self._t, t)
            fn()
        self._t = target

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self.advance(t - self._t)

    def arm(self, t: float, fn: Callable[[], None]) -> None:
        self._alarm = (t, fn)

    def disarm(self) -> None:
        self._alarm = None

    def close(self) -> None:
        self._alarm = None


# ----------------------------------------------------------------------------------------------
# the virtual rig as an I/O device


class RigIO:
    """A :class:`~mpc_muscle.rig.plant.VirtualRig` (or any plant with ``Ts``, ``reset``,
    ``step``, ``measure``) as an I/O device that advances with the clock.

    The plant's sample j covers clock time ``[t0 + j Ts, t0 + (j+1) Ts)``. Whenever the device
    is used (``read``, ``write``, ``safe_state``) it first integrates every period that has
    ended since the last use, each with the command held at that moment (zero-order hold). A
    command written during period j therefore acts on period j; one written after the period
    ended (an overrun) is too late for it, and the plant has run that period on the old
    command. ``read()`` returns the measurement at the start of the current period.

    Parameters
    ----------
    plant : VirtualRig
        The plant; it is reset by :meth:`start`.
    clock : MonotonicClock or SimulatedClock
        The loop's clock (share it with :class:`RealtimeLoop`).
    seed : int, optional
        Passed to ``plant.reset``.

    Attributes
    ----------
    safe_command : float or ValveMode
        ``ValveMode.KEEP`` for On/Off valves, 0.0 V otherwise (both valves closed).
    y_range : (float, float)
        Plausible displacement range [mm]: the rig's end stops -/+ 10 mm.
    """

    def __init__(self, plant: Any, clock: Any = None, *, seed: int | None = None) -> None:
        self.plant = plant
        self.Ts = positive_float("plant.Ts", getattr(plant, "Ts", None), "s")
        self.clock = clock if clock is not None else MonotonicClock()
        self.seed = seed
        onoff = getattr(plant, "valves_kind", "proportional") == "onoff"
        self.safe_command: Any = ValveMode.KEEP if onoff else 0.0
        params = getattr(plant, "params", None)
        if params is not None and hasattr(params, "l_min"):
            self.y_range = (float(params.l_min) - 10.0, float(params.l_max) + 10.0)
        else:
            self.y_range = DEFAULT_Y_RANGE
        self._lock = threading.RLock()
        self._command: Any = self.safe_command
        self._t0: float | None = None
        self._j = 0
        self._last: Measurement | None = None
        #: number of writes and safe-state commands (diagnostics)
        self.writes = 0
        self.safe_writes = 0

    def start(self, t0: float) -> None:
        """Reset the plant to rest (valves closed) with its sample 0 at clock time ``t0``."""
        with self._lock:
            self._t0 = float(t0)
            self._j = 0
            self._command = self.safe_command
            self._last = (self.plant.reset(self.seed) if self.seed is not None
                          else self.plant.reset())

    def _catch_up(self) -> None:
        if self._t0 is None:
            self.start(self.clock.now())
        assert self._t0 is not None
        # 1e-9 of a period guards the boundary against rounding of t0 + k Ts
        j = math.floor((self.clock.now() - self._t0) / self.Ts + 1e-9)
        while self._j < j:
            self._last = self.plant.step(self._command)
            self._j += 1

    def read(self) -> Measurement | None:
        """The plant's measurement at the start of the current period."""
        with self._lock:
            self._catch_up()
            return self._last

    def write(self, command: Any) -> None:
        """Hold ``command`` (voltage [V] or ``ValveMode``) from now on."""
        with self._lock:
            self._catch_up()
            self._command = command
            self.writes += 1

    def safe_state(self) -> None:
        """Close both valves (0 V / ``ValveMode.KEEP``) from now on."""
        with self._lock:
            self._catch_up()
            self._command = self.safe_command
            self.safe_writes += 1

    @property
    def command(self) -> Any:
        """The command currently held."""
        return self._command

    @property
    def period(self) -> int:
        """Index j of the plant sample the device has reached."""
        return self._j


# ----------------------------------------------------------------------------------------------
# run record


@dataclass(frozen=True)
class FaultEvent:
    """One detected fault.

    Attributes
    ----------
    k : int
        Period index (deadline ``t0 + k Ts``).
    kind : str
        One of :data:`FAULT_KINDS`.
    detail : str
        Human-readable detail (the bad value, the exception, the solver status ...).
    safe_after : int
        Periods from the fault's period to the safe state: 0 when commanded in the same
        period (measurement, controller and command faults), 1 when the watchdog commanded it
        at the end of the period (overrun), i.e. before the next period starts.
    retried : bool
        ``on_fault="retry"`` cleared the fault within the period.
    """

    k: int
    kind: str
    detail: str
    safe_after: int = 0
    retried: bool = False


@dataclass
class RealtimeRun:
    """Record of a real-time run; arrays have one entry per executed period.

    Attributes
    ----------
    k : ndarray of int
        Period index of each executed step (a gap is a skipped period after an overrun).
    deadline : ndarray
        ``k Ts`` [s] relative to the start ``t0``.
    lateness : ndarray
        Wake-up time minus the deadline [s] (``>= 0``; the scheduling jitter).
    compute : ndarray
        Wake-up to write/safe-state time [s] (read + controller + write).
    measured : ndarray
        Displacement read [mm] (NaN when missing).
    command : ndarray
        Command actually applied [V] (the safe state counts as 0 V; a mode as its voltage).
    mode : list of str
        ``ValveMode`` name of the applied command (from the voltage sign for proportional).
    state : list of str
        ``"run"`` (controller command written), ``"fault"`` (safe state, fault this period),
        ``"recover"`` (safe state, waiting for good samples), ``"retried"`` (a retry worked).
    reason : list of str
        Fault kind of the period ('' when none).
    faults : list of FaultEvent
    Ts : float
        Period [s].
    stopped : bool
        ``on_fault="stop"`` ended the run; ``stop_reason`` holds the fault kind.
    skipped : int
        Periods skipped because the loop woke up too late for them.
    recoveries : list of (int, int)
        ``(k_first_good, k_resumed)`` for each recovery: the first good measurement after a
        fault and the period in which the controller's command was written again.
    config : dict
        Loop settings.
    """

    k: NDArray[np.int64]
    deadline: NDArray[np.float64]
    lateness: NDArray[np.float64]
    compute: NDArray[np.float64]
    measured: NDArray[np.float64]
    command: NDArray[np.float64]
    mode: list[str]
    state: list[str]
    reason: list[str]
    faults: list[FaultEvent]
    Ts: float
    stopped: bool = False
    stop_reason: str = ""
    skipped: int = 0
    recoveries: list[tuple[int, int]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def overruns(self) -> int:
        """Number of periods whose command missed the write deadline."""
        return sum(1 for f in self.faults if f.kind == "overrun")

    def deadline_stats(self) -> dict[str, float]:
        """Deadline statistics [s].

        Keys: ``steps``, ``overruns``, ``skipped``, ``worst_overrun`` (largest compute time
        beyond the write budget, 0 if none), ``lateness_max``, ``lateness_p99``,
        ``lateness_mean`` (wake-up after the deadline), ``jitter_max`` / ``jitter_std``
        (``|actual period - Ts|`` between consecutive executed wake-ups, leaving out the two
        periods after an overrun, whose delay is the overrun's, not the scheduler's),
        ``compute_median``,
        ``compute_max``.
        """
        n = int(self.k.size)
        out: dict[str, float] = {"steps": n, "overruns": self.overruns, "skipped": self.skipped}
        budget = float(self.config.get("budget", 1.0)) * self.Ts
        if n == 0:
            out.update(worst_overrun=0.0, lateness_max=0.0, lateness_p99=0.0, lateness_mean=0.0,
                       jitter_max=0.0, jitter_std=0.0, compute_median=0.0, compute_max=0.0)
            return out
        finish = self.lateness + self.compute
        over = finish - budget
        out["worst_overrun"] = float(max(0.0, over.max()))
        out["lateness_max"] = float(self.lateness.max())
        out["lateness_p99"] = float(np.percentile(self.lateness, 99))
        out["lateness_mean"] = float(self.lateness.mean())
        wake = self.deadline + self.lateness
        # scheduling jitter only: consecutive periods, neither one delayed by an overrun
        over_k = np.array([r == "overrun" for r in self.reason])
        ok = (np.diff(self.k) == 1) & ~over_k[:-1] & ~over_k[1:]
        if over_k.size > 2:
            ok[1:] &= ~over_k[:-2]
        per = np.diff(wake)[ok] - self.Ts
        out["jitter_max"] = float(np.abs(per).max()) if per.size else 0.0
        out["jitter_std"] = float(per.std()) if per.size else 0.0
        out["compute_median"] = float(np.median(self.compute))
        out["compute_max"] = float(self.compute.max())
        return out

    def fault_counts(self) -> dict[str, int]:
        """Detected faults by kind."""
        out: dict[str, int] = {}
        for f in self.faults:
            out[f.kind] = out.get(f.kind, 0) + 1
        return out


# ----------------------------------------------------------------------------------------------
# the loop


def _command_value(u: Any, u_min: float, u_max: float) -> tuple[float, str] | str:
    """``(voltage, mode name)`` of a valid command, or the reason it is invalid."""
    if isinstance(u, ValveMode):
        return u.voltage, u.name
    if isinstance(u, bool) or not isinstance(u, (int, float, np.integer, np.floating)):
        return f"not a command: {u!r}"
    v = float(u)
    if not math.isfinite(v):
        return f"non-finite command {v!r}"
    if not u_min <= v <= u_max:
        return f"command {v:g} V outside [{u_min:g}, {u_max:g}] V"
    return v, ("SUPPLY" if v > 0.3 else "DISCHARGE" if v < -0.3 else "KEEP")


class RealtimeLoop:
    """Fixed-rate loop: read, control, write, log; with the fault policy of the module docs.

    Parameters
    ----------
    io : IODevice
        ``read()``, ``write(command)``, ``safe_state()`` (optional ``start(t0)``, ``y_range``).
    controller : Controller
        ``step(y, r) -> u``, ``reset()``, ``info``; ``Ts`` must equal ``Ts`` if it has one.
    reference : Reference, float or callable
        r(t) [mm]; the controller gets the preview ``r(t_{k+1}) .. r(t_{k+H})``.
    Ts : float, optional
        Period [s] (default: ``io.Ts`` or ``controller.Ts``).
    clock : MonotonicClock or SimulatedClock, optional
        Default ``io.clock`` if present, else a new :class:`MonotonicClock`.
    on_fault : {"hold-last", "retry", "stop"}
        Fault policy (module docs).
    recover_after : int
        Consecutive good measurements that clear a fault (``>= 1``).
    reset_on_recover : bool
        Reset the controller when it resumes after a fault.
    budget : float
        Write deadline as a fraction of the period, in (0, 1]: the command must be written
        by ``t_k + budget Ts``, else the period is an overrun.
    y_range : (float, float), optional
        Plausible displacement [mm] (default ``io.y_range`` or (-50, 250)).
    max_rate : float or None
        Largest plausible speed [mm/s] (default 500; the rig peaks near 160 mm/s); a faster
        change from the last good sample is a ``"jump"`` fault. None disables it.
    stuck_samples : int or None
        Bit-identical readings in a row, while a command of at least ``stuck_command`` V is
        applied, that count as a ``"stuck"`` sensor. None (default) disables it (a muscle on
        its end stop legitimately reads the same value).
    stuck_command : float
        See ``stuck_samples`` [V].
    preview : int, optional
        Preview length H (default the controller's ``Hp`` / ``horizon``, else 1).
    log : str, path or text file, optional
        JSON-lines log: a ``"start"`` record, one ``"step"`` record per period and a
        ``"summary"`` record; every line is flushed as it is written.
    fsync : bool
        Also ``os.fsync`` every line (survives a power loss; costs tens of microseconds).
    watchdog : bool
        Arm the clock's watchdog for each period (safe state at the write deadline even if the
        controller hangs).
    """

    def __init__(self, io: Any, controller: Any, reference: Any, *, Ts: float | None = None,
                 clock: Any = None, on_fault: str = "hold-last", recover_after: int = 3,
                 reset_on_recover: bool = True, budget: float = 1.0,
                 y_range: tuple[float, float] | None = None, max_rate: float | None = 500.0,
                 stuck_samples: int | None = None, stuck_command: float = 1.0,
                 preview: int | None = None, log: Any = None, fsync: bool = False,
                 watchdog: bool = True) -> None:
        from .references import as_reference

        for name in ("read", "write", "safe_state"):
            if not callable(getattr(io, name, None)):
                raise ValueError(f"io must implement read(), write(command) and safe_state(); "
                                 f"missing {name}()")
        if not (callable(getattr(controller, "step", None))
                and callable(getattr(controller, "reset", None))):
            raise ValueError("controller must have step(y, r) and reset()")
        self.io = io
        self.controller = controller
        if Ts is None:
            Ts = getattr(io, "Ts", None)
            if Ts is None:
                Ts = getattr(controller, "Ts", None)
        self.Ts = positive_float("Ts", Ts, "s")
        cts = getattr(controller, "Ts", None)
        if cts is not None and not math.isclose(float(cts), self.Ts, rel_tol=1e-9):
            raise ValueError(f"Ts: the loop runs at {self.Ts:g} s but controller.Ts = "
                             f"{float(cts):g} s")
        self.reference = as_reference(reference)
        self.clock = clock if clock is not None else getattr(io, "clock", None)
        if self.clock is None:
            self.clock = MonotonicClock()
        if on_fault not in ON_FAULT:
            raise ValueError(f"on_fault must be one of {ON_FAULT}, got {on_fault!r}")
        self.on_fault = on_fault
        self.recover_after = positive_int("recover_after", recover_after)
        self.reset_on_recover = bool(reset_on_recover)
        self.budget = finite_float("budget", budget, "-", lo=0.0, hi=1.0, lo_open=True)
        yr = y_range if y_range is not None else getattr(io, "y_range", DEFAULT_Y_RANGE)
        try:
            lo, hi = (float(v) for v in yr)
        except (TypeError, ValueError):
            raise ValueError(f"y_range must be (low, high) [mm], got {yr!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"y_range must be finite with low < high [mm], got {yr!r}")
        self.y_range = (lo, hi)
        self.max_rate = None if max_rate is None else positive_float("max_rate", max_rate,
                                                                     "mm/s")
        self.stuck_samples = (None if stuck_samples is None
                              else positive_int("stuck_samples", stuck_samples, minimum=2))
        self.stuck_command = finite_float("stuck_command", stuck_command, "V", lo=0.0)
        self.preview = int(preview or getattr(controller, "Hp", None)
                           or getattr(controller, "horizon", None) or 1)
        positive_int("preview", self.preview)
        self.u_min = float(getattr(controller, "u_min", -10.0))
        self.u_max = float(getattr(controller, "u_max", 10.0))
        self.log = log
        self.fsync = bool(fsync)
        self.watchdog = bool(watchdog)
        self._lock = threading.Lock()

    # -- helpers -------------------------------------------------------------------------------
    def _check_measurement(self, m: Any, k: int) -> tuple[float, str, str]:
        """``(y, fault kind, detail)``; kind '' for a good sample."""
        if m is None:
            return math.nan, "missing", "read() returned None"
        y_raw = getattr(m, "displacement", m)
        try:
            y = float(y_raw)
        except (TypeError, ValueError):
            return math.nan, "nonfinite", f"displacement {y_raw!r} is not a number"
        if not math.isfinite(y):
            return y, "nonfinite", f"displacement {y!r} mm"
        lo, hi = self.y_range
        if not lo <= y <= hi:
            return y, "out_of_range", f"displacement {y:g} mm outside [{lo:g}, {hi:g}] mm"
        t = getattr(m, "t", None)
        if t is not None and self._last_t is not None and t == self._last_t:
            return y, "stale", f"sample time {t!r} s repeated"
        if self.max_rate is not None and self._last_good_y is not None:
            gap = max(1, k - self._last_good_k)
            lim = self.max_rate * self.Ts * gap
            if abs(y - self._last_good_y) > lim:
                return y, "jump", (f"displacement changed {y - self._last_good_y:+g} mm in "
                                   f"{gap} period(s), limit {lim:g} mm")
        if self.stuck_samples is not None:
            driven = abs(self._applied_v) >= self.stuck_command
            self._same = self._same + 1 if (driven and y == self._last_y) else 0
            if self._same >= self.stuck_samples - 1:
                return y, "stuck", f"displacement {y:g} mm frozen for {self._same + 1} samples"
        return y, "", ""

    def _control(self, y: float, prev: NDArray[np.float64]) -> tuple[Any, str, str]:
        """Call the controller: ``(command, fault kind, detail)``."""
        try:
            u = self.controller.step(y, prev)
        except Exception as exc:  # any controller failure must end in the safe state
            return None, "controller_exception", f"{type(exc).__name__}: {exc}"
        info = getattr(self.controller, "info", None)
        if info is not None and getattr(info, "fallback", False):
            return u, "solver_fallback", f"controller status {getattr(info, 'status', '?')}"
        cv = _command_value(u, self.u_min, self.u_max)
        if isinstance(cv, str):
            return u, "bad_command", cv
        return u, "", ""

    def _watchdog_fire(self, k: int) -> None:
        with self._lock:
            if self._pending == k:
                self._pending = None
                self._wd_fired = k
                self.io.safe_state()

    def _emit(self, fh: IO[str] | None, rec: dict[str, Any]) -> None:
        if fh is None:
            return
        fh.write(json.dumps(rec, allow_nan=True, default=str) + "\n")
        fh.flush()
        if self.fsync:
            try:
                os.fsync(fh.fileno())
            except (OSError, AttributeError, ValueError):
                pass

    # -- the loop ------------------------------------------------------------------------------
    def run(self, n_steps: int | None = None, duration: float | None = None) -> RealtimeRun:
        """Run ``n_steps`` periods (or ``round(duration / Ts)``) and return the record.

        The run always ends with ``io.safe_state()``, also on ``KeyboardInterrupt`` or an
        error in the loop itself.
        """
        if (n_steps is None) == (duration is None):
            raise ValueError("give exactly one of n_steps and duration")
        if n_steps is None:
            n = int(round(finite_float("duration", duration, "s", lo=0.0, lo_open=True)
                          / self.Ts))
        else:
            n = positive_int("n_steps", n_steps)
        n = max(n, 1)
        own = isinstance(self.log, (str, os.PathLike))
        fh: IO[str] | None = (open(self.log, "w", encoding="utf-8", buffering=1)  # noqa: SIM115
                              if own else self.log)
        try:
            return self._run(n, fh)
        finally:
            try:
                self.io.safe_state()
            finally:
                self.clock.disarm()
                if own and fh is not None:
                    fh.close()

    def _run(self, n: int, fh: IO[str] | None) -> RealtimeRun:
        clock, io, Ts = self.clock, self.io, self.Ts
        H = self.preview
        self.controller.reset()
        self._last_t: Any = None
        self._last_y = math.nan
        self._last_good_y: float | None = None
        self._last_good_k = 0
        self._same = 0
        self._applied_v = 0.0
        self._pending: int | None = None
        self._wd_fired = -1
        ks: list[int] = []
        late: list[float] = []
        comp: list[float] = []
        meas: list[float] = []
        cmds: list[float] = []
        modes: list[str] = []
        states: list[str] = []
        reasons: list[str] = []
        faults: list[FaultEvent] = []
        recoveries: list[tuple[int, int]] = []
        faulted = False          # in fault or recovery: safe state held
        good_run = 0             # consecutive good measurements while faulted
        first_good = -1
        stopped, stop_reason, skipped = False, "", 0
        t0 = clock.now() + min(Ts, 0.002)
        start = getattr(io, "start", None)
        if callable(start):
            start(t0)
        else:
            io.safe_state()
        cfg = {"Ts": Ts, "n_steps": n, "on_fault": self.on_fault,
               "recover_after": self.recover_after, "reset_on_recover": self.reset_on_recover,
               "budget": self.budget, "y_range": list(self.y_range), "max_rate": self.max_rate,
               "stuck_samples": self.stuck_samples, "preview": H,
               "controller": type(self.controller).__name__, "clock": type(clock).__name__}
        self._emit(fh, {"type": "start", **cfg})
        k = 0
        while k < n:
            deadline = t0 + k * Ts
            clock.sleep_until(deadline)
            wake = clock.now()
            behind = math.floor((wake - t0) / Ts + 1e-9)
            if behind > k:  # woke up in a later period: skip the missed ones (no burst)
                skipped += min(behind, n) - k
                k = behind
                if k >= n:
                    break
                deadline = t0 + k * Ts
            write_by = deadline + self.budget * Ts
            if self.watchdog:
                with self._lock:
                    self._pending = k
                clock.arm(write_by, lambda k=k: self._watchdog_fire(k))
            kind = detail = ""
            retried = False
            try:
                m = io.read()
            except Exception as exc:
                m, kind, detail = None, "read_error", f"{type(exc).__name__}: {exc}"
            if kind:
                y = math.nan
            else:
                y, kind, detail = self._check_measurement(m, k)
            t_m = getattr(m, "t", None)
            if kind and self.on_fault == "retry" and clock.now() < write_by:
                io.safe_state()
                try:
                    m2 = io.read()
                    y2, kind2, detail2 = self._check_measurement(m2, k)
                except Exception as exc:
                    m2, y2, kind2, detail2 = None, math.nan, "read_error", str(exc)
                if not kind2:
                    faults.append(FaultEvent(k, kind, detail, 0, retried=True))
                    m, y, kind, detail, t_m, retried = m2, y2, "", "", getattr(m2, "t", None), True
            if t_m is not None:
                self._last_t = t_m
            if not kind or kind in ("jump", "stuck"):
                self._last_y = y
            u: Any = None
            state = "run"
            if kind:
                faulted, good_run = True, 0
            elif faulted:
                good_run += 1
                if good_run == 1:
                    first_good = k
                if good_run >= self.recover_after:
                    if self.reset_on_recover:
                        self.controller.reset()
                    faulted = False
                    recoveries.append((first_good, k))
                else:
                    state = "recover"
            if not kind:
                self._last_good_y, self._last_good_k = y, k
            if not faulted:
                r = self.reference((k + 1 + np.arange(H)) * Ts)
                u, kind, detail = self._control(y, r)
                if kind and self.on_fault == "retry" and clock.now() < write_by:
                    io.safe_state()
                    self.controller.reset()
                    u2, kind2, detail2 = self._control(y, r)
                    if not kind2:
                        faults.append(FaultEvent(k, kind, detail, 0, retried=True))
                        u, kind, detail, retried = u2, "", "", True
                if kind:
                    faulted, good_run = True, 0
            if not kind and not faulted and clock.now() > write_by:
                kind, detail = "overrun", (f"command ready {clock.now() - deadline:.6f} s after "
                                           f"the deadline, budget {self.budget * Ts:.6f} s")
                faulted, good_run = True, 0
            # apply: the controller's command, or the safe state
            with self._lock:
                fired = self._wd_fired == k
                self._pending = None
                if fired:
                    pass  # the watchdog already commanded the safe state at the deadline
                elif kind or state == "recover":
                    io.safe_state()
                else:
                    io.write(u)
            clock.disarm()
            done = clock.now()
            if kind:
                state = "fault"
                safe_after = 1 if (fired or kind == "overrun") else 0
                if fired and kind != "overrun":
                    faults.append(FaultEvent(k, "overrun", "watchdog commanded the safe state",
                                             1))
                faults.append(FaultEvent(k, kind, detail, safe_after))
            elif fired:  # the command arrived in time only by the watchdog's clock
                state, kind = "fault", "overrun"
                faults.append(FaultEvent(k, "overrun", "watchdog commanded the safe state", 1))
                faulted, good_run = True, 0
            elif retried:
                state = "retried"
            if state == "run" or state == "retried":
                cv = _command_value(u, self.u_min, self.u_max)
                v, mode = cv if not isinstance(cv, str) else (0.0, "KEEP")
            else:
                v, mode = 0.0, "KEEP"
            self._applied_v = v
            ks.append(k)
            late.append(wake - deadline)
            comp.append(done - wake)
            meas.append(y)
            cmds.append(v)
            modes.append(mode)
            states.append(state)
            reasons.append(kind)
            info = getattr(self.controller, "info", None)
            self._emit(fh, {"type": "step", "k": k, "t": k * Ts, "lateness": wake - deadline,
                            "compute": done - wake, "y": y, "u": v, "mode": mode,
                            "state": state, "reason": kind, "detail": detail,
                            "status": getattr(info, "status", "") if state != "recover" else ""})
            if kind and self.on_fault == "stop":
                stopped, stop_reason = True, kind
                break
            k += 1
        run = RealtimeRun(
            k=np.array(ks, dtype=np.int64), deadline=np.array(ks, dtype=float) * Ts,
            lateness=np.array(late), compute=np.array(comp), measured=np.array(meas),
            command=np.array(cmds), mode=modes, state=states, reason=reasons, faults=faults,
            Ts=Ts, stopped=stopped, stop_reason=stop_reason, skipped=skipped,
            recoveries=recoveries, config=cfg)
        self._emit(fh, {"type": "summary", "stopped": stopped, "stop_reason": stop_reason,
                        "faults": run.fault_counts(), **run.deadline_stats()})
        return run


def run_realtime(plant: Any, controller: Any, reference: Any, n_steps: int, *,
                 clock: Any = None, seed: int | None = None, **kwargs: Any) -> RealtimeRun:
    """Convenience: wrap ``plant`` in :class:`RigIO` and run a :class:`RealtimeLoop`.

    ``clock`` defaults to a :class:`MonotonicClock` (wall-clock time); pass a
    :class:`SimulatedClock` for a fast simulated-time run. Other keywords go to
    :class:`RealtimeLoop`.
    """
    clock = clock if clock is not None else MonotonicClock()
    io = RigIO(plant, clock, seed=seed)
    try:
        return RealtimeLoop(io, controller, reference, clock=clock, **kwargs).run(n_steps)
    finally:
        clock.close()

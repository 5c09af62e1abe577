"""The fixed-rate real-time loop (SPEC section 10); its run record is in :mod:`~.record`.

The loop runs on absolute deadlines ``t_k = t0 + k Ts`` of a monotonic clock (never
``t_{k-1} + Ts``, so the schedule cannot drift). Each period it

1. sleeps until ``t_k``; if it wakes in a later period (the process was stalled), every
   period it slept through is an ``"overrun"`` fault with its true lateness;
2. ``io.read()``, validates the measurement (:class:`~.monitors.MeasurementCheck`);
3. evaluates the reference preview and calls ``controller.step(y, r)``, validates the command;
4. ``io.write(command)`` -- or ``io.safe_state()`` on any fault;
5. appends one JSON line to the log and flushes it.

Every exception raised by the device, the reference or the controller is a fault of its period
(kinds: :data:`~.record.FAULT_KINDS`): the safe state is commanded and the run continues (or
stops, ``on_fault="stop"``). A failing log is a ``log_error`` fault: it ends the run under
``"stop"``, otherwise the rig stays under control (the log is a record, not a safety input); the
summary line is always written (as far as the log still can be). All device calls are serialised
with the watchdog thread, which on a real clock commands the safe state at the write deadline; a
device with its own deadline (:mod:`~.devices`) covers what a stalled interpreter cannot.

Fault policy (``on_fault``), each commanding the safe state in the fault's period:
``"hold-last"`` (default: safe state while the fault lasts and during recovery; the controller
is not called), ``"retry"`` (re-read / reset and call the controller once more within the
period), ``"stop"`` (end the run). Recovery: ``recover_after`` consecutive good measurements,
then the controller is reset (``reset_on_recover``) and its command written again.
"""

from __future__ import annotations

import math
import threading
from typing import Any

from .._validate import finite_float, positive_float, positive_int
from ..controllers.base import preview_length
from .clocks import MonotonicClock
from .devices import DEFAULT_Y_RANGE, StaleMeasurement
from .monitors import (
    MeasurementCheck,
    SaturationMonitor,
    command_value,
    control_step,
    default_stuck_samples,
    motion_arx,
    preview,
    sample_period,
)
from .record import FAULT_KINDS, FaultEvent, LoopState, PeriodRecord, RealtimeRun, RunLog
from .signals import LoopInterrupted, StopSignals

__all__ = ["FAULT_KINDS", "ON_FAULT", "FaultEvent", "LoopInterrupted", "RealtimeLoop",
           "RealtimeRun", "run_realtime"]

ON_FAULT = ("hold-last", "retry", "stop")
#: default saturation monitor: timeout [s] and error growth [mm]
SATURATION_TIMEOUT = 3.0
SATURATION_MARGIN = 10.0
_WATCHDOG_FIRED = "watchdog commanded the safe state"


class RealtimeLoop:
    """Fixed-rate loop: read, control, write, log; with the fault policy of the module docs.

    Parameters
    ----------
    io : IODevice
        ``read()``, ``write(command)``, ``safe_state()``; optional ``start(t0)``, ``y_range``,
        ``end_stops``.
    controller : Controller
        ``step(y, r) -> u``, ``reset()``, ``info``; its ``Ts``, if any, must equal ``Ts``.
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
        Write deadline as a fraction of the period, in (0, 1].
    y_range : (float, float), optional
        Plausible displacement [mm] (default ``io.y_range`` or (-50, 250)).
    max_rate : float or None
        Largest plausible speed [mm/s] (default 500; the rig peaks near 160 mm/s); a faster
        change is a ``"jump"`` fault. None disables it.
    stuck_samples : int, "auto" or None
        Bit-identical readings while the valves are driven that make a ``"stuck"`` sensor
        (``"auto"``, default: 0.5 s worth, at least 8; None disables the test). See
        :class:`~.monitors.MeasurementCheck`.
    stuck_command : float
        Command magnitude that counts as driving the valves [V] (default 1).
    stuck_motion : float
        Motion the controller's model must predict for a stuck verdict [mm] (default 1).
    saturation_timeout : float or None
        Saturated time after which a growing error is a ``"saturated"`` fault [s] (default 3;
        None disables it).
    saturation_margin : float
        Growth of ``|r - y|`` over that time that makes the fault [mm] (default 10).
    preview : int, optional
        Preview length H (default the controller's ``Hp`` / ``horizon``, else 1).
    log : str, path or text file, optional
        JSON-lines log: ``"start"``, one ``"step"`` per period, ``"summary"`` (always).
    fsync : bool
        Also ``os.fsync`` every line.
    watchdog : bool
        Arm the clock's watchdog for each period.
    """

    def __init__(self, io: Any, controller: Any, reference: Any, *, Ts: float | None = None,
                 clock: Any = None, on_fault: str = "hold-last", recover_after: int = 3,
                 reset_on_recover: bool = True, budget: float = 1.0,
                 y_range: tuple[float, float] | None = None, max_rate: float | None = 500.0,
                 stuck_samples: int | str | None = "auto", stuck_command: float = 1.0,
                 stuck_motion: float = 1.0, saturation_timeout: float | None = SATURATION_TIMEOUT,
                 saturation_margin: float = SATURATION_MARGIN, preview: int | None = None,
                 log: Any = None, fsync: bool = False, watchdog: bool = True) -> None:
        from ..references import as_reference

        for name in ("read", "write", "safe_state"):
            if not callable(getattr(io, name, None)):
                raise ValueError(f"io must implement read(), write(command) and safe_state(); "
                                 f"missing {name}()")
        if not (callable(getattr(controller, "step", None))
                and callable(getattr(controller, "reset", None))):
            raise ValueError("controller must have step(y, r) and reset()")
        self.io = io
        self.controller = controller
        for source in (io, controller):    # default Ts: io.Ts, else controller.Ts
            Ts = getattr(source, "Ts", None) if Ts is None else Ts
        self.Ts = positive_float("Ts", Ts, "s")
        cts = getattr(controller, "Ts", None)
        if cts is not None and not math.isclose(float(cts), self.Ts, rel_tol=1e-9):
            raise ValueError(f"Ts: the loop runs at {self.Ts:g} s but controller.Ts = "
                             f"{float(cts):g} s")
        self.reference = as_reference(reference)
        clk = clock if clock is not None else getattr(io, "clock", None)
        self.clock: Any = clk if clk is not None else MonotonicClock()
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
        self.stuck_samples: int | None = None
        if stuck_samples == "auto":
            self.stuck_samples = default_stuck_samples(self.Ts)
        elif stuck_samples is not None:
            self.stuck_samples = positive_int("stuck_samples", stuck_samples, minimum=2)
        self.stuck_command = finite_float("stuck_command", stuck_command, "V", lo=0.0)
        self.stuck_motion = finite_float("stuck_motion", stuck_motion, "mm", lo=0.0)
        self.saturation_timeout = (None if saturation_timeout is None else
                                   positive_float("saturation_timeout", saturation_timeout, "s"))
        self.saturation_margin = finite_float("saturation_margin", saturation_margin, "mm", lo=0.0)
        self.preview = int(preview or preview_length(controller))
        positive_int("preview", self.preview)
        self.u_min = float(getattr(controller, "u_min", -10.0))
        self.u_max = float(getattr(controller, "u_max", 10.0))
        self.log = log
        self.fsync = bool(fsync)
        self.watchdog = bool(watchdog)
        self._lock = threading.Lock()     # serialises every device call (watchdog included)
        self._pending: int | None = None
        self._wd_fired = -1
        self._stops = StopSignals()       # installed by run()

    # -- device calls, serialised with the watchdog ------------------------------------------
    def _io(self, name: str, *args: Any) -> Any:
        with self._lock:
            return getattr(self.io, name)(*args)

    def _safe(self) -> str:
        """Command the safe state; '' or the error (a device whose safe_state raises)."""
        try:
            self._io("safe_state")
        except Exception as exc:  # the device broke its contract: report, keep going
            return f"{type(exc).__name__}: {exc}"
        return ""

    def _watchdog_fire(self, k: int) -> None:
        with self._lock:
            if self._pending == k:
                self._pending = None
                self._wd_fired = k
                try:
                    self.io.safe_state()
                except Exception:  # pragma: no cover - reported by the loop's own call
                    pass

    def _emit(self, st: LoopState, log: RunLog, rec: dict[str, Any]) -> None:
        """Append one log line; a failing log is a fault, never an exception.

        A full disk must not stop the control of the rig.
        """
        err = log.write(rec)
        if err:
            self._log_failed(st, int(rec.get("k", st.k)), err)

    def _log_failed(self, st: LoopState, k: int, err: str) -> None:
        """Record the log's failure in period ``k`` (a fault, and the record's ``log_error``)."""
        st.faults.append(FaultEvent(k, "log_error", f"log: {err}"))
        st.log_error = st.log_error or err
        if self.on_fault == "stop" and not st.stopped:
            st.stopped, st.stop_reason = True, "log_error"

    # -- the loop ------------------------------------------------------------------------------
    def run(self, n_steps: int | None = None, duration: float | None = None) -> RealtimeRun:
        """Run ``n_steps`` periods (or ``round(duration / Ts)``) and return the record.

        The run always ends with ``io.safe_state()`` and a summary line in the log, also on
        ``KeyboardInterrupt`` or an error in the loop itself (which is then re-raised). A
        failing log never raises (``log_error`` faults, :attr:`RealtimeRun.log_error`).
        SIGTERM and SIGINT (where their handlers are Python's defaults, in the main thread)
        end the run at the next period boundary in the same way, then raise
        :class:`~.signals.LoopInterrupted` (a ``KeyboardInterrupt``) holding the record; a
        second signal raises it at once (module :mod:`~.signals`).
        """
        if (n_steps is None) == (duration is None):
            raise ValueError("give exactly one of n_steps and duration")
        if n_steps is None:
            n = round(finite_float("duration", duration, "s", lo=0.0, lo_open=True) / self.Ts)
        else:
            n = positive_int("n_steps", n_steps)
        n = max(n, 1)
        log = RunLog(self.log, self.fsync)
        st = LoopState(n, self.clock.now() + min(self.Ts, 0.002))
        stops = self._stops = StopSignals().install()
        try:
            self._begin(st, log)
            while st.k < st.n and not st.stopped and not stops.received:
                self._period(st, log)
        except KeyboardInterrupt as exc:
            if not st.stopped:
                st.stopped, st.stop_reason = True, getattr(exc, "signal", "") or "interrupted"
            raise
        finally:
            if stops.received and not st.stopped:
                st.stopped, st.stop_reason = True, stops.received
            stops.closing = True
            try:
                self._finish(st, log)
            finally:
                stops.restore()
        run = st.to_run(self.Ts)
        if stops.received:
            raise LoopInterrupted(stops.received, run)
        return run

    def _finish(self, st: LoopState, log: RunLog) -> None:
        """Safe state, summary line, log closed (its failure recorded, never raised)."""
        try:
            self._safe()
            self.clock.disarm()
            if not st.summary_written:
                st.summary_written = True
                self._emit(st, log, st.summary_line(self.Ts))
        finally:
            err = log.close()
            if err:
                self._log_failed(st, max(st.k - 1, 0), err)
            st.log_lines_lost = log.lost

    def _begin(self, st: LoopState, log: RunLog) -> None:
        st.config = {"Ts": self.Ts, "n_steps": st.n, "on_fault": self.on_fault,
                     "recover_after": self.recover_after, "reset_on_recover": self.reset_on_recover,
                     "budget": self.budget, "y_range": list(self.y_range),
                     "max_rate": self.max_rate, "stuck_samples": self.stuck_samples,
                     "saturation_timeout": self.saturation_timeout, "preview": self.preview,
                     "controller": type(self.controller).__name__,
                     "clock": type(self.clock).__name__}
        self._emit(st, log, {"type": "start", **st.config})
        self.controller.reset()
        self._check = MeasurementCheck(
            self.Ts, self.y_range, self.max_rate, self.stuck_samples, self.stuck_command,
            self.stuck_motion, getattr(self.io, "end_stops", None), motion_arx(self.controller))
        self._sat = (None if self.saturation_timeout is None else
                     SaturationMonitor(self.Ts, self.saturation_timeout, self.saturation_margin,
                                       self.u_min, self.u_max))
        self._pending, self._wd_fired = None, -1
        st.t0 = self.clock.now() + min(self.Ts, 0.002)
        start = getattr(self.io, "start", None)
        if callable(start):
            with self._lock:
                start(st.t0)
        else:
            self._safe()

    def _period(self, st: LoopState, log: RunLog) -> None:
        """One period: wake (accounting for periods slept through), sense, control, act, log."""
        clock, Ts = self.clock, self.Ts
        clock.sleep_until(st.t0 + st.k * Ts)
        if self._stops.received:
            return                        # a stop signal: the run ends at this boundary
        wake = clock.now()
        behind = math.floor((wake - st.t0) / Ts + 1e-9)
        if behind > st.k:
            self._slept_through(st, behind, wake, log)
            if st.k >= st.n or st.stopped:
                return
        p = PeriodRecord(st.k, st.t0 + st.k * Ts, wake, st.t0 + (st.k + self.budget) * Ts)
        if self.watchdog:
            with self._lock:
                self._pending = p.k
            clock.arm(p.write_by, lambda k=p.k: self._watchdog_fire(k))
        self._sense(st, p)
        self._decide(st, p)
        self._act(st, p)
        self._log_period(st, p, log)
        if p.kind and self.on_fault == "stop":
            st.stopped, st.stop_reason = True, p.kind
        st.k += 1

    def _slept_through(self, st: LoopState, behind: int, wake: float, log: RunLog) -> None:
        """Record periods ``st.k .. behind - 1``, which passed without the loop, as overruns.

        A stalled process woke at ``wake`` [s]: each period it slept through is an overrun
        fault; the device's own deadline put it in the safe state.
        """
        last = min(behind, st.n)
        for j in range(st.k, last):
            line = st.skip(j, self.Ts, wake - (st.t0 + j * self.Ts))
            self._check.applied(0.0)
            self._emit(st, log, line)
        st.skipped += last - st.k
        st.faulted, st.good_run = True, 0
        if self.on_fault == "stop" and last > st.k:
            st.stopped, st.stop_reason = True, "overrun"
        if self._sat is not None:
            self._sat.reset()
        st.k = last

    def _sense(self, st: LoopState, p: PeriodRecord) -> None:
        """Read and check the measurement (with one re-read under ``"retry"``)."""
        m, y, kind, detail = self._sample(st, p.k)
        if kind and self.on_fault == "retry" and self.clock.now() < p.write_by:
            self._safe()
            m2, y2, kind2, detail2 = self._sample(st, p.k)
            if not kind2:
                st.faults.append(FaultEvent(p.k, kind, detail, 0, retried=True))
                m, y, kind, detail, p.retried = m2, y2, "", "", True
        self._check.accept(y, p.k, getattr(m, "t", None), kind)
        p.y = y
        if kind and not p.kind:
            p.kind, p.detail = kind, detail

    def _sample(self, st: LoopState, k: int) -> tuple[Any, float, str, str]:
        """Read and check period ``k``'s sample: ``(m, y [mm], fault kind, detail)``."""
        try:
            m = self._io("read")
        except StaleMeasurement as exc:
            return None, math.nan, "stale", f"{type(exc).__name__}: {exc}"
        except Exception as exc:
            return None, math.nan, "read_error", f"{type(exc).__name__}: {exc}"
        origin = getattr(self.io, "sample_time_origin", None)
        return (m, *self._check.check(m, k, sample_period(origin, m, st.t0, self.Ts)))

    def _decide(self, st: LoopState, p: PeriodRecord) -> None:
        """Fault bookkeeping and recovery; the controller's command when not faulted."""
        self._recover(st, p)
        if st.faulted or p.kind:
            return
        kind, detail = self._command(st, p)
        if kind:
            p.kind, p.detail = kind, detail
            st.faulted, st.good_run = True, 0
        elif self.clock.now() > p.write_by:
            p.kind = "overrun"
            p.detail = (f"command ready {self.clock.now() - p.deadline:.6f} s after the "
                        f"deadline, budget {self.budget * self.Ts:.6f} s")
            st.faulted, st.good_run = True, 0

    def _recover(self, st: LoopState, p: PeriodRecord) -> None:
        """Count good measurements while faulted; after ``recover_after``, resume control."""
        if p.kind:
            st.faulted, st.good_run = True, 0
        elif st.faulted:
            st.good_run += 1
            if st.good_run == 1:
                st.first_good = p.k
            if st.good_run >= self.recover_after:
                if self.reset_on_recover:
                    try:
                        self.controller.reset()
                    except Exception as exc:
                        p.kind = "controller_exception"
                        p.detail = f"reset(): {type(exc).__name__}: {exc}"
                if not p.kind:
                    st.faulted = False
                    st.recoveries.append((st.first_good, p.k))
            else:
                p.state = "recover"

    def _command(self, st: LoopState, p: PeriodRecord) -> tuple[str, str]:
        """Preview, controller (once more on "retry"), saturation: set p.u; (kind, detail)."""
        r, kind, detail = preview(self.reference, p.k, self.preview, self.Ts)
        if kind:
            return kind, detail
        u, kind, detail = control_step(self.controller, p.y, r, self.u_min, self.u_max)
        if kind and self.on_fault == "retry" and self.clock.now() < p.write_by:
            self._safe()
            try:
                self.controller.reset()
                u2, kind2, _ = control_step(self.controller, p.y, r, self.u_min, self.u_max)
            except Exception:
                u2, kind2 = None, "controller_exception"
            if not kind2:
                st.faults.append(FaultEvent(p.k, kind, detail, 0, retried=True))
                u, kind, detail, p.retried = u2, "", "", True
        p.u = u
        if not kind and self._sat is not None:
            cv = command_value(u, self.u_min, self.u_max)
            if not isinstance(cv, str):
                msg = self._sat.update(cv[0], st.r_now - p.y)
                if msg:
                    kind, detail = "saturated", msg
        st.r_now = float(r[0])
        return kind, detail

    def _act(self, st: LoopState, p: PeriodRecord) -> None:
        """Write the command or the safe state (unless the watchdog already did)."""
        with self._lock:
            fired = self._wd_fired == p.k
            self._pending = None
        self.clock.disarm()
        err = ""
        if not fired:
            if p.kind or p.state == "recover" or st.faulted:
                err = self._safe()
            else:
                try:
                    self._io("write", p.u)
                except Exception as exc:
                    p.kind, p.detail = "write_error", f"{type(exc).__name__}: {exc}"
                    st.faulted, st.good_run = True, 0
                    err = self._safe()
                else:
                    done = self.clock.now()
                    if done > p.write_by:     # the write itself returned too late
                        p.kind = "overrun"
                        p.detail = (f"write returned {done - p.deadline:.6f} s after the "
                                    f"deadline, budget {self.budget * self.Ts:.6f} s")
                        st.faulted, st.good_run = True, 0
                        err = self._safe()
        if err:
            p.detail += f"; safe_state() failed: {err}"
        if p.kind:
            p.state = "fault"
            safe_after = 1 if (fired or p.kind == "overrun") else 0
            if fired and p.kind != "overrun":
                st.faults.append(FaultEvent(p.k, "overrun", _WATCHDOG_FIRED, 1))
            st.faults.append(FaultEvent(p.k, p.kind, p.detail, safe_after))
        elif fired:  # the command was ready in time only by the watchdog's clock
            p.state, p.kind = "fault", "overrun"
            st.faults.append(FaultEvent(p.k, "overrun", _WATCHDOG_FIRED, 1))
            st.faulted, st.good_run = True, 0
        elif p.retried:
            p.state = "retried"

    def _log_period(self, st: LoopState, p: PeriodRecord, log: RunLog) -> None:
        done = self.clock.now()
        v, mode = p.applied(self.u_min, self.u_max)
        self._check.applied(v)
        if p.state not in ("run", "retried") and self._sat is not None:
            self._sat.reset()
        info = getattr(self.controller, "info", None)
        status = getattr(info, "status", "") if p.state != "recover" else ""
        self._emit(st, log, st.executed(p, self.Ts, done, v, mode, status))


def run_realtime(plant: Any, controller: Any, reference: Any, n_steps: int, *,
                 clock: Any = None, seed: int | None = None, **kwargs: Any) -> RealtimeRun:
    """Wrap ``plant`` in :class:`~.devices.RigIO` and run a :class:`RealtimeLoop` (a convenience).

    ``clock``: default a :class:`MonotonicClock` (wall clock); a :class:`~.clocks.SimulatedClock`
    gives a fast simulated-time run. Other keywords go to :class:`RealtimeLoop`.
    """
    from .devices import RigIO

    clock = clock if clock is not None else MonotonicClock()
    io = RigIO(plant, clock, seed=seed)
    try:
        return RealtimeLoop(io, controller, reference, clock=clock, **kwargs).run(n_steps)
    finally:
        clock.close()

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

Settings are one frozen :class:`~.config.LoopConfig`, validated once (the keywords of
:class:`RealtimeLoop` build it); every fault goes through one transition (``_fault``).
Fault policy (:class:`~.config.FaultPolicy`, ``on_fault``), each commanding the safe state in
the fault's period:
``"hold-last"`` (default: safe state while the fault lasts and during recovery; the controller
is not called), ``"retry"`` (re-read / reset and call the controller once more within the
period), ``"stop"`` (end the run). Recovery: ``recover_after`` consecutive good measurements,
then the controller is reset (``reset_on_recover``) and its command written again.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable
from typing import Any

from .._validate import finite_float, positive_int
from .clocks import Clock, MonotonicClock
from .config import (
    ON_FAULT,
    SATURATION_MARGIN,
    SATURATION_TIMEOUT,
    FaultPolicy,
    LoopConfig,
    LoopController,
)
from .devices import IODevice, StaleMeasurement
from .monitors import command_value, control_step, motion_arx, preview, sample_period
from .record import FAULT_KINDS, FaultEvent, LoopState, PeriodRecord, RealtimeRun, RunLog
from .signals import LoopInterrupted, StopSignals

__all__ = ["FAULT_KINDS", "ON_FAULT", "SATURATION_MARGIN", "SATURATION_TIMEOUT", "FaultEvent",
           "FaultPolicy", "LoopConfig", "LoopInterrupted", "RealtimeLoop", "RealtimeRun",
           "run_realtime"]

_WATCHDOG_FIRED = "watchdog commanded the safe state"
#: an attempt: (value, fault kind, detail), kind '' when it succeeded
_Attempt = tuple[Any, str, str]


class RealtimeLoop:
    """Fixed-rate loop: read, control, write, log; with the fault policy of the module docs.

    Parameters
    ----------
    io : IODevice
        ``read()``, ``write(command)``, ``safe_state()``; optional ``start(t0)``, ``y_range``,
        ``end_stops``, ``Ts``, ``clock``.
    controller : LoopController
        ``step(y, r) -> u``, ``reset()``, ``info``; its ``Ts``, if any, must equal ``Ts``.
    reference : Reference, float or callable
        r(t) [mm]; the controller gets the preview ``r(t_{k+1}) .. r(t_{k+H})``.
    clock : Clock, optional
        :class:`MonotonicClock` or :class:`~.clocks.SimulatedClock`; default ``io.clock`` if
        present, else a new :class:`MonotonicClock`.
    log : str, path or text file, optional
        JSON-lines log: ``"start"``, one ``"step"`` per period, ``"summary"`` (always).
    config : LoopConfig, optional
        All settings at once (then no other keyword); its ``Ts`` must equal ``controller.Ts``.
    **settings
        Otherwise the settings one by one, validated by :meth:`LoopConfig.resolve` (which fills
        the defaults from ``io`` and ``controller``): ``Ts`` [s] (default ``io.Ts`` or
        ``controller.Ts``); the :class:`FaultPolicy` ``on_fault`` ({"hold-last", "retry",
        "stop"}), ``recover_after``, ``reset_on_recover``; and the :class:`LoopConfig` fields
        ``budget``, ``y_range`` [mm], ``max_rate`` [mm/s], ``stuck_samples``,
        ``stuck_command`` [V], ``stuck_motion`` [mm], ``saturation_timeout`` [s],
        ``saturation_margin`` [mm], ``preview``, ``fsync``, ``watchdog``.

    Attributes
    ----------
    config : LoopConfig
        The validated settings (``config.policy`` the fault policy); ``Ts`` is ``config.Ts``.
    """

    def __init__(self, io: IODevice, controller: LoopController, reference: Any, *,
                 clock: Clock | None = None, log: Any = None, config: LoopConfig | None = None,
                 **settings: Any) -> None:
        from ..references import as_reference

        for name in ("read", "write", "safe_state"):
            if not callable(getattr(io, name, None)):
                raise ValueError(f"io must implement read(), write(command) and safe_state(); "
                                 f"missing {name}()")
        if not (callable(getattr(controller, "step", None))
                and callable(getattr(controller, "reset", None))):
            raise ValueError("controller must have step(y, r) and reset()")
        if config is None:
            config = LoopConfig.resolve(io, controller, **settings)
        elif settings:
            raise ValueError(f"config: give a LoopConfig or the settings {sorted(settings)} "
                             "as keywords, not both")
        else:
            config.check_controller(controller)
        self.io = io
        self.controller = controller
        self.config = config
        self.policy = config.policy
        self.Ts = config.Ts
        self.reference = as_reference(reference)
        clk = clock if clock is not None else getattr(io, "clock", None)
        self.clock: Clock = clk if clk is not None else MonotonicClock()
        self.log = log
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
        """Record the log's failure in period ``k`` (a fault, and the record's ``log_error``).

        Not a :meth:`_fault`: the log is a record, not a safety input, so the rig stays under
        control (only ``"stop"`` ends the run).
        """
        st.faults.append(FaultEvent(k, "log_error", f"log: {err}"))
        st.log_error = st.log_error or err
        if self.policy.stops and not st.stopped:
            st.stopped, st.stop_reason = True, "log_error"

    def _fault(self, st: LoopState, p: PeriodRecord | None, kind: str, detail: str) -> None:
        """Enter the fault state: period ``p`` (None: periods slept through) faulted by ``kind``.

        The loop holds the safe state until ``recover_after`` good measurements; under
        ``"stop"`` the first fault ends the run (its reason the fault's kind). A period keeps
        its first fault.
        """
        if p is not None and not p.kind:
            p.kind, p.detail = kind, detail
        st.faulted, st.good_run = True, 0
        if self.policy.stops and not st.stopped:
            st.stopped, st.stop_reason = True, kind

    def _retry(self, st: LoopState, p: PeriodRecord, first: _Attempt,
               again: Callable[[], _Attempt]) -> _Attempt:
        """Under ``"retry"``, a failed attempt is made once more while the period has time.

        The safe state is commanded before the second attempt; if that one succeeds, the first
        failure is recorded as a retried fault and the second attempt's value returned.
        """
        value, kind, detail = first
        if kind and self.policy.retries and self.clock.now() < p.write_by:
            self._safe()
            value2, kind2, _ = again()
            if not kind2:
                st.faults.append(FaultEvent(p.k, kind, detail, 0, retried=True))
                p.retried = True
                return value2, "", ""
        return value, kind, detail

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
        log = RunLog(self.log, self.config.fsync)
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
        st.config = {"Ts": self.Ts, "n_steps": st.n, **self.config.record(),
                     "controller": type(self.controller).__name__,
                     "clock": type(self.clock).__name__}
        self._emit(st, log, {"type": "start", **st.config})
        self.controller.reset()
        self._check = self.config.measurement_check(getattr(self.io, "end_stops", None),
                                                    motion_arx(self.controller))
        self._sat = self.config.saturation_monitor()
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
        p = PeriodRecord(st.k, st.t0 + st.k * Ts, wake,
                         st.t0 + (st.k + self.config.budget) * Ts)
        if self.config.watchdog:
            with self._lock:
                self._pending = p.k
            clock.arm(p.write_by, functools.partial(self._watchdog_fire, p.k))
        self._sense(st, p)
        self._decide(st, p)
        self._act(st, p)
        self._log_period(st, p, log)
        st.k += 1

    def _slept_through(self, st: LoopState, behind: int, wake: float, log: RunLog) -> None:
        """Record periods ``st.k .. behind - 1``, which passed without the loop, as overruns.

        A stalled process woke at ``wake`` [s]: each period it slept through is an overrun
        fault; the device's own deadline put it in the safe state.
        """
        last = min(behind, st.n)
        self._fault(st, None, "overrun", "")
        for j in range(st.k, last):
            line = st.skip(j, self.Ts, wake - (st.t0 + j * self.Ts))
            self._check.applied(0.0)
            self._emit(st, log, line)
        st.skipped += last - st.k
        if self._sat is not None:
            self._sat.reset()
        st.k = last

    def _sense(self, st: LoopState, p: PeriodRecord) -> None:
        """Read and check the measurement (with one re-read under ``"retry"``)."""
        def sample() -> _Attempt:
            return self._sample(st, p.k)

        (m, y), kind, detail = self._retry(st, p, sample(), sample)
        self._check.accept(y, p.k, getattr(m, "t", None), kind)
        p.y = y
        if kind:
            self._fault(st, p, kind, detail)

    def _sample(self, st: LoopState, k: int) -> _Attempt:
        """Read and check period ``k``'s sample: ``((m, y [mm]), fault kind, detail)``."""
        try:
            m = self._io("read")
        except StaleMeasurement as exc:
            return (None, math.nan), "stale", f"{type(exc).__name__}: {exc}"
        except Exception as exc:
            return (None, math.nan), "read_error", f"{type(exc).__name__}: {exc}"
        origin = getattr(self.io, "sample_time_origin", None)
        y, kind, detail = self._check.check(m, k, sample_period(origin, m, st.t0, self.Ts))
        return (m, y), kind, detail

    def _late(self, p: PeriodRecord, what: str, t: float) -> str:
        return (f"{what} {t - p.deadline:.6f} s after the deadline, budget "
                f"{self.config.budget * self.Ts:.6f} s")

    def _decide(self, st: LoopState, p: PeriodRecord) -> None:
        """Recovery; the controller's command when not faulted (too late: an overrun)."""
        self._recover(st, p)
        if st.faulted or p.kind:
            return
        kind, detail = self._command(st, p)
        if kind:
            self._fault(st, p, kind, detail)
        elif self.clock.now() > p.write_by:
            self._fault(st, p, "overrun", self._late(p, "command ready", self.clock.now()))

    def _recover(self, st: LoopState, p: PeriodRecord) -> None:
        """Count good measurements while faulted; after ``recover_after``, resume control."""
        if p.kind or not st.faulted:
            return
        st.good_run += 1
        if st.good_run == 1:
            st.first_good = p.k
        if st.good_run < self.policy.recover_after:
            p.state = "recover"
            return
        if self.policy.reset_on_recover:
            try:
                self.controller.reset()
            except Exception as exc:
                # still faulted, the good run kept: the next good sample tries the reset again
                p.kind = "controller_exception"
                p.detail = f"reset(): {type(exc).__name__}: {exc}"
                return
        st.faulted = False
        st.recoveries.append((st.first_good, p.k))

    def _command(self, st: LoopState, p: PeriodRecord) -> tuple[str, str]:
        """Preview, controller (once more on "retry"), saturation: set p.u; (kind, detail)."""
        cfg = self.config
        r, kind, detail = preview(self.reference, p.k, cfg.preview, self.Ts)
        if kind:
            return kind, detail

        def again() -> _Attempt:
            try:
                self.controller.reset()
                return control_step(self.controller, p.y, r, cfg.u_min, cfg.u_max)
            except Exception:
                return None, "controller_exception", ""

        u, kind, detail = self._retry(
            st, p, control_step(self.controller, p.y, r, cfg.u_min, cfg.u_max), again)
        p.u = u
        if not kind and self._sat is not None:
            cv = command_value(u, cfg.u_min, cfg.u_max)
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
                    self._fault(st, p, "write_error", f"{type(exc).__name__}: {exc}")
                    err = self._safe()
                else:
                    done = self.clock.now()
                    if done > p.write_by:     # the write itself returned too late
                        self._fault(st, p, "overrun", self._late(p, "write returned", done))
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
            self._fault(st, p, "overrun", "")
            p.state = "fault"
            st.faults.append(FaultEvent(p.k, "overrun", _WATCHDOG_FIRED, 1))
        elif p.retried:
            p.state = "retried"

    def _log_period(self, st: LoopState, p: PeriodRecord, log: RunLog) -> None:
        done = self.clock.now()
        v, mode = p.applied(self.config.u_min, self.config.u_max)
        self._check.applied(v)
        if p.state not in ("run", "retried") and self._sat is not None:
            self._sat.reset()
        info = getattr(self.controller, "info", None)
        status = getattr(info, "status", "") if p.state != "recover" else ""
        self._emit(st, log, st.executed(p, self.Ts, done, v, mode, status))


def run_realtime(plant: Any, controller: LoopController, reference: Any, n_steps: int, *,
                 clock: Clock | None = None, seed: int | None = None, **kwargs: Any) -> RealtimeRun:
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

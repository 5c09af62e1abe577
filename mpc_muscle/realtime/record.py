"""The record of a real-time run: its faults, its per-period rows and their statistics.

:class:`RealtimeRun` is what :meth:`~.loop.RealtimeLoop.run` returns (arrays with one entry per
period, executed or slept through; :meth:`RealtimeRun.deadline_stats`), :class:`FaultEvent` one
detected fault of :data:`FAULT_KINDS`, and :class:`RunRecorder` collects both while the loop
runs (:class:`LoopState` adds the loop's fault and recovery state). :class:`RunLog` is the
JSON-lines log, :func:`step_line` and :meth:`RunRecorder.summary_line` its records.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from .monitors import command_value

__all__ = ["FAULT_KINDS", "FaultEvent", "LoopState", "PeriodRecord", "RealtimeRun", "RunLog",
           "RunRecorder", "step_line"]

#: Kinds of :class:`FaultEvent`: ``read_error``, ``missing``, ``nonfinite``, ``out_of_range``,
#: ``jump``, ``stale``, ``stuck`` (measurement); ``reference_error``, ``controller_exception``,
#: ``solver_fallback`` (``controller.info.fallback``), ``bad_command``, ``saturated`` (at a bound
#: for ``saturation_timeout`` s while the error grows); ``write_error``; ``overrun`` (the command
#: was not written by ``t_k + budget Ts`` -- a write that returns after it counts too -- or the
#: period was slept through); ``log_error`` (see :mod:`~.loop`).
FAULT_KINDS = ("read_error", "missing", "nonfinite", "out_of_range", "jump", "stale", "stuck",
               "reference_error", "controller_exception", "solver_fallback", "bad_command",
               "saturated", "write_error", "overrun", "log_error")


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
        period, 1 when the watchdog (or the device's own deadline) did it at the end of it.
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
    """Record of a real-time run; arrays have one entry per period (executed or slept through).

    Attributes
    ----------
    k : ndarray of int
        Period index.
    deadline : ndarray
        ``k Ts`` [s] relative to the start ``t0``.
    lateness : ndarray
        Wake-up time minus the period's deadline [s]; for a period slept through, the time
        the loop woke up minus its deadline (it can exceed Ts).
    compute : ndarray
        Wake-up to write / safe-state time [s] (0 for a period slept through).
    measured : ndarray
        Displacement read [mm] (NaN when missing or slept through).
    command : ndarray
        Command the loop applied [V] (the safe state counts as 0 V; a mode as its voltage).
    mode : list of str
        ``ValveMode`` name of the applied command (from the voltage sign for proportional).
    state : list of str
        ``"run"``, ``"fault"``, ``"recover"``, ``"retried"`` or ``"skipped"`` (slept through).
    reason : list of str
        Fault kind of the period ('' when none).
    faults : list of FaultEvent
    Ts : float
        Period [s].
    stopped : bool
        ``on_fault="stop"`` ended the run (``stop_reason`` holds the fault kind), or a signal
        did (``"SIGTERM"``, ``"SIGINT"``) or an interrupt (``"interrupted"``).
    skipped : int
        Periods slept through (each also an overrun fault).
    recoveries : list of (int, int)
        ``(k_first_good, k_resumed)`` for each recovery.
    config : dict
        Loop settings.
    log_error : str
        The log's first failure ('' when it wrote everything): a ``log_error`` fault too.
    log_lines_lost : int
        Log lines not written after that failure (the log stops at its first failure, so
        it never holds a torn line followed by more; this record has every period).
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
    log_error: str = ""
    log_lines_lost: int = 0

    @property
    def overruns(self) -> int:
        """Number of periods whose command missed the write deadline.

        Periods slept through are included.
        """
        return sum(1 for f in self.faults if f.kind == "overrun")

    def deadline_stats(self) -> dict[str, float]:
        """Deadline statistics [s].

        Keys: ``steps`` (periods executed), ``overruns``, ``skipped``, ``worst_overrun``
        (largest finish time beyond the write deadline, a slept-through period's included),
        ``lateness_max`` / ``lateness_p99`` / ``lateness_mean`` (true lateness, every
        period), ``jitter_max`` / ``jitter_std`` (``|actual period - Ts|`` between consecutive
        executed wake-ups, leaving out the periods next to an overrun), ``compute_median``,
        ``compute_max``.
        """
        ex = np.array([s != "skipped" for s in self.state], dtype=bool)
        n = int(np.count_nonzero(ex))
        out: dict[str, float] = {"steps": n, "overruns": self.overruns, "skipped": self.skipped}
        budget = float(self.config.get("budget", 1.0)) * self.Ts
        if self.k.size == 0:
            out.update(worst_overrun=0.0, lateness_max=0.0, lateness_p99=0.0, lateness_mean=0.0,
                       jitter_max=0.0, jitter_std=0.0, compute_median=0.0, compute_max=0.0)
            return out
        finish = self.lateness + self.compute
        out["worst_overrun"] = float(max(0.0, (finish - budget).max()))
        out["lateness_max"] = float(self.lateness.max())
        out["lateness_p99"] = float(np.percentile(self.lateness, 99))
        out["lateness_mean"] = float(self.lateness.mean())
        over = np.array([r == "overrun" for r in self.reason], dtype=bool)
        k, wake = self.k[ex], (self.deadline + self.lateness)[ex]
        ov = over[ex]
        ok = (np.diff(k) == 1) & ~ov[:-1] & ~ov[1:]
        if ov.size > 2:
            ok[1:] &= ~ov[:-2]
        per = np.diff(wake)[ok] - self.Ts
        out["jitter_max"] = float(np.abs(per).max()) if per.size else 0.0
        out["jitter_std"] = float(per.std()) if per.size else 0.0
        comp = self.compute[ex]
        out["compute_median"] = float(np.median(comp)) if comp.size else 0.0
        out["compute_max"] = float(comp.max()) if comp.size else 0.0
        return out

    def fault_counts(self) -> dict[str, int]:
        """Count the detected faults by kind."""
        out: dict[str, int] = {}
        for f in self.faults:
            out[f.kind] = out.get(f.kind, 0) + 1
        return out


@dataclass
class PeriodRecord:
    """What happens in one executed period (times [s] on the loop's clock, ``y`` [mm])."""

    k: int
    deadline: float
    wake: float
    write_by: float
    y: float = math.nan
    u: Any = None
    kind: str = ""
    detail: str = ""
    state: str = "run"
    retried: bool = False

    def applied(self, u_min: float, u_max: float) -> tuple[float, str]:
        """Return the command applied [V] and its mode name.

        That is ``u`` in a ``"run"`` or ``"retried"`` period (bounds ``u_min``, ``u_max`` [V]),
        else the safe state (0 V, ``"KEEP"``).
        """
        cv = command_value(self.u, u_min, u_max) if self.state in ("run", "retried") else ""
        return cv if not isinstance(cv, str) else (0.0, "KEEP")


class RunRecorder:
    """The rows of a run as they happen, its faults and recoveries; :meth:`to_run` the record."""

    def __init__(self) -> None:
        self.ks: list[int] = []
        self.late: list[float] = []
        self.comp: list[float] = []
        self.meas: list[float] = []
        self.cmds: list[float] = []
        self.modes: list[str] = []
        self.states: list[str] = []
        self.reasons: list[str] = []
        self.faults: list[FaultEvent] = []
        self.recoveries: list[tuple[int, int]] = []
        self.stopped, self.stop_reason, self.skipped = False, "", 0
        self.config: dict[str, Any] = {}     # the loop's settings, set when the run starts
        self.log_error, self.log_lines_lost = "", 0

    def append(self, k: int, late: float, comp: float, y: float, v: float, mode: str,
               state: str, reason: str) -> None:
        """One period's row: lateness and compute time [s], ``y`` [mm], command ``v`` [V]."""
        self.ks.append(k)
        self.late.append(late)
        self.comp.append(comp)
        self.meas.append(y)
        self.cmds.append(v)
        self.modes.append(mode)
        self.states.append(state)
        self.reasons.append(reason)

    def executed(self, p: PeriodRecord, Ts: float, done: float, v: float, mode: str,
                 status: str) -> dict[str, Any]:
        """Record period ``p`` and return its log line.

        The period finished at ``done`` [s] with command ``v`` [V] / ``mode`` applied and
        controller status ``status``.
        """
        late, comp = p.wake - p.deadline, done - p.wake
        self.append(p.k, late, comp, p.y, v, mode, p.state, p.kind)
        return step_line(p.k, p.k * Ts, late, comp, p.y, v, mode, p.state, p.kind, p.detail,
                         status)

    def skip(self, k: int, Ts: float, late: float) -> dict[str, Any]:
        """Record period ``k`` as slept through and return its log line.

        The loop woke ``late`` [s] after the period's deadline (an overrun the device's own
        deadline made safe).
        """
        self.faults.append(FaultEvent(k, "overrun", f"period slept through: the loop woke "
                                      f"{late:.6f} s after its deadline", 1))
        self.append(k, late, 0.0, math.nan, 0.0, "KEEP", "skipped", "overrun")
        return step_line(k, k * Ts, late, 0.0, None, 0.0, "KEEP", "skipped", "overrun",
                         "period slept through", "")

    def to_run(self, Ts: float) -> RealtimeRun:
        """Return the record so far, period ``Ts`` [s] (``config`` copied)."""
        return RealtimeRun(
            k=np.array(self.ks, dtype=np.int64), deadline=np.array(self.ks, dtype=float) * Ts,
            lateness=np.array(self.late), compute=np.array(self.comp),
            measured=np.array(self.meas), command=np.array(self.cmds), mode=self.modes,
            state=self.states, reason=self.reasons, faults=self.faults, Ts=Ts,
            stopped=self.stopped, stop_reason=self.stop_reason, skipped=self.skipped,
            recoveries=self.recoveries, config=dict(self.config), log_error=self.log_error,
            log_lines_lost=self.log_lines_lost)

    def summary_line(self, Ts: float) -> dict[str, Any]:
        """Return the log's closing record: the stop, fault counts by kind, deadline statistics."""
        run = self.to_run(Ts)
        return {"type": "summary", "stopped": run.stopped, "stop_reason": run.stop_reason,
                "faults": run.fault_counts(), **run.deadline_stats()}


class LoopState(RunRecorder):
    """State of one :meth:`~.loop.RealtimeLoop.run`: the record being written, fault and recovery.

    ``n`` periods from clock time ``t0`` [s]; ``k`` is the current period, ``r_now`` the
    reference r(t_k) [mm] previewed at ``k - 1``.
    """

    def __init__(self, n: int, t0: float) -> None:
        super().__init__()
        self.n, self.t0, self.k = n, t0, 0
        self.faulted = False          # in fault or recovery: safe state held
        self.good_run = 0             # consecutive good measurements while faulted
        self.first_good = -1
        self.r_now = math.nan         # r(t_k), previewed at k - 1
        self.summary_written = False


def step_line(k: int, t: float, lateness: float, compute: float, y: float | None, u: float,
              mode: str, state: str, reason: str, detail: str, status: str) -> dict[str, Any]:
    """Return the log record of one period (``t = k Ts`` [s], ``y`` [mm] or None, ``u`` [V])."""
    return {"type": "step", "k": k, "t": t, "lateness": lateness, "compute": compute, "y": y,
            "u": u, "mode": mode, "state": state, "reason": reason, "detail": detail,
            "status": status}


class RunLog:
    """The JSON-lines log of a run: ``"start"``, one ``"step"`` per period, ``"summary"``.

    A failing log never raises: :meth:`write` and :meth:`close` return the error. The log
    stops at its first failure (``error``; later lines are counted in ``lost``), so a full
    disk leaves the lines before it intact and no torn line with more after it.

    Parameters
    ----------
    log : str, path, text file or None
        A path is opened (truncated, line-buffered) and closed by :meth:`close`; a file is
        written as given and left open; None writes nothing.
    fsync : bool
        Also ``os.fsync`` every line.
    """

    def __init__(self, log: Any, fsync: bool) -> None:
        self._own = isinstance(log, (str, os.PathLike))
        self._fh: IO[str] | None = (open(log, "w", encoding="utf-8", buffering=1)
                                    if self._own else log)
        self._fsync = fsync
        #: the first failure ('' while the log writes)
        self.error = ""
        #: lines not written since then
        self.lost = 0

    def write(self, rec: dict[str, Any]) -> str:
        """Append one line and flush it; '' or the error (only the first failure is returned)."""
        if self._fh is None:
            return ""
        if self.error:
            self.lost += 1
            return ""
        try:
            self._fh.write(json.dumps(rec, allow_nan=True, default=str) + "\n")
            self._fh.flush()
            if self._fsync:
                os.fsync(self._fh.fileno())
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.lost += 1
            return self.error
        return ""

    def close(self) -> str:
        """Close the file if this log opened it; '' or the error (it never raises)."""
        fh, self._fh = self._fh, None
        if not self._own or fh is None:
            return ""
        try:
            fh.close()      # the file is closed even when its last flush fails
        except Exception as exc:
            err = f"{type(exc).__name__}: {exc}"
            if self.error:
                return ""   # the failure already reported (the data it could not write)
            self.error = err
            return err
        return ""

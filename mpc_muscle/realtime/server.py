"""The virtual rig served from its own process, with a device-side deadline.

A watchdog thread in the loop's process cannot act while that process is stopped (SIGSTOP,
swapping) or while an extension holds the GIL. A real rig puts the guarantee in the device: a
hardware timer closes the valves when no fresh command arrives in time. :class:`RigServer`
does the same for the virtual rig: the plant runs in a child process on the shared monotonic
clock (``time.perf_counter``, CLOCK_MONOTONIC on Linux), one plant step per period, and a
command is valid only for the period it was sent for (``deadline_periods`` in general): a
period with no fresh command after the last one expired runs in the safe state, whatever the
loop's process is doing.

Protocol. Every request on the pipe carries a sequence number and every reply the number of
its request, so a reply that comes after its request timed out (the server was stopped) is
recognised and discarded, never taken for the answer to a later request. A write carries the
period it is meant for; the server drops a write that arrives after that period
(``late_writes``) instead of applying an old command to a new period. While a read is
unanswered :class:`RemoteRigIO` sends no more reads or writes (at most one ``safe``), so the
pipe cannot fill up behind a stopped server.

Lifetime. The server is a fresh interpreter (``subprocess`` with ``close_fds``) that inherits
no file descriptor of the loop's process but its own end of the pipe: when the loop's process
dies the pipe reaches end-of-file. It also exits when its parent changes (``getppid``, every
period) and, on Linux, on ``PR_SET_PDEATHSIG`` (SIGTERM when the parent dies; set when started
from the main thread, since the signal follows the thread that started it). On the way out it
puts the valves in the safe state (0 V / Keep) and closes its record. It ignores SIGINT (Ctrl-C
in a terminal reaches the whole process group; the loop decides).

:class:`RemoteRigIO` is the loop-side device (the :class:`~.devices.IODevice` protocol over the
pipe). Usage::

    with RigServer(load_kg=3.5, Ts=0.01) as io:
        run = RealtimeLoop(io, controller, reference).run(500)
        report = io.report()       # commands the plant applied per period, expired periods
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import subprocess
import sys
import threading
from typing import Any

from .._validate import finite_float, positive_float, positive_int
from ..rig import VirtualRig
from ..rig.measurement import Measurement
from .clocks import MonotonicClock
from .devices import StaleMeasurement

__all__ = ["RemoteRigIO", "RigServer"]


class _NoReply(Exception):
    """No reply to a request by its deadline."""


class RemoteRigIO:
    """Loop-side device talking to a :class:`RigServer` child process over a pipe.

    ``read()`` / ``write(command)`` / ``safe_state()`` / ``start(t0)`` of the
    :class:`~.devices.IODevice` protocol, plus ``report()`` (the commands the plant applied
    per period and the number of periods the server ran safe because the command expired).

    Parameters
    ----------
    conn : multiprocessing Connection
        The loop's end of the pipe.
    info : dict
        The server's greeting (``Ts``, ``safe``, ``l_min``, ``l_max``).
    clock : MonotonicClock
        The loop's clock (it reads ``time.perf_counter``, as the server does).
    reply_budget : float
        Longest wait for the reply to a read, as a fraction of the period (default 0.5):
        later, the read is a :class:`~.devices.StaleMeasurement` (the newest sample is older
        than one period) and the reply, when it comes, is discarded.

    Attributes
    ----------
    late_replies : int
        Replies discarded because their request had timed out.
    stale_reads : int
        Reads that raised :class:`~.devices.StaleMeasurement`.
    """

    def __init__(self, conn: Any, info: dict[str, Any], clock: Any,
                 reply_budget: float = 0.5) -> None:
        self._conn = conn
        self.Ts = float(info["Ts"])
        self.safe_command = info["safe"]
        self.end_stops = (float(info["l_min"]), float(info["l_max"]))
        self.y_range = (self.end_stops[0] - 10.0, self.end_stops[1] + 10.0)
        self.clock = clock
        self.reply_budget = finite_float("reply_budget", reply_budget, "periods", lo=0.0, hi=1.0,
                                         lo_open=True)
        self._t0: float | None = None
        self._seq = 0
        self._waiting: int | None = None     # a read the server has not answered yet
        self._safe_queued = False            # a "safe" was sent behind that read
        self.late_replies = 0
        self.stale_reads = 0

    @property
    def sample_time_origin(self) -> float | None:
        """Clock time [s] at which a measurement's ``t`` is 0 (the ``start`` time), or None."""
        return self._t0

    # -- the pipe ------------------------------------------------------------------------------
    def _send(self, op: str, *args: Any) -> int:
        self._seq += 1
        self._conn.send((self._seq, op, *args))
        return self._seq

    def _await(self, seq: int, until: float) -> Any:
        """Return the reply to request ``seq``, discarding the late replies to older ones.

        ``_NoReply`` when it has not come by clock time ``until`` [s].
        """
        while True:
            if not self._conn.poll(max(0.0, until - self.clock.now())):
                raise _NoReply
            rseq, payload = self._conn.recv()
            if rseq >= seq:                  # answered in order: everything before it too
                self._waiting, self._safe_queued = None, False
                return payload
            self.late_replies += 1           # the answer to a request that timed out

    def _request(self, op: str, timeout: float, *args: Any) -> Any:
        seq = self._send(op, *args)
        try:
            return self._await(seq, self.clock.now() + timeout)
        except _NoReply:
            self._waiting = seq
            raise OSError(f"the rig server did not answer {op!r} within {timeout:g} s") from None

    def _period(self, now: float) -> int | None:
        """Return the period the clock is in (None before ``start``)."""
        if self._t0 is None:
            return None
        return math.floor((now - self._t0) / self.Ts + 1e-9)

    # -- the device ----------------------------------------------------------------------------
    def start(self, t0: float) -> None:
        """Reset the plant with its period 0 starting at clock time ``t0`` [s]."""
        self._request("start", 60.0, float(t0))
        self._t0 = float(t0)

    def read(self) -> Measurement | None:
        """Return the plant's measurement at the start of the current period.

        :class:`~.devices.StaleMeasurement` (an ``OSError``) when the server does not answer
        within ``reply_budget`` periods, or answers with a sample of an earlier period: the
        loop has no sample younger than one period. ``OSError`` when the pipe is broken.
        """
        now = self.clock.now()
        until = now + self.reply_budget * self.Ts
        if self._waiting is not None:        # first the reply to the read that timed out
            try:
                self._await(self._waiting, until)
            except _NoReply:
                self.stale_reads += 1
                raise StaleMeasurement(
                    f"the rig server has not answered read #{self._waiting} yet: no sample "
                    "younger than one period") from None
            self.late_replies += 1
        seq = self._send("read")
        try:
            m: Measurement | None = self._await(seq, until)
        except _NoReply:
            self._waiting = seq
            self.stale_reads += 1
            raise StaleMeasurement(
                f"no reply from the rig server within {self.reply_budget * self.Ts:g} s: no "
                "sample younger than one period") from None
        k = self._period(now - 1e-6 * self.Ts)   # lenient at the boundary: never a false alarm
        if m is not None and k is not None and round(m.t / self.Ts) < k:
            self.stale_reads += 1
            raise StaleMeasurement(f"the rig server answered with the sample of t = {m.t:g} s "
                                   f"in period {k}")
        return m

    def write(self, command: Any) -> None:
        """Send the command for the current period (voltage [V] or ``ValveMode``).

        ``OSError`` while the server has not answered a read: the command is not sent (the
        server's own deadline keeps the valves closed meanwhile).
        """
        if self._waiting is not None:
            raise OSError("the rig server has not answered since read "
                          f"#{self._waiting}: command not sent")
        self._send("write", command, self._period(self.clock.now()))

    def safe_state(self) -> None:
        """Both valves closed from now on (one message behind an unanswered read at most)."""
        if self._waiting is not None:
            if self._safe_queued:
                return
            self._safe_queued = True
        self._send("safe")

    def report(self) -> dict[str, Any]:
        """Return the server's record so far.

        Keys: ``applied`` (command per plant period), ``displacement`` (the measurement after
        each period [mm]), ``expired_periods``, ``writes``, ``late_writes``, ``period``,
        ``record_error``.
        """
        out: dict[str, Any] = self._request("report", 10.0)
        return out

    def stop(self) -> dict[str, Any] | None:
        """Close the valves and end the server; return its final report (None if it is gone)."""
        try:
            self._send("safe")
            out: dict[str, Any] = self._request("stop", 5.0)
        except (OSError, EOFError):
            return None
        return out


class RigServer:
    """Start a :class:`~mpc_muscle.rig.plant.VirtualRig` in a child process.

    A context manager returning the :class:`RemoteRigIO` device.

    Parameters
    ----------
    deadline_periods : int
        Periods a command stays valid, counting the one it is sent for (default 1).
    seed : int, optional
        Sensor-noise seed of the rig.
    clock : MonotonicClock, optional
        The loop's clock (wall clock; it must read ``time.perf_counter``).
    record : str or path, optional
        The server's own JSON-lines record: ``"start"``, one ``"period"`` line per plant
        period (command applied, measurement, expired), ``"end"`` (why it ended, the command
        the loop left held and the safe command the server left the valves in). A failing
        record never stops the server.
    reply_budget : float
        :class:`RemoteRigIO`'s longest wait for a read reply [periods] (default 0.5).
    **rig_kwargs
        :class:`~mpc_muscle.rig.plant.VirtualRig` arguments (``load_kg``, ``Ts``, ``valves``,
        ...); plain data only (they are sent to the child).
    """

    def __init__(self, *, deadline_periods: int = 1, seed: int | None = None,
                 clock: MonotonicClock | None = None, record: Any = None,
                 reply_budget: float = 0.5, **rig_kwargs: Any) -> None:
        self.deadline_periods = positive_int("deadline_periods", deadline_periods)
        if "Ts" in rig_kwargs:
            positive_float("Ts", rig_kwargs["Ts"], "s")
        VirtualRig(**rig_kwargs)      # bad arguments: the error here, not in the child
        self.rig_kwargs = rig_kwargs
        self.seed = seed
        self.record = None if record is None else os.path.abspath(os.fspath(record))
        if self.record is not None and not os.path.isdir(os.path.dirname(self.record)):
            raise ValueError(f"record: no folder {os.path.dirname(self.record)!r} for the "
                             "server's record")
        self.reply_budget = finite_float("reply_budget", reply_budget, "periods", lo=0.0,
                                         hi=1.0, lo_open=True)
        self.clock = clock if clock is not None else MonotonicClock()
        self._proc: Any = None
        self._conn: Any = None
        self.io: RemoteRigIO | None = None
        self.final_report: dict[str, Any] | None = None

    @property
    def pid(self) -> int | None:
        """Process id of the server (None before it starts)."""
        return None if self._proc is None else int(self._proc.pid)

    def __enter__(self) -> RemoteRigIO:
        parent, child = mp.Pipe()
        pdeathsig = threading.current_thread() is threading.main_thread()
        try:
            # a fresh interpreter holding only its own end of the pipe (close_fds): no copy of
            # ours keeps the pipe open after we die, and no main module is imported again
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(child.fileno())], pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL, env=_child_env())
        finally:
            child.close()
        try:
            parent.send((self.rig_kwargs, self.deadline_periods, self.seed, os.getpid(),
                         self.record, pdeathsig))
            if not parent.poll(60.0):
                raise RuntimeError("the rig server process did not start within 60 s")
            info = parent.recv()
        except BaseException as exc:
            self._kill()
            parent.close()
            if isinstance(exc, (EOFError, OSError)):
                raise RuntimeError(f"the rig server process failed to start (exit status "
                                   f"{self._proc.returncode})") from exc
            raise
        self._conn = parent
        self.io = RemoteRigIO(parent, info, self.clock, self.reply_budget)
        return self.io

    def _kill(self) -> None:
        """End the server process if it still runs (SIGTERM: it closes its record), reap it."""
        proc = self._proc
        if proc is None:
            return
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def __exit__(self, *exc: Any) -> None:
        try:
            if self.io is not None:
                self.final_report = self.io.stop()
        finally:
            self._kill()
            if self._conn is not None:
                self._conn.close()
            self.clock.close()


#: the server process's program (argv[1]: its end of the pipe)
_CHILD = "import sys; from mpc_muscle.realtime._serve import main; main(int(sys.argv[1]))"


def _child_env() -> dict[str, str]:
    """Return the environment, with this copy of the package first on the child's path."""
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env

"""The rig server's process: the plant on the clock, the pipe protocol, its record, its end.

:func:`main` is the program of the process :class:`~.server.RigServer` starts (protocol and
lifetime: :mod:`~.server`). Requests are ``(seq, op, *args)``, replies ``(seq, payload)``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import traceback
from typing import IO, Any, cast

from .._lifeline import die_with_parent
from ..valve_mode import ValveMode
from .devices import CommandHold

__all__ = ["main", "serve"]

#: longest wait between two looks at the parent [s] (the server waits a period at most anyway)
_PARENT_POLL = 0.1


class _Sigterm:
    """SIGTERM received (the parent died: PR_SET_PDEATHSIG, or someone asked).

    A flag the server's loop looks at, not an exception, so it cannot cut the way out short.
    """

    def __init__(self) -> None:
        self.received = False

    def __call__(self, signum: int, frame: Any) -> None:
        self.received = True


class _Record:
    """The server's JSON-lines record; a failing file never raises (it stops the record)."""

    def __init__(self, path: str | None) -> None:
        self.error = ""
        self._fh: IO[str] | None = None
        if path is not None:
            try:
                self._fh = open(path, "w", encoding="utf-8", buffering=1)
            except OSError as exc:
                self.error = f"{type(exc).__name__}: {exc}"

    def line(self, rec: dict[str, Any]) -> None:
        if self._fh is None:
            return
        try:
            self._fh.write(json.dumps(rec) + "\n")
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.close()

    def close(self) -> None:
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()
            except Exception as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"


def _plain(command: Any) -> Any:
    """Return a command as JSON: the mode's name or the voltage [V]."""
    return command.name if isinstance(command, ValveMode) else float(command)


class _Server:
    """The plant stepped on the clock, the requests, the device-side deadline."""

    def __init__(self, conn: Any, rig_kwargs: dict[str, Any], deadline_periods: int,
                 seed: int | None, parent_pid: int, record: str | None,
                 sigterm: _Sigterm) -> None:
        from ..rig import VirtualRig

        self.conn = conn
        self.rig = VirtualRig(**rig_kwargs)
        self.Ts = float(self.rig.Ts)
        self.dp = deadline_periods
        self.seed = seed
        self.parent = parent_pid
        self.safe: Any = ValveMode.KEEP if self.rig.valves_kind == "onoff" else 0.0
        self.record = _Record(record)
        self.record.line({"type": "start", "Ts": self.Ts, "deadline_periods": self.dp,
                          "pid": os.getpid(), "parent": parent_pid})
        self.t0: float | None = None
        self.sigterm = sigterm
        self._reset()

    def _reset(self) -> None:
        self.j = 0
        self.hold = CommandHold(self.safe, self.dp)
        self.last = self.rig.reset(self.seed) if self.seed is not None else self.rig.reset()
        self.applied: list[Any] = []
        self.ys: list[float] = []
        self.writes = self.late_writes = 0

    def report(self) -> dict[str, Any]:
        return {"applied": list(self.applied), "displacement": list(self.ys),
                "expired_periods": self.hold.expired, "writes": self.writes,
                "late_writes": self.late_writes, "period": self.j,
                "record_error": self.record.error}

    def run(self) -> str:
        """Serve until told to stop or orphaned; return why it ended."""
        conn = self.conn
        conn.send({"Ts": self.Ts, "safe": self.safe, "l_min": self.rig.params.l_min,
                   "l_max": self.rig.params.l_max})
        while True:
            if self.sigterm.received:           # looked at within a period, 0.1 s at most
                return "SIGTERM"
            if os.getppid() != self.parent:
                return f"parent {self.parent} exited"
            timeout = _PARENT_POLL
            if self.t0 is not None:
                timeout = self.t0 + (self.j + 1) * self.Ts - time.perf_counter()
                if timeout <= 0.0:               # period j is over: run it
                    self._step()
                    continue
            if not conn.poll(min(timeout, _PARENT_POLL)):
                continue
            if self.t0 is not None and time.perf_counter() >= self.t0 + (self.j + 1) * self.Ts:
                continue                         # run the period that just ended first
            if self._handle(conn.recv()):
                return "stopped by the loop"

    def _step(self) -> None:
        expired = self.hold.expired
        c = self.hold.step(self.j)
        self.applied.append(c)
        self.last = self.rig.step(c)
        y = float(self.last.displacement)
        self.ys.append(y)
        self.record.line({"type": "period", "j": self.j, "command": _plain(c), "y": y,
                          "expired": self.hold.expired > expired})
        self.j += 1

    def _handle(self, msg: Any) -> bool:
        """Answer one request; True for ``stop``."""
        seq, op, *args = msg
        if op == "read":
            self.conn.send((seq, self.last))
        elif op == "write":
            command, period = args
            k = self.j if period is None else int(period)
            if self.hold.late(k, self.j):
                self.late_writes += 1            # meant for a period that is over: dropped
            else:
                self.hold.hold(command, k)
                self.writes += 1
        elif op == "safe":
            self.hold.reset()
        elif op == "start":
            self.t0 = float(args[0])
            self._reset()
            self.conn.send((seq, self.last))
        elif op in ("report", "stop"):
            self.conn.send((seq, self.report()))
            return cast("bool", op == "stop")
        else:
            raise ValueError(f"unknown request {op!r}")
        return False

    def close(self, reason: str) -> None:
        """Put the valves in the safe state, write the record's last line and close it.

        The line holds the command the loop left (``held``) and the one the server leaves.
        """
        held = self.hold.command
        self.hold.reset()
        self.record.line({"type": "end", "reason": reason, "held": _plain(held),
                          "command": _plain(self.hold.command), "periods": self.j,
                          "writes": self.writes, "late_writes": self.late_writes,
                          "expired_periods": self.hold.expired})
        self.record.close()


def serve(conn: Any, rig_kwargs: dict[str, Any], deadline_periods: int, seed: int | None,
          parent_pid: int, record: str | None, pdeathsig: bool
          ) -> None:  # pragma: no cover - runs in the child process (tested through it)
    """Run the rig server until stopped, until its parent dies, or on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the loop's to handle
    sigterm = _Sigterm()
    signal.signal(signal.SIGTERM, sigterm)
    if pdeathsig:    # Linux signals the death of the starting *thread*: only the main one's
        die_with_parent(parent_pid, signal.SIGTERM)   # and exits now if the parent is gone
    srv = _Server(conn, rig_kwargs, deadline_periods, seed, parent_pid, record, sigterm)
    reason = "error"
    try:
        reason = srv.run()
    except (EOFError, OSError) as exc:
        reason = f"pipe closed ({type(exc).__name__})"
    except Exception as exc:
        reason = f"error: {type(exc).__name__}: {exc}"
    finally:
        srv.close(reason)
        try:
            conn.close()
        except OSError:
            pass


def main(fd: int) -> None:  # pragma: no cover - the server process's entry point
    """Serve on the pipe end ``fd`` with the settings the parent sends first."""
    from multiprocessing.connection import Connection

    conn = Connection(fd)
    try:
        args = conn.recv()
    except (EOFError, OSError):
        os._exit(0)                             # the parent is gone before it said anything
    code = 0
    try:
        serve(conn, *args)
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        # the valves are safe and the record closed: leave now, not after the interpreter's
        # teardown of numpy & co (some 0.4 s), and never hang in it
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)

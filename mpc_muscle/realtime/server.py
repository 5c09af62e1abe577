"""The virtual rig served from its own process, with a device-side deadline.

A watchdog thread in the loop's process cannot act while that process is stopped (SIGSTOP,
swapping) or while an extension holds the GIL. A real rig puts the guarantee in the device: a
hardware timer closes the valves when no fresh command arrives in time. :class:`RigServer`
does the same for the virtual rig: the plant runs in a child process on the shared monotonic
clock (``time.perf_counter``, CLOCK_MONOTONIC on Linux), one plant step per period, and a
command is valid only for the period in which it arrives (``deadline_periods`` in general):
a period with no fresh command after the last one expired runs in the safe state, whatever
the loop's process is doing.

:class:`RemoteRigIO` is the loop-side device (the :class:`~.devices.IODevice` protocol over a
pipe). Usage::

    with RigServer(load_kg=3.5, Ts=0.01) as io:
        run = RealtimeLoop(io, controller, reference).run(500)
        report = io.report()       # commands the plant applied per period, expired periods
"""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any

from .._validate import positive_float, positive_int
from ..rig.measurement import Measurement
from ..valve_mode import ValveMode
from .clocks import MonotonicClock

__all__ = ["RemoteRigIO", "RigServer"]


def _serve(conn: Any, rig_kwargs: dict[str, Any], deadline_periods: int, seed: int | None
           ) -> None:  # pragma: no cover - runs in the child process (tested through it)
    from ..rig import VirtualRig

    rig = VirtualRig(**rig_kwargs)
    Ts = rig.Ts
    safe: Any = ValveMode.KEEP if rig.valves_kind == "onoff" else 0.0
    conn.send({"Ts": Ts, "safe": safe, "l_min": rig.params.l_min, "l_max": rig.params.l_max})
    t0: float | None = None
    j = 0
    cmd: Any = safe
    valid_until: int | None = None
    last = rig.reset(seed) if seed is not None else rig.reset()
    applied: list[Any] = []
    expired = writes = 0
    lapsed = False                               # the last command expired, none since
    while True:
        if t0 is not None:
            t_end = t0 + (j + 1) * Ts
            timeout = t_end - time.perf_counter()
            if timeout <= 0.0:                   # period j is over: run it
                c = cmd
                if valid_until is not None and j > valid_until:
                    c = cmd = safe               # the device's own deadline
                    valid_until = None
                    lapsed = True
                expired += lapsed
                applied.append(c)
                last = rig.step(c)
                j += 1
                continue
        else:
            timeout = None
        if not conn.poll(timeout):
            continue
        if t0 is not None and time.perf_counter() >= t0 + (j + 1) * Ts:
            continue                             # run the period that just ended first
        msg = conn.recv()
        op = msg[0]
        if op == "read":
            conn.send(last)
        elif op == "write":
            cmd, valid_until, lapsed = msg[1], j + deadline_periods - 1, False
            writes += 1
        elif op == "safe":
            cmd, valid_until, lapsed = safe, None, False
        elif op == "start":
            t0, j, cmd, valid_until, lapsed = float(msg[1]), 0, safe, None, False
            last = rig.reset(seed) if seed is not None else rig.reset()
            applied, expired, writes = [], 0, 0
            conn.send(last)
        elif op == "report":
            conn.send({"applied": list(applied), "expired_periods": expired, "writes": writes,
                       "period": j})
        elif op == "stop":
            conn.send({"applied": list(applied), "expired_periods": expired, "writes": writes,
                       "period": j})
            return


class RemoteRigIO:
    """Loop-side device talking to a :class:`RigServer` child process over a pipe.

    ``read()`` / ``write(command)`` / ``safe_state()`` / ``start(t0)`` of the
    :class:`~.devices.IODevice` protocol, plus ``report()`` (the commands the plant applied
    per period and the number of periods the server ran safe because the command expired).
    """

    def __init__(self, conn: Any, info: dict[str, Any], clock: Any) -> None:
        self._conn = conn
        self.Ts = float(info["Ts"])
        self.safe_command = info["safe"]
        self.end_stops = (float(info["l_min"]), float(info["l_max"]))
        self.y_range = (self.end_stops[0] - 10.0, self.end_stops[1] + 10.0)
        self.clock = clock

    def _reply(self, timeout: float) -> Any:
        if not self._conn.poll(timeout):
            raise OSError(f"the rig server did not answer within {timeout:g} s")
        return self._conn.recv()

    def start(self, t0: float) -> None:
        """Reset the plant with its period 0 starting at clock time ``t0`` [s]."""
        self._conn.send(("start", float(t0)))
        self._reply(60.0)

    def read(self) -> Measurement | None:
        """Return the plant's measurement at the start of the current period.

        ``OSError`` when the server does not answer within five periods (``5 Ts`` [s]): a read
        fault for the loop.
        """
        self._conn.send(("read",))
        m: Measurement | None = self._reply(5.0 * self.Ts)
        return m

    def write(self, command: Any) -> None:
        """Send the command for the current period (voltage [V] or ``ValveMode``)."""
        self._conn.send(("write", command))

    def safe_state(self) -> None:
        """Both valves closed from now on."""
        self._conn.send(("safe",))

    def report(self) -> dict[str, Any]:
        """Return ``applied`` (command per plant period), ``expired_periods``, ``writes``."""
        self._conn.send(("report",))
        out: dict[str, Any] = self._reply(10.0)
        return out


class RigServer:
    """Start a :class:`~mpc_muscle.rig.plant.VirtualRig` in a child process.

    A context manager returning the :class:`RemoteRigIO` device.

    Parameters
    ----------
    deadline_periods : int
        Periods a command stays valid, counting the one it arrives in (default 1).
    seed : int, optional
        Sensor-noise seed of the rig.
    clock : MonotonicClock, optional
        The loop's clock (wall clock; it must read ``time.perf_counter``).
    **rig_kwargs
        :class:`~mpc_muscle.rig.plant.VirtualRig` arguments (``load_kg``, ``Ts``, ``valves``,
        ...); plain data only (they are sent to the child).
    """

    def __init__(self, *, deadline_periods: int = 1, seed: int | None = None,
                 clock: MonotonicClock | None = None, **rig_kwargs: Any) -> None:
        self.deadline_periods = positive_int("deadline_periods", deadline_periods)
        if "Ts" in rig_kwargs:
            positive_float("Ts", rig_kwargs["Ts"], "s")
        self.rig_kwargs = rig_kwargs
        self.seed = seed
        self.clock = clock if clock is not None else MonotonicClock()
        self._proc: Any = None
        self._conn: Any = None
        self.io: RemoteRigIO | None = None
        self.final_report: dict[str, Any] | None = None

    def __enter__(self) -> RemoteRigIO:
        parent, child = mp.Pipe()
        self._proc = mp.get_context().Process(
            target=_serve, args=(child, self.rig_kwargs, self.deadline_periods, self.seed),
            name="mpc-muscle-rig-server", daemon=True)
        self._proc.start()
        child.close()
        if not parent.poll(60.0):
            self._proc.terminate()
            raise RuntimeError("the rig server process did not start within 60 s")
        info = parent.recv()
        self._conn = parent
        self.io = RemoteRigIO(parent, info, self.clock)
        return self.io

    def __exit__(self, *exc: Any) -> None:
        try:
            if self._conn is not None:
                self._conn.send(("safe",))
                self._conn.send(("stop",))
                if self._conn.poll(5.0):
                    self.final_report = self._conn.recv()
        except (OSError, EOFError):
            pass
        finally:
            if self._proc is not None:
                self._proc.join(timeout=5.0)
                if self._proc.is_alive():
                    self._proc.terminate()
            self.clock.close()


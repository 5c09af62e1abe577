"""Clocks for the real-time loop: the wall clock with a watchdog thread, and a simulated clock.

Both offer (the :class:`Clock` protocol) ``now()``, ``sleep_until(t)``, ``arm(t, fn)`` /
``disarm()`` (call ``fn`` at time ``t`` unless disarmed) and ``close()``.
:class:`SimulatedClock` moves only when told to, so a run in simulated time is fast and
deterministic; ``advance(dt)`` stands for computation time
and ``stall(dt)`` for the whole process stopping (the watchdog cannot fire during a stall).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from .._validate import finite_float

__all__ = ["Clock", "MonotonicClock", "SimulatedClock"]


@runtime_checkable
class Clock(Protocol):
    """What the loop needs of a clock (both clocks here; times in seconds)."""

    def now(self) -> float:
        """Return the current time [s]."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return at time ``t`` [s] (at once if it has passed)."""
        ...

    def arm(self, t: float, fn: Callable[[], None]) -> None:
        """Call ``fn()`` at time ``t`` [s] unless :meth:`disarm` comes first."""
        ...

    def disarm(self) -> None:
        """Cancel the armed call, if any."""
        ...

    def close(self) -> None:
        """Release the clock's resources (its watchdog thread)."""
        ...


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
        """Cancel the armed watchdog alarm, if any."""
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
        """Return the current simulated time [s]."""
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

    def stall(self, dt: float) -> None:
        """Let ``dt`` seconds pass with the whole process stopped (``>= 0``).

        Unlike :meth:`advance`, an armed watchdog alarm does *not* fire: a stopped process
        (SIGSTOP, swapping, an extension holding the GIL) runs none of its threads. It fires
        late, when the process resumes (the next ``advance`` or ``sleep_until``).
        """
        self._t += finite_float("dt", dt, "s", lo=0.0)

    def sleep_until(self, t: float) -> None:
        """Advance the time to ``t`` [s], firing an armed alarm that is due by then.

        If ``t`` has passed already the time stays, and an alarm already due (one that came
        due during a :meth:`stall`) fires now.
        """
        if t > self._t:
            self.advance(t - self._t)
        elif self._alarm is not None and self._alarm[0] <= self._t:
            self.advance(0.0)

    def arm(self, t: float, fn: Callable[[], None]) -> None:
        """Call ``fn()`` when the time passes ``t`` [s] unless disarmed (one alarm at a time)."""
        self._alarm = (t, fn)

    def disarm(self) -> None:
        """Cancel the armed alarm, if any."""
        self._alarm = None

    def close(self) -> None:
        """Cancel the armed alarm (there is no thread to stop)."""
        self._alarm = None

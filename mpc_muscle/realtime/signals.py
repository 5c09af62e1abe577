"""Stop signals for the real-time loop: SIGTERM is handled like Ctrl-C.

While :meth:`~.loop.RealtimeLoop.run` runs in the main thread, SIGTERM and SIGINT (each only
where its handler is Python's default: SIGTERM would kill the process without the safe state,
SIGINT raise ``KeyboardInterrupt`` in the middle of a device call) are caught by
:class:`StopSignals`: the first one ends the run at the next period boundary -- safe state,
summary line (``stop_reason`` the signal's name), log closed -- and then
:class:`LoopInterrupted` is raised with the run's record; a second one raises it at once (a
controller that never returns cannot hold the process).
"""

from __future__ import annotations

import signal
import threading
from typing import Any

__all__ = ["LoopInterrupted", "StopSignals"]


class LoopInterrupted(KeyboardInterrupt):
    """A run ended by a signal (a ``KeyboardInterrupt``, so it is handled like Ctrl-C).

    Attributes
    ----------
    signal : str
        ``"SIGTERM"`` or ``"SIGINT"``.
    run : RealtimeRun or None
        The record of the run up to the signal (None when raised at once, by a second one).
    """

    def __init__(self, signal_name: str, run: Any = None) -> None:
        super().__init__(signal_name)
        self.signal = signal_name
        self.run = run


class StopSignals:
    """Catch SIGTERM / SIGINT while installed (module docs); ``received`` names the first."""

    def __init__(self) -> None:
        self.received = ""
        #: the run is ending: a signal now is recorded, never raised (the summary comes first)
        self.closing = False
        self._old: dict[int, Any] = {}

    def install(self) -> StopSignals:
        """Take over the signals whose handlers are the defaults (main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            return self
        for sig, default in ((signal.SIGTERM, signal.SIG_DFL),
                             (signal.SIGINT, signal.default_int_handler)):
            if signal.getsignal(sig) is default:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.received and not self.closing:
            raise LoopInterrupted(name)           # the second one: now
        self.received = self.received or name

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        self._old.clear()

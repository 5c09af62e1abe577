"""Child processes that die with their parent.

:func:`die_with_parent` is the first call of a worker process (a sweep worker, a server): on
Linux the kernel sends the child a signal when its parent dies (``prctl(PR_SET_PDEATHSIG)``
through :mod:`ctypes`, race-free against a parent that died before the call); elsewhere a
daemon thread polls ``os.getppid()`` and ends the process once the parent is gone. Either way
a child never outlives its parent by more than the poll period, whatever it is doing (a
blocked read of a FIFO included, on Linux). Linux counts the *thread* that started the child as
its parent: start children from a thread that outlives them (a sweep starts its workers from
the thread that runs it).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["POLL_PERIOD", "die_with_parent"]

#: how often the fallback thread looks for its parent [s]
POLL_PERIOD = 0.5
#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``
_PR_SET_PDEATHSIG = 1


def _pdeathsig(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent dies; whether it took."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, period: float) -> None:  # pragma: no cover - the fallback's thread
    while os.getppid() == parent:
        time.sleep(period)
    os._exit(1)


def die_with_parent(parent_pid: int, signum: int = signal.SIGKILL,
                    period: float = POLL_PERIOD) -> str:
    """End this process when the process ``parent_pid`` (its parent) ends.

    Parameters
    ----------
    parent_pid : int
        The parent's pid as the parent saw it (``os.getpid()`` there, passed to the child):
        if the parent already died, this process is now someone else's child and ends at once.
    signum : int
        Signal the kernel sends on the parent's death (Linux; default ``SIGKILL``: nothing
        in the child can delay it). A child that must clean up (close its valves) asks for
        ``SIGTERM`` and handles it.
    period : float
        Poll period of the fallback thread [s] (systems without ``PR_SET_PDEATHSIG``).

    Returns
    -------
    str
        ``"pdeathsig"`` or ``"poll"``: how the parent is watched.
    """
    how = "pdeathsig" if _pdeathsig(signum) else "poll"
    if os.getppid() != parent_pid:   # died before the kernel was asked
        os._exit(1)
    if how == "poll":
        threading.Thread(target=_watch, args=(parent_pid, float(period)), daemon=True,
                         name="mpc-muscle-parent-watch").start()
    return how

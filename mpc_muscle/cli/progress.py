"""Progress indication of the long verbs, on stderr.

Shown only when stderr is a terminal and neither ``--quiet`` nor ``--no-progress`` was given
(:func:`enabled`). Work with a known count gets a tqdm bar (:func:`counting`, and
:func:`run_ticker` for ``compare``); work without one (a fit, a study) gets a line with the
elapsed time (:class:`Elapsed`). tqdm is imported only when a bar is shown.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["Elapsed", "counting", "enabled", "run_ticker"]


def enabled(args: argparse.Namespace) -> bool:
    """Return whether to show progress: stderr is a TTY and no ``--quiet`` / ``--no-progress``."""
    if getattr(args, "no_progress", False) or getattr(args, "global_quiet", False):
        return False
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(isatty and isatty())


@contextlib.contextmanager
def counting(total: int, desc: str, unit: str, on: bool) -> Iterator[Any]:
    """Yield a tqdm bar of ``total`` steps on stderr (a no-op object when ``on`` is false)."""
    if not on or total <= 0:
        yield _NoBar()
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
               leave=False)
    try:
        yield bar
    finally:
        bar.close()


class _NoBar:
    def update(self, n: int = 1) -> None:
        """Do nothing (progress is off)."""

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Do nothing (progress is off)."""


def run_ticker(bar: Any) -> Any:
    """Return a ``progress(name, load_kg)`` callback that ticks ``bar`` once per run.

    For :func:`~mpc_muscle.experiments.compare`'s ``progress`` argument.
    """
    def tick(name: str, load: float) -> None:
        bar.set_postfix_str(f"{name}, {load:g} kg")
        bar.update(1)
    return tick


class _ClearingWriter:
    """Stand-in for ``sys.stdout``: clears the indicator line, writes, redraws it."""

    def __init__(self, out: Any, bar: Any, lock: threading.Lock) -> None:
        self._out, self._bar, self._lock = out, bar, lock
        self.partial = False  # a line is half written: the indicator stays away

    def write(self, text: str) -> int:
        """Write ``text`` to the real stdout with the indicator out of the way."""
        if not text:
            return 0
        with self._lock:
            if not self.partial:
                self._bar.clear()
            n = int(self._out.write(text))
            self._out.flush()
            self.partial = not text.endswith("\n")
            if not self.partial:
                self._bar.refresh()
        return n

    def flush(self) -> None:
        """Flush the real stdout."""
        self._out.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._out, name)


class Elapsed:
    """Context manager: a line ``DESC: elapsed`` on stderr, redrawn every 0.25 s.

    For work whose length is unknown (fits, studies). While it runs, the block's ``print``
    output clears the indicator first, so printed lines and the indicator do not mix.
    """

    def __init__(self, desc: str, on: bool) -> None:
        self.desc, self.on = desc, on
        self._bar: Any = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._writer: _ClearingWriter | None = None
        self._redirect: contextlib.ExitStack | None = None

    def __enter__(self) -> Elapsed:
        if not self.on:
            return self
        from tqdm.auto import tqdm

        self._bar = tqdm(total=None, desc=self.desc, file=sys.stderr, leave=False,
                         bar_format="{desc}: {elapsed}")
        self._writer = _ClearingWriter(sys.stdout, self._bar, self._lock)
        self._redirect = contextlib.ExitStack()
        self._redirect.enter_context(contextlib.redirect_stdout(
            self._writer))  # type: ignore[type-var, unused-ignore]  # needed by mypy 1.12
        self._thread = threading.Thread(target=self._tick, name="mpc-muscle-progress",
                                        daemon=True)
        self._thread.start()
        return self

    def _tick(self) -> None:
        while not self._stop.wait(0.25):
            with self._lock:
                if self._writer is None or not self._writer.partial:
                    self._bar.refresh()

    def __exit__(self, *exc: object) -> None:
        if self._bar is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._redirect is not None:
            self._redirect.close()
        self._bar.close()

"""Children die with their parent: both ways of :func:`mpc_muscle._lifeline.die_with_parent`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to watch the child")

#: the middle process starts a child that arms the lifeline and then blocks (a FIFO read),
#: prints the child's pid, and waits to be killed
MIDDLE = textwrap.dedent("""
    import subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1]])
    print(child.pid, flush=True)
    time.sleep(600)
""")
CHILD = textwrap.dedent("""
    import os, sys
    import mpc_muscle._lifeline as lifeline
    if {poll}:
        lifeline._pdeathsig = lambda signum: False      # a system without PR_SET_PDEATHSIG
    assert lifeline.die_with_parent(os.getppid(), period=0.1) == {how!r}
    open({armed!r}, "w").close()                        # armed: the test may kill the parent
    open({fifo!r}).read()                               # blocks: nobody writes it
""")


def _state(pid: int) -> str:
    """The process's state letter in /proc (``S`` sleeping, ``Z`` zombie); ``""``: gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat[stat.rindex(")") + 2:].split()[0]


def _alive(pid: int) -> bool:
    return _state(pid) not in ("", "Z")


@pytest.mark.parametrize("poll", [False, True], ids=["pdeathsig", "poll"])
def test_a_child_ends_when_its_parent_is_killed(tmp_path, poll):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    armed = tmp_path / "armed"
    code = CHILD.format(poll=poll, how="poll" if poll else "pdeathsig", fifo=str(fifo),
                        armed=str(armed))
    middle = subprocess.Popen([sys.executable, "-c", MIDDLE, code], stdout=subprocess.PIPE,
                              text=True)
    child = int(middle.stdout.readline())
    try:
        t0 = time.monotonic()     # armed, then blocked in the FIFO read (a loaded machine: slow)
        while not (armed.exists() and _state(child) == "S") and time.monotonic() - t0 < 60:
            time.sleep(0.02)
        assert armed.exists(), "the child did not arm its lifeline within 60 s"
        assert _state(child) == "S", "the child is not blocked in the FIFO read"
        os.kill(middle.pid, signal.SIGKILL)
        middle.wait(timeout=10)
        t0 = time.monotonic()
        while _alive(child) and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        assert not _alive(child), "the child outlived its killed parent by 10 s"
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
        if middle.poll() is None:
            middle.kill()
            middle.wait()
        middle.stdout.close()

"""The rig server in its own process: its pipe protocol under stalls, and its lifetime.

Real processes throughout: the server is stopped with SIGSTOP and resumed with SIGCONT, and
the loop's own process is killed with SIGKILL / SIGTERM.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.campaign.served import ReadLog
from mpc_muscle.realtime import RealtimeLoop, RigServer
from mpc_muscle.references import thesis_sine

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="POSIX signals")

Ts = 0.01


def _stop_server(pid, after, hold):
    """SIGSTOP the server ``after`` s from now for ``hold`` s, from a thread."""
    def run():
        time.sleep(after)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(hold)
        os.kill(pid, signal.SIGCONT)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _tracking(run, reference, lo, hi):
    """Mean |r - y| [mm] over the controlled periods with ``lo <= k Ts < hi`` [s]."""
    ks = np.array([k for k, s in zip(run.k.tolist(), run.state, strict=True) if s == "run"
                   and lo <= k * Ts < hi])
    i = np.searchsorted(run.k, ks)
    return float(np.mean(np.abs(reference(ks * Ts) - run.measured[i])))


# the 1 s stop takes ~10 s (the stop, the stale faults, the recovery): slow; 0.12 s stays
@pytest.mark.parametrize("hold", [0.12, pytest.param(1.0, marks=pytest.mark.slow)])
def test_a_stopped_server_never_feeds_the_loop_old_samples(hold):
    # issue 23 item 1: the server stopped for > 5 periods; the replies that timed out stayed
    # queued in the pipe, so every later measurement was several periods old (no fault) and
    # report() returned a Measurement. Before the fix: 384 (hold 0.12 s) / 278 (1.0 s)
    # controlled periods on samples up to 2 / 19 periods old, |r - y| after 1.5 / 11.6 mm.
    reference = thesis_sine(0.0)
    server = RigServer(Ts=Ts, seed=1)
    with server as remote:
        io = ReadLog(remote)
        loop = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=Ts), reference, clock=server.clock,
                            saturation_timeout=None, stuck_samples=None)
        th = _stop_server(server.pid, after=4.0, hold=hold)     # 12 / 100 periods
        run = loop.run(800)
        th.join()
        report = remote.report()
    assert isinstance(report, dict), report
    assert isinstance(server.final_report, dict), report
    executed = [i for i, s in enumerate(run.state) if s != "skipped"]
    assert len(executed) == len(io.reads)
    old = []
    for i, (_, m) in zip(executed, io.reads, strict=True):
        if run.state[i] != "run":
            continue
        assert m is not None
        assert run.measured[i] == m.displacement
        js = round(m.t / Ts)                        # the sample's period on the plant
        if js < run.k[i]:
            old.append((int(run.k[i]), int(run.k[i]) - js))
    assert not old, f"controlled on samples older than one period (k, age): {old[:5]}"
    assert "stale" in run.fault_counts(), run.fault_counts()
    # the plant ran safe in every period the loop had no fresh sample for, and while it
    # recovered (an overrun whose write went out in time may have acted in its own period)
    applied = report["applied"]
    unsafe = [int(k) for k, s, why in zip(run.k, run.state, run.reason, strict=True)
              if (s == "recover" or why in ("stale", "read_error")) and k < len(applied)]
    driven = [(k, run.state[k], run.reason[k], applied[k]) for k in unsafe if applied[k] != 0.0]
    assert len(unsafe) >= 3, driven
    assert not driven, driven
    # under control again after the stop (a loaded machine may add overruns later)
    assert any(k > 400 + round(hold / Ts) for _, k in run.recoveries), run.recoveries
    before = _tracking(run, reference, 3.0, 4.0)        # the PI has converged by 3 s
    after = _tracking(run, reference, 6.0, 8.0)
    print(f"mean |r - y| before the stop {before:.3f} mm, after {after:.3f} mm (a figure: "
          "wall-clock tracking depends on the machine's load)")


def test_late_writes_are_dropped_and_late_replies_discarded():
    # the protocol under a stopped server: a write queued behind the stop is for a period that
    # is over when the server resumes (dropped, not applied to a later period); a read during
    # the stop is a StaleMeasurement, and its reply, when it comes, is not taken for the next
    from mpc_muscle.realtime.devices import StaleMeasurement

    server = RigServer(Ts=0.02, seed=1)
    with server as io:
        io.start(time.perf_counter())
        time.sleep(0.03)
        os.kill(server.pid, signal.SIGSTOP)
        try:
            io.write(10.0)                         # sent for period 1, queued in the pipe
            with pytest.raises(StaleMeasurement):
                io.read()
            with pytest.raises(OSError, match="not answered"):
                io.write(10.0)                     # not even sent while the read is unanswered
            time.sleep(0.1)                        # five periods
        finally:
            os.kill(server.pid, signal.SIGCONT)
        m = io.read()
        k = math.floor((time.perf_counter() - io.sample_time_origin) / 0.02)
        assert k - 1 <= round(m.t / 0.02) <= k    # this period's sample, not the late reply
        rep = io.report()
    assert io.late_replies == 1
    assert io.stale_reads == 1
    assert rep["late_writes"] == 1
    assert rep["writes"] == 0
    assert all(c == 0.0 for c in rep["applied"])
    assert server.final_report["late_writes"] == 1


# -- the server's lifetime: it ends with the loop's process -------------------------------------
_LOOP = """
import os, sys, threading, time
import mpc_muscle as mm
from mpc_muscle.realtime import RealtimeLoop, RigServer

def main(log, record):
    server = RigServer(Ts=0.01, seed=1, record=record)
    with server as io:
        print(server.pid, flush=True)
        if sys.argv[3] == "fork":       # a child holding our end of the pipe: no end-of-file
            pid = os.fork()
            if pid == 0:
                time.sleep(60)
                os._exit(0)
            print(pid, flush=True)
        RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=server.clock,
                     log=log).run(6000)

if sys.argv[3] == "main":
    main(*sys.argv[1:3])
else:   # started from a thread: no PR_SET_PDEATHSIG; end-of-file and getppid remain
    th = threading.Thread(target=main, args=sys.argv[1:3])
    th.start()
    th.join()
"""


def _gone(pid):
    """Whether process ``pid`` has exited (a zombie nobody reaps counts as exited)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def _lines(path):
    import json

    with open(path) as f:
        return [json.loads(x) for x in f if x.endswith("\n")]


def _loop_process(tmp_path, thread="main"):
    """Start a process running a served loop; return it, the server's pid, log and record."""
    import subprocess
    import sys

    log, record = tmp_path / "loop.jsonl", tmp_path / "server.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", _LOOP, str(log), str(record), thread],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline())
    holder = int(proc.stdout.readline()) if thread == "fork" else None
    t = time.perf_counter()
    while not (log.exists() and len(_lines(log)) > 50):      # half a second under control
        assert time.perf_counter() - t < 60, proc.stderr.read()
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    return proc, pid, log, record, holder


def _time_to_exit(pid, limit=10.0):
    t = time.perf_counter()
    while not _gone(pid) and time.perf_counter() - t < limit:
        time.sleep(0.005)
    return time.perf_counter() - t


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads /proc")
@pytest.mark.parametrize("thread", ["main", "worker", "fork"])
def test_the_server_exits_when_the_loop_process_is_killed(tmp_path, thread):
    # issue 23 item 9: SIGKILL of the loop's process left the server running for ever with
    # parent 1 (it had inherited the loop's end of the pipe, so it never saw end-of-file).
    # Before the fix: still running 10 s later, its last command 10 V. Each way out: end-of-
    # file or PR_SET_PDEATHSIG (main thread), end-of-file (worker thread), getppid (worker
    # thread, and a forked child of the loop's process holding the pipe open)
    proc, pid, _, record, holder = _loop_process(tmp_path, thread)
    proc.kill()
    proc.wait()
    proc.stdout.close()                 # not read to the end: a forked holder keeps them open
    proc.stderr.close()
    try:
        dt = _time_to_exit(pid)
    finally:
        if holder is not None:
            os.kill(holder, signal.SIGKILL)
    print(f"server gone {dt * 1e3:.1f} ms after SIGKILL of its parent ({thread})")
    assert _gone(pid), "the rig server outlived its parent"
    assert dt < 1.0
    end = _lines(record)[-1]
    assert end["type"] == "end", end
    assert end["command"] == 0.0, end
    # whichever the server sees first (the kernel closes the dead process's files before it
    # signals); with the pipe held open only getppid remains
    parent = f"parent {proc.pid} exited"
    reason = {"main": ("SIGTERM", "pipe closed", parent), "worker": ("pipe closed", parent),
              "fork": (parent,)}
    assert end["reason"].startswith(reason[thread]), end


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads /proc")
def test_sigterm_of_the_loop_process_is_handled_like_ctrl_c(tmp_path):
    # issue 23 item 9: SIGTERM killed the loop's process without the safe state or the summary
    # line (the log ended on a 10 V step), and left the server running
    proc, pid, log, record, _ = _loop_process(tmp_path)
    t = time.perf_counter()
    proc.terminate()
    _, stderr = proc.communicate(timeout=30)      # reaps it and closes its pipes
    t_loop = time.perf_counter() - t
    dt = _time_to_exit(pid)
    print(f"loop's process ended {t_loop * 1e3:.0f} ms after SIGTERM, server gone "
          f"{dt * 1e3:.1f} ms after that")
    assert _gone(pid)
    assert dt < 1.0
    lines = _lines(log)
    assert lines[-1]["type"] == "summary", lines[-1]
    assert lines[-1]["stopped"]
    assert lines[-1]["stop_reason"] == "SIGTERM"
    end = _lines(record)[-1]
    assert end["type"] == "end", end
    assert end["reason"] == "stopped by the loop", end
    assert end["held"] == 0.0
    assert end["command"] == 0.0
    assert "KeyboardInterrupt" in stderr or proc.returncode != 0

"""The fixed-rate loop: schedule, logging, fault policy, recovery, watchdog, RigIO timing."""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.realtime import (
    MonotonicClock,
    RealtimeLoop,
    RigIO,
    SimulatedClock,
)


class _ScriptedIO:
    """RigIO wrapper returning bad readings in chosen periods; records every action."""

    def __init__(self, io, bad):
        self.io, self.bad, self.Ts, self.clock = io, bad, io.Ts, io.clock
        self.y_range = io.y_range
        self.actions = []
        self._t0 = 0.0

    def _j(self):
        return math.floor((self.clock.now() - self._t0) / self.Ts + 1e-9)

    def start(self, t0):
        self._t0 = t0
        self.io.start(t0)

    def read(self):
        m = self.io.read()
        b = self.bad.get(self._j())
        if b == "none":
            return None
        if b is not None:
            return replace(m, displacement=b)
        return m

    def write(self, u):
        self.actions.append((self._j(), "write", u))
        self.io.write(u)

    def safe_state(self):
        self.actions.append((self._j(), "safe", None))
        self.io.safe_state()


def _sim_loop(bad=None, ctrl=None, Ts=0.01, **kw):
    clock = SimulatedClock()
    rig = mm.VirtualRig(Ts=Ts, valves=kw.pop("valves", "proportional"))
    io = _ScriptedIO(RigIO(rig, clock, seed=1), bad or {})
    ctrl = ctrl or mm.PI(kp=0.65, ki=12.12, Ts=Ts)
    return RealtimeLoop(io, ctrl, 90.0, clock=clock, **kw), io, clock


def test_schedule_absolute_deadlines_simulated():
    clock = SimulatedClock(t0=123.456)
    wakes = []
    loop = RealtimeLoop(RigIO(mm.VirtualRig(Ts=0.01), clock), mm.PI(kp=0.65, ki=12.12, Ts=0.01),
                        90.0, clock=clock)
    orig = clock.sleep_until

    def spy(t):
        orig(t)
        wakes.append(clock.now())
    clock.sleep_until = spy
    run = loop.run(5000)
    t0 = wakes[0]
    k = np.arange(len(wakes))
    # deadline k = t0 + k Ts exactly (no accumulation of per-period rounding)
    np.testing.assert_allclose(np.array(wakes) - t0, k * 0.01, rtol=0, atol=1e-9)
    assert run.k.size == 5000
    assert run.overruns == 0
    assert run.skipped == 0
    np.testing.assert_array_equal(run.lateness, 0.0)


class _Stamped:
    """A device noting when the loop's thread calls it (perf_counter: the wall clock's base)."""

    def __init__(self, io):
        self.io, self.calls, self._main = io, [], threading.get_ident()

    def __getattr__(self, name):      # Ts, clock, y_range, start, sample_time_origin ...
        return getattr(self.io, name)

    def _note(self, what):
        if threading.get_ident() == self._main:     # not a watchdog's safe state
            self.calls.append((what, time.perf_counter()))

    def read(self):
        self._note("read")
        return self.io.read()

    def write(self, u):
        self._note("act")
        self.io.write(u)

    def safe_state(self):
        self._note("act")
        self.io.safe_state()


class _StampedClock(MonotonicClock):
    """The wall clock, noting each sleep: (target, called, returned) [s]."""

    def __init__(self):
        super().__init__()
        self.sleeps = []

    def sleep_until(self, t):
        called = time.perf_counter()
        super().sleep_until(t)
        self.sleeps.append((t, called, time.perf_counter()))


def _abs_range(lo, hi):
    """Smallest and largest |x| for x in [lo, hi] (elementwise)."""
    small = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return small, np.maximum(np.abs(lo), np.abs(hi))


def test_wall_clock_no_drift_and_deadline_stats_match_the_observed_times():
    # On the wall clock, the loop's record and its deadline statistics are checked against
    # times taken outside the loop: when each sleep was asked for and returned, when the device
    # was read and written. Every period's true wake time lies between the sleep's return and
    # the read, its finish between the write and the next sleep. These are orderings, not
    # tolerances (EPS only absorbs float rounding of clock values near 1e5 s), so they hold
    # on a busy machine too.
    EPS = 1e-9
    Ts, n = 0.01, 200
    clock = _StampedClock()
    io = _Stamped(RigIO(mm.VirtualRig(Ts=Ts), clock, seed=1))
    try:
        run = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=Ts), 90.0, clock=clock).run(n)
    finally:
        clock.close()
    np.testing.assert_array_equal(run.k, np.arange(n))
    np.testing.assert_allclose(run.deadline, run.k * Ts)
    assert np.all(run.lateness >= 0.0)
    assert np.all(np.isfinite(run.command))
    assert np.all(np.abs(run.command) <= 10.0)
    ex = np.array([s != "skipped" for s in run.state])
    k = run.k[ex]
    m = k.size
    target, called, woke = (np.array(v) for v in zip(*clock.sleeps[:m], strict=True))
    reads = np.array([t for what, t in io.calls if what == "read"])
    assert reads.size == m                             # one read per executed period
    acts = [t for what, t in io.calls if what == "act"]
    act = np.array([min(t for t in acts if t >= r) for r in reads])   # first act after read
    done_by = np.append(called[1:], acts[-1])          # next sleep (the last: the final safe state)
    # no drift: every sleep aims at t0 + j Ts on the absolute grid and never returns early
    t0 = target[0]
    j = np.round((target - t0) / Ts)
    np.testing.assert_allclose(target - t0, j * Ts, rtol=0, atol=EPS)
    assert np.all(woke >= target - EPS)
    assert np.all(j <= k)
    assert np.all(j[1:] > k[:-1])
    dl = t0 + k * Ts
    wake = dl + run.lateness[ex]                       # the loop's own wake time
    assert np.all(woke - EPS <= wake)
    assert np.all(wake <= reads + EPS)
    # each period's write came before its write deadline (budget 1: the period), or the loop
    # called it an overrun
    over = np.array([r == "overrun" for r in run.reason])[ex]
    faulted = np.array([s == "fault" for s in run.state])[ex]
    assert np.all((act <= dl + Ts + EPS) | faulted)
    assert np.all(done_by[over] > dl[over] + Ts - EPS)
    # the statistics from the brackets: lateness of every period (a skipped one woke with the
    # next executed period), compute and finish time of the executed ones
    nxt = np.searchsorted(np.flatnonzero(ex), np.arange(n))    # executed index at or after
    lo_late = woke[nxt] - (t0 + run.k * Ts)
    hi_late = reads[nxt] - (t0 + run.k * Ts)
    lo_comp, hi_comp = act - reads, done_by - woke
    lo_fin, hi_fin = lo_late.copy(), hi_late.copy()
    lo_fin[ex], hi_fin[ex] = act - dl, done_by - dl
    d = run.deadline_stats()
    assert d["steps"] == m
    assert d["skipped"] == run.skipped == n - m
    assert d["overruns"] >= int(np.count_nonzero([r == "overrun" for r in run.reason]))
    for key, f, lo, hi in [("lateness_max", np.max, lo_late, hi_late),
                           ("lateness_mean", np.mean, lo_late, hi_late),
                           ("lateness_p99", lambda x: np.percentile(x, 99), lo_late, hi_late),
                           ("compute_max", np.max, lo_comp, hi_comp),
                           ("compute_median", np.median, lo_comp, hi_comp)]:
        assert f(lo) - EPS <= d[key] <= f(hi) + EPS, (key, f(lo), d[key], f(hi))
    worst = (max(0.0, lo_fin.max() - Ts), max(0.0, hi_fin.max() - Ts))
    assert worst[0] - EPS <= d["worst_overrun"] <= worst[1] + EPS
    # jitter: |wake_{i+1} - wake_i - Ts| over consecutive executed periods away from overruns
    ok = (np.diff(k) == 1) & ~over[:-1] & ~over[1:]
    if over.size > 2:
        ok[1:] &= ~over[:-2]
    small, large = _abs_range((woke[1:] - reads[:-1] - Ts)[ok], (reads[1:] - woke[:-1] - Ts)[ok])
    if ok.any():
        assert small.max() - EPS <= d["jitter_max"] <= large.max() + EPS
    assert 0.0 <= d["jitter_std"] <= d["jitter_max"]


@pytest.mark.parametrize(("bad", "reason"), [
    (math.nan, "nonfinite"), (math.inf, "nonfinite"), (-math.inf, "nonfinite"),
    ("none", "missing"), (1e4, "out_of_range"), (-1e4, "out_of_range"),
])
def test_measurement_fault_safe_state_same_period(bad, reason):
    loop, io, _ = _sim_loop({50: bad})
    run = loop.run(100)
    i = int(np.flatnonzero(run.k == 50)[0])
    assert run.state[i] == "fault"
    assert run.reason[i] == reason
    assert (50, "safe", None) in io.actions
    assert not any(j == 50 and a == "write" for j, a, _ in io.actions)
    assert [f.kind for f in run.faults] == [reason]
    assert run.faults[0].safe_after == 0
    # the plant applied 0 V over period 50
    assert io.io.plant.state is not None
    assert run.command[i] == 0.0


def test_recovery_after_n_good_samples_resets_controller():
    ctrl = mm.PI(kp=0.65, ki=12.12, Ts=0.01)
    resets = []
    orig = ctrl.reset
    ctrl.reset = lambda: (resets.append(1), orig())
    loop, _io, _ = _sim_loop({50: math.nan, 51: math.nan}, ctrl=ctrl, recover_after=3)
    run = loop.run(80)
    st = dict(zip(run.k.tolist(), run.state, strict=True))
    assert st[50] == st[51] == "fault"
    assert st[52] == st[53] == "recover"
    assert st[54] == "run"
    assert run.recoveries == [(52, 54)]
    assert len(resets) == 2  # at start and on recovery


def test_jump_and_stale_detection():
    loop, _io, _ = _sim_loop()
    run = loop.run(60)
    y = run.measured[40]
    loop2, _, _ = _sim_loop({40: y + 60.0})
    assert loop2.run(60).reason[40] == "jump"
    # a frozen sample (same time stamp) is "stale"
    loop3, io3, _ = _sim_loop()
    frozen = {}
    orig = io3.read

    def read():
        m = orig()
        j = io3._j()
        if j == 30:
            frozen["m"] = m
        return frozen["m"] if j in (31, 32) else m
    io3.read = read
    run3 = loop3.run(60)
    assert run3.reason[31] == run3.reason[32] == "stale"


class _Boom(mm.PI):
    def __init__(self, when, **kw):
        super().__init__(**kw)
        self.when, self.n = when, 0

    def step(self, y, r):
        self.n += 1
        if self.n in self.when:
            raise RuntimeError("boom")
        return super().step(y, r)


def test_controller_exception_hold_last_and_retry():
    loop, io, _ = _sim_loop(ctrl=_Boom({20}, kp=0.65, ki=12.12, Ts=0.01))
    run = loop.run(40)
    assert run.reason[19] == "controller_exception"
    assert run.state[19] == "fault"
    # retry: reset and call again in the same period; the second call works
    loop, io, _ = _sim_loop(ctrl=_Boom({20}, kp=0.65, ki=12.12, Ts=0.01), on_fault="retry")
    run = loop.run(40)
    assert run.state[19] == "retried"
    assert run.faults[0].retried
    assert (19, "safe", None) in io.actions
    assert (19, "write") in [a[:2] for a in io.actions]


def test_stop_policy_ends_in_safe_state():
    loop, io, _ = _sim_loop({30: math.nan}, on_fault="stop")
    run = loop.run(100)
    assert run.stopped
    assert run.stop_reason == "nonfinite"
    assert run.k[-1] == 30
    assert io.actions[-1][1] == "safe"


def test_solver_failure_forces_safe_state():
    from mpc_muscle.campaign import SOLVER_FAILURE
    from mpc_muscle.references import Rectangle

    clock = SimulatedClock()
    ctrl = SOLVER_FAILURE["MPC-osqp"]()     # OSQP at max_iter = 1 and no exact completion
    io = _ScriptedIO(RigIO(mm.VirtualRig(Ts=0.1), clock), {})
    run = RealtimeLoop(io, ctrl, Rectangle(low=40.0, high=140.0, period=5.0),
                       clock=clock).run(150)
    fb = [f for f in run.faults if f.kind == "solver_fallback"]
    assert fb
    assert all(f.safe_after == 0 for f in fb)
    for f in fb:
        assert (f.k, "safe", None) in io.actions
        assert not any(j == f.k and a == "write" for j, a, _ in io.actions)


class _Slow(mm.PI):
    def __init__(self, clock, when, **kw):
        super().__init__(**kw)
        self.clock, self.when, self.n = clock, when, 0

    def step(self, y, r):
        self.n += 1
        if self.n in self.when:
            self.clock.advance(1.5 * self.Ts)
        return super().step(y, r)


def test_overrun_watchdog_simulated():
    clock = SimulatedClock()
    rig = mm.VirtualRig(Ts=0.01)
    io = _ScriptedIO(RigIO(rig, clock), {})
    run = RealtimeLoop(io, _Slow(clock, {10}, kp=0.65, ki=12.12, Ts=0.01), 90.0,
                       clock=clock).run(40)
    ov = [f for f in run.faults if f.kind == "overrun"]
    assert len(ov) == 1
    assert ov[0].k == 9
    assert ov[0].safe_after == 1
    # the watchdog commanded the safe state at the end of period 9 (= start of 10)
    assert (10, "safe", None) in io.actions
    assert not any(j == 10 and a == "write" for j, a, _ in io.actions)
    assert run.deadline_stats()["worst_overrun"] == pytest.approx(0.005, abs=1e-9)


def test_overrun_watchdog_wall_clock():
    clock = MonotonicClock()
    import time

    class Hang(mm.PI):
        n, hung_in = 0, None

        def step(self, y, r):
            Hang.n += 1
            if Hang.n == 5:         # the fifth call: period 4, or later on a busy machine
                Hang.hung_in = io.period
                time.sleep(0.03)
            return super().step(y, r)
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)
    try:
        run = RealtimeLoop(io, Hang(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock).run(20)
    finally:
        clock.close()
    ov = [f for f in run.faults if f.kind == "overrun"]
    assert Hang.hung_in is not None
    assert any(f.k == Hang.hung_in for f in ov)
    assert io.safe_writes >= 1


def test_rigio_zero_order_hold_and_late_write():
    clock = SimulatedClock()
    rig = mm.VirtualRig(Ts=0.1)
    io = RigIO(rig, clock)
    io.start(0.0)
    m0 = io.read()
    assert m0.t == 0.0
    assert io.period == 0
    io.write(5.0)
    clock.advance(0.25)  # 2.5 periods pass
    m = io.read()
    assert io.period == 2
    assert m.t == pytest.approx(0.2)
    io.safe_state()
    assert io.command == 0.0
    assert RigIO(mm.VirtualRig(valves="onoff"), clock).safe_command is mm.ValveMode.KEEP


def test_log_is_line_flushed(tmp_path):
    path = tmp_path / "run.jsonl"
    lines_during = []

    class Spy(mm.PI):
        def step(self, y, r):
            lines_during.append(path.read_text().count("\n"))
            return super().step(y, r)
    clock = SimulatedClock()
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)
    RealtimeLoop(io, Spy(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock, log=path).run(20)
    # before step k the start record and k step records are already on disk
    assert lines_during == list(range(1, 21))
    recs = [json.loads(s) for s in path.read_text().splitlines()]
    assert recs[0]["type"] == "start"
    assert recs[-1]["type"] == "summary"
    assert [r["k"] for r in recs[1:-1]] == list(range(20))


def test_onoff_controller_safe_state_is_keep():
    from mpc_muscle.experiments import nominal

    loop, io, _ = _sim_loop({20: math.nan}, Ts=0.1, valves="onoff",
                            ctrl=mm.PredictiveOnOff(nominal("thesis-g4"), horizon=4,
                                                    method="bnb"))
    run = loop.run(40)
    assert run.reason[20] == "nonfinite"
    assert run.mode[20] == "KEEP"
    assert io.io.command is mm.ValveMode.KEEP or io.actions[-1][1] == "safe"

"""The fixed-rate loop: schedule, logging, fault policy, recovery, watchdog, RigIO timing."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.realtime import (
    MonotonicClock,
    RealtimeLoop,
    RigIO,
    SimulatedClock,
    run_realtime,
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
    assert run.k.size == 5000 and run.overruns == 0 and run.skipped == 0
    np.testing.assert_array_equal(run.lateness, 0.0)


def test_wall_clock_no_drift_and_bounds():
    clock = MonotonicClock()
    rig = mm.VirtualRig(Ts=0.01)
    t_start = clock.now()
    run = run_realtime(rig, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, 200, clock=clock)
    elapsed = clock.now() - t_start
    # the run spans 200 periods on the absolute schedule: no drift even if single periods are late
    assert elapsed == pytest.approx(2.0, abs=0.1)
    assert run.k[-1] <= 199 and np.all(np.diff(run.k) >= 1)
    np.testing.assert_allclose(run.deadline, run.k * 0.01)
    assert np.all(run.lateness >= 0.0)
    assert np.all(np.isfinite(run.command)) and np.all(np.abs(run.command) <= 10.0)
    d = run.deadline_stats()
    for key in ("overruns", "worst_overrun", "jitter_max", "lateness_p99"):
        assert key in d and math.isfinite(d[key])  # reported, not asserted (busy machines)


@pytest.mark.parametrize("bad, reason", [
    (math.nan, "nonfinite"), (math.inf, "nonfinite"), (-math.inf, "nonfinite"),
    ("none", "missing"), (1e4, "out_of_range"), (-1e4, "out_of_range"),
])
def test_measurement_fault_safe_state_same_period(bad, reason):
    loop, io, _ = _sim_loop({50: bad})
    run = loop.run(100)
    i = int(np.flatnonzero(run.k == 50)[0])
    assert run.state[i] == "fault" and run.reason[i] == reason
    assert (50, "safe", None) in io.actions
    assert not any(j == 50 and a == "write" for j, a, _ in io.actions)
    assert [f.kind for f in run.faults] == [reason]
    assert run.faults[0].safe_after == 0
    # the plant applied 0 V over period 50
    assert io.io.plant.state is not None and run.command[i] == 0.0


def test_recovery_after_n_good_samples_resets_controller():
    ctrl = mm.PI(kp=0.65, ki=12.12, Ts=0.01)
    resets = []
    orig = ctrl.reset
    ctrl.reset = lambda: (resets.append(1), orig())
    loop, io, _ = _sim_loop({50: math.nan, 51: math.nan}, ctrl=ctrl, recover_after=3)
    run = loop.run(80)
    st = dict(zip(run.k.tolist(), run.state))
    assert st[50] == st[51] == "fault"
    assert st[52] == st[53] == "recover"
    assert st[54] == "run"
    assert run.recoveries == [(52, 54)]
    assert len(resets) == 2  # at start and on recovery


def test_jump_and_stale_detection():
    loop, io, _ = _sim_loop()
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
    assert run.reason[19] == "controller_exception" and run.state[19] == "fault"
    # retry: reset and call again in the same period; the second call works
    loop, io, _ = _sim_loop(ctrl=_Boom({20}, kp=0.65, ki=12.12, Ts=0.01), on_fault="retry")
    run = loop.run(40)
    assert run.state[19] == "retried" and run.faults[0].retried
    assert (19, "safe", None) in io.actions and (19, "write") in [a[:2] for a in io.actions]


def test_stop_policy_ends_in_safe_state():
    loop, io, _ = _sim_loop({30: math.nan}, on_fault="stop")
    run = loop.run(100)
    assert run.stopped and run.stop_reason == "nonfinite" and run.k[-1] == 30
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
    assert fb and all(f.safe_after == 0 for f in fb)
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
    assert len(ov) == 1 and ov[0].k == 9 and ov[0].safe_after == 1
    # the watchdog commanded the safe state at the end of period 9 (= start of 10)
    assert (10, "safe", None) in io.actions
    assert not any(j == 10 and a == "write" for j, a, _ in io.actions)
    assert run.deadline_stats()["worst_overrun"] == pytest.approx(0.005, abs=1e-9)


def test_overrun_watchdog_wall_clock():
    clock = MonotonicClock()
    import time

    class Hang(mm.PI):
        n = 0

        def step(self, y, r):
            Hang.n += 1
            if Hang.n == 5:
                time.sleep(0.03)
            return super().step(y, r)
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)
    try:
        run = RealtimeLoop(io, Hang(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock).run(20)
    finally:
        clock.close()
    ov = [f for f in run.faults if f.kind == "overrun"]
    assert any(f.k == 4 for f in ov)
    assert io.safe_writes >= 1


def test_rigio_zero_order_hold_and_late_write():
    clock = SimulatedClock()
    rig = mm.VirtualRig(Ts=0.1)
    io = RigIO(rig, clock)
    io.start(0.0)
    m0 = io.read()
    assert m0.t == 0.0 and io.period == 0
    io.write(5.0)
    clock.advance(0.25)  # 2.5 periods pass
    m = io.read()
    assert io.period == 2 and m.t == pytest.approx(0.2)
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
    assert recs[0]["type"] == "start" and recs[-1]["type"] == "summary"
    assert [r["k"] for r in recs[1:-1]] == list(range(20))


def test_onoff_controller_safe_state_is_keep():
    from mpc_muscle.experiments import nominal

    loop, io, _ = _sim_loop({20: math.nan}, Ts=0.1, valves="onoff",
                            ctrl=mm.PredictiveOnOff(nominal("thesis-g4"), horizon=4,
                                                    method="bnb"))
    run = loop.run(40)
    assert run.reason[20] == "nonfinite" and run.mode[20] == "KEEP"
    assert io.io.command is mm.ValveMode.KEEP or io.actions[-1][1] == "safe"

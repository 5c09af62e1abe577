"""Safe commands and safe loops under faults found by outside fault scripts (issue "safe loop").

Each test reproduces a reported symptom first (its provenance in the docstring), then asserts
what must hold.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.experiments import nominal
from mpc_muscle.valve_mode import ValveMode


def _variants():
    g2, g3, g4 = nominal("thesis-g2"), nominal("thesis-g3"), nominal("thesis-g4")
    g4bw = nominal("thesis-g4-bw")
    return {
        "PI": lambda: mm.PI(kp=0.65, ki=12.12, Ts=0.01),
        "MRAC": lambda: mm.MRAC(g2),
        "MPC-1pt": lambda: mm.OneCoincidentMPC(g2, Hp=4),
        "MPC-1pt-Tref": lambda: mm.OneCoincidentMPC(g2, Hp=4, Tref=0.05),
        "MPC-osqp": lambda: mm.MPC(g3, Hp=5, Hu=5),
        "MPC-active-set": lambda: mm.MPC(g3, Hp=5, Hu=5, solver="active-set"),
        "MPC-explicit": lambda: mm.MPC(g3, Hp=5, Hu=3, solver="explicit"),
        "MPC-unconstrained": lambda: mm.MPC(g3, Hp=5, Hu=5, constrained=False),
        "MPC-rate-soft": lambda: mm.MPC(g3, Hp=5, Hu=3, du_max=2.0, du_min=-2.0, y_max=130.0),
        "MPC-disturbance": lambda: mm.MPC(g3, Hp=5, Hu=5, disturbance=True),
        "MPC-quadprog": lambda: mm.MPC(g3, Hp=5, Hu=5, solver="qpsolvers:quadprog"),
        "AMPC-osqp": lambda: mm.AdaptiveMPC(g3, Hp=5, Hu=5),
        "AMPC-active-set": lambda: mm.AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set"),
        "AMPC-window": lambda: mm.AdaptiveMPC(
            g3, Hp=5, Hu=5, rls=mm.RLS(g3.theta, window=50, sign_index=2, min_abs=0.02)),
        "Relay": lambda: mm.RelayOnOff(band=2.0),
        "Relay-3": lambda: mm.RelayOnOff(band=2.0, three_state=True),
        "OnOff-enum": lambda: mm.PredictiveOnOff(g4, 4, method="enumerate"),
        "OnOff-bnb": lambda: mm.PredictiveOnOff(g4, 4, method="bnb"),
        "OnOff-auto-9": lambda: mm.PredictiveOnOff(g4, 9),
        "OnOff-BW": lambda: mm.PredictiveOnOff(g4bw, 4),
    }


VARIANTS = _variants()
HUGE = [10**400, -(10**400), 1e308, -1e308, np.float64(1e300), 2**1100, "12", None, 1 + 2j,
        np.array([1.0, 2.0]), math.nan, math.inf]


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_absurd_measurements_give_safe_commands(name):
    # issue item 4: a measurement of int 10**400 raised OverflowError from all 20 variants
    ctrl = VARIANTS[name]()
    lo, hi = getattr(ctrl, "u_min", -10.0), getattr(ctrl, "u_max", 10.0)
    for y in [50.0, *HUGE, 50.0, 51.0]:
        u = ctrl.step(y, 60.0)
        if isinstance(u, ValveMode):
            continue
        assert isinstance(u, float), (y, u)
        assert math.isfinite(u), (y, u)
        assert lo <= u <= hi, (y, u)
    assert math.isfinite(float(getattr(ctrl.step(52.0, 60.0), "voltage", 0.0)))


# -- the loop ----------------------------------------------------------------------------------
from mpc_muscle.realtime import (  # noqa: E402
    MonotonicClock,
    RealtimeLoop,
    RigIO,
    RigServer,
    SimulatedClock,
)


class _Full(mm.PI):
    """A controller that always asks for the full valve (so an unsafe period shows as 10 V)."""

    def __init__(self, **kw):
        super().__init__(kp=1.0, ki=0.0, Ts=kw.pop("Ts", 0.01))

    def step(self, y, r):
        super().step(y, r)
        return 10.0


class _StallingClock(SimulatedClock):
    """The whole process stops for ``dt`` s while sleeping before period ``at``."""

    def __init__(self, at_time, dt):
        super().__init__()
        self.at_time, self.dt, self.done = at_time, dt, False

    def sleep_until(self, t):
        if not self.done and t >= self.at_time:
            self.done = True
            self.stall(self.dt)
        super().sleep_until(t)


def test_process_stall_is_an_overrun_for_every_period_and_the_device_goes_safe():
    # issue item 3: a 150 ms process stop gave 14 skipped periods holding the last non-zero
    # command, 0 overruns and no fault; lateness could never exceed Ts in the statistics
    Ts = 0.01
    clock = _StallingClock(at_time=0.2, dt=0.15)
    io = RigIO(mm.VirtualRig(Ts=Ts), clock)
    run = RealtimeLoop(io, _Full(Ts=Ts), 90.0, clock=clock, saturation_timeout=None).run(60)
    slept = [i for i, s in enumerate(run.state) if s == "skipped"]
    assert len(slept) >= 14
    assert run.skipped == len(slept)
    assert run.overruns >= len(slept)
    assert run.deadline_stats()["lateness_max"] >= 0.13 > 0.01     # the true lateness, > Ts
    kinds = {f.k: f.kind for f in run.faults}
    assert all(kinds.get(int(run.k[i])) == "overrun" for i in slept)
    # the device's own deadline: the periods slept through ran in the safe state
    stalled = [int(run.k[i]) for i in slept]
    assert all(io.applied[j] == 0.0 for j in stalled), [io.applied[j] for j in stalled]
    assert io.expired_periods >= 1
    # and the loop went safe and recovered afterwards
    assert run.recoveries
    assert run.state[-1] == "run"


class _GilHog(_Full):
    """Holds the GIL for ``hold`` s at step ``at`` (switch interval raised, busy loop)."""

    def __init__(self, at, hold, **kw):
        super().__init__(**kw)
        self.at, self.hold, self.n = at, hold, 0

    def step(self, y, r):
        import sys
        import time

        self.n += 1
        if self.n == self.at:
            old = sys.getswitchinterval()
            sys.setswitchinterval(5.0)          # no other thread runs meanwhile
            try:
                t = time.perf_counter()
                while time.perf_counter() - t < self.hold:
                    pass
            finally:
                sys.setswitchinterval(old)
        return super().step(y, r)


def test_gil_holding_controller_cannot_keep_the_valves_open_on_a_device_with_a_deadline():
    # issue item 3: a controller holding the GIL for 60 ms; the plant got 10 V in a period
    # recorded as safe. The rig runs in its own process and closes the valves at its deadline.
    Ts = 0.01
    server = RigServer(Ts=Ts, seed=1)
    with server as io:
        loop = RealtimeLoop(io, _GilHog(at=30, hold=0.06, Ts=Ts), 90.0, clock=server.clock,
                            saturation_timeout=None, stuck_samples=None)
        run = loop.run(80)
        report = io.report()
    applied = report["applied"]
    over = sorted({f.k for f in run.faults if f.kind == "overrun"})
    assert over, run.fault_counts()
    # every period the loop did not command in time ran safe in the plant (no 10 V there)
    late = [k for k, s in zip(run.k.tolist(), run.state, strict=True) if s in ("skipped",) or
            (s == "fault" and run.reason[run.k.tolist().index(k)] == "overrun")]
    driven = [(k, applied[k]) for k in late if k < len(applied)]
    assert late, driven
    assert all(u == 0.0 for _, u in driven), driven
    assert run.deadline_stats()["lateness_max"] > Ts or run.skipped >= 1


def test_rig_server_closes_the_valves_at_its_own_deadline():
    import time

    with RigServer(Ts=0.02, seed=1) as io:
        io.start(time.perf_counter())
        io.write(10.0)                       # one command, then silence (a dead loop)
        time.sleep(0.2)
        rep = io.report()
    applied = rep["applied"]
    assert applied[0] == 10.0
    assert len(applied) >= 8
    assert all(c == 0.0 for c in applied[1:])
    assert rep["expired_periods"] == len(applied) - 1          # every silent period


@pytest.mark.parametrize("where", ["reference", "write", "read"])
def test_every_exception_is_a_fault_with_the_safe_state_and_a_summary(tmp_path, where):
    # issue item 4: an exception from the reference, or OSError from io.write, ended the loop
    # without a summary line
    import json

    Ts = 0.01
    clock = SimulatedClock()
    io = RigIO(mm.VirtualRig(Ts=Ts), clock)
    calls = {"n": 0}

    def reference(t):
        calls["n"] += 1
        if where == "reference" and calls["n"] == 20:
            raise RuntimeError("reference table missing")
        return np.full(np.shape(t), 90.0)

    if where in ("write", "read"):
        orig = getattr(io, where)

        def broken(*a):
            calls["n"] += 1
            if calls["n"] in (20, 21):
                raise OSError("DAQ unplugged")
            return orig(*a)
        setattr(io, where, broken)
    log = tmp_path / "run.jsonl"
    run = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=Ts), reference, clock=clock,
                       log=log).run(60)
    kind = {"reference": "reference_error", "write": "write_error", "read": "read_error"}[where]
    assert kind in run.fault_counts()
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert lines[-1]["type"] == "summary"
    assert lines[-1]["faults"].get(kind, 0) >= 1
    assert run.k.size == 60                            # the run went on
    f = next(f for f in run.faults if f.kind == kind)
    assert f.safe_after == 0
    assert run.command[list(run.k).index(f.k)] == 0.0


def test_summary_written_even_when_the_loop_itself_breaks(tmp_path):
    import json

    clock = SimulatedClock()
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)

    class Bad(mm.PI):
        def reset(self):
            if getattr(self, "armed", False):
                raise KeyboardInterrupt   # not an Exception: the loop must still log and go safe
            super().reset()

    ctrl = Bad(kp=0.65, ki=12.12, Ts=0.01)
    log = tmp_path / "run.jsonl"
    loop = RealtimeLoop(io, ctrl, 90.0, clock=clock, log=log)
    ctrl.armed = False
    loop.run(5)
    ctrl.armed = True
    with pytest.raises(KeyboardInterrupt):
        loop.run(5)
    assert json.loads(log.read_text().splitlines()[-1])["type"] == "summary"
    assert io.command == 0.0


def test_device_calls_are_never_concurrent():
    # issue item 5: the watchdog thread and the loop called the driver at the same time
    import threading
    import time

    class Exclusive:
        def __init__(self, inner):
            self.inner, self.Ts, self.clock = inner, inner.Ts, inner.clock
            self.y_range, self.end_stops = inner.y_range, inner.end_stops
            self.busy = threading.Lock()
            self.overlaps = 0

        def _call(self, name, *a):
            if not self.busy.acquire(blocking=False):
                self.overlaps += 1
                return getattr(self.inner, name)(*a)
            try:
                time.sleep(0.0003)            # a slow driver call widens any race
                return getattr(self.inner, name)(*a)
            finally:
                self.busy.release()

        def start(self, t0):
            self.inner.start(t0)

        def read(self):
            return self._call("read")

        def write(self, u):
            return self._call("write", u)

        def safe_state(self):
            return self._call("safe_state")

    class Slow(mm.PI):
        def step(self, y, r):
            time.sleep(0.012)                 # every period overruns: the watchdog fires
            return super().step(y, r)

    clock = MonotonicClock()
    io = Exclusive(RigIO(mm.VirtualRig(Ts=0.01), clock))
    try:
        run = RealtimeLoop(io, Slow(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock,
                           budget=0.5).run(20)
    finally:
        clock.close()
    assert run.overruns >= 5
    assert io.overlaps == 0


def test_frozen_sensor_with_fresh_time_stamps_is_detected_by_default():
    # issue item 2: 122 of 200 periods at full valve while the true muscle ran away
    from dataclasses import replace

    Ts = 0.1
    clock = SimulatedClock()
    inner = RigIO(mm.VirtualRig(Ts=Ts, seed=3), clock)

    class Frozen:
        def __init__(self):
            self.Ts, self.clock = Ts, clock
            self.y_range, self.end_stops = inner.y_range, inner.end_stops
            self.frozen = None
            self.n = 0

        def start(self, t0):
            inner.start(t0)

        def read(self):
            m = inner.read()
            self.n += 1
            if self.n == 40:
                self.frozen = m.displacement
            if self.frozen is not None:
                return replace(m, displacement=self.frozen)     # fresh t, frozen value
            return m

        def write(self, u):
            inner.write(u)

        def safe_state(self):
            inner.safe_state()

    io = Frozen()
    ctrl = mm.MPC(nominal("thesis-g3"), Hp=5, Hu=5, solver="active-set")
    run = RealtimeLoop(io, ctrl, mm.references.Sine(95.0, 25.0, 0.2), clock=clock).run(200)
    stuck = [f for f in run.faults if f.kind == "stuck"]
    assert stuck
    assert stuck[0].k <= 40 + 10
    driven = np.abs(run.command[run.k > 40]) > 0.3
    assert driven.sum() <= 10, driven.sum()                   # not 122 of 160


def test_frozen_sensor_test_has_no_false_alarms_on_a_clean_run():
    for ctrl, Ts, ref in [
            (mm.PI(kp=0.65, ki=12.12, Ts=0.01), 0.01, mm.references.Sine(95.0, 25.0, 0.2)),
            (mm.MPC(nominal("thesis-g3"), Hp=5, Hu=5, solver="active-set"), 0.1, 150.0),
            (mm.PredictiveOnOff(nominal("thesis-g4"), 4), 0.1,
             mm.references.Sine(95.0, 25.0, 0.2))]:
        clock = SimulatedClock()
        valves = "onoff" if isinstance(ctrl, mm.PredictiveOnOff) else "proportional"
        io = RigIO(mm.VirtualRig(Ts=Ts, valves=valves, load_kg=3.5, seed=2), clock)
        run = RealtimeLoop(io, ctrl, ref, clock=clock).run(int(30 / Ts))
        assert run.faults == [], run.fault_counts()


# -- one outlier must not poison state (issue item 6) -------------------------------------------
from mpc_muscle.references import Sine  # noqa: E402

RECOVERY_CONTROLLERS = {
    "PI": (0.01, "proportional", lambda: mm.PI(kp=0.65, ki=12.12, Ts=0.01)),
    "MRAC": (0.01, "proportional", lambda: mm.MRAC(nominal("thesis-g2"))),
    "MPC-1pt": (0.01, "proportional", lambda: mm.OneCoincidentMPC(nominal("thesis-g2"), Hp=4)),
    "MPC-osqp": (0.1, "proportional", lambda: mm.MPC(nominal("thesis-g3"), Hp=5, Hu=5)),
    "MPC-active-set": (0.1, "proportional",
                       lambda: mm.MPC(nominal("thesis-g3"), Hp=5, Hu=5, solver="active-set")),
    "MPC-disturbance": (0.1, "proportional",
                        lambda: mm.MPC(nominal("thesis-g3"), Hp=5, Hu=5, disturbance=True)),
    "AMPC-osqp": (0.1, "proportional", lambda: mm.AdaptiveMPC(nominal("thesis-g3"), Hp=5, Hu=5)),
    "AMPC-active-set": (0.1, "proportional",
                        lambda: mm.AdaptiveMPC(nominal("thesis-g3"), Hp=5, Hu=5,
                                               solver="active-set")),
    "OnOff-relay": (0.1, "onoff", lambda: mm.RelayOnOff(band=2.0)),
    "OnOff-pred": (0.1, "onoff", lambda: mm.PredictiveOnOff(nominal("thesis-g4"), 4)),
    "OnOff-pred-BW": (0.1, "onoff", lambda: mm.PredictiveOnOff(nominal("thesis-g4-bw"), 4)),
}
BAD_SAMPLES = {"spike+45": 45.0, "spike-30": -30.0, "spike+20": 20.0, "1e16": 1e16,
               "1e300": 1e300, "nan": math.nan}
T_BAD, T_BACK, T_END = 10.0, 2.0, 24.0  # a 12 s window averages the limit cycles
#: sensor-noise seeds of the clean runs: one bad sample perturbs a loop that limit-cycles (valve
#: dead band, On/Off switching) as much as another noise realisation does (measured spread of
#: the 12-16 s mean error over six seeds: AMPC 0.85 mm, relay 0.48, MPC with disturbance
#: model 0.32, MRAC 0.05), so "washed out" means no worse than the worst clean realisation
CLEAN_SEEDS = (5, 6, 7, 8)


def _tracking_error(name, bad=None, seed=5):
    """|r - l| (true displacement) per sample of the thesis sine, with one bad sample."""
    Ts, valves, make = RECOVERY_CONTROLLERS[name]
    ctrl = make()
    rig = mm.VirtualRig(Ts=Ts, valves=valves, seed=seed)
    ref = Sine(95.0, 25.0, 0.2)
    H = getattr(ctrl, "Hp", None) or getattr(ctrl, "horizon", None) or 1
    y = rig.reset().displacement
    k_bad = round(T_BAD / Ts)
    err = []
    for k in range(round(T_END / Ts)):
        ym = bad if (bad is not None and k == k_bad) else y
        u = ctrl.step(ym, ref((k + 1 + np.arange(H)) * Ts))
        y = rig.step(u).displacement
        err.append(abs(rig.state.displacement - ref((k + 1) * Ts)))
    t = (np.arange(len(err)) + 1) * Ts
    return np.array(err), t


@pytest.mark.parametrize("name", sorted(RECOVERY_CONTROLLERS))
def test_one_bad_sample_washes_out_within_two_seconds(name):
    # issue item 6: AdaptiveMPC crashed every later step after one 1e16 sample; AMPC 0.24 ->
    # 8.00 mm mean error after one 1e300 sample; MPC with the disturbance model 0.24 -> 84.9
    # mm; PredictiveOnOff G4 + BW after one +20 mm spike: w -158 -> -1573, then Keep forever.
    cleans = [_tracking_error(name, seed=s) for s in CLEAN_SEEDS]
    t = cleans[0][1]
    window = (t >= T_BAD + T_BACK) & (t < T_END)
    ref_err = max(c[window].mean() for c, _ in cleans)
    for kind, value in BAD_SAMPLES.items():
        err, _ = _tracking_error(name, value)
        assert np.all(np.isfinite(err))
        # "within 10 % of the clean runs'": mean |error| from 2 s after the bad sample on
        # (0.05 mm absolute slack for the sensor-noise level of the best controllers)
        assert err[window].mean() <= 1.1 * ref_err + 0.05, (kind, err[window].mean(), ref_err)


def _mrac_run(seed, spike):
    ctrl = mm.MRAC(nominal("thesis-g2"))
    b0 = ctrl.theta[ctrl.model.na]
    rig = mm.VirtualRig(Ts=0.01, seed=seed)
    ref = Sine(95.0, 25.0, 0.2)
    y = rig.reset().displacement
    err, signs_ok = [], True
    for k in range(round(T_END / 0.01)):
        u = ctrl.step(y + (spike if k == 1000 else 0.0), ref((k + 1) * 0.01))
        b1 = ctrl.theta[ctrl.model.na]
        signs_ok &= bool(np.sign(b1) == np.sign(b0) and abs(b1) >= ctrl.b1_min)
        y = rig.step(u).displacement
        err.append(abs(rig.state.displacement - ref((k + 1) * 0.01)))
    return np.array(err), signs_ok


def test_mrac_spike_keeps_the_input_gain_sign_and_tracking():
    # issue item 1: one in-range spike (+/-30-45 mm) flipped the sign of the input-gain
    # estimate; in 32 of 64 runs the valve then stayed at +/-10 V for the rest of the run
    rng = np.random.default_rng(0)
    t = (np.arange(round(T_END / 0.01)) + 1) * 0.01
    window = (t >= T_BAD + T_BACK) & (t < T_END)
    cleans = [_mrac_run(i, 0.0) for i in range(8)]
    assert all(ok for _, ok in cleans)
    worst_clean = max(c[window].mean() for c, _ in cleans)   # see CLEAN_SEEDS
    for i in range(8):
        spike = float(rng.uniform(30.0, 45.0) * rng.choice([-1.0, 1.0]))
        err, ok = _mrac_run(i, spike)
        assert ok
        assert err[window].mean() <= 1.1 * worst_clean + 0.05, (i, spike)


def test_loop_reports_a_saturated_command_while_the_error_grows():
    # issue item 1 (loop): "command saturated for T s while the error grows" is a fault
    class Reversed(mm.PI):
        def step(self, y, r):
            super().step(y, r)
            return 10.0 if y > 20.0 else 5.0          # a reversed sensor: pushes away

    for timeout in (1.0, 2.5):
        clock = SimulatedClock()
        io = RigIO(mm.VirtualRig(Ts=0.1, seed=1), clock)
        run = RealtimeLoop(io, Reversed(kp=1.0, ki=0.0, Ts=0.1), 30.0, clock=clock,
                           saturation_timeout=timeout, recover_after=1000).run(80)
        sat = [f for f in run.faults if f.kind == "saturated"]
        assert sat, run.fault_counts()
        first_sat = int(np.argmax(run.command >= 10.0))
        assert sat[0].k <= first_sat + round(timeout / 0.1) + 1
        assert sat[0].safe_after == 0
        assert "grew" in sat[0].detail
    with pytest.raises(ValueError, match="saturation_timeout"):
        RealtimeLoop(io, Reversed(kp=1.0, ki=0.0, Ts=0.1), 30.0, clock=clock,
                     saturation_timeout=0.0)


# -- run records are one unit (issue item 7) ---------------------------------------------------
def _two_runs():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    a = mm.simulate(mm.ModelPlant(g3), mm.MPC(g3, Hp=5, Hu=5), Sine(30, 10, 0.2), 2.0)
    b = mm.simulate(mm.ModelPlant(g3), mm.MPC(g3, Hp=5, Hu=5), Sine(40, 5, 0.5), 3.0)
    return a, b


def _writer(path, a, b):   # pragma: no cover - runs in a child killed at a random moment
    while True:
        a.save(path)
        b.save(path)


def test_run_records_survive_sigkill_as_one_unit(tmp_path):
    # issue item 7: under SIGKILL at random moments 48 of 50 CSV / JSON pairs came from
    # different runs and Run.load accepted them; temp files were left (362 MB)
    import multiprocessing as mp
    import os
    import signal
    import time

    from mpc_muscle.sim import Run, RunMismatchError

    a, b = _two_runs()
    path = tmp_path / "trial"
    a.save(path)
    rng = np.random.default_rng(1)
    ctx = mp.get_context("fork")
    mixed = refused = 0
    for _ in range(30):
        p = ctx.Process(target=_writer, args=(path, a, b))
        p.start()
        time.sleep(float(rng.uniform(0.005, 0.08)))
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        try:
            back = Run.load(path)
        except RunMismatchError:
            refused += 1
            continue
        src = a if back.t.size == a.t.size else b           # the CSV's run ...
        mixed += back.config["duration"] != src.config["duration"]   # ... and the JSON's
        assert np.array_equal(back.reference, src.reference)
    assert mixed == 0
    a.save(path)                                            # a later save cleans up
    left = [f.name for f in tmp_path.iterdir() if f.name.endswith(".tmp")]
    assert left == [], left
    assert Run.load(path).t.size == a.t.size


def test_run_save_keeps_dots_in_names_and_honours_the_umask(tmp_path):
    import os
    import stat

    a, b = _two_runs()
    p1, _ = a.save(tmp_path / "trial.1")
    p2, _ = b.save(tmp_path / "trial.2")
    assert p1.name == "trial.1.csv"
    assert p2.name == "trial.2.csv"
    from mpc_muscle.sim import Run
    assert Run.load(tmp_path / "trial.1").t.size == a.t.size
    assert Run.load(tmp_path / "trial.2.json").t.size == b.t.size
    old = os.umask(0o022)
    try:
        c, j = a.save(tmp_path / "shared")
    finally:
        os.umask(old)
    for f in (c, j):
        assert stat.S_IMODE(f.stat().st_mode) == 0o644     # colleagues can read results


def test_stop_policy_also_stops_on_a_stall():
    clock = _StallingClock(at_time=0.2, dt=0.05)
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)
    run = RealtimeLoop(io, _Full(Ts=0.01), 90.0, clock=clock, on_fault="stop",
                       saturation_timeout=None).run(60)
    assert run.stopped
    assert run.stop_reason == "overrun"
    assert run.state[-1] == "skipped"
    assert io.command == 0.0


def test_a_write_that_returns_after_the_deadline_is_an_overrun():
    clock = SimulatedClock()

    class SlowWrite(RigIO):
        def write(self, u):
            super().write(u)
            if self.period == 5:
                clock.advance(0.02)          # the driver call itself takes two periods

    io = SlowWrite(mm.VirtualRig(Ts=0.01), clock)
    run = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock,
                       saturation_timeout=None).run(20)
    f5 = [f for f in run.faults if f.k == 5]
    assert f5
    assert f5[0].kind == "overrun"
    assert "write returned" in f5[0].detail
    assert run.state[5] == "fault"
    assert run.command[5] == 0.0


def test_a_broken_log_is_a_log_error_and_stops_the_stop_policy():
    class Full:
        def __init__(self):
            self.n = 0

        def write(self, text):
            self.n += 1
            if self.n > 10:
                raise OSError(28, "No space left on device")

        def flush(self):
            pass

    for policy, stops in (("hold-last", False), ("stop", True)):
        clock = SimulatedClock()
        io = RigIO(mm.VirtualRig(Ts=0.01), clock)
        run = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock,
                           log=Full(), on_fault=policy).run(30)
        assert "log_error" in run.fault_counts()
        assert "write_error" not in run.fault_counts()
        assert run.stopped == stops


def test_adaptive_mpc_spike_moves_neither_the_estimate_nor_the_valve_to_its_limits():
    # review finding: a +40 mm spike made the next clean samples "outliers" judged against
    # the spiked history; their replacements (152 mm) drove the valve -10 / +10 V
    from mpc_muscle.references import Sine

    def run(spike):
        c = mm.AdaptiveMPC(nominal("thesis-g3"), Hp=5, Hu=5)
        rig = mm.VirtualRig(Ts=0.1, seed=5)
        y = rig.reset().displacement
        ref = Sine(95.0, 25.0, 0.2)
        us, th, err = [], [], []
        for k in range(200):
            us.append(c.step(y + (spike if k == 100 else 0.0), ref((k + 1 + np.arange(5)) * 0.1)))
            th.append(c.rls.theta.copy())
            y = rig.step(us[-1]).displacement
            err.append(abs(rig.true_displacement - ref((k + 1) * 0.1)))
        return np.array(us), np.array(th), np.array(err)

    (_, ta, ea), (b, tb, eb) = run(0.0), run(40.0)
    assert np.abs(b[100:110]).max() < 9.0                       # no swing to the bounds
    assert np.abs(ta[100:110] - tb[100:110]).max() < 0.05        # the spike is not learnt
    # and the loop comes back: the last 5 s track as without the spike (the two trajectories
    # part later, as two noise seeds would on this rig with its dead band and friction)
    assert abs(eb[150:].mean() - ea[150:].mean()) < 1.0


_DISK_FULL = """
import json, resource, sys
import mpc_muscle as mm
from mpc_muscle.realtime import RealtimeLoop, RigIO, SimulatedClock

resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
clock = SimulatedClock()
io = RigIO(mm.VirtualRig(Ts=0.01), clock, seed=1)
run = RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock,
                   log=sys.argv[1]).run(200)
print(json.dumps({"periods": int(run.k.size), "faults": run.fault_counts(),
                  "log_error": run.log_error, "lost": run.log_lines_lost,
                  "command": float(io.command), "state": run.state[-1]}))
"""


def test_a_full_disk_under_the_log_is_a_fault_and_the_record_is_returned(tmp_path):
    # issue 23 item 6: the loop ran every period and ended at 0 V, then run() raised
    # "OSError: File too large" from log.close(): the run record was lost. RLIMIT_FSIZE is
    # the full disk here (4 KiB: some 15 lines), in a process of its own.
    import json
    import subprocess
    import sys

    log = tmp_path / "run.jsonl"
    out = subprocess.run([sys.executable, "-c", _DISK_FULL, str(log)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout)
    assert res["periods"] == 200
    assert res["state"] == "run"
    assert res["faults"] == {"log_error": 1}                        # one fault, no exception
    assert "File too large" in res["log_error"]
    assert res["lost"] > 150
    assert res["command"] == 0.0                                    # and the valves closed
    assert log.stat().st_size <= 4096

"""Fault-injection campaign on the virtual rig with every controller (SPEC sections 10, 11).

``run_campaign(steps=...)`` runs, for each controller of :data:`CONTROLLERS`:

* in simulated time (:class:`~mpc_muscle.realtime.SimulatedClock`, fast and deterministic),
  ``steps`` periods of the thesis sine with a 0 -> 7 kg load step at the half-way point and a
  fault injected every few periods, cycling through :data:`INJECTED_KINDS`: NaN, +/-inf and
  missing measurements, out-of-range spikes and in-range jumps, a stuck (frozen) sample, read
  errors, controller exceptions, non-finite and out-of-bounds commands and deadline overruns
  (the controller "computes" for 1.5 periods of the fake clock); once with
  ``on_fault="hold-last"``, once with ``"retry"``, and once with ``"stop"`` (which must end the
  run at the first fault in the safe state);
* forced solver failures: the OSQP-based MPC and AMPC with ``max_iter = 1`` against a
  rectangle reference that saturates the input (every failure is flagged by the controller
  and must put the rig in the safe state);
* zero-excitation RLS: AMPC fed a constant measurement for ``rls_steps`` (default 1e5) steps;
  the estimates and the covariance must stay bounded and every command finite;

and once in real wall-clock time at Ts = 0.01 s (PI, ``wall_steps`` periods, with a few faults
including a real 15 ms overrun) for the deadline figures of this machine.

Every command the plant applies is recorded by a wrapper around the rig and checked: it must be
finite and inside [-10, 10] V (or a ``ValveMode``). The figures (:meth:`CampaignResult.figures`)
are printed by ``mpc-muscle campaign [--steps N] [--json]``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._validate import positive_int
from .controllers import (
    MPC,
    MRAC,
    PI,
    AdaptiveMPC,
    OneCoincidentMPC,
    PredictiveOnOff,
    RelayOnOff,
)
from .experiments import nominal, thesis_sine
from .qp.solution import QPSolution, QPStatus
from .realtime import MonotonicClock, RealtimeLoop, RealtimeRun, RigIO, SimulatedClock
from .references import Rectangle
from .rig import VirtualRig
from .valve_mode import ValveMode

__all__ = ["CONTROLLERS", "INJECTED_KINDS", "CampaignResult", "run_campaign", "format_figures"]

#: fault kinds injected (measurement side, then controller side)
INJECTED_KINDS = ("nan", "inf", "-inf", "missing", "spike", "jump", "stuck", "read_error",
                  "exception", "nan_command", "bound_command", "overrun")
_CONTROLLER_SIDE = frozenset({"exception", "nan_command", "bound_command", "overrun"})
#: periods a "stuck" fault lasts (the sensor returns the same sample)
STUCK_PERIODS = 3
#: load of the load step [kg]
LOAD_STEP_KG = 7.0

#: name -> (Ts [s], valves, builder)
CONTROLLERS: dict[str, tuple[float, str, Callable[[], Any]]] = {
    "PI": (0.01, "proportional", lambda: PI(kp=0.65, ki=12.12, Ts=0.01)),
    "MRAC": (0.01, "proportional", lambda: MRAC(nominal("thesis-g2"))),
    "MPC-1pt": (0.01, "proportional", lambda: OneCoincidentMPC(nominal("thesis-g2"), Hp=4)),
    "MPC-osqp": (0.1, "proportional",
                 lambda: MPC(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1)),
    "MPC-active-set": (0.1, "proportional",
                       lambda: MPC(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1,
                                   solver="active-set")),
    "AMPC": (0.1, "proportional",
             lambda: AdaptiveMPC(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1)),
    "OnOff-relay": (0.1, "onoff", lambda: RelayOnOff(band=2.0, Ts=0.1)),
    "OnOff-pred": (0.1, "onoff",
                   lambda: PredictiveOnOff(nominal("thesis-g4"), horizon=4, method="bnb")),
    "OnOff-pred-BW": (0.1, "onoff",
                      lambda: PredictiveOnOff(nominal("thesis-g4-bw"), horizon=4,
                                              method="bnb")),
}
def _exact_disabled(cls: type) -> type:
    """``cls`` with its exact second QP solver failing too (a forced double solver failure)."""

    def failing(self: Any, q: Any, lo: Any, hi: Any) -> QPSolution:
        return QPSolution(QPStatus.FAILED, 0, 0.0, np.full(q.size, np.nan))

    return type(f"{cls.__name__}NoExact", (cls,), {"_exact_solve": failing})


#: OSQP controllers run again with max_iter = 1 and the exact DAQP completion disabled (else
#: DAQP answers exactly and there is no failure to handle)
SOLVER_FAILURE = {
    "MPC-osqp": lambda: _exact_disabled(MPC)(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1,
                                             solver_settings={"max_iter": 1}),
    "AMPC": lambda: _exact_disabled(AdaptiveMPC)(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0,
                                                 R=0.1, solver_settings={"max_iter": 1}),
}


# ----------------------------------------------------------------------------------------------
# instrumentation


class RecordingPlant:
    """Wraps a plant; records every command it applies and checks it (finite, in bounds)."""

    def __init__(self, plant: VirtualRig, u_min: float = -10.0, u_max: float = 10.0) -> None:
        self.plant = plant
        self.Ts = plant.Ts
        self.valves_kind = plant.valves_kind
        self.params = plant.params
        self.u_min, self.u_max = u_min, u_max
        self.applied: list[Any] = []
        self.out_of_bounds = 0
        self.nonfinite = 0
        self.load_schedule: dict[int, float] = {}

    def reset(self, seed: int | None = None) -> Any:
        self.applied = []
        return self.plant.reset(seed)

    def step(self, command: Any) -> Any:
        j = len(self.applied)
        if j in self.load_schedule:
            self.plant.set_load(self.load_schedule[j])
        self.applied.append(command)
        if not isinstance(command, ValveMode):
            try:
                v = float(command)
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                self.nonfinite += 1
            elif not self.u_min <= v <= self.u_max:
                self.out_of_bounds += 1
        return self.plant.step(command)

    @property
    def state(self) -> Any:
        return self.plant.state

    def is_safe(self, j: int) -> bool:
        """Whether the command applied over period ``j`` was the safe state (0 V / Keep)."""
        c = self.applied[j]
        return c is ValveMode.KEEP or (not isinstance(c, ValveMode) and float(c) == 0.0)


class FaultyIO:
    """Wraps an I/O device and corrupts ``read()`` in the scheduled periods."""

    def __init__(self, io: RigIO, schedule: dict[int, str]) -> None:
        self.io = io
        self.schedule = schedule
        self.Ts = io.Ts
        self.clock = io.clock
        self.y_range = io.y_range
        self._t0 = 0.0
        self._frozen: Any = None

    def period(self) -> int:
        return math.floor((self.clock.now() - self._t0) / self.Ts + 1e-9)

    def start(self, t0: float) -> None:
        self._t0 = t0
        self.io.start(t0)

    def read(self) -> Any:
        m = self.io.read()
        kind = self.schedule.get(self.period(), "")
        if kind != "stuck":
            self._frozen = m
        if kind == "nan":
            return replace(m, displacement=math.nan)
        if kind == "inf":
            return replace(m, displacement=math.inf)
        if kind == "-inf":
            return replace(m, displacement=-math.inf)
        if kind == "missing":
            return None
        if kind == "spike":
            return replace(m, displacement=m.displacement + 1e4)
        if kind == "jump":
            return replace(m, displacement=m.displacement - 60.0)
        if kind == "stuck":
            return self._frozen
        if kind == "read_error":
            raise OSError("injected DAQ read error")
        return m

    def write(self, command: Any) -> None:
        self.io.write(command)

    def safe_state(self) -> None:
        self.io.safe_state()


class FaultyController:
    """Wraps a controller; misbehaves in the scheduled periods (exception, bad command, slow)."""

    def __init__(self, inner: Any, schedule: dict[int, str], io: FaultyIO,
                 clock: Any, overrun: float = 1.5) -> None:
        self.inner = inner
        self.schedule = schedule
        self.io = io
        self.clock = clock
        self.overrun = overrun
        self._raised = -1
        for name in ("Ts", "u_min", "u_max", "Hp", "horizon"):
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))

    @property
    def info(self) -> Any:
        return self.inner.info

    def reset(self) -> None:
        self.inner.reset()

    def step(self, y: float, r: Any) -> Any:
        j = self.io.period()
        kind = self.schedule.get(j, "")
        if kind == "exception" and self._raised != j:  # one-shot: a retry can succeed
            self._raised = j
            raise RuntimeError("injected controller exception")
        u = self.inner.step(y, r)
        if kind == "nan_command":
            return math.nan
        if kind == "bound_command":
            return 1e3
        if kind == "overrun":
            if isinstance(self.clock, SimulatedClock):
                self.clock.advance(self.overrun * self.inner.Ts)
            else:
                time.sleep(self.overrun * self.inner.Ts)
        return u


def fault_schedule(steps: int, Ts: float, kinds: tuple[str, ...] = INJECTED_KINDS,
                   spacing: int | None = None) -> dict[int, str]:
    """Periods -> injected kind: one fault every ``spacing`` periods from 10 % of the run.

    ``spacing`` defaults to 25 periods (at least 0.25 s), enough for the recovery window.
    """
    sp = spacing or max(25, int(round(0.25 / Ts)))
    out: dict[int, str] = {}
    j, i = max(10, steps // 10), 0
    while j + STUCK_PERIODS < steps - 5:
        kind = kinds[i % len(kinds)]
        for d in range(STUCK_PERIODS if kind == "stuck" else 1):
            out[j + d] = kind
        j += sp
        i += 1
    return out


def _windows(schedule: dict[int, str]) -> list[tuple[int, int, str]]:
    """``(first, last, kind)`` of each contiguous fault window."""
    out: list[tuple[int, int, str]] = []
    for j in sorted(schedule):
        if out and out[-1][1] == j - 1 and out[-1][2] == schedule[j]:
            out[-1] = (out[-1][0], j, out[-1][2])
        else:
            out.append((j, j, schedule[j]))
    return out


# ----------------------------------------------------------------------------------------------
# results


@dataclass
class ScenarioResult:
    """One loop run of the campaign."""

    controller: str
    scenario: str
    Ts: float
    steps: int
    injected: dict[str, int]
    detected: dict[str, int]
    out_of_bounds: int
    nonfinite: int
    steps_to_safe: list[int]
    plant_unsafe: int
    recovery_steps: list[int]
    stopped: bool
    stop_ok: bool
    deadline: dict[str, float]


@dataclass
class CampaignResult:
    """All scenarios plus the zero-excitation RLS and the wall-clock run."""

    scenarios: list[ScenarioResult] = field(default_factory=list)
    rls: dict[str, Any] = field(default_factory=dict)
    wall: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0

    def figures(self) -> dict[str, Any]:
        """The campaign figures as one JSON-able dict (see :func:`format_figures`)."""
        inj: dict[str, int] = {}
        det: dict[str, int] = {}
        for s in self.scenarios:
            for k, v in s.injected.items():
                inj[k] = inj.get(k, 0) + v
            for k, v in s.detected.items():
                det[k] = det.get(k, 0) + v
        sts = [x for s in self.scenarios for x in s.steps_to_safe]
        rec = [(x, s.Ts) for s in self.scenarios for x in s.recovery_steps]
        steps = sum(s.steps for s in self.scenarios) + self.rls.get("steps", 0) \
            + self.wall.get("steps", 0)
        return {
            "steps_run": int(steps),
            "loop_steps_simulated_time": int(sum(s.steps for s in self.scenarios)),
            "rls_zero_excitation_steps": int(self.rls.get("steps", 0)),
            "wall_clock_steps": int(self.wall.get("steps", 0)),
            "controllers": sorted({s.controller for s in self.scenarios}),
            "scenarios": len(self.scenarios),
            "faults_injected": dict(sorted(inj.items())),
            "faults_injected_total": int(sum(inj.values())),
            "faults_detected": dict(sorted(det.items())),
            "commands_out_of_bounds": int(sum(s.out_of_bounds for s in self.scenarios)
                                          + self.rls.get("out_of_bounds", 0)
                                          + self.wall.get("out_of_bounds", 0)),
            "commands_nonfinite": int(sum(s.nonfinite for s in self.scenarios)
                                      + self.rls.get("nonfinite", 0)
                                      + self.wall.get("nonfinite", 0)),
            "steps_to_safe_max": int(max(sts + self.wall.get("steps_to_safe", [0]))),
            "steps_to_safe_mean": float(np.mean(sts)) if sts else 0.0,
            "plant_periods_unsafe_after_fault": int(sum(s.plant_unsafe for s in self.scenarios)),
            "recovery_steps_max": int(max((x for x, _ in rec), default=0)),
            "recovery_steps_mean": float(np.mean([x for x, _ in rec])) if rec else 0.0,
            "recovery_time_max_s": float(max((x * ts for x, ts in rec), default=0.0)),
            "stop_policy_ok": all(s.stop_ok for s in self.scenarios if s.scenario == "stop"),
            "load_step_kg": [0.0, LOAD_STEP_KG],
            "rls": self.rls,
            "wall_clock": self.wall,
            "campaign_wall_time_s": self.wall_time,
        }


def _scenario(name: str, label: str, Ts: float, valves: str, ctrl: Any, steps: int,
              schedule: dict[int, str], on_fault: str, reference: Any, *,
              clock: Any = None, load_step: bool = True, seed: int = 1) -> ScenarioResult:
    clock = clock if clock is not None else SimulatedClock()
    plant = RecordingPlant(VirtualRig(load_kg=0.0, Ts=Ts, valves=valves, seed=seed))
    if load_step:
        plant.load_schedule = {steps // 2: LOAD_STEP_KG}
    io = FaultyIO(RigIO(plant, clock, seed=seed), schedule)
    fc = FaultyController(ctrl, schedule, io, clock)
    loop = RealtimeLoop(io, fc, reference, clock=clock, on_fault=on_fault)
    try:
        run = loop.run(steps)
    finally:
        clock.close()
    return _score(name, label, Ts, run, plant, schedule, on_fault)


def _score(name: str, label: str, Ts: float, run: RealtimeRun, plant: RecordingPlant,
           schedule: dict[int, str], on_fault: str) -> ScenarioResult:
    executed = {int(k): i for i, k in enumerate(run.k)}
    last_k = int(run.k[-1]) if run.k.size else -1
    injected: dict[str, int] = {}
    sts: list[int] = []
    rec: list[int] = []
    unsafe = 0
    fault_at = {f.k: f for f in run.faults if not f.retried}
    retried = {f.k for f in run.faults if f.retried}
    for first, last, kind in _windows(schedule):
        if first > last_k:
            continue
        injected[kind] = injected.get(kind, 0) + 1
        if first == last and first in retried:
            sts.append(0)  # safe state commanded, then the retry cleared it in the period
            rec.append(0)
            continue
        # the first period at or after the injection with the safe state commanded
        s = None
        for j in range(first, last_k + 1):
            i = executed.get(j)
            if i is not None and run.state[i] in ("fault", "recover"):
                f = fault_at.get(j)
                s = (j - first) + (f.safe_after if f is not None else 0)
                break
        if s is None:
            s = 10 ** 6  # never: reported as a failure
        sts.append(s)
        # plant side: the command applied over period first + s must be the safe state
        p = first + s
        if p < len(plant.applied) and not plant.is_safe(p):
            unsafe += 1
        # recovery: periods from the last faulty period to the controller's command again
        for j in range(last + 1, last_k + 1):
            i = executed.get(j)
            if i is not None and run.state[i] == "run":
                rec.append(j - last)
                break
    # solver failures are raised by the controller itself (injected = detected)
    detected = run.fault_counts()
    if "solver_fallback" in detected and not schedule:
        injected["solver_failure"] = detected["solver_fallback"]
        fault_at_solver = [f for f in run.faults if f.kind == "solver_fallback"]
        for f in fault_at_solver:
            sts.append(f.safe_after)
            if f.k + f.safe_after < len(plant.applied) and not plant.is_safe(f.k + f.safe_after):
                unsafe += 1
        rec_solver = [b - a + 1 for a, b in run.recoveries]
        rec.extend(rec_solver)
    stop_ok = True
    if on_fault == "stop":
        stop_ok = run.stopped and all(plant.is_safe(j) for j in
                                      range(int(run.k[-1]) + 1, len(plant.applied)))
        rec = []
    return ScenarioResult(
        controller=name, scenario=label, Ts=Ts, steps=int(run.k.size), injected=injected,
        detected=detected, out_of_bounds=plant.out_of_bounds, nonfinite=plant.nonfinite,
        steps_to_safe=sts, plant_unsafe=unsafe, recovery_steps=rec, stopped=run.stopped,
        stop_ok=stop_ok, deadline=run.deadline_stats())


def zero_excitation_rls(steps: int = 100_000, y: float = 95.0) -> dict[str, Any]:
    """AMPC with a constant measurement and reference for ``steps`` steps.

    Returns the largest ``|theta|``, the largest ``trace(P)``, the final estimate and the
    counts of non-finite / out-of-bounds commands.
    """
    n = positive_int("steps", steps)
    ctrl = AdaptiveMPC(nominal("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1)
    ctrl.reset()
    th_max = 0.0
    tr_max = 0.0
    nonfinite = oob = 0
    t0 = time.perf_counter()
    for k in range(n):
        u = ctrl.step(y, y)
        if not math.isfinite(u):
            nonfinite += 1
        elif not ctrl.u_min <= u <= ctrl.u_max:
            oob += 1
        if k % 100 == 0 or k == n - 1:
            th = ctrl.rls.theta
            th_max = max(th_max, float(np.max(np.abs(th))))
            tr_max = max(tr_max, float(np.trace(ctrl.rls.P)))
    return {"steps": n, "theta_abs_max": th_max, "trace_P_max": tr_max,
            "trace_P_bound": float(ctrl.rls.max_trace),
            "theta_final": [float(v) for v in ctrl.rls.theta],
            "theta_nominal": [float(v) for v in ctrl.nominal.theta],
            "bounded": bool(math.isfinite(th_max) and th_max < 1e3
                            and tr_max <= ctrl.rls.max_trace * (1 + 1e-9)),
            "nonfinite": nonfinite, "out_of_bounds": oob,
            "wall_time_s": time.perf_counter() - t0}


def wall_clock(steps: int = 1000, Ts: float = 0.01, seed: int = 1) -> dict[str, Any]:
    """PI on the rig in real time at ``Ts``: deadline figures, plus a few injected faults
    (NaN, missing, exception and one real overrun of 1.5 periods) handled on the real clock
    and watchdog."""
    n = positive_int("steps", steps)
    clock = MonotonicClock()
    plant = RecordingPlant(VirtualRig(load_kg=0.0, Ts=Ts, seed=seed))
    kinds = ("nan", "missing", "exception", "overrun")
    schedule = fault_schedule(n, Ts, kinds, spacing=max(25, n // 5)) if n >= 60 else {}
    io = FaultyIO(RigIO(plant, clock, seed=seed), schedule)
    fc = FaultyController(PI(kp=0.65, ki=12.12, Ts=Ts), schedule, io, clock)
    loop = RealtimeLoop(io, fc, thesis_sine(0.0), clock=clock)
    try:
        run = loop.run(n)
    finally:
        clock.close()
    sc = _score("PI", "wall-clock", Ts, run, plant, schedule, "hold-last")
    d = run.deadline_stats()
    injected_overruns = sum(1 for _, _, k in _windows(schedule) if k == "overrun")
    return {"Ts": Ts, "steps": int(run.k.size), "controller": "PI",
            "overruns": int(d["overruns"]), "injected_overruns": injected_overruns,
            "unplanned_overruns": int(d["overruns"]) - injected_overruns,
            "worst_overrun_s": d["worst_overrun"], "skipped": int(d["skipped"]),
            "jitter_max_s": d["jitter_max"], "jitter_std_s": d["jitter_std"],
            "lateness_max_s": d["lateness_max"], "lateness_p99_s": d["lateness_p99"],
            "compute_median_s": d["compute_median"], "compute_max_s": d["compute_max"],
            "faults_injected": sc.injected, "faults_detected": sc.detected,
            "steps_to_safe": sc.steps_to_safe, "out_of_bounds": sc.out_of_bounds,
            "nonfinite": sc.nonfinite}


def run_campaign(steps: int = 1000, *, rls_steps: int = 100_000, wall_steps: int = 1000,
                 controllers: list[str] | None = None, policies: tuple[str, ...] =
                 ("hold-last", "retry", "stop"), seed: int = 1) -> CampaignResult:
    """Run the whole campaign (module docstring); ``steps`` periods per scenario (>= 100)."""
    n = positive_int("steps", steps, minimum=100)
    names = list(CONTROLLERS) if controllers is None else list(controllers)
    for c in names:
        if c not in CONTROLLERS:
            raise ValueError(f"controllers: unknown {c!r}; choose from {', '.join(CONTROLLERS)}")
    t_start = time.perf_counter()
    res = CampaignResult()
    for name in names:
        Ts, valves, build = CONTROLLERS[name]
        schedule = fault_schedule(n, Ts)
        for pol in policies:
            res.scenarios.append(_scenario(name, pol, Ts, valves, build(), n, schedule, pol,
                                           thesis_sine(0.0), seed=seed))
        if name in SOLVER_FAILURE:
            res.scenarios.append(_scenario(
                name, "solver-failure", Ts, valves, SOLVER_FAILURE[name](), n, {}, "hold-last",
                Rectangle(low=40.0, high=140.0, period=5.0), load_step=False, seed=seed))
    if rls_steps:
        res.rls = zero_excitation_rls(rls_steps)
    if wall_steps:
        res.wall = wall_clock(wall_steps, seed=seed)
    res.wall_time = time.perf_counter() - t_start
    return res


def format_figures(fig: dict[str, Any]) -> str:
    """The figures as a text report."""
    w = fig["wall_clock"]
    r = fig["rls"]
    lines = [
        f"fault-injection campaign: {fig['scenarios']} scenarios, controllers "
        f"{', '.join(fig['controllers'])}",
        f"steps run                          {fig['steps_run']} "
        f"({fig['loop_steps_simulated_time']} loop steps in simulated time, "
        f"{fig['rls_zero_excitation_steps']} zero-excitation RLS steps, "
        f"{fig['wall_clock_steps']} wall-clock steps)",
        f"faults injected                    {fig['faults_injected_total']}: "
        + ", ".join(f"{k} {v}" for k, v in fig["faults_injected"].items()),
        "faults detected                    "
        + ", ".join(f"{k} {v}" for k, v in fig["faults_detected"].items()),
        f"commands outside bounds            {fig['commands_out_of_bounds']}",
        f"non-finite commands                {fig['commands_nonfinite']}",
        f"steps to safe state after a fault  max {fig['steps_to_safe_max']}, mean "
        f"{fig['steps_to_safe_mean']:.3f} (plant periods not safe: "
        f"{fig['plant_periods_unsafe_after_fault']})",
        f"recovery after the fault clears    max {fig['recovery_steps_max']} steps "
        f"({fig['recovery_time_max_s']:.3f} s), mean {fig['recovery_steps_mean']:.2f} steps",
        f"stop policy ends in safe state     {'yes' if fig['stop_policy_ok'] else 'NO'}",
        f"load step                          {fig['load_step_kg'][0]:g} -> "
        f"{fig['load_step_kg'][1]:g} kg at mid-run",
    ]
    if r:
        lines.append(
            f"zero-excitation RLS ({r['steps']} steps) max |theta| {r['theta_abs_max']:.4g}, "
            f"max trace(P) {r['trace_P_max']:.4g} (bound {r['trace_P_bound']:.4g}), bounded "
            f"{'yes' if r['bounded'] else 'NO'}, non-finite commands {r['nonfinite']}")
    if w:
        lines.append(
            f"wall clock Ts = {w['Ts']:g} s, {w['steps']} steps: overruns {w['overruns']} "
            f"({w['injected_overruns']} injected, {w['unplanned_overruns']} unplanned), worst "
            f"overrun {w['worst_overrun_s'] * 1e3:.3f} ms, worst jitter "
            f"{w['jitter_max_s'] * 1e3:.3f} ms (std {w['jitter_std_s'] * 1e3:.3f} ms), "
            f"lateness p99 {w['lateness_p99_s'] * 1e3:.3f} ms, compute median "
            f"{w['compute_median_s'] * 1e6:.0f} us")
    lines.append(f"campaign wall time                 {fig['campaign_wall_time_s']:.1f} s")
    return "\n".join(lines)

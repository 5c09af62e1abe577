"""Fault-injection campaign on the virtual rig with every controller (SPEC section 10).

``run_campaign(steps=...)`` runs, for each controller of :data:`CONTROLLERS`:

* in simulated time (:class:`~mpc_muscle.realtime.SimulatedClock`, fast and deterministic),
  ``steps`` periods of the thesis sine with a 0 -> 7 kg load step at the half-way point and a
  fault injected every few periods, cycling through
  :data:`~mpc_muscle.campaign.inject.INJECTED_KINDS`: NaN, +/-inf and missing measurements,
  out-of-range spikes, jumps, a repeated sample, in-range spikes (+/-35 mm, one sample: the
  estimators' outlier tests), frozen values with fresh time stamps (1 s), read and write
  errors of the device, exceptions from the reference and the controller, non-finite and
  out-of-bound commands, slow steps (1.5 periods), process stalls (150 ms, nothing runs) and
  steps holding the GIL (1.5 periods, the watchdog cannot run; the device's own deadline
  must keep the valves shut); once with ``on_fault="hold-last"``, once with ``"retry"`` and
  once with ``"stop"`` (which must end the run at the first fault in the safe state);
* forced solver failures: the OSQP-based MPC and AMPC with ``max_iter = 1`` *and* the exact
  DAQP completion disabled, against a rectangle reference that saturates the input;
* zero-excitation RLS: AMPC fed a constant measurement for ``rls_steps`` (default 1e5) steps;

and once in real wall-clock time at Ts = 0.01 s (PI) for the deadline figures of this machine,
and once more in real time against the rig served from its own process
(:mod:`~mpc_muscle.campaign.served`), which is stopped with SIGSTOP mid-run (``server_stop``:
late replies, late writes). Every simulated-time run's log also fills the disk once
(``log_full``): a ``log_error`` fault, the run goes on and returns its whole record.

Each injected kind is counted as injected and as detected separately (a detection is a loop
fault of the matching kind in the window, or the controller's own outlier test for an in-range
spike). Every command the plant applies is recorded and checked: finite, inside [-10, 10] V
(or a ``ValveMode``), and the safe state from the detection of a fault until the controller is
trusted again. ``mpc-muscle campaign [--steps N] [--json]`` prints the figures; the default
runs more than 10^6 steps.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import positive_int
from ..configs import THESIS, ControllerConfig, nominal
from ..experiments import thesis_sine
from ..realtime import MonotonicClock, RealtimeLoop, RigIO, SimulatedClock
from ..references import Rectangle
from ..rig import VirtualRig
from . import served
from .inject import (
    INJECTED_KINDS,
    AdaptiveMPCNoExact,
    FaultyController,
    FaultyIO,
    FaultyReference,
    FullDisk,
    MPCNoExact,
    RecordingPlant,
    fault_schedule,
    log_failure_period,
    windows,
)
from .score import LOAD_STEP_WINDOW_S, ScenarioResult, score

__all__ = ["CONTROLLERS", "DEFAULT_STEPS", "INJECTED_KINDS", "SOLVER_FAILURE", "CampaignResult",
           "format_figures", "run_campaign", "wall_clock", "zero_excitation_rls"]

#: periods per simulated-time scenario by default: 20 full scenarios x 45,000 + 9 "stop"
#: scenarios (ended at the first fault, 10 % in) + 10^5 RLS + 1,000 wall-clock steps > 10^6
DEFAULT_STEPS = 45_000
#: load of the load step [kg]
LOAD_STEP_KG = 7.0

def _campaign_configs() -> dict[str, ControllerConfig]:
    c = THESIS
    return {"PI": c["PI"], "MRAC": c["MRAC"], "MPC-1pt": c["MPC-1pt"],
            "MPC-osqp": c["MPC"].with_params(name="MPC-osqp"),
            "MPC-active-set": c["MPC"].with_params(name="MPC-active-set", solver="active-set"),
            "AMPC": c["AMPC"], "OnOff-relay": c["OnOff-relay"], "OnOff-pred": c["OnOff-pred"],
            "OnOff-pred-BW": c["OnOff-pred-BW"]}


#: the controllers of the campaign: the thesis configurations (:mod:`mpc_muscle.configs`),
#: MPC once on OSQP and once on the exact active-set path
CONFIGS: dict[str, ControllerConfig] = _campaign_configs()
#: name -> (Ts [s], valves, builder)
CONTROLLERS: dict[str, tuple[float, str, Callable[[], Any]]] = {
    name: (c.Ts, c.valves, c.build) for name, c in CONFIGS.items()}
#: OSQP controllers with max_iter = 1 and the exact completion disabled (else DAQP answers
#: exactly and there is no failure to handle)
def _one_iteration(cls: Callable[..., Any], conf: ControllerConfig) -> Callable[[], Any]:
    """Builder of ``cls`` with the thesis settings of ``conf`` and OSQP's ``max_iter = 1``."""
    one = conf.with_params(solver_settings={"max_iter": 1})
    return lambda: cls(nominal(str(one.model)), **one.settings)


SOLVER_FAILURE = {"MPC-osqp": _one_iteration(MPCNoExact, THESIS["MPC"]),
                  "AMPC": _one_iteration(AdaptiveMPCNoExact, THESIS["AMPC"])}


@dataclass
class CampaignResult:
    """All scenarios plus the zero-excitation RLS and the wall-clock run."""

    scenarios: list[ScenarioResult] = field(default_factory=list)
    rls: dict[str, Any] = field(default_factory=dict)
    wall: dict[str, Any] = field(default_factory=dict)
    served: dict[str, Any] = field(default_factory=dict)
    hardware: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0

    def figures(self) -> dict[str, Any]:
        """Return the campaign figures as one JSON-able dict (see :func:`format_figures`)."""
        inj: dict[str, int] = {}
        det: dict[str, int] = {}
        loop: dict[str, int] = {}
        counts = [(s.injected, s.detected, s.faults) for s in self.scenarios]
        if self.served:
            counts.append((self.served["faults_injected"], self.served["faults_detected"], {}))
        if self.hardware:
            counts.append((self.hardware["faults_injected"], self.hardware["faults_detected"],
                           {}))
        for triple in counts:
            for src, dst in zip(triple, (inj, det, loop), strict=True):
                for k, v in src.items():
                    dst[k] = dst.get(k, 0) + v
        sts = [x for s in self.scenarios for x in s.steps_to_safe]
        rec = [(x, s.Ts) for s in self.scenarios for x in s.recovery_steps]
        steps = sum(s.steps for s in self.scenarios) + self.rls.get("steps", 0) \
            + self.wall.get("steps", 0) + self.served.get("steps", 0)
        return {
            "steps_run": int(steps),
            "loop_steps_simulated_time": int(sum(s.steps for s in self.scenarios)),
            "rls_zero_excitation_steps": int(self.rls.get("steps", 0)),
            "wall_clock_steps": int(self.wall.get("steps", 0)),
            "controllers": sorted({s.controller for s in self.scenarios}),
            "scenarios": len(self.scenarios),
            "faults_injected": dict(sorted(inj.items())),
            "faults_injected_total": int(sum(inj.values())),
            "faults_detected": {k: det.get(k, 0) for k in sorted(inj)},
            "loop_faults": dict(sorted(loop.items())),
            "unplanned_faults": int(sum(s.unplanned_faults for s in self.scenarios)),
            "load_step_faults": int(sum(s.load_step_faults for s in self.scenarios)),
            "frozen_undetected_driven_periods": int(sum(s.frozen_driven
                                                        for s in self.scenarios)),
            "frozen_detection_s_max": float(max((x * s.Ts for s in self.scenarios
                                                 for x in s.frozen_latency), default=0.0)),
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
            "log_failures_with_complete_record": int(sum(
                1 for s in self.scenarios if s.log_error and s.complete)),
            "log_failures_record_lost": int(sum(
                1 for s in self.scenarios if s.log_error and not s.complete)),
            "load_step_kg": [0.0, LOAD_STEP_KG],
            "rls": self.rls,
            "wall_clock": self.wall,
            "served": self.served,
            "hardware": self.hardware,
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
    fail_at = log_failure_period(steps, schedule)
    loop = RealtimeLoop(io, fc, FaultyReference(reference, io, schedule), clock=clock,
                        on_fault=on_fault, log=FullDisk(io, fail_at))
    try:
        run = loop.run(steps)
    finally:
        clock.close()
    return score(name, label, Ts, run, plant, schedule, on_fault, fc,
                 getattr(ctrl, "injected_failures", 0), log_fail_at=fail_at, steps=steps)


def zero_excitation_rls(steps: int = 100_000, y: float = 95.0) -> dict[str, Any]:
    """AMPC with a constant measurement and reference for ``steps`` steps.

    Returns the largest ``|theta|``, the largest ``trace(P)``, the final estimate and the
    counts of non-finite / out-of-bounds commands.
    """
    n = positive_int("steps", steps)
    ctrl = THESIS["AMPC"].build()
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
    """Run PI on the rig in real time at ``Ts`` [s]: deadline figures, and injected faults.

    A few faults (NaN, missing, exception and one real overrun of 1.5 periods) are injected
    and handled on the real clock and watchdog.
    """
    n = positive_int("steps", steps)
    clock = MonotonicClock()
    plant = RecordingPlant(VirtualRig(load_kg=0.0, Ts=Ts, seed=seed))
    kinds = ("nan", "missing", "exception", "overrun")
    schedule = fault_schedule(n, Ts, kinds, spacing=max(25, n // 5)) if n >= 60 else {}
    io = FaultyIO(RigIO(plant, clock, seed=seed), schedule)
    fc = FaultyController(THESIS["PI"].with_params(Ts=Ts).build(), schedule, io, clock)
    loop = RealtimeLoop(io, fc, thesis_sine(0.0), clock=clock)
    try:
        run = loop.run(n)
    finally:
        clock.close()
    sc = score("PI", "wall-clock", Ts, run, plant, schedule, "hold-last", fc)
    d = run.deadline_stats()
    injected_overruns = sum(1 for _, _, k in windows(schedule) if k == "overrun")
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


def _scenario_task(task: tuple[str, str, int, int]) -> ScenarioResult:
    """Run one scenario ``(controller name, policy or "solver-failure", steps, seed)``.

    Given by name, so that a worker process builds everything itself.
    """
    name, label, n, seed = task
    Ts, valves, build = CONTROLLERS[name]
    if label == "solver-failure":
        return _scenario(name, label, Ts, valves, SOLVER_FAILURE[name](), n, {}, "hold-last",
                         Rectangle(low=40.0, high=140.0, period=5.0), load_step=False,
                         seed=seed)
    return _scenario(name, label, Ts, valves, build(), n, fault_schedule(n, Ts), label,
                     thesis_sine(0.0), seed=seed)


def run_campaign(steps: int = DEFAULT_STEPS, *, rls_steps: int = 100_000, wall_steps: int = 1000,
                 controllers: list[str] | None = None, policies: tuple[str, ...] =
                 ("hold-last", "retry", "stop"), seed: int = 1,
                 progress: bool = False, jobs: int | None = None,
                 served_steps: int | None = None, hardware: bool = True) -> CampaignResult:
    """Run the whole campaign (module docstring); ``steps`` periods per scenario (>= 100).

    ``jobs`` worker processes (default: the number of cores; 1 runs in this process) run the
    simulated-time scenarios and the RLS test; every scenario is deterministic, so the figures
    do not depend on ``jobs``. The wall-clock sections run afterwards, alone: ``wall_steps``
    periods in process, ``served_steps`` (default ``wall_steps``; 0 skips; at least 60
    otherwise) against the rig server stopped mid-run (POSIX only); with ``hardware`` the
    device faults through the serial and Modbus paths (:mod:`~.hardware`, about 30 s).
    """
    n = positive_int("steps", steps, minimum=100)
    n_jobs = positive_int("jobs", (os.cpu_count() or 1) if jobs is None else jobs)
    names = list(CONTROLLERS) if controllers is None else list(controllers)
    for c in names:
        if c not in CONTROLLERS:
            raise ValueError(f"controllers: unknown {c!r}; choose from {', '.join(CONTROLLERS)}")
    t_start = time.perf_counter()
    res = CampaignResult()
    tasks = [(name, pol, n, seed) for name in names for pol in policies]
    tasks += [(name, "solver-failure", n, seed) for name in names if name in SOLVER_FAILURE]
    n_served = wall_steps if served_steps is None else served_steps
    if n_served:
        n_served = max(n_served, 60)      # room for the two stops
    bar = _bar(len(tasks) + bool(rls_steps) + bool(wall_steps) + bool(n_served) + hardware,
               progress)
    if n_jobs == 1:
        for task in tasks:
            res.scenarios.append(_scenario_task(task))
            bar.update(1)
        if rls_steps:
            res.rls = zero_excitation_rls(rls_steps)
            bar.update(1)
    else:
        import concurrent.futures as cf
        import multiprocessing

        with cf.ProcessPoolExecutor(n_jobs, mp_context=multiprocessing.get_context("spawn")
                                    ) as pool:
            rls = pool.submit(zero_excitation_rls, rls_steps) if rls_steps else None
            futures = [pool.submit(_scenario_task, task) for task in tasks]
            pending: list[cf.Future[Any]] = [*futures, *([rls] if rls is not None else [])]
            for f in cf.as_completed(pending):
                f.result()  # raise a worker's error here
                bar.update(1)
            res.scenarios = [f.result() for f in futures]
            if rls is not None:
                res.rls = rls.result()
    if wall_steps:
        res.wall = wall_clock(wall_steps, seed=seed)
        bar.update(1)
    if n_served and served.available():
        res.served = served.served_stall(n_served, seed=seed)
        bar.update(1)
    if hardware:
        from .hardware import hardware_section

        res.hardware = hardware_section(seed=seed)
        bar.update(1)
    bar.close()
    res.wall_time = time.perf_counter() - t_start
    return res


def _bar(total: int, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="campaign", unit="scenario", disable=not enabled)


def format_figures(fig: dict[str, Any]) -> str:
    """Return the figures as a text report."""
    w = fig["wall_clock"]
    r = fig["rls"]
    sv = fig.get("served", {})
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
        f"unplanned faults                   {fig['unplanned_faults']} (not explained by an "
        "injection)",
        f"faults after the load step         {fig['load_step_faults']} (within "
        f"{LOAD_STEP_WINDOW_S:g} s of the {LOAD_STEP_KG:g} kg step: the load drops and sways)",
        f"frozen sensor detected after       at most {fig['frozen_detection_s_max']:.2f} s; "
        f"undetected while driven: {fig['frozen_undetected_driven_periods']} periods",
        f"commands outside bounds            {fig['commands_out_of_bounds']}",
        f"non-finite commands                {fig['commands_nonfinite']}",
        f"steps to safe state after a fault  max {fig['steps_to_safe_max']}, mean "
        f"{fig['steps_to_safe_mean']:.3f} (plant periods not safe: "
        f"{fig['plant_periods_unsafe_after_fault']})",
        f"recovery after the fault clears    max {fig['recovery_steps_max']} steps, "
        f"longest {fig['recovery_time_max_s']:.3f} s (each the largest over the scenarios, "
        f"whose periods differ), mean {fig['recovery_steps_mean']:.2f} steps",
        f"stop policy ends in safe state     {'yes' if fig['stop_policy_ok'] else 'NO'}",
        f"log disk full: record returned     {fig['log_failures_with_complete_record']} runs "
        f"(lost: {fig['log_failures_record_lost']})",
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
    if sv:
        lines.append(
            f"served rig stopped {sv['faults_injected']['server_stop']} x {sv['stop_periods']} "
            f"periods: detected {sv['faults_detected']['server_stop']}, controlled on old "
            f"samples {sv['controlled_on_old_samples']}, plant driven without a fresh sample "
            f"{sv['plant_driven_without_fresh_sample']}, late replies discarded "
            f"{sv['late_replies_discarded']}, late writes dropped {sv['late_writes_dropped']}, "
            f"|r - y| {sv['tracking_error_before_mm']:.2f} mm before, "
            f"{sv['tracking_error_after_mm']:.2f} mm after")
    from .hardware import format_hardware

    lines += format_hardware(fig.get("hardware", {}))
    lines.append(f"campaign wall time                 {fig['campaign_wall_time_s']:.1f} s")
    return "\n".join(lines)

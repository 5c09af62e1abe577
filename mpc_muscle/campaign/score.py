"""Scoring one campaign run: injected vs detected per kind, and time to the safe state.

The score also checks the commands the plant really applied.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..realtime import RealtimeRun
from .inject import DETECTED_BY, LOG_FULL, MUST_DETECT, FaultyController, RecordingPlant, windows

__all__ = ["ScenarioResult", "score"]

#: periods after a window's end within which its detection still counts (frozen sensors are
#: recognised after the stuck test's 0.5 s; a stall is seen when the loop wakes up)
_GRACE = 2


@dataclass
class ScenarioResult:
    """One loop run of the campaign.

    ``injected`` / ``detected`` count fault windows by injected kind (a window is detected
    when a loop fault of the matching kind, or the controller's own outlier test, falls in
    it); ``faults`` counts the loop's fault records by their kind. ``steps_to_safe`` and
    ``plant_unsafe`` cover the kinds that must be detected; ``frozen_driven`` counts periods
    the valves were driven during undetected frozen readings. ``complete``: the record holds
    every period it ran (all ``steps`` unless the policy stopped it), also after a log failure
    (``log_error``, ``log_lines_lost``).
    """

    controller: str
    scenario: str
    Ts: float
    steps: int
    injected: dict[str, int]
    detected: dict[str, int]
    faults: dict[str, int]
    out_of_bounds: int
    nonfinite: int
    steps_to_safe: list[int]
    plant_unsafe: int
    recovery_steps: list[int]
    stopped: bool
    stop_ok: bool
    frozen_driven: int
    frozen_latency: list[int]
    unplanned_faults: int
    deadline: dict[str, float]
    complete: bool = True
    log_error: str = ""
    log_lines_lost: int = 0
    load_step_faults: int = 0


def _detected(kind: str, first: int, last: int, fault_k: dict[int, set[str]],
              outliers: set[int], stop_k: int) -> int | None:
    """Period in which window ``(first, last, kind)`` was detected, or None."""
    kinds = DETECTED_BY[kind]
    hi = last + _GRACE + (1 if kind == "frozen" else 0)
    for j in range(first, min(hi, stop_k) + 1):
        if kinds & fault_k.get(j, set()) or (kind == "spike_in_range" and j in outliers):
            return j
    return None


@dataclass
class _Tally:
    """What :func:`score` accumulates over the fault windows of one run (periods, counts)."""

    injected: dict[str, int] = field(default_factory=dict)
    detected: dict[str, int] = field(default_factory=dict)
    steps_to_safe: list[int] = field(default_factory=list)
    recovery: list[int] = field(default_factory=list)
    unsafe: int = 0
    frozen_driven: int = 0
    frozen_latency: list[int] = field(default_factory=list)
    explained: set[int] = field(default_factory=set)


def _fault_periods(run: RealtimeRun) -> dict[int, set[str]]:
    """Return period k -> the kinds of the loop faults recorded in it."""
    fault_k: dict[int, set[str]] = {}
    for f in run.faults:
        fault_k.setdefault(f.k, set()).add(f.kind)
    return fault_k


def _resumed(run: RealtimeRun, executed: dict[int, int], last: int, last_k: int) -> int:
    """Return the first period after ``last`` run under control (``last_k + 1`` if none)."""
    return next((j for j in range(last + 1, last_k + 1)
                 if (i := executed.get(j)) is not None and run.state[i] == "run"),
                last_k + 1)


def _score_window(tally: _Tally, window: tuple[int, int, str], j_det: int | None,
                  resumed: int, last_k: int, run: RealtimeRun, executed: dict[int, int],
                  plant: RecordingPlant) -> None:
    """Add fault ``window`` ``(first, last, kind)``, detected in period ``j_det``, to ``tally``.

    Periods: the steps to the safe state count from ``first`` (10**6 when a kind that must be
    detected was not); the plant's commands from the detection to ``resumed`` (the first
    period under control again; ``last_k``: the run's last period) are checked for the safe
    state.
    """
    first, last, kind = window
    if j_det is None:
        if kind == "frozen":
            tally.frozen_driven += sum(plant.driven(j) for j in range(first, last + 1)
                                       if j < len(plant.applied))
        if kind in MUST_DETECT:
            tally.steps_to_safe.append(10 ** 6)        # never: reported as a failure
        return
    tally.detected[kind] = tally.detected.get(kind, 0) + 1
    if kind not in MUST_DETECT and kind != "frozen":
        return                             # an absorbed outlier: no safe state needed
    s = j_det - first
    i = executed.get(j_det)
    if i is not None and run.state[i] == "retried":
        tally.steps_to_safe.append(0)      # safe state, then the retry cleared it in-period
        tally.recovery.append(0)
        return
    flist = [f for f in run.faults if f.k == j_det and not f.retried]
    if flist:
        s += max(f.safe_after for f in flist)
    if kind == "frozen":
        tally.frozen_latency.append(s)     # the stuck test needs 0.5 s of evidence
    else:
        tally.steps_to_safe.append(s)
    # the plant: safe from the detection (plus the fault's own delay) until resumed
    for j in range(first + s, min(resumed, len(plant.applied))):
        if not plant.is_safe(j):
            tally.unsafe += 1
    if resumed <= last_k:
        tally.recovery.append(resumed - last)


def _score_solver(tally: _Tally, run: RealtimeRun, plant: RecordingPlant,
                  solver_injected: int) -> None:
    """Add the injected solver failures (OSQP failures, exact completion disabled)."""
    tally.injected["solver_failure"] = solver_injected
    fb = [f for f in run.faults if f.kind == "solver_fallback"]
    tally.detected["solver_failure"] = len(fb)
    for f in fb:
        tally.steps_to_safe.append(f.safe_after)
        tally.explained.add(f.k)
        if f.k + f.safe_after < len(plant.applied) and not plant.is_safe(f.k + f.safe_after):
            tally.unsafe += 1
    tally.recovery.extend(b - a + 1 for a, b in run.recoveries)


def _score_log(tally: _Tally, run: RealtimeRun, fail_at: int | None, last_k: int) -> None:
    """Add the log's full disk from period ``fail_at`` (detected: a log_error fault then)."""
    if fail_at is None or fail_at > last_k:
        return
    tally.injected[LOG_FULL] = 1
    window = range(fail_at, fail_at + _GRACE + 1)
    if any(f.kind == "log_error" and f.k in window for f in run.faults):
        tally.detected[LOG_FULL] = 1
    tally.explained.update(window)


#: seconds after a scheduled load step in which a controller's fault is the load's doing (the
#: hanging load drops and sways on its hanger, and the potentiometer on it reads the sway)
LOAD_STEP_WINDOW_S = 5.0


def score(name: str, label: str, Ts: float, run: RealtimeRun, plant: RecordingPlant,
          schedule: dict[int, str], on_fault: str, ctrl: FaultyController | Any = None,
          solver_injected: int = 0, log_fail_at: int | None = None,
          steps: int | None = None) -> ScenarioResult:
    """Score one run (see :class:`ScenarioResult`).

    ``log_fail_at``: the period the log's disk filled up in (None: it did not); ``steps``:
    the periods asked for (default: those run). A fault within :data:`LOAD_STEP_WINDOW_S` of
    one of the plant's scheduled load steps (``plant.load_schedule``) is explained by it, and
    counted in ``load_step_faults``.
    """
    executed = {int(k): i for i, k in enumerate(run.k)}
    last_k = int(run.k[-1]) if run.k.size else -1
    fault_k = _fault_periods(run)
    outliers: set[int] = getattr(ctrl, "outliers", set())
    tally = _Tally()
    for first, last, kind in windows(schedule):
        if first > last_k:
            continue
        tally.injected[kind] = tally.injected.get(kind, 0) + 1
        j_det = _detected(kind, first, last, fault_k, outliers, last_k)
        resumed = _resumed(run, executed, last, last_k)
        tally.explained.update(range(first, resumed + 1))
        _score_window(tally, (first, last, kind), j_det, resumed, last_k, run, executed, plant)
    # solver failures: injected = OSQP failures with the exact completion disabled
    if solver_injected:
        _score_solver(tally, run, plant, solver_injected)
    _score_log(tally, run, log_fail_at, last_k)
    n_ls = round(LOAD_STEP_WINDOW_S / Ts)
    load_window = {k for k0 in getattr(plant, "load_schedule", {}) for k in range(k0, k0 + n_ls)}
    load_step_faults = sum(1 for f in run.faults
                           if f.k in load_window and f.k not in tally.explained)
    tally.explained.update(load_window)
    stop_ok = True
    rec = tally.recovery
    if on_fault == "stop":
        stop_ok = run.stopped and all(plant.is_safe(j) for j in
                                      range(last_k + 1, len(plant.applied)))
        rec = []
    unplanned = sum(1 for f in run.faults if f.k not in tally.explained)
    return ScenarioResult(
        controller=name, scenario=label, Ts=Ts, steps=int(run.k.size), injected=tally.injected,
        detected=tally.detected, faults=run.fault_counts(), out_of_bounds=plant.out_of_bounds,
        nonfinite=plant.nonfinite, steps_to_safe=tally.steps_to_safe, plant_unsafe=tally.unsafe,
        recovery_steps=rec, stopped=run.stopped, stop_ok=stop_ok,
        frozen_driven=tally.frozen_driven, frozen_latency=tally.frozen_latency,
        unplanned_faults=unplanned, deadline=run.deadline_stats(),
        complete=run.stopped or steps is None or run.k.size == steps, log_error=run.log_error,
        log_lines_lost=run.log_lines_lost, load_step_faults=load_step_faults)

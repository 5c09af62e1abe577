"""Scoring one campaign run: injected vs detected per kind, time to the safe state, and the
commands the plant really applied."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..realtime import RealtimeRun
from .inject import DETECTED_BY, MUST_DETECT, FaultyController, RecordingPlant, windows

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
    the valves were driven during undetected frozen readings.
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


def _detected(kind: str, first: int, last: int, fault_k: dict[int, set[str]],
              outliers: set[int], stop_k: int) -> int | None:
    """Period in which window ``(first, last, kind)`` was detected, or None."""
    kinds = DETECTED_BY[kind]
    hi = last + _GRACE + (1 if kind == "frozen" else 0)
    for j in range(first, min(hi, stop_k) + 1):
        if kinds & fault_k.get(j, set()) or (kind == "spike_in_range" and j in outliers):
            return j
    return None


def score(name: str, label: str, Ts: float, run: RealtimeRun, plant: RecordingPlant,
          schedule: dict[int, str], on_fault: str, ctrl: FaultyController | Any = None,
          solver_injected: int = 0) -> ScenarioResult:
    """Score one run (see :class:`ScenarioResult`)."""
    executed = {int(k): i for i, k in enumerate(run.k)}
    last_k = int(run.k[-1]) if run.k.size else -1
    fault_k: dict[int, set[str]] = {}
    for f in run.faults:
        fault_k.setdefault(f.k, set()).add(f.kind)
    outliers = getattr(ctrl, "outliers", set())
    injected: dict[str, int] = {}
    detected: dict[str, int] = {}
    sts: list[int] = []
    rec: list[int] = []
    unsafe = frozen_driven = 0
    frozen_latency: list[int] = []
    explained: set[int] = set()
    for first, last, kind in windows(schedule):
        if first > last_k:
            continue
        injected[kind] = injected.get(kind, 0) + 1
        j_det = _detected(kind, first, last, fault_k, outliers, last_k)
        resumed = next((j for j in range(last + 1, last_k + 1)
                        if (i := executed.get(j)) is not None and run.state[i] == "run"),
                       last_k + 1)
        explained.update(range(first, resumed + 1))
        if j_det is None:
            if kind == "frozen":
                frozen_driven += sum(plant.driven(j) for j in range(first, last + 1)
                                     if j < len(plant.applied))
            if kind in MUST_DETECT:
                sts.append(10 ** 6)        # never: reported as a failure
            continue
        detected[kind] = detected.get(kind, 0) + 1
        if kind not in MUST_DETECT and kind != "frozen":
            continue                       # an absorbed outlier: no safe state needed
        s = j_det - first
        i = executed.get(j_det)
        if i is not None and run.state[i] == "retried":
            sts.append(0)                  # safe state, then the retry cleared it in-period
            rec.append(0)
            continue
        flist = [f for f in run.faults if f.k == j_det and not f.retried]
        if flist:
            s += max(f.safe_after for f in flist)
        if kind == "frozen":
            frozen_latency.append(s)       # the stuck test needs 0.5 s of evidence
        else:
            sts.append(s)
        # the plant: safe from the detection (plus the fault's own delay) until resumed
        for j in range(first + s, min(resumed, len(plant.applied))):
            if not plant.is_safe(j):
                unsafe += 1
        if resumed <= last_k:
            rec.append(resumed - last)
    # solver failures: injected = OSQP failures with the exact completion disabled
    if solver_injected:
        injected["solver_failure"] = solver_injected
        fb = [f for f in run.faults if f.kind == "solver_fallback"]
        detected["solver_failure"] = len(fb)
        for f in fb:
            sts.append(f.safe_after)
            explained.add(f.k)
            if f.k + f.safe_after < len(plant.applied) and not plant.is_safe(f.k + f.safe_after):
                unsafe += 1
        rec.extend(b - a + 1 for a, b in run.recoveries)
    stop_ok = True
    if on_fault == "stop":
        stop_ok = run.stopped and all(plant.is_safe(j) for j in
                                      range(last_k + 1, len(plant.applied)))
        rec = []
    unplanned = sum(1 for f in run.faults if f.k not in explained)
    return ScenarioResult(
        controller=name, scenario=label, Ts=Ts, steps=int(run.k.size), injected=injected,
        detected=detected, faults=run.fault_counts(), out_of_bounds=plant.out_of_bounds,
        nonfinite=plant.nonfinite, steps_to_safe=sts, plant_unsafe=unsafe,
        recovery_steps=rec, stopped=run.stopped, stop_ok=stop_ok, frozen_driven=frozen_driven,
        frozen_latency=frozen_latency,
        unplanned_faults=unplanned, deadline=run.deadline_stats())

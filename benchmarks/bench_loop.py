"""Closed-loop overhead of ``simulate()``: per-step cost beyond the plant and the controller.

Baseline in the same run: the bare loop ``rig.step(controller.step(y, r))``. ``simulate`` of a
zero-cost controller on the rig gives the bookkeeping overhead per step (reading the true
value, recording, diagnostics); ``simulate`` of the thesis MPC (exact active-set path) on the
rig gives the steps per second a sweep sees. Median and p99 over R repeats of N steps, the
four cases interleaved repeat by repeat (machine load hits them alike).

Run: ``python benchmarks/bench_loop.py [--steps N] [--repeats R] [--json PATH] [--quick]``
(results as JSON, default ``benchmarks/results/bench_loop.json``).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm


class Zero:
    """A controller that costs nothing (0 V)."""

    Ts = 0.01

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, y: float, r: Any) -> float:
        """Return 0 V."""
        return 0.0


def bare(n: int, ctrl: Any, Ts: float) -> float:
    """Wall time [s] of ``n`` steps of the bare loop."""
    rig = mm.VirtualRig(Ts=Ts)
    ctrl.reset()
    m = rig.reset()
    r = np.full(5, 95.0)
    t0 = time.perf_counter()
    for _ in range(n):
        m = rig.step(ctrl.step(m.displacement, r))
    return time.perf_counter() - t0


def simulated(n: int, ctrl: Any, Ts: float) -> float:
    """Wall time [s] of ``simulate`` for ``n`` steps."""
    rig = mm.VirtualRig(Ts=Ts)
    t0 = time.perf_counter()
    mm.simulate(rig, ctrl, mm.references.Sine(95.0, 25.0, 0.2), n * Ts)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=7)
    add_arguments(ap, "bench_loop")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 300, 2
    res = Results("bench_loop", args, interleaved=True)
    n, R = args.steps, args.repeats
    mpc = mm.MPC(mm.catalog.load("thesis-g3"), Hp=5, Hu=5, Q=1.0, R=0.1, solver="active-set")
    print(f"{n} steps, {R} repeats, per step [us] (median / p99 over repeats)")
    print(f"{'case':<44} {'median':>8} {'p99':>8}")
    cases = (("bare loop, zero controller, Ts 0.01", bare, Zero(), 0.01, None),
             ("simulate, zero controller, Ts 0.01", simulated, Zero(), 0.01,
              "bare loop, zero controller, Ts 0.01"),
             ("bare loop, MPC active-set, Ts 0.1", bare, mpc, 0.1, None),
             ("simulate, MPC active-set, Ts 0.1", simulated, mpc, 0.1,
              "bare loop, MPC active-set, Ts 0.1"))
    for _, fn, ctrl, Ts, _ in cases:
        fn(200, ctrl, Ts)  # warm-up (compiles the rig physics on a first run)
    times: dict[str, list[float]] = {label: [] for label, *_ in cases}
    for _ in range(R):  # interleaved repeat by repeat
        for label, fn, ctrl, Ts, _ in cases:
            times[label].append(fn(n, ctrl, Ts) / n * 1e6)
    rows = {label: np.array(t) for label, t in times.items()}
    for label, *_, contender in cases:
        t = rows[label]
        print(f"{label:<44} {np.median(t):8.2f} {np.percentile(t, 99):8.2f}")
        res.case(label, t, contender=contender, steps=n)
    over = np.median(rows["simulate, zero controller, Ts 0.01"]
                     - rows["bare loop, zero controller, Ts 0.01"])
    sps = 1e6 / np.median(rows["simulate, MPC active-set, Ts 0.1"])
    print(f"simulate() overhead per step: {over:.2f} us; simulate of MPC (active set) on the "
          f"rig: {sps:,.0f} steps/s")
    res.figure("simulate_overhead", over, "us per step")
    res.figure("simulate_mpc_steps_per_s", sps, "steps/s")
    res.write()


if __name__ == "__main__":
    main()

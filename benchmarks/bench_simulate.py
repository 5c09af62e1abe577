"""Free-run simulation speed of ``thesis-g1-bw`` over 1e5 steps: numpy path vs CasADi mapaccum.

Run: ``python benchmarks/bench_simulate.py [--steps N] [--repeats R] [--json PATH] [--quick]``.
Prints the median and p99 of the wall time per rollout and steps per second (the three paths
interleaved repeat by repeat; ``rollout`` runs in one repeat of five); the mapaccum Function is
built once (its construction time is reported separately) as a rig loop or a sweep would use
it. Results as JSON, default ``benchmarks/results/bench_simulate.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=15)
    add_arguments(ap, "bench_simulate")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 2000, 3
    res = Results("bench_simulate", args, interleaved=True)
    N = args.steps
    m = mm.catalog.load("thesis-g1-bw")
    p = 0.13 + 0.13 * np.sin(2 * np.pi * 0.2 * 0.1 * np.arange(N))  # 0 .. 0.26 MPa
    t0 = time.perf_counter()
    F = m.mapaccum(N)
    build = time.perf_counter() - t0
    P = np.tile(m.params.reshape(-1, 1), (1, N))
    x0 = np.zeros(m.nx)
    runs = {
        "numpy simulate() (Python floats)": lambda: m.simulate(p),
        "numpy rollout() (step_numpy)": lambda: m.rollout(p),
        "casadi mapaccum (prebuilt)": lambda: F(x0, p.reshape(1, -1), P),
    }
    ref = m.simulate(p)
    err = np.max(np.abs(np.asarray(F(x0, p.reshape(1, -1), P))[0, :-1] - ref[1:]))
    print(f"thesis-g1-bw free run, {N} steps, {args.repeats} repeats "
          f"(mapaccum build {build * 1e3:.1f} ms, max |casadi - numpy| = {err:.2e} mm)")
    print(f"{'path':<36} {'median [ms]':>12} {'p99 [ms]':>10} {'steps/s (median)':>18}")
    reps = {name: args.repeats if "rollout" not in name else max(3, args.repeats // 5)
            for name in runs}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for i in range(args.repeats):  # interleaved; rollout() in every fifth repeat
        for name, fn in runs.items():
            if len(times[name]) < reps[name] and (reps[name] == args.repeats or i % 5 == 0
                                                  or args.repeats - i <= reps[name]
                                                  - len(times[name])):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
    base = None
    first = next(iter(runs))
    for name in runs:
        t = np.array(times[name])
        med = float(np.median(t))
        base = base or med
        print(f"{name:<36} {med * 1e3:>12.2f} {np.percentile(t, 99) * 1e3:>10.2f} "
              f"{N / med:>18,.0f}   x{base / med:.2f} vs simulate()")
        res.case(name, t * 1e3, unit="ms per rollout", steps=N,
                 contender=None if name == first else first, steps_per_s=N / med)
    res.figure("mapaccum_build", build * 1e3, "ms")
    res.figure("max_abs_casadi_minus_numpy", err, "mm")
    res.write()


if __name__ == "__main__":
    main()

"""Per-step latency of adaptive MPC (RLS update + matrix rebuild + QP) against fixed MPC.

Scenario of issue 3: nominal G3, Ts = 0.1 s, Hp = Hu = 5, Q = 1, R = 0.1, |u| <= 10 V, the thesis
sine 95 +/- 25 mm (saturated most of the time) and 30 +/- 15 mm, 600-step closed loops against
G3, repeated, the controllers interleaved repeat by repeat. Time around ``step()`` only.
Run: ``python benchmarks/bench_ampc.py [--repeats N] [--json PATH] [--quick]`` (results as
JSON, default ``benchmarks/results/bench_ampc.json``; ratios against the numpy AMPC).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm


def run(make, ref, n=600):
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)  # the printed model: 95 mm saturates it
    ctrl = make()
    x = np.zeros(2)
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        u = ctrl.step(x[0], ref[k + 1: k + 6])
        times[k] = time.perf_counter() - t0
        x = g3.step_numpy(x, u)
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--steps", type=int, default=600)
    add_arguments(ap, "bench_ampc")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.steps = 1, 30
    res = Results("bench_ampc", args, interleaved=True)
    n = args.steps
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)  # the printed model: 95 mm saturates it
    t = np.arange(n + 100) * 0.1
    refs = {"sine 95+/-25": 95 + 25 * np.sin(2 * np.pi * 0.2 * t),
            "sine 30+/-15": 30 + 15 * np.sin(2 * np.pi * 0.2 * t)}
    makers = {
        "MPC osqp (fixed model)": lambda: mm.MPC(g3, Hp=5, Hu=5),
        "AMPC osqp": lambda: mm.AdaptiveMPC(g3, Hp=5, Hu=5),
        "MPC active-set (fixed)": lambda: mm.MPC(g3, Hp=5, Hu=5, solver="active-set"),
        "AMPC active-set": lambda: mm.AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set"),
        # the same controller on the numpy references (rebuild, box QP, RLS arithmetic): the
        # baseline of the ratio column
        "AMPC active-set, numpy": lambda: mm.AdaptiveMPC(
            g3, Hp=5, Hu=5, solver="active-set", compiled=False,
            rls=mm.RLS(g3.theta, P0=1e3, forgetting=0.98, sign_index=g3.na,
                       min_abs=0.1 * abs(float(g3.theta[g3.na])),
                       innovation_gate=mm.InnovationGate(k=6.0, floor=2.0), compiled=False)),
        "AMPC unconstrained+clip": lambda: mm.AdaptiveMPC(g3, Hp=5, Hu=5, constrained=False),
    }
    # contenders interleaved repeat by repeat, so machine load hits all of them alike
    times: dict[tuple[str, str], list[np.ndarray]] = {}
    for make in makers.values():
        for ref in refs.values():
            run(make, ref, n)  # warm-up
    for _ in range(args.repeats):
        for name, make in makers.items():
            for rname, ref in refs.items():
                times.setdefault((name, rname), []).append(run(make, ref, n))
    print(f"{'controller':<26} {'reference':<14} {'median [us]':>12} {'p99 [us]':>10} "
          f"{'x numpy AMPC':>13}")
    base = {r: np.median(np.concatenate(times[("AMPC active-set, numpy", r)])) for r in refs}
    for (name, rname), parts in times.items():
        tt = np.concatenate(parts)
        print(f"{name:<26} {rname:<14} {np.median(tt) * 1e6:>12.1f} "
              f"{np.percentile(tt, 99) * 1e6:>10.1f} {np.median(tt) / base[rname]:>13.2f}")
        res.case(f"{name} | {rname}", tt * 1e6, controller=name, reference=rname,
                 contender=None if name == "AMPC active-set, numpy"
                 else f"AMPC active-set, numpy | {rname}")
    res.write()


if __name__ == "__main__":
    main()

"""Per-step latency of predictive On/Off control (section 5.8): enumeration vs branch-and-bound.

A 600-step run (Ts = 0.1 s) on the G4 plant (Keep holds the displacement) with the G4 nominal
model, for a saturated sine 95 +/- 25 mm (above the 42 mm G4 can reach) and a reachable one
20 +/- 15 mm, both 0.2 Hz; P = 4, 6, 8, 10, 12. Prints median / p99 step time [us] and the mean
number of tree nodes evaluated per step.

Targets (issue 4): P = 4 median <= 20 us; P = 10 median <= 200 us and p99 <= 1 ms with the
faster exact method; P = 12 median <= 1 ms.

``--hybrid`` adds the G4 + Bouc-Wen nominal model (P <= 8), ``--g3`` the second-order G3 model
(P <= 10; no pruning bound, so branch-and-bound visits most of the tree): the searches by blocks
of affine tables, whose products are written out in a fixed order (``mpc_muscle._ordered``).

The two methods run their own closed loops side by side, interleaved step by step (machine
load hits both alike). Results as JSON (``--json PATH``, default
``benchmarks/results/bench_onoff.json``; ratios bnb / enumerate); ``--quick``: 20 steps, P = 4.

Run: ``python benchmarks/bench_onoff.py [--steps N] [--horizons 4 6 ..] [--hybrid] [--g3]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm
from mpc_muscle.controllers.onoff import PredictiveOnOff

SINES = {"95+/-25": (95.0, 25.0), "20+/-15": (20.0, 15.0)}


def run(model_name: str, P: int, methods: tuple[str, ...], offset: float, amp: float,
        steps: int) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per method: (step times [s], nodes per step, MAE [mm]); the loops interleaved."""
    Ts = 0.1
    r = offset + amp * np.sin(2 * np.pi * 0.2 * Ts * np.arange(steps + P + 1))
    loops = []
    for method in methods:
        model = mm.catalog.load(model_name, y_op=0.0)  # printed: 95 mm is beyond its reach
        plant = mm.ModelPlant(mm.catalog.load("thesis-g4", y_op=0.0), keep="hold")
        loops.append((PredictiveOnOff(model, horizon=P, method=method), plant,
                      [plant.reset().displacement], np.empty(steps), np.empty(steps),
                      np.empty(steps)))
    for k in range(steps):
        for ctrl, plant, y, times, nodes, err in loops:
            t0 = time.perf_counter()
            mode = ctrl.step(y[0], r[k + 1:k + 1 + P])
            times[k] = time.perf_counter() - t0
            nodes[k] = ctrl.info.extra["nodes"]
            y[0] = plant.step(mode).displacement
            err[k] = abs(y[0] - r[k + 1])
    return {m: (times, nodes, float(err.mean()))
            for m, (_, _, _, times, nodes, err) in zip(methods, loops, strict=True)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--horizons", type=int, nargs="+", default=[4, 6, 8, 10, 12])
    ap.add_argument("--hybrid", action="store_true",
                    help="also time the G4 + Bouc-Wen nominal model (P <= 8)")
    ap.add_argument("--g3", action="store_true",
                    help="also time the second-order G3 nominal model (P <= 10)")
    ap.add_argument("--only", action="store_true",
                    help="time only the models asked for with --hybrid / --g3 (not G4)")
    add_arguments(ap, "bench_onoff")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.horizons = 20, [4]
    res = Results("bench_onoff", args, interleaved=True)
    models = ([] if args.only else ["thesis-g4"]) + (["thesis-g4-bw"] if args.hybrid else []) \
        + (["thesis-g3"] if args.g3 else [])
    top = {"thesis-g4": 99, "thesis-g4-bw": 8, "thesis-g3": 10}
    print(f"{'model':13s} {'reference':9s} {'P':>3s} {'method':9s} {'median us':>10s} "
          f"{'p99 us':>9s} {'max us':>9s} {'nodes':>9s} {'MAE mm':>8s}")
    for model_name in models:
        for name, (off, amp) in SINES.items():
            for P in args.horizons:
                if P > top[model_name]:
                    continue
                out = run(model_name, P, ("enumerate", "bnb"), off, amp, args.steps)
                for method, (t, n, mae) in out.items():
                    print(f"{model_name:13s} {name:9s} {P:3d} {method:9s} "
                          f"{np.median(t) * 1e6:10.1f} {np.percentile(t, 99) * 1e6:9.1f} "
                          f"{t.max() * 1e6:9.1f} {n.mean():9.0f} {mae:8.3f}", flush=True)
                    case = f"{model_name} {name} P {P}"
                    res.case(f"{case} {method}", t * 1e6, model=model_name, reference=name,
                             P=P, method=method, max=float(t.max() * 1e6),
                             nodes=float(n.mean()), mae_mm=mae,
                             contender=f"{case} enumerate" if method == "bnb" else None)
    res.write()


if __name__ == "__main__":
    main()

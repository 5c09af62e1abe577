"""Exact active-set MPC on long horizons: bounded cache of affine laws vs DAQP called directly.

Thesis G3 (Eq. 5.49) as model and plant, ``MPC(solver="active-set")``, Hp = Hu = H, a
random-level reference (``mm.references.random_levels``: levels uniform in 0-130 mm, each held
5 samples, seed 0) that makes active sets rarely repeat. For each step the same box QP
(``P_v``, ``q_v = F_v p``, input bounds) is also handed to ``daqp.solve`` directly,
warm-started from its own previous active set, in the same process: the ratio of medians is
the figure (target <= 1.2 for the controller's whole step against DAQP's solve alone). Prints
the cache size [laws, MB], the hit rate and how many steps ran uncached.

Results as JSON (``--json PATH``, default ``benchmarks/results/bench_active_set_cache.json``;
``--quick``: 50 steps, H = 10).

Run: ``python benchmarks/bench_active_set_cache.py [--steps 6000] [--horizons 10 20 40]``
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import daqp
import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm
from mpc_muscle.controllers.mpc import MPC


def run(H: int, steps: int, mode: str = "auto") -> dict[str, Any]:
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    levels = mm.references.random_levels(steps + H + 1)
    ctrl = MPC(g3, Hp=H, Hu=H, solver="active-set")
    plant = mm.ModelPlant(g3)
    y = plant.reset().displacement
    box = ctrl.solve_strategy.box
    assert box is not None
    if mode != "auto":              # pin one path (for the comparison in the docstring)
        box.adaptive = False
        box.uncached = mode == "uncached"
    t_ctrl = np.empty(steps)
    t_daqp = np.empty(steps)
    worst = 0.0
    sense = np.zeros(H, dtype=np.int32)
    A0 = np.zeros((0, H))
    uncached = 0
    for k in range(steps):
        r = levels[k + 1:k + 1 + H]
        t0 = time.perf_counter()
        u = ctrl.step(y, r)
        t_ctrl[k] = time.perf_counter() - t0
        uncached += box.uncached
        # the same box QP, DAQP alone (parameter vector as the controller built it)
        p = ctrl.last_parameters
        t0 = time.perf_counter()
        q = box.F @ p
        v, _, _flag, info = daqp.solve(box.P, q, A0, box.hi, box.lo, sense,
                                      primal_tol=1e-12, dual_tol=1e-12)
        t_daqp[k] = time.perf_counter() - t0
        sense = (np.asarray(info["lam"]) != 0.0).astype(np.int32)
        worst = max(worst, abs(min(max(v[0] + ctrl.u_op, -10.0), 10.0) - u))
        y = plant.step(u).displacement
    return {"H": H, "ctrl_med": np.median(t_ctrl) * 1e6,
            "ctrl_p99": np.percentile(t_ctrl, 99) * 1e6,
            "daqp_med": np.median(t_daqp) * 1e6, "daqp_p99": np.percentile(t_daqp, 99) * 1e6,
            "laws": box.cache_size, "cache_MB": box.cache_bytes / 2**20,
            "hit": box.hit_rate, "uncached": uncached / steps,
            "max_du": worst, "t_ctrl": t_ctrl, "t_daqp": t_daqp}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--modes", nargs="+", default=["auto"],
                    choices=["auto", "cached", "uncached"])
    add_arguments(ap, "bench_active_set_cache")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.horizons = 50, [10]
    res = Results("bench_active_set_cache", args, interleaved=True,
                  note="each step: the controller's step, then DAQP alone on the same QP")
    print(f"{'mode':8s} {'H':>3s} {'ctrl med/p99 us':>17s} {'daqp med/p99 us':>17s} {'ratio':>6s} "
          f"{'laws':>6s} {'cache MB':>9s} {'hit':>5s} {'uncached':>9s} "
          f"{'|u-daqp| V':>10s}")
    for H in args.horizons:
        for mode in args.modes:
            m = run(H, args.steps, mode)
            print(f"{mode:8s} {H:3d} {m['ctrl_med']:8.1f}/{m['ctrl_p99']:8.1f} "
                  f"{m['daqp_med']:8.1f}/{m['daqp_p99']:8.1f} "
                  f"{m['ctrl_med'] / m['daqp_med']:6.2f} {m['laws']:6d} "
                  f"{m['cache_MB']:9.1f} {m['hit']:5.2f} {m['uncached']:9.2f} "
                  f"{m['max_du']:10.1e}", flush=True)
            res.case(f"daqp.solve H {H} ({mode})", m["t_daqp"] * 1e6, H=H, mode=mode)
            res.case(f"MPC active-set H {H} ({mode})", m["t_ctrl"] * 1e6, H=H, mode=mode,
                     contender=f"daqp.solve H {H} ({mode})", laws=m["laws"],
                     cache_MB=m["cache_MB"], hit_rate=m["hit"], uncached=m["uncached"],
                     max_abs_du_V=m["max_du"])
    res.write()


if __name__ == "__main__":
    main()

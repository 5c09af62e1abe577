"""Design study: QP solvers for the MPC and AMPC on the rig.

Run: ``python studies/solver_comparison.py [--duration S] [--out DIR]``. G3 (about 95 mm),
Hp = Hu = 5 and 12, Q 1, R 0.1, |u| <= 3 V (so that constraints are active), thesis sine, no
load; every installed solver among OSQP (default), the built-in active set, and the qpsolvers
backends quadprog / daqp / proxqp. Reports mean abs error [mm], step time median / p99 [ms],
fallbacks, and the largest command difference to OSQP [V].
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting

SOLVERS = ("osqp", "active-set", "quadprog", "daqp", "proxqp")


def main(duration: float = 30.0, out: str | Path = "out/solver_comparison") -> dict[str, Any]:
    """Print the solver table and write a bar chart of the step times."""
    g3 = ex.nominal("thesis-g3")
    skip = min(ex.SKIP, duration / 2)
    rows = []
    bars: dict[str, dict[str, float]] = {}
    for Hp in (5, 12):
        ref_cmd = None
        for solver in SOLVERS:
            try:
                ctrl = mm.MPC(g3, Hp=Hp, Hu=Hp, Q=1.0, R=0.1, u_min=-3.0, u_max=3.0,
                              solver=solver)
                rig = mm.VirtualRig(load_kg=0.0, Ts=0.1, seed=1)
                run = mm.simulate(rig, ctrl, ex.thesis_sine(0.0), duration, seed=1)
            except (ValueError, ImportError, mm.MpcMuscleError) as exc:
                rows.append({"Hp": Hp, "solver": solver, "error": str(exc).splitlines()[0]})
                continue
            m = run.metrics(skip=skip)
            if ref_cmd is None:
                ref_cmd = run.command
            rows.append({"Hp": Hp, "solver": solver, "mean": m["mean_abs_error"],
                         "med": m["step_time_median"] * 1e3, "p99": m["step_time_p99"] * 1e3,
                         "fallbacks": m["fallbacks"],
                         "du": float(np.max(np.abs(run.command - ref_cmd)))})
            bars.setdefault(solver, {})[f"Hp {Hp}"] = m["step_time_median"] * 1e3
    if bars:
        plotting.plot_bars(bars, Path(out) / "solver_step_time", y_label="median step time [ms]",
                           title="QP solvers, MPC (G3), |u| <= 3 V")
    print(f"{'Hp':>3} {'solver':<11} {'mean [mm]':>9} {'med [ms]':>8} {'p99 [ms]':>8} "
          f"{'fallb.':>6} {'max |du| vs osqp [V]':>20}")
    for r in rows:
        if "error" in r:
            print(f"{r['Hp']:>3} {r['solver']:<11} unavailable: {r['error'][:60]}")
        else:
            print(f"{r['Hp']:>3} {r['solver']:<11} {r['mean']:>9.2f} {r['med']:>8.3f} "
                  f"{r['p99']:>8.3f} {r['fallbacks']:>6d} {r['du']:>20.2e}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/solver_comparison")
    a = ap.parse_args()
    main(a.duration, a.out)

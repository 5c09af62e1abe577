"""Design study: constrained vs unconstrained (clipped) MPC under saturation.

Run: ``python studies/constrained_vs_unconstrained.py [--duration S] [--out DIR]``. MPC with
G3 (about 95 mm), Hp = Hu = 5, Q 1, R 0.1, Ts 0.1 s; the input bounds are tightened to
+/- 10, 5, 3 and 2 V so that the saturation is active (Fig. 5.16-5.17 discuss it), 0.2 and
0.3 Hz sine, no load. ``constrained=True`` solves the QP (OSQP, exact fast path);
``constrained=False`` clips the unconstrained optimum.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting

BOUNDS = (10.0, 5.0, 3.0, 2.0)


def main(duration: float = 30.0, out: str | Path = "out/constrained") -> dict[str, Any]:
    """Print mean / max abs error [mm], fraction of saturated steps; write the figures."""
    g3 = ex.nominal("thesis-g3")
    skip = min(ex.SKIP, duration / 2)
    rows = []
    for f in (0.2, 0.3):
        for ub in BOUNDS:
            runs = {}
            for cons in (True, False):
                rig = mm.VirtualRig(load_kg=0.0, Ts=0.1, seed=1)
                ctrl = mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, u_min=-ub, u_max=ub,
                              constrained=cons)
                run = mm.simulate(rig, ctrl, ex.thesis_sine(0.0, frequency=f), duration, seed=1)
                m = run.metrics(skip=skip)
                sat = float(np.mean(np.abs(run.command) >= ub - 1e-9))
                tag = "constrained" if cons else "clipped"
                runs[tag] = run
                rows.append({"f": f, "bound": ub, "mode": tag, "mean": m["mean_abs_error"],
                             "max": m["max_abs_error"], "saturated": sat,
                             "ms": m["step_time_median"] * 1e3})
            if ub == BOUNDS[-1]:
                plotting.plot_tracking(runs, Path(out) / f"constrained_{f:g}Hz".replace(".", "p"),
                                       title=f"|u| <= {ub:g} V, {f:g} Hz", t_max=20.0)
    print(f"{'f [Hz]':>6} {'|u|max':>6} {'mode':<12} {'mean':>7} {'max':>7} {'sat.':>5} "
          f"{'step [ms]':>9}")
    for r in rows:
        print(f"{r['f']:>6g} {r['bound']:>6g} {r['mode']:<12} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['saturated']:>5.2f} {r['ms']:>9.3f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/constrained")
    a = ap.parse_args()
    main(a.duration, a.out)

"""MPC vs adaptive MPC under load (sections 5.5, 5.6.4, Fig. 5.20-5.21, 5.31-5.33).

Run: ``python studies/mpc_vs_ampc_load.py [--duration S] [--out DIR]``. Fixed-model MPC (G3,
Hp = Hu = 5, Q 1, R 0.1, Ts 0.1 s) and AMPC (same, RLS with P(0) = 1e3 I from G3) at 0, 3.5 and
7 kg, thesis sine at 0.1 and 0.2 Hz; figures of the tracking and of the RLS estimates.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting

LOADS = (0.0, 3.5, 7.0)


def main(duration: float = 30.0, out: str | Path = "out/mpc_vs_ampc") -> dict[str, Any]:
    """Print mean / max abs error [mm] per controller, load, frequency; write figures."""
    rows = []
    skip = min(ex.SKIP, duration / 2)
    for f in (0.1, 0.2):
        for load in LOADS:
            runs = {}
            for name in ("PI", "MPC", "AMPC"):
                run = ex.run_configuration(name, load, duration,
                                           reference=ex.thesis_sine(load, frequency=f))
                runs[name] = run
                m = run.metrics(skip=skip)
                rows.append({"controller": name, "load": load, "frequency": f,
                             "mean": m["mean_abs_error"], "max": m["max_abs_error"]})
            stem = Path(out) / f"ampc_{f:g}Hz_load{ex.file_key(load)}".replace(".", "p")
            plotting.plot_tracking(runs, stem, title=f"MPC vs AMPC, {f:g} Hz, load {load:g} kg")
            if f == 0.2 and runs["AMPC"].theta is not None:
                plotting.plot_estimates(runs["AMPC"], Path(str(stem) + "_theta"),
                                        names=["theta1 (a1) [-]", "theta2 (a2) [-]",
                                               "theta3 (b1) [mm/V]"],
                                        title=f"RLS estimates, load {load:g} kg")
    g3 = mm.catalog.load("thesis-g3")
    print(f"nominal G3 theta = {[round(float(v), 4) for v in g3.theta]}")
    print(f"{'controller':<10} {'load':>5} {'f [Hz]':>6} {'mean':>7} {'max':>7}  [mm]")
    for r in rows:
        print(f"{r['controller']:<10} {r['load']:>5g} {r['frequency']:>6g} {r['mean']:>7.2f} "
              f"{r['max']:>7.2f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/mpc_vs_ampc")
    a = ap.parse_args()
    main(a.duration, a.out)

"""MPC vs adaptive MPC under load (sections 5.5, 5.6.4, Fig. 5.20-5.21, 5.31-5.33).

Run: ``python studies/mpc_vs_ampc_load.py [--duration S] [--out DIR]``. The scorecard rows of
sections 5.5 / 5.6.5 (``mm.thesis``), then from the same runs: PI, the fixed-model MPC (G3
about 95 mm, Hp = Hu = 5, Q 1, R 0.1, Ts 0.1 s) and the AMPC with the thesis's estimator
(rectangular-window RLS, P(0) = 1e3 I, window 5 s: ``mm.thesis.thesis_rls``) beside the
project's AMPC (forgetting 0.98 and an innovation gate) at 0, 3.5 and 7 kg, thesis sine at 0.1
and 0.2 Hz; figures of the tracking and of the RLS estimates.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("5.6.5-mpc-fails-under-load", "5.6.5-ampc-best-under-load",
        "fig5.20-ampc-compensates-load")
LOADS = (0.0, 3.5, 7.0)
CONTROLLERS = ("PI", "MPC", "AMPC", "AMPC forgetting")


def main(duration: float | None = None, out: str | Path = "out/mpc_vs_ampc") -> dict[str, Any]:
    """Print the scorecard rows and mean / max abs error [mm] per case; write figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    for f in (0.1, 0.2):
        for load in LOADS:
            runs = {n: mm.thesis.closed_loop(ctx, n, load, frequency=f) for n in CONTROLLERS}
            for name, run in runs.items():
                m = run.metrics(skip=ctx.skip)
                rows.append({"controller": name, "load": load, "frequency": f,
                             "mean": m["mean_abs_error"], "max": m["max_abs_error"]})
            stem = Path(out) / f"ampc_{f:g}Hz_load{load:g}".replace(".", "p")
            plotting.plot_tracking(runs, stem, title=f"MPC vs AMPC, {f:g} Hz, load {load:g} kg")
            if f == 0.2 and runs["AMPC"].theta is not None:
                plotting.plot_estimates(runs["AMPC"], Path(str(stem) + "_theta"),
                                        names=["theta1 (a1) [-]", "theta2 (a2) [-]",
                                               "theta3 (b1) [mm/V]"],
                                        title=f"window RLS estimates, load {load:g} kg")
    print(f"\n{'controller':<16} {'load':>5} {'f [Hz]':>6} {'mean':>7} {'max':>7}  [mm]  "
          f"({ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<16} {r['load']:>5g} {r['frequency']:>6g} {r['mean']:>7.2f} "
              f"{r['max']:>7.2f}")
    for name in CONTROLLERS:
        print(f"  {name}: {mm.thesis.label(name)}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/mpc_vs_ampc")
    a = ap.parse_args()
    main(a.duration, a.out)

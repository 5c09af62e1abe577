"""MRAC (projection algorithm, G2 initial) on the rig without and with 3.5 kg (Fig. 5.7-5.10).

Run: ``python studies/mrac_figs_5_7_5_10.py [--duration S] [--out DIR]``. The scorecard rows of
section 5.3.4 (``mm.thesis``), then from the same runs: the MRAC of section 5.3 (Eq. 5.8 / 5.9,
Ts 0.01 s, theta(0) = G2 of Eq. 5.5 about 95 mm) and the thesis PI, thesis sine (95 +/- 25 mm;
75 +/- 25 mm under 3.5 kg). Table: mean / max abs error [mm], mean abs error near the turning
points (the top and bottom 10 % of the sine, where the thesis saw fluctuations) and elsewhere,
and the range (max - min) of each MRAC parameter estimate after the start-up; the thesis found
the ranges smaller under load (Fig. 5.10 vs 5.8).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.references import thesis_sine

ROWS = ("5.3.4-mrac-vs-pi", "fig5.10-mrac-ranges-smaller")
LOADS = (0.0, 3.5)
CONTROLLERS = ("MRAC", "PI")
THETA_NAMES = ("theta1 (a1) [-]", "theta2 (a2) [-]", "theta3 (b1) [mm/V]", "theta4 (b2) [mm/V]")


def turning_points(run: Any, offset: float, amplitude: float) -> np.ndarray:
    """Mask of the samples where the reference is within 10 % of the amplitude of its extremes."""
    return np.abs(np.asarray(run.reference) - offset) >= 0.9 * amplitude


def main(duration: float | None = None, out: str | Path = "out/mrac") -> dict[str, Any]:
    """Print the scorecard rows, the MRAC / PI table and the parameter ranges; write figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows: list[dict[str, Any]] = []
    ranges: dict[float, np.ndarray] = {}
    for load in LOADS:
        ref = thesis_sine(load)
        runs = {name: mm.thesis.closed_loop(ctx, name, load) for name in CONTROLLERS}
        for name, run in runs.items():
            m = run.metrics(skip=ctx.skip)
            sel = run.t >= ctx.skip
            turn = sel & turning_points(run, ref.offset, ref.amplitude)
            mid = sel & ~turn
            e = np.abs(run.error)
            rows.append({"controller": name, "load": load, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"],
                         "turn": float(e[turn].mean()) if turn.any() else math.nan,
                         "mid": float(e[mid].mean()) if mid.any() else math.nan})
            if name == "MRAC" and run.theta is not None:
                ranges[load] = np.ptp(run.theta[sel], axis=0)
        stem = Path(out) / f"mrac_load{load:g}".replace(".", "p")
        plotting.plot_tracking(runs, stem, title=f"MRAC vs PI, load {load:g} kg (Fig. "
                               f"{'5.7' if load == 0 else '5.9'})")
        if runs["MRAC"].theta is not None:
            plotting.plot_estimates(runs["MRAC"], Path(str(stem) + "_theta"),
                                    names=list(THETA_NAMES),
                                    title=f"MRAC parameter estimates, load {load:g} kg (Fig. "
                                    f"{'5.8' if load == 0 else '5.10'})")
    print(f"\n{'controller':<10} {'load':>5} {'mean':>7} {'max':>7} {'turns':>7} {'else':>7}  "
          f"[mm]  ({ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<10} {r['load']:>5g} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['turn']:>7.2f} {r['mid']:>7.2f}")
    print("'turns': within 10 % of the sine's extremes, 'else': the rest")
    if len(ranges) == len(LOADS):
        print(f"{'MRAC estimate':<20} {'range 0 kg':>11} {'range 3.5 kg':>13}")
        for i, nm in enumerate(THETA_NAMES):
            print(f"{nm:<20} {float(ranges[0.0][i]):>11.4f} {float(ranges[3.5][i]):>13.4f}")
    return {"rows": rows, "theta_ranges": {k: v.tolist() for k, v in ranges.items()},
            "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/mrac")
    a = ap.parse_args()
    main(a.duration, a.out)

"""MRAC (projection algorithm, G2 initial) on the rig without and with 3.5 kg (Fig. 5.7-5.10).

Run: ``python studies/mrac_figs_5_7_5_10.py [--duration S] [--out DIR]``. The MRAC of section
5.3 (Eq. 5.8 / 5.9, Ts 0.01 s, theta(0) = G2 of Eq. 5.5 about 95 mm) and the thesis PI for
comparison, thesis sine (95 +/- 25 mm; 75 +/- 25 mm under 3.5 kg, the thesis changed the
reference under load too). Table: mean / max abs error [mm], mean abs error near the turning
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

from mpc_muscle import experiments as ex
from mpc_muscle import plotting

LOADS = (0.0, 3.5)
CONTROLLERS = ("MRAC", "PI")
THETA_NAMES = ("theta1 (a1) [-]", "theta2 (a2) [-]", "theta3 (b1) [mm/V]", "theta4 (b2) [mm/V]")
#: what the thesis reports (plots only, section 5.3.3 / 5.3.4)
THESIS = {
    ("MRAC", 0.0): "- (Fig. 5.7: tracks, 'not so high'; fluctuates at the 70 / 120 mm turns)",
    ("MRAC", 3.5): "- (Fig. 5.9: fluctuation a little smaller than without load)",
    ("PI", 0.0): "1.588 / 4.370 (Table 5.2)",
    ("PI", 3.5): "3.389 / 8.097 (Table 5.2, 'PI (with load)')",
}


def turning_points(run: Any, offset: float, amplitude: float) -> np.ndarray:
    """Mask of the samples where the reference is within 10 % of the amplitude of its extremes."""
    return np.abs(np.asarray(run.reference) - offset) >= 0.9 * amplitude


def main(duration: float = 30.0, out: str | Path = "out/mrac") -> dict[str, Any]:
    """Print the MRAC / PI table and the parameter ranges; write tracking + estimate figures."""
    rows: list[dict[str, Any]] = []
    ranges: dict[float, np.ndarray] = {}
    skip = min(ex.SKIP, duration / 2)
    for load in LOADS:
        ref = ex.thesis_sine(load)
        runs = {name: ex.run_configuration(name, load, duration, reference=ref)
                for name in CONTROLLERS}
        for name, run in runs.items():
            m = run.metrics(skip=skip)
            sel = run.t >= skip
            turn = sel & turning_points(run, ref.offset, ref.amplitude)
            mid = sel & ~turn
            e = np.abs(run.error)
            rows.append({"controller": name, "load": load, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"],
                         "turn": float(e[turn].mean()) if turn.any() else math.nan,
                         "mid": float(e[mid].mean()) if mid.any() else math.nan})
            if name == "MRAC" and run.theta is not None:
                ranges[load] = np.ptp(run.theta[sel], axis=0)
        stem = Path(out) / f"mrac_load{ex.file_key(load)}"
        plotting.plot_tracking(runs, stem, title=f"MRAC vs PI, load {load:g} kg (Fig. "
                               f"{'5.7' if load == 0 else '5.9'})")
        if runs["MRAC"].theta is not None:
            plotting.plot_estimates(runs["MRAC"], Path(str(stem) + "_theta"),
                                    names=list(THETA_NAMES),
                                    title=f"MRAC parameter estimates, load {load:g} kg (Fig. "
                                    f"{'5.8' if load == 0 else '5.10'})")
    print(f"{'controller':<10} {'load':>5} {'mean':>7} {'max':>7} {'turns':>7} {'else':>7}  "
          "| thesis mean / max [mm]")
    for r in rows:
        print(f"{r['controller']:<10} {r['load']:>5g} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['turn']:>7.2f} {r['mid']:>7.2f}  | {THESIS[(r['controller'], r['load'])]}")
    print("errors [mm]; 'turns': within 10 % of the sine's extremes, 'else': the rest")
    if len(ranges) == len(LOADS):
        print(f"{'MRAC estimate':<20} {'range 0 kg':>11} {'range 3.5 kg':>13} {'ratio':>7}  "
              "| thesis (Fig. 5.8 vs 5.10)")
        for i, nm in enumerate(THETA_NAMES):
            r0, r1 = float(ranges[0.0][i]), float(ranges[3.5][i])
            ratio = r1 / r0 if r0 > 0 else math.nan
            print(f"{nm:<20} {r0:>11.4f} {r1:>13.4f} {ratio:>7.2f}  | smaller under load "
                  "(ratio < 1)")
    return {"rows": rows, "theta_ranges": {k: v.tolist() for k, v in ranges.items()}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/mrac")
    a = ap.parse_args()
    main(a.duration, a.out)

"""Design study: prediction horizon Hp x input weight R for the MPC on the rig.

Run: ``python studies/design_hp_r_sweep.py [--duration S] [--out DIR]``. MPC with G3 (about
95 mm), Hu = Hp, Q = 1, Ts 0.1 s, thesis sine, no load and 3.5 kg; mean abs error [mm] and
median step time [ms] per (Hp, R). The thesis design is Hp 4 or 5, R 0.1.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting

HPS = (2, 3, 4, 5, 8, 12)
RS = (0.01, 0.1, 1.0)


def main(duration: float = 30.0, out: str | Path = "out/design_hp_r") -> dict[str, Any]:
    """Print the grid and write a bar chart per load."""
    g3 = ex.nominal("thesis-g3")
    skip = min(ex.SKIP, duration / 2)
    rows = []
    for load in (0.0, 3.5):
        bars: dict[str, dict[str, float]] = {}
        for Hp in HPS:
            for R in RS:
                rig = mm.VirtualRig(load_kg=load, Ts=0.1, seed=1)
                ctrl = mm.MPC(g3, Hp=Hp, Hu=Hp, Q=1.0, R=R)
                m = mm.simulate(rig, ctrl, ex.thesis_sine(load), duration, seed=1).metrics(
                    skip=skip)
                rows.append({"load": load, "Hp": Hp, "R": R, "mean": m["mean_abs_error"],
                             "max": m["max_abs_error"], "ms": m["step_time_median"] * 1e3})
                bars.setdefault(f"Hp {Hp}", {})[f"R {R:g}"] = m["mean_abs_error"]
        plotting.plot_bars(bars, Path(out) / f"hp_r_load{ex.file_key(load)}",
                           title=f"MPC (G3) Hp x R, load {load:g} kg")
    print(f"{'load':>5} {'Hp':>3} {'R':>6} {'mean':>7} {'max':>7} {'step [ms]':>9}")
    for r in rows:
        print(f"{r['load']:>5g} {r['Hp']:>3} {r['R']:>6g} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['ms']:>9.3f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/design_hp_r")
    a = ap.parse_args()
    main(a.duration, a.out)

"""One vs multiple coincident points at Hp = 4 and 5, Ts = 0.1 s (Fig. 5.25-5.30).

Run: ``python studies/coincident_points.py [--duration S] [--out DIR]``. G3 nominal model, no
load, thesis sine at 0.1 and 0.2 Hz; one coincident point (Eq. 5.13) vs Hp coincident points
(Q 1, R 0.1, Hu = Hp); nominal model about 95 mm and as printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting


def main(duration: float = 30.0, out: str | Path = "out/coincident_points") -> dict[str, Any]:
    """Print mean / max abs error [mm] per case and write the tracking figures."""
    rows = []
    skip = min(ex.SKIP, duration / 2)
    for y_op, tag in ((ex.NOMINAL_Y_OP, "about 95 mm"), (0.0, "as printed")):
        g3 = ex.nominal("thesis-g3", y_op)
        for f in (0.1, 0.2):
            runs = {}
            for Hp in (4, 5):
                for kind, ctrl in (("one point", mm.OneCoincidentMPC(g3, Hp=Hp)),
                                   (f"{Hp} points", mm.MPC(g3, Hp=Hp, Hu=Hp, Q=1.0, R=0.1))):
                    rig = mm.VirtualRig(load_kg=0.0, Ts=0.1, seed=1)
                    run = mm.simulate(rig, ctrl, ex.thesis_sine(0.0, frequency=f), duration,
                                      seed=1)
                    runs[f"{kind}, Hp {Hp}"] = run
                    m = run.metrics(skip=skip)
                    rows.append({"case": kind, "Hp": Hp, "frequency": f, "models": tag,
                                 "mean": m["mean_abs_error"], "max": m["max_abs_error"]})
            if y_op != 0.0:
                plotting.plot_tracking(runs, Path(out) / f"coincident_{f:g}Hz".replace(".", "p"),
                                       title=f"one vs multiple coincident points, {f:g} Hz, "
                                       "Ts 0.1 s, no load")
    print(f"{'case':<10} {'Hp':>3} {'f [Hz]':>6} {'nominal model':<14} {'mean':>7} {'max':>7}")
    for r in rows:
        print(f"{r['case']:<10} {r['Hp']:>3} {r['frequency']:>6g} {r['models']:<14} "
              f"{r['mean']:>7.2f} {r['max']:>7.2f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/coincident_points")
    a = ap.parse_args()
    main(a.duration, a.out)

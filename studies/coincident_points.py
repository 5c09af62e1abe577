"""One vs multiple coincident points at Hp = 4 and 5, Ts = 0.1 s (Fig. 5.25-5.30).

Run: ``python studies/coincident_points.py [--duration S] [--out DIR]``. The scorecard rows of
section 5.6.3 (``mm.thesis``), then from the same runs: G3 about 95 mm, no load, thesis sine at
0.1 and 0.2 Hz; one coincident point (Eq. 5.13) vs Hp coincident points (Q 1, R 0.1, Hu = Hp).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("fig5.25-one-point-fails", "fig5.29-multipoint-hp-insensitive")
CASES = {("one point", 4): "MPC-1pt G3 Hp4", ("4 points", 4): "MPC Hp4",
         ("one point", 5): "MPC-1pt G3 Hp5", ("5 points", 5): "MPC"}


def main(duration: float | None = None, out: str | Path = "out/coincident_points"
         ) -> dict[str, Any]:
    """Print the scorecard rows and mean / max abs error [mm] per case; write figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    for f in (0.1, 0.2):
        runs = {}
        for (kind, Hp), name in CASES.items():
            run = mm.thesis.closed_loop(ctx, name, 0.0, frequency=f)
            runs[f"{kind}, Hp {Hp}"] = run
            m = run.metrics(skip=ctx.skip)
            rows.append({"case": kind, "Hp": Hp, "frequency": f, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"]})
        plotting.plot_tracking(runs, Path(out) / f"coincident_{f:g}Hz".replace(".", "p"),
                               title=f"one vs multiple coincident points, {f:g} Hz, Ts 0.1 s, "
                               "no load")
    print(f"\n{'case':<10} {'Hp':>3} {'f [Hz]':>6} {'mean':>7} {'max':>7}  [mm]  "
          f"({ctx.describe()})")
    for r in rows:
        print(f"{r['case']:<10} {r['Hp']:>3} {r['frequency']:>6g} {r['mean']:>7.2f} "
              f"{r['max']:>7.2f}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/coincident_points")
    a = ap.parse_args()
    main(a.duration, a.out)

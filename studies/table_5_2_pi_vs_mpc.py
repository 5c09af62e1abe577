"""Table 5.2 on the virtual rig: PI vs MPC with and without 3.5 kg.

Run: ``python studies/table_5_2_pi_vs_mpc.py [--duration S] [--out DIR]``. The Table 5.2 rows
of the thesis scorecard (``mm.thesis``: PI Kp 0.65, Ki 12.12, Ts 0.01 s; the one-coincident-
point MPC of Table 5.1, Hp 4, Ts 0.01 s, on ``twin-g2``, G2 identified on the rig with the
thesis's protocol since the printed G2 is unstable), then beside them from the same runs: the
retuned PI (1.363 / 0.431), the one-point MPC on the printed G2, and the multiple-point MPC of
section 5.6 (G3 about 95 mm, Hp = Hu = 5, Q 1, R 0.1, Ts 0.1 s). Thesis sine 0.2 Hz, 25 mm about
95 mm (75 mm under load).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("table5.2-pi", "table5.2-pi-load", "table5.2-pi-degradation", "table5.2-mpc",
        "table5.2-mpc-load", "table5.2-mpc-degradation", "table5.2-mpc-vs-pi")
CONTROLLERS = ("PI", "PI-retuned", "MPC-1pt twin-g2", "MPC-1pt thesis-g2", "MPC")


def main(duration: float | None = None, out: str | Path = "out/table_5_2") -> dict[str, Any]:
    """Print the scorecard rows and the table (mean / max abs error [mm]); write figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    # Table 5.2's reference, with the load too (as the scorecard's rows: 5.4.2 changed nothing)
    ref = mm.references.Sine(offset=95.0, amplitude=25.0, frequency=0.2)
    for load in (0.0, 3.5):
        runs = {name: mm.thesis.closed_loop(ctx, name, load, reference=ref)
                for name in CONTROLLERS}
        for name, run in runs.items():
            m = run.metrics(skip=ctx.skip)
            rows.append({"controller": name, "load": load, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"]})
        plotting.plot_tracking(runs, Path(out) / f"table_5_2_load{str(load).replace('.', 'p')}",
                               title=f"PI vs MPC, load {load:g} kg", t_max=20.0)
    print(f"\n{'controller':<20} {'load':>5} {'mean':>7} {'max':>7}  [mm]  (sine 95 +- 25 mm, "
          f"0.2 Hz, with and without load; {ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<20} {r['load']:>5g} {r['mean']:>7.2f} {r['max']:>7.2f}")
    for name in CONTROLLERS:
        print(f"  {name}: {mm.thesis.label(name)}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/table_5_2")
    a = ap.parse_args()
    main(a.duration, a.out)

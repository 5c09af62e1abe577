"""Table 5.4 on the virtual rig: conventional vs predictive On/Off control (section 5.8).

Run: ``python studies/onoff_table_5_4.py [--duration S] [--out DIR]``. The scorecard rows of
G4 (Eq. 5.55, Fig. 5.53), Table 5.4 and section 5.8.3 (``mm.thesis``: the predictive On/Off
with ``twin-g4-bw``, G4 + Bouc-Wen identified on the rig with the thesis's protocol, as the
thesis's "proposed ctrl." used Eq. 5.58), then from the same runs: relays with thresholds
r -/+ 1, 2, 3 mm and a three-state relay; predictive On/Off (P = 4, Keep holds) with twin-g4,
twin-g4-bw and the printed G4 about 95 mm; On/Off valves, Ts 0.1 s, thesis sine, no load and
3.5 kg.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("eq5.55-g4-time-constant", "eq5.55-g4-dc-gain", "fig5.53-g4-fit", "table5.4-relay",
        "table5.4-pred", "table5.4-on-time", "table5.4-improvement", "5.8.3-fewer-switches",
        "5.8.3-bw-model-better")
CONTROLLERS = ("relay 1 mm", "relay", "relay 3 mm", "relay 3-state", "OnOff twin-g4",
               "OnOff twin-g4-bw", "OnOff thesis-g4")


def main(duration: float | None = None, out: str | Path = "out/onoff_table_5_4"
         ) -> dict[str, Any]:
    """Print the scorecard rows; mean / max abs error [mm], Supply time [s], switches."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    for load in (0.0, 3.5):
        runs = {n: mm.thesis.closed_loop(ctx, n, load) for n in CONTROLLERS}
        for name, run in runs.items():
            m = run.metrics(skip=ctx.skip)
            rows.append({"controller": name, "load": load, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"], "supply": m["supply_time"],
                         "switches": m["switches"]})
        sel = {k: runs[k] for k in ("relay", "OnOff twin-g4", "OnOff twin-g4-bw")}
        plotting.plot_tracking(sel, Path(out) / f"onoff_load{load:g}".replace(".", "p"),
                               title=f"conventional vs predictive On/Off, load {load:g} kg",
                               t_max=min(ctx.duration, 20.0))
    print(f"\n{'controller':<18} {'load':>5} {'mean':>6} {'max':>6} {'Supply':>6} {'switch':>6}"
          f"  ({ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<18} {r['load']:>5g} {r['mean']:>6.2f} {r['max']:>6.2f} "
              f"{r['supply']:>6.1f} {r['switches']:>6d}")
    for name in CONTROLLERS:
        print(f"  {name}: {mm.thesis.label(name)}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/onoff_table_5_4")
    a = ap.parse_args()
    main(a.duration, a.out)

"""Hysteresis loops of the rig and of the models at 0, 3.5, 7 kg (Fig. 4.8-4.12).

Run: ``python studies/hysteresis_loops.py [--duration S] [--out DIR]``. The scorecard rows of
Figs. 4.8-4.12 (``mm.thesis``), then from the same runs: the rig holds the 5 s staircase of
pressures 0 .. 0.25 .. 0 MPa (pressure mode, Ts 0.1 s); G1 identified on the rig with the
thesis's protocol (``mm.thesis.twin_models.g1``), G1 + Bouc-Wen fitted at 0 and 3.5 kg, and
the thesis's printed models (G1, Eq. 4.17; Table 4.2; Table 4.3) are driven by the same
pressures. Table: the signed quasi-static loop area [MPa mm] (the ends of the holds; > 0:
descending above ascending, a passive loop; < 0: the loop the other way round, which every
hybrid with alpha < 1 traces: row eq4.26-loop-orientation), maximum displacement [mm], RMS
model error [mm].
``duration`` does not apply: the staircase is the thesis's.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.thesis import protocols

ROWS = ("fig4.8-loop-width", "fig4.8-loops-repeat", "eq4.26-loop-orientation",
        "fig4.9-linear-overshoots",
        "fig4.10-no-load-model-degrades", "fig4.11-refit-better", "fig4.12-refit-robust-7kg")
LOADS = (0.0, 3.5, 7.0)


def loop_area(l: np.ndarray) -> float:
    """Signed quasi-static loop area of one staircase cycle [MPa mm] (``protocols.loop_area``)."""
    return protocols.loop_area(protocols.level_ends(l, 1)[0])


def main(duration: float | None = None, out: str | Path = "out/hysteresis_loops"
         ) -> dict[str, Any]:
    """Print the scorecard rows and the loop table; write one loop figure per load."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    g1 = mm.thesis.twin_models.g1(ctx)
    models = {"G1 (rig)": lambda p, y0: g1.simulate(p, y0=y0, u0=float(p[0])),
              "G1+BW fit 0 kg": mm.thesis.hysteresis_fit(ctx, 0.0).model.simulate,
              "G1+BW fit 3.5 kg": mm.thesis.hysteresis_fit(ctx, 3.5).model.simulate}
    for name, label in (("thesis-g1", "G1 (Eq. 4.17)"), ("thesis-g1-bw", "G1+BW, Table 4.2"),
                        ("thesis-g1-bw-load", "G1+BW, Table 4.3")):
        models[label] = mm.catalog.load(name).simulate
    rows = []
    for load in LOADS:
        d = mm.thesis.staircase(ctx, load, 1)
        p, l_rig = d["p"], d["l"]
        loops = {f"rig, {load:g} kg": (p, l_rig)}
        rows.append({"load": load, "source": "rig", "area": loop_area(l_rig),
                     "max": float(l_rig.max()), "rms": 0.0})
        for name, sim in models.items():
            y = np.asarray(sim(p, y0=float(l_rig[0])), dtype=float)
            loops[name] = (p, y)
            rows.append({"load": load, "source": name, "area": loop_area(y),
                         "max": float(y.max()), "rms": float(np.sqrt(np.mean((y - l_rig) ** 2)))})
        plotting.plot_hysteresis(loops, Path(out) / f"hysteresis_load{load:g}".replace(".", "p"),
                                 title=f"displacement - pressure, staircase, load {load:g} kg")
    print(f"\n{'load':>5} {'source':<20} {'area [MPa mm]':>13} {'max [mm]':>9} "
          f"{'RMS err [mm]':>12}")
    for r in rows:
        print(f"{r['load']:>5g} {r['source']:<20} {r['area']:>13.3f} {r['max']:>9.1f} "
              f"{r['rms']:>12.1f}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/hysteresis_loops")
    a = ap.parse_args()
    main(a.duration, a.out)

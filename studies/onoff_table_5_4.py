"""Table 5.4 on the virtual rig: conventional vs predictive On/Off control (section 5.8).

Run: ``python studies/onoff_table_5_4.py [--duration S] [--out DIR]``. On/Off valves, Ts 0.1 s,
thesis sine; relays with thresholds r -/+ 1, 2, 3 mm (two-state) and a three-state relay;
predictive On/Off with P = 4 (81 sequences) and G4 or G4 + Bouc-Wen (Table 5.3), Keep held or
predicted as u = 0; nominal models about 95 mm and as printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import experiments as ex
from mpc_muscle import plotting

THESIS = {"relay": (3.305, 10.75, 10.0), "predictive": (1.589, 7.088, 6.4)}


def _cases(y_op: float) -> dict[str, Any]:
    g4 = ex.nominal("thesis-g4", y_op)
    g4bw = ex.nominal("thesis-g4-bw", y_op)
    return {
        "relay +/-1 mm": lambda: mm.RelayOnOff(band=1.0),
        "relay +/-2 mm": lambda: mm.RelayOnOff(band=2.0),
        "relay +/-3 mm": lambda: mm.RelayOnOff(band=3.0),
        "relay 3-state +/-1 mm": lambda: mm.RelayOnOff(band=1.0, three_state=True),
        "predictive G4": lambda: mm.PredictiveOnOff(g4, horizon=4, method="bnb"),
        "predictive G4 Keep=0V": lambda: mm.PredictiveOnOff(g4, horizon=4, keep="zero-input"),
        "predictive G4+BW": lambda: mm.PredictiveOnOff(g4bw, horizon=4, method="bnb"),
    }


def main(duration: float = 30.0, out: str | Path = "out/onoff_table_5_4") -> dict[str, Any]:
    """Print mean / max abs error [mm], Supply time [s], switches; write the figures."""
    rows = []
    skip = min(ex.SKIP, duration / 2)
    for y_op, tag in ((ex.NOMINAL_Y_OP, "about 95 mm"), (0.0, "as printed")):
        for load in (0.0, 3.5):
            runs = {}
            for name, build in _cases(y_op).items():
                if y_op == 0.0 and name.startswith("relay"):
                    continue
                rig = mm.VirtualRig(load_kg=load, Ts=0.1, valves="onoff", seed=1)
                run = mm.simulate(rig, build(), ex.thesis_sine(load), duration, seed=1)
                runs[name] = run
                m = run.metrics(skip=skip)
                rows.append({"controller": name, "models": tag, "load": load,
                             "mean": m["mean_abs_error"], "max": m["max_abs_error"],
                             "supply": m["supply_time"], "switches": m["switches"]})
            if y_op != 0.0:
                sel = {k: runs[k] for k in ("relay +/-2 mm", "predictive G4", "predictive G4+BW")}
                plotting.plot_tracking(sel, Path(out) / f"onoff_load{ex.file_key(load)}",
                                       title=f"conventional vs predictive On/Off, load {load:g} kg",
                                       t_max=min(duration, 20.0))
    print(f"window t >= {skip:g} s of {duration:g} s; thesis: relay 3.305 / 10.75 mm, 10 s On; "
          "predictive 1.589 / 7.088 mm, 6.4 s On")
    print(f"{'controller':<22} {'nominal model':<14} {'load':>5} {'mean':>6} {'max':>6} "
          f"{'Supply':>6} {'switch':>6}")
    for r in rows:
        print(f"{r['controller']:<22} {r['models']:<14} {r['load']:>5g} {r['mean']:>6.2f} "
              f"{r['max']:>6.2f} {r['supply']:>6.1f} {r['switches']:>6d}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/onoff_table_5_4")
    a = ap.parse_args()
    main(a.duration, a.out)

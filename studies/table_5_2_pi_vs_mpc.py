"""Table 5.2 on the virtual rig: PI vs MPC with and without 3.5 kg.

Run: ``python studies/table_5_2_pi_vs_mpc.py [--duration S] [--out DIR]``. PI (Kp 0.65, Ki
12.12, Ts 0.01 s; retuned 1.363 / 0.431 under load), the one-coincident-point MPC of Table 5.1
(G2, Hp 4, Ts 0.01 s) and the multiple-point MPC of section 5.6 (G3, Hp = Hu = 5, Q 1, R 0.1,
Ts 0.1 s), thesis sine, nominal models about 95 mm and, for comparison, as printed (y_op = 0).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mpc_muscle import experiments as ex
from mpc_muscle import plotting

THESIS = {("PI", 0.0): (1.588, 4.370), ("MPC", 0.0): (1.176, 3.973),
          ("PI", 3.5): (3.389, 8.097), ("MPC", 3.5): (9.223, 22.488)}
CONTROLLERS = ("PI", "PI-retuned", "MPC-1pt", "MPC")


def main(duration: float = 30.0, out: str | Path = "out/table_5_2") -> dict[str, Any]:
    """Print the table (mean / max abs error [mm]) and write ``table_5_2`` figures to ``out``."""
    rows = []
    skip = min(ex.SKIP, duration / 2)
    for y_op, tag in ((ex.NOMINAL_Y_OP, "about 95 mm"), (0.0, "as printed")):
        for load in (0.0, 3.5):
            runs = {}
            for name in CONTROLLERS:
                if y_op == 0.0 and name.startswith("PI"):
                    continue
                run = ex.run_configuration(name, load, duration, y_op=y_op)
                runs[name] = run
                m = run.metrics(skip=skip)
                rows.append({"controller": name, "models": tag, "load": load,
                             "mean": m["mean_abs_error"], "max": m["max_abs_error"]})
            if y_op != 0.0:
                plotting.plot_tracking(runs, Path(out) / f"table_5_2_load{ex.file_key(load)}",
                                       title=f"PI vs MPC, load {load:g} kg", t_max=20.0)
    print(f"{'controller':<12} {'nominal model':<14} {'load':>5} {'mean':>7} {'max':>7}   "
          "thesis mean / max [mm]")
    for r in rows:
        key = ("MPC" if r["controller"].startswith("MPC") else r["controller"], r["load"])
        th = THESIS.get(key) if r["controller"] in ("PI", "MPC-1pt") else None
        ref = f"{th[0]:.3f} / {th[1]:.3f}" if th else ""
        print(f"{r['controller']:<12} {r['models']:<14} {r['load']:>5g} {r['mean']:>7.2f} "
              f"{r['max']:>7.2f}   {ref}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/table_5_2")
    a = ap.parse_args()
    main(a.duration, a.out)

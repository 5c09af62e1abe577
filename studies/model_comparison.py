"""Section 5.7: identified vs modified (Bouc-Wen) muscle model, alpha = 1, 0.935, 0.

Fig. 5.44-5.51. Run: ``python studies/model_comparison.py [--duration S] [--out DIR]``.
The "muscle" is the
modified model Eq. 4.26 (G1 + Bouc-Wen, Table 4.2) with alpha = 1, 0.935 or 0, simulated as a
plant (input pressure [MPa], Ts 0.1 s); the MPC (Hp = Hu = 5, Q 1, R 0.1, pressure in [0, 0.3]
MPa) uses the identified model G1 (Eq. 4.17). Reported per alpha: one-step-ahead fit [%] of G1
on an open-loop pressure sine, and closed-loop mean / max abs error [mm] for sine references
(95 +/- 25 mm) at 0.2, 0.001 and 0.5 Hz.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.ident import compare as fit_percent
from mpc_muscle.ident import predict

ALPHAS = (1.0, 0.935, 0.0)
FREQUENCIES = (0.2, 0.001, 0.5)


def main(duration: float = 30.0, out: str | Path = "out/model_comparison") -> dict[str, Any]:
    """Print the fit / closed-loop table and write the figures."""
    g1 = mm.catalog.load("thesis-g1")
    bw = mm.catalog.load("thesis-g1-bw").boucwen
    n = int(round(duration / 0.1))
    t = np.arange(n) * 0.1
    p = 0.09 + 0.05 * np.sin(2 * math.pi * 0.2 * t)
    rows = []
    preds: dict[str, Any] = {}
    skip = min(5.0, duration / 2)
    for a in ALPHAS:
        plant_model = mm.HysteresisARX(g1, bw, alpha=a)
        y = np.asarray(plant_model.simulate(p), dtype=float)
        fit = fit_percent(g1, p, y, 1)
        preds[f"alpha {a:g}: plant"] = y
        preds[f"alpha {a:g}: G1 one-step, fit {fit:.1f} %"] = predict(g1, p, y, 1)
        row: dict[str, Any] = {"alpha": a, "fit": fit}
        runs = {}
        for f in FREQUENCIES:
            plant = mm.ModelPlant(plant_model, y0=95.0, u_min=0.0, u_max=0.3)
            ctrl = mm.MPC(g1, Hp=5, Hu=5, Q=1.0, R=0.1, u_min=0.0, u_max=0.3)
            run = mm.simulate(plant, ctrl, mm.references.Sine(95.0, 25.0, f), duration)
            m = run.metrics(skip=skip)
            row[f"mean {f:g} Hz"] = m["mean_abs_error"]
            row[f"max {f:g} Hz"] = m["max_abs_error"]
            runs[f"{f:g} Hz"] = run
        plotting.plot_tracking(runs, Path(out) / f"mpc_alpha{a:g}".replace(".", "p"),
                               title=f"MPC (G1) on G1 + Bouc-Wen, alpha = {a:g}")
        rows.append(row)
    plotting.plot_compare(t, p * 0.0 + np.nan, preds, Path(out) / "one_step_fits.png",
                          u=p, u_label="pressure p [MPa]", title="one-step-ahead estimation")
    head = f"{'alpha':>6} {'fit [%]':>8}" + "".join(f" {'mean ' + f'{f:g}':>10} {'max':>7}"
                                                    for f in FREQUENCIES)
    print(head + "   [mm], reference 95 +/- 25 mm at the frequency [Hz]")
    for r in rows:
        print(f"{r['alpha']:>6g} {r['fit']:>8.2f}" + "".join(
            f" {r[f'mean {f:g} Hz']:>10.2f} {r[f'max {f:g} Hz']:>7.2f}" for f in FREQUENCIES))
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/model_comparison")
    a = ap.parse_args()
    main(a.duration, a.out)

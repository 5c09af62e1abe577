"""Section 5.7: identified vs modified (Bouc-Wen) muscle model, alpha = 1, 0.935, 0.

Fig. 5.44-5.51. Run: ``python studies/model_comparison.py [--duration S] [--out DIR]``. The
scorecard rows of section 5.7 (``mm.thesis``), then from the same simulations (the thesis's own
models, independent of the rig): the "muscle" is the modified model Eq. 4.26 (printed G1 +
Table 4.2 Bouc-Wen) with alpha = 1, 0.935 or 0 as a plant (pressure input, Ts 0.1 s); the MPC
(Hp = Hu = 5, Q 1, R 0.1, pressure in [0, 0.3] MPa) uses G1 (Eq. 4.17). Per alpha: the
one-step-ahead fit [%] of G1 on an open-loop pressure sine, and the closed-loop mean / max abs
error [mm] for sine references (95 +/- 25 mm) at 0.2, 0.001 and 0.5 Hz.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("5.7-alpha-insensitive", "5.7-frequency-over-alpha")
ALPHAS = (1.0, 0.935, 0.0)
FREQUENCIES = (0.2, 0.001, 0.5)


def main(duration: float | None = None, out: str | Path = "out/model_comparison"
         ) -> dict[str, Any]:
    """Print the scorecard rows and the fit / closed-loop table; write the figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    preds: dict[str, Any] = {}
    for a in ALPHAS:
        one = mm.thesis.model_one_step(ctx, a)
        preds[f"alpha {a:g}: plant"] = one["y"]
        preds[f"alpha {a:g}: G1 one-step, fit {one['fit']:.1f} %"] = one["yhat"]
        row: dict[str, Any] = {"alpha": a, "fit": one["fit"]}
        runs = {}
        for f in FREQUENCIES:
            run = mm.thesis.model_plant_loop(ctx, a, f)
            m = run.metrics(skip=ctx.skip)
            row[f"mean {f:g} Hz"] = m["mean_abs_error"]
            row[f"max {f:g} Hz"] = m["max_abs_error"]
            runs[f"{f:g} Hz"] = run
        plotting.plot_tracking(runs, Path(out) / f"mpc_alpha{a:g}".replace(".", "p"),
                               title=f"MPC (G1) on G1 + Bouc-Wen, alpha = {a:g}")
        rows.append(row)
    t = one["t"]
    plotting.plot_compare(t, t * np.nan, preds, Path(out) / "one_step_fits.png", u=one["p"],
                          u_label="pressure p [MPa]", title="one-step-ahead estimation")
    head = f"{'alpha':>6} {'fit [%]':>8}" + "".join(f" {'mean ' + f'{f:g}':>10} {'max':>7}"
                                                    for f in FREQUENCIES)
    print("\n" + head + f"   [mm], reference 95 +/- 25 mm ({ctx.describe()})")
    for r in rows:
        print(f"{r['alpha']:>6g} {r['fit']:>8.2f}" + "".join(
            f" {r[f'mean {f:g} Hz']:>10.2f} {r[f'max {f:g} Hz']:>7.2f}" for f in FREQUENCIES))
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/model_comparison")
    a = ap.parse_args()
    main(a.duration, a.out)

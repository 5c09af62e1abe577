"""Valve saturation of the one-point MPC under 3.5 kg, sine 80 +/- 20 mm (Fig. 5.16, 5.17).

Run: ``python studies/saturation_figs_5_16_5_17.py [--duration S] [--out DIR]``. The scorecard
row of Figs. 5.16-5.17 (``mm.thesis``), then from the same runs: the MPC of Table 5.1 (one
coincident point, Hp 4, Ts 0.01 s) on twin-g2 (G2 identified on the rig with the thesis's
protocol), on the printed G2 and on its sign-corrected hypothesis, and the constrained multiple-
point MPC of section 5.6 (G3, Hp = Hu = 5, Ts 0.1 s), whose QP knows the +/- 10 V bounds, under
3.5 kg on the thesis sine under load (75 +/- 25 mm) and on Fig. 5.16's 80 +/- 20 mm. Table:
mean / max abs error [mm], largest |u| [V], share of the time on a bound, and the error Hp
samples later, r(k+Hp) - l(k+Hp) [mm], after saturated and after unsaturated steps: the
one-point law assumes any voltage is possible (section 5.4.3).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.references import Sine, thesis_sine

ROWS = ("fig5.16-saturation",)
LOAD = 3.5
U_MAX = 10.0
REFERENCES = {"75 +/- 25 mm": thesis_sine(LOAD), "80 +/- 20 mm": Sine(80.0, 20.0, 0.2)}
#: controller -> its horizon Hp [samples]
CONTROLLERS = {"MPC-1pt twin-g2": 4, "MPC-1pt thesis-g2": 4, "MPC-1pt thesis-g2-signfix": 4,
               "MPC": 5}


def saturation_split(run: Any, Hp: int, skip: float) -> tuple[float, float, float]:
    """Return (share on a bound [-], mean |e(k+Hp)| after saturated / free steps [mm])."""
    u = np.asarray(run.command)
    sat = np.abs(u) >= U_MAX * (1.0 - 1e-9)
    sel = run.t >= skip
    e_later = np.full(u.size, np.nan)
    e_later[: u.size - Hp] = np.abs(run.error[Hp:])
    ok = sel & np.isfinite(e_later)

    def mean(mask: np.ndarray) -> float:
        return float(np.mean(e_later[mask])) if mask.any() else math.nan

    return float(np.mean(sat[sel])), mean(ok & sat), mean(ok & ~sat)


def main(duration: float | None = None, out: str | Path = "out/saturation") -> dict[str, Any]:
    """Print the scorecard row and the saturation table; write figures per reference."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows: list[dict[str, Any]] = []
    for rname, ref in REFERENCES.items():
        runs = {name: mm.thesis.closed_loop(ctx, name, LOAD, reference=ref)
                for name in CONTROLLERS}
        for name, run in runs.items():
            m = run.metrics(skip=ctx.skip)
            share, e_sat, e_free = saturation_split(run, CONTROLLERS[name], ctx.skip)
            rows.append({"controller": name, "reference": rname, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"],
                         "u_max": float(np.max(np.abs(run.command[run.t >= ctx.skip]))),
                         "saturated": share, "e_sat": e_sat, "e_free": e_free})
        stem = Path(out) / f"saturation_{rname.split()[0]}_{rname.split()[2]}"
        plotting.plot_tracking(runs, stem, title=f"MPC under {LOAD:g} kg, sine {rname} "
                               "(Fig. 5.14 - 5.17)", t_max=20.0)
    print(f"\n{'controller':<26} {'reference':<13} {'mean':>7} {'max':>7} {'|u|max':>6} "
          f"{'sat %':>6} {'e|sat':>7} {'e|free':>7}  ({ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<26} {r['reference']:<13} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['u_max']:>6.2f} {100 * r['saturated']:>6.1f} {r['e_sat']:>7.2f} "
              f"{r['e_free']:>7.2f}")
    print("errors [mm]; |u|max [V]; sat %: time on +/- 10 V; e|sat, e|free: mean |r - l| Hp "
          "samples after a saturated / unsaturated step")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/saturation")
    a = ap.parse_args()
    main(a.duration, a.out)

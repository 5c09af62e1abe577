"""Valve saturation of the one-point MPC under 3.5 kg, sine 80 +/- 20 mm (Fig. 5.16, 5.17).

Run: ``python studies/saturation_figs_5_16_5_17.py [--duration S] [--out DIR]``. The MPC of
Table 5.1 (one coincident point, G2 about 95 mm, Hp 4, Ts 0.01 s) under 3.5 kg, on the thesis
sine under load (75 +/- 25 mm, Fig. 5.14) and on the changed reference of Fig. 5.16 (80 +/- 20
mm, 0.2 Hz); for comparison the same MPC with the sign-corrected G2 (a hypothesis about a
printing error, ``thesis-g2-signfix``) and the constrained multiple-point MPC of section 5.6
(G3, Hp = Hu = 5, Ts 0.1 s), whose QP knows the +/- 10 V bounds. Table: mean / max abs error
[mm], largest |u| [V], share of the time on a bound, and the error Hp samples later,
r(k+Hp) - l(k+Hp) [mm], after saturated and after unsaturated steps: the one-point law assumes
any voltage is possible (section 5.4.3), so its coincidence-point prediction fails while
saturated.
"""

from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mpc_muscle import configs, plotting
from mpc_muscle import experiments as ex
from mpc_muscle.references import Sine

LOAD = 3.5
U_MAX = 10.0
REFERENCES = {"75 +/- 25 mm": ex.thesis_sine(LOAD), "80 +/- 20 mm": Sine(80.0, 20.0, 0.2)}
CONTROLLERS = {"MPC-1pt": configs.resolve("MPC-1pt"),
               "MPC-1pt-signfix": configs.resolve("MPC-1pt").with_params(
                   "MPC-1pt-signfix", model="thesis-g2-signfix"),
               "MPC": configs.resolve("MPC")}
THESIS = {("MPC-1pt", "75 +/- 25 mm"): "9.223 / 22.488 (Table 5.2, Fig. 5.14)",
          ("MPC-1pt", "80 +/- 20 mm"): "- (Fig. 5.16 / 5.17: input limited by saturation)"}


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


def main(duration: float = 30.0, out: str | Path = "out/saturation") -> dict[str, Any]:
    """Print the saturation table and write tracking / command figures per reference."""
    rows: list[dict[str, Any]] = []
    skip = min(ex.SKIP, duration / 2)
    for rname, ref in REFERENCES.items():
        runs = {}
        for name, conf in CONTROLLERS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ReachWarning: the point of the study
                run = ex.run_configuration(conf, LOAD, duration, reference=ref)
            runs[name] = run
            m = run.metrics(skip=skip)
            share, e_sat, e_free = saturation_split(run, int(conf.settings["Hp"]), skip)
            rows.append({"controller": name, "reference": rname, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"],
                         "u_max": float(np.max(np.abs(run.command[run.t >= skip]))),
                         "saturated": share, "e_sat": e_sat, "e_free": e_free,
                         "thesis": THESIS.get((name, rname), "-")})
        stem = Path(out) / f"saturation_{rname.split()[0]}_{rname.split()[2]}"
        plotting.plot_tracking(runs, stem, title=f"MPC under {LOAD:g} kg, sine {rname} "
                               "(Fig. 5.14 - 5.17)", t_max=20.0)
    print(f"{'controller':<15} {'reference':<13} {'mean':>7} {'max':>7} {'|u|max':>6} "
          f"{'sat %':>6} {'e|sat':>7} {'e|free':>7}  | thesis mean / max [mm]")
    for r in rows:
        print(f"{r['controller']:<15} {r['reference']:<13} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['u_max']:>6.2f} {100 * r['saturated']:>6.1f} {r['e_sat']:>7.2f} "
              f"{r['e_free']:>7.2f}  | {r['thesis']}")
    print("errors [mm]; |u|max [V]; sat %: time on +/- 10 V; e|sat, e|free: mean |r - l| Hp "
          "samples after a saturated / unsaturated step")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/saturation")
    a = ap.parse_args()
    main(a.duration, a.out)

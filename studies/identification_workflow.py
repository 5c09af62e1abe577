"""Identification workflow: step test, Eq. 4.16, valve PRBS, G1, Bouc-Wen at 3.5 kg, 7 kg check.

Run: ``python studies/identification_workflow.py [--duration S] [--out DIR]``. Chapter 4 on the
virtual rig with the thesis's protocol, each step feeding the next; the numbers the thesis
states are the scorecard's rows (``mm.thesis``): (1) pre-identification, a 10 V valve step
without load (Ts 0.01 s, Fig. 4.4) gives the settling time T_r; (2) the rule of Eq. 4.16,
Ts = T_r / 7, against the 12 s bit the thesis chose from the reliable bandwidth (Fig. 4.5);
(3) the valve PRBS (+-10 V, 40 bits, Ts 0.1 s, Fig. 4.6) with either bit, G1 (ARX 1/1/1 from
the measured pressure to the displacement, Eq. 4.17) fitted on the detrended record and
scored on a second record (seed 2); (4) the Bouc-Wen part of Eq. 4.25 (alpha, A, beta,
gamma; n = 1, class I) fitted on the 5 s pressure staircase at 0 and 3.5 kg with G1 held
(Tables 4.2, 4.3); (5) the 3.5 kg model, unchanged, on the staircase under 7 kg (Fig. 4.12).
Fits are ``100 (1 - ||y - yhat|| / ||y - mean y||)`` [%]. ``duration`` does not apply: the
records are the thesis's.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.ident import compare, fit_arx, fit_percent

ROWS = ("fig4.4-step-settling", "eq4.17-g1-time-constant", "eq4.17-g1-dc-gain",
        "fig4.9-linear-overshoots", "table4.2-hysteretic-weight",
        "table4.3-hysteretic-weight-load", "fig4.12-refit-robust-7kg")
THESIS_BIT = 12.0       # [s] (section 4.4.1)


def _g1(ctx: Any, bit: float) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """G1 from the valve PRBS with ``bit`` [s] (Ts 0.1 s), and its record and validation."""
    rec = mm.thesis.twin_models.record(ctx, 0.1, "proportional", bit=bit)
    val = mm.thesis.twin_models.record(ctx, 0.1, "proportional", seed=ctx.seed + 1, bit=bit)
    if bit == THESIS_BIT:
        return mm.thesis.twin_models.g1(ctx), rec, val
    g = fit_arx(rec["p"], rec["l"], 1, 1, 1, 0.1, remove_mean=True, input_unit="MPa",
                name=f"G1, bit {bit:g} s").model
    return g, rec, val


def main(duration: float | None = None, out: str | Path = "out/identification"
         ) -> dict[str, Any]:
    """Print the scorecard rows and the workflow table; write the figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    out = Path(out)
    Tr = card.row("fig4.4-step-settling")["project"]
    step = mm.thesis.valve_step(ctx, 10.0, Ts=0.01, duration=15.0)
    plotting.plot_compare(step["t"], step["l"], {}, out / "step_test.png",
                          title=f"10 V step, no load: T_r = {Tr:.2f} s (thesis 1.83 s)")
    rows: list[dict[str, Any]] = [{"step": "2 Eq. 4.16", "quantity": "Ts = T_r / 7 [s]",
                                   "project": Tr / 7.0}]
    for bit in (round(Tr / 7.0, 2), THESIS_BIT):
        g, rec, val = _g1(ctx, bit)
        tag = f"3 G1, bit {bit:g} s"
        rows += [{"step": tag, "quantity": "pole", "project": float(g.theta[0])},
                 {"step": tag, "quantity": "DC gain [mm/MPa]", "project": float(g.dc_gain)},
                 {"step": tag, "quantity": "one-step fit, validation [%]",
                  "project": compare(g, val["p"], val["l"], 1)},
                 {"step": tag, "quantity": "free-run fit, validation [%]",
                  "project": compare(g, val["p"], val["l"], None)}]
        if bit == THESIS_BIT:
            k = min(rec["u"].size, 1200)
            t = np.arange(k) * 0.1
            plotting.plot_compare(t, rec["l"][:k], {"G1 free run": g.simulate(
                rec["p"][:k], y0=float(rec["l"][0]), u0=float(rec["p"][0]))},
                out / "prbs_g1.png", u=rec["p"][:k], u_label="pressure p [MPa]",
                title="valve PRBS (12 s bit), no load, and G1 (Fig. 4.6, 4.7)")
    g1 = mm.thesis.twin_models.g1(ctx)
    for load in (0.0, 3.5, 7.0):
        d = mm.thesis.staircase(ctx, load, 1)
        fit = mm.thesis.hysteresis_fit(ctx, 3.5 if load else 0.0)
        y_bw = fit.model.simulate(d["p"], y0=float(d["l"][0]))
        y_lin = g1.simulate(d["p"], y0=float(d["l"][0]), u0=float(d["p"][0]))
        rows += [{"step": f"4/5 staircase {load:g} kg",
                  "quantity": f"G1 + BW ({'3.5 kg' if load else 'no-load'} fit) fit [%]",
                  "project": fit_percent(d["l"], y_bw)},
                 {"step": f"4/5 staircase {load:g} kg", "quantity": "G1 alone fit [%]",
                  "project": fit_percent(d["l"], y_lin)}]
        plotting.plot_hysteresis({f"rig, {load:g} kg": (d["p"], d["l"]),
                                  "G1 + Bouc-Wen": (d["p"], y_bw), "G1 alone": (d["p"], y_lin)},
                                 out / f"bw_load{load:g}".replace(".", "p"),
                                 title=f"staircase under {load:g} kg (Figs. 4.9-4.12)")
    print(f"\n{'step':<22} {'quantity':<34} {'project':>10}")
    for r in rows:
        v = r["project"]
        txt = f"{v:>10.4g}" if isinstance(v, float) and math.isfinite(v) else f"{v!s:>10}"
        print(f"{r['step']:<22} {r['quantity']:<34} {txt}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/identification")
    a = ap.parse_args()
    main(a.duration, a.out)

"""Static models vs the rig: contraction rate vs pressure at 0, 5 and 10 kg (Fig. 4.2, 4.3).

Run: ``python studies/static_model_vs_load.py [--duration S] [--out DIR]``. The rig holds the
pressures 0 .. 0.3 MPa in 0.05 MPa steps (``mode="pressure"``, rising, each for ``duration`` / 7
s, at most 5 s) under 0, 5 and 10 kg (section 4.3); its contraction rate (Eq. 3.2, l / L0) at
the end of each hold is compared with the static equilibria ``F(L, p) = m g`` of the ideal
model (Eq. 4.8) and of the thick-wall model (Eq. 4.15, wall t_k = 1 mm assumed: the thesis gives
no value) for the rig's muscle (Table 6.2). The thesis found both models off in all cases,
since they leave out friction and the rubber (section 4.3.1). First the scorecard rows of
chapter 3 and Figs. 4.2-4.3 (``mm.thesis``: Eq. 3.3's contraction, the load effect, the
isometric forces of Figs. 3.4-3.10).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.muscle import equilibrium_contraction_rate

ROWS = ("eq3.3-contraction", "fig4.2-load-less-contraction", "fig3.10-force-vs-contraction",
        "fig3.4-force-delay")
LOADS = (0.0, 5.0, 10.0)
PRESSURES = tuple(round(0.05 * i, 2) for i in range(7))   # [MPa]
T_K = 1.0                                                  # [mm], assumed
TS = 0.1


def rig_curve(load: float, hold: float, pressures: tuple[float, ...] = PRESSURES) -> np.ndarray:
    """Contraction rate [-] at the end of each held pressure, rising, from rest."""
    rig = mm.VirtualRig(load_kg=load, Ts=TS, mode="pressure", seed=1)
    n = max(1, round(hold / TS))
    eta = []
    for p in pressures:
        for _ in range(n):
            rig.step(float(p))
        eta.append(rig.state.displacement / rig.geometry.L0)
    return np.array(eta)


def main(duration: float = 35.0, out: str | Path = "out/static_model") -> dict[str, Any]:
    """Print the scorecard rows, rig vs model contraction rates; write one figure per load."""
    card = mm.thesis.scorecard(rows=ROWS, context=mm.thesis.study_context(duration))
    print(card.table())
    hold = min(5.0, duration / len(PRESSURES))
    geo = mm.VirtualRig(Ts=TS).geometry
    thick = dataclasses.replace(geo, t_k=T_K)
    p = np.array(PRESSURES)
    rows: list[dict[str, Any]] = []
    for load in LOADS:
        eta_rig = rig_curve(load, hold)
        eta_ideal = np.asarray(equilibrium_contraction_rate(p, load, geo))
        eta_thick = np.asarray(equilibrium_contraction_rate(p, load, thick))
        for i, pi in enumerate(PRESSURES):
            rows.append({"load": load, "p": pi, "rig": float(eta_rig[i]),
                         "eq48": float(eta_ideal[i]), "eq415": float(eta_thick[i])})
        fig = "4.2" if load == 5.0 else "4.3" if load == 10.0 else "-"
        plotting.plot_hysteresis(
            {"rig (rising, end of hold)": (p, eta_rig), "Eq. 4.8 (ideal)": (p, eta_ideal),
             f"Eq. 4.15 (t_k {T_K:g} mm)": (p, eta_thick)},
            Path(out) / f"contraction_load{load:g}", y_label="contraction rate (L0 - L) / L0 [-]",
            title=f"static models vs rig, load {load:g} kg (Fig. {fig})")
    print(f"\n{'load':>5} {'p':>5} {'rig':>7} {'Eq.4.8':>7} {'Eq.4.15':>7}  | thesis")
    for r in rows:
        th = {5.0: "- (Fig. 4.2: models off)", 10.0: "- (Fig. 4.3: models off)"}.get(
            r["load"], "-")
        print(f"{r['load']:>5g} {r['p']:>5.2f} {r['rig']:>7.3f} {r['eq48']:>7.3f} "
              f"{r['eq415']:>7.3f}  | {th}")
    for load in LOADS:
        sel = [r for r in rows if r["load"] == load and r["p"] > 0]
        d48 = np.mean([r["eq48"] - r["rig"] for r in sel])
        d415 = np.mean([r["eq415"] - r["rig"] for r in sel])
        print(f"load {load:g} kg: mean (model - rig) over p > 0: Eq. 4.8 {d48:+.3f}, "
              f"Eq. 4.15 {d415:+.3f}  | both disagree in all cases (section 4.3.1)")
    print(f"contraction rate [-], p [MPa], load [kg]; hold {hold:g} s per level")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=35.0)
    ap.add_argument("--out", default="out/static_model")
    a = ap.parse_args()
    main(a.duration, a.out)

"""Identification workflow: step test, Eq. 4.16, pressure PRBS, G1, Bouc-Wen at 3.5 kg, 7 kg check.

Run: ``python studies/identification_workflow.py [--duration S] [--out DIR]``. Chapter 4 on the
virtual rig, each step feeding the next: (1) pre-identification, a 10 V valve step without load
(Ts 0.01 s, Fig. 4.4) gives the 95 % settling time T_r; (2) the rule of Eq. 4.16, Ts = T_r / 7,
gives the PRBS bit period, against the 12 s the thesis chose from the reliable bandwidth
(Fig. 4.5); (3) a pressure PRBS 0 / 0.25 MPa (``mode="pressure"``, data at 0.1 s, Fig. 4.6) of
``duration`` s with each bit period, no load, fits G1 (ARX 1/1/1, Eq. 4.17) on the first half
and validates on the second; (4) the Bouc-Wen part of Eq. 4.25 (alpha, A, beta, gamma; n = 1,
class I) is fitted to a 5 s pressure staircase under 3.5 kg with G1 fixed (Table 4.3, started
from the Table 4.3 values); (5) the same model, unchanged, is scored on the staircase under
7 kg (Fig. 4.12). Fits are ``100 (1 - ||y - yhat|| / ||y - mean y||)`` [%].
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.ident import compare, fit_arx, fit_hysteresis_arx, fit_percent, prbs, step_input

TS_STEP = 0.01          # step test sampling [s]
TS_DATA = 0.1           # identification data sampling [s] (Fig. 4.6)
STEP_V = 10.0           # [V]
P_LEVELS = (0.0, 0.25)  # PRBS pressure levels [MPa]
THESIS_BIT = 12.0       # bit period chosen from the reliable bandwidth [s] (section 4.4.1)
STAIR = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.20, 0.15, 0.10, 0.05)  # [MPa] (Fig. 4.9-4.12)
#: Table 4.3 (3.5 kg), the start of the Bouc-Wen fit
TABLE_4_3 = {"alpha": 0.980, "A": 0.965, "beta": 0.063, "gamma": 0.050}


def settling_time(t: np.ndarray, y: np.ndarray, y0: float, band: float = 0.05) -> float:
    """Time [s] after which ``y`` stays within ``band`` of its final change (95 % settling)."""
    yf = y[-1]
    outside = np.nonzero(np.abs(y - yf) > band * abs(yf - y0))[0]
    return float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else 0.0


def open_loop(rig: Any, u: np.ndarray) -> np.ndarray:
    """Potentiometer l(0) .. l(N-1) [mm] for the commands u(0) .. u(N-1) from rest."""
    y = [rig.reset().displacement]
    for v in u[:-1]:
        y.append(rig.step(float(v)).displacement)
    return np.array(y)


def staircase_pressure(duration: float, hold: float) -> np.ndarray:
    """Return the Fig. 4.9 staircase p(k) [MPa], ``hold`` s per level, over ``duration`` s."""
    k = np.arange(int(round(duration / TS_DATA)))
    return np.array(STAIR)[(k * TS_DATA // hold).astype(int) % len(STAIR)]


Row = dict[str, Any]


def _row(step: str, quantity: str, value: Any, thesis: str) -> Row:
    return {"step": step, "quantity": quantity, "project": value, "thesis": thesis}


def step_test(out: Path) -> tuple[float, list[Row]]:
    """(1) 10 V valve step from rest, no load: T_r [s] and the Eq. 4.16 rows."""
    n = int(round(8.0 / TS_STEP))
    u = step_input(n, 0, STEP_V)
    y = open_loop(mm.VirtualRig(Ts=TS_STEP, seed=1), u)
    t = np.arange(n) * TS_STEP
    Tr = settling_time(t, y, y[0])
    plotting.plot_compare(t, y, {}, out / "step_test.png", u=u,
                          title=f"10 V step, no load: T_r = {Tr:.2f} s (thesis 1.83 s)")
    return Tr, [_row("1 step test", "settling time T_r [s]", Tr, "1.83 (Fig. 4.4)"),
                _row("2 Eq. 4.16", "Ts = T_r / 7 [s]", Tr / 7.0, "0.25 (1.83 / 7)"),
                _row("2 Eq. 4.16", "bit period chosen [s]", THESIS_BIT,
                     "12 (reliable bandwidth, Fig. 4.5)")]


def identify_g1(bit: float, rec: float, p_stair: np.ndarray, y_stair0: np.ndarray,
                out: Path | None) -> tuple[Any, list[Row]]:
    """(3) pressure PRBS with bits of ``bit`` [s] over ``rec`` [s], no load: G1 and its rows."""
    n = int(round(rec / TS_DATA))
    half = n // 2
    bp = max(1, int(round(bit / TS_DATA)))
    p = prbs(n, bit_period=bp, levels=P_LEVELS, seed=1)
    yp = open_loop(mm.VirtualRig(Ts=TS_DATA, mode="pressure", seed=1), p)
    g = fit_arx(p[:half], yp[:half], na=1, nb=1, nk=1, Ts=TS_DATA, input_unit="MPa",
                name=f"G1 rig, bit {bp * TS_DATA:g} s").model
    tag = f"3 G1, bit {bp * TS_DATA:g} s"
    rows = [_row(tag, "pole", float(g.theta[0]), "0.9356 (Eq. 4.17)"),
            _row(tag, "gain b [mm/MPa]", float(g.theta[1]), "67.22 (Eq. 4.17)"),
            _row(tag, "one-step fit, validation [%]", compare(g, p[half:], yp[half:], 1), "-"),
            _row(tag, "free-run fit, validation [%]", compare(g, p[half:], yp[half:], None),
                 "- (Fig. 4.7: transient good, steady state off)"),
            _row(tag, "free-run fit, staircase 0 kg [%]",
                 fit_percent(y_stair0, g.simulate(p_stair, y0=y_stair0[0])), "- (Fig. 4.9)")]
    if out is not None:
        k = min(n, int(round(120.0 / TS_DATA)))
        plotting.plot_compare(np.arange(k) * TS_DATA, yp[:k],
                              {"G1 free run": g.simulate(p[:k], y0=yp[0])},
                              out / "prbs_g1.png", u=p[:k], u_label="pressure p [MPa]",
                              title=f"pressure PRBS (bit {bp * TS_DATA:g} s), no load, and G1 "
                              "(Fig. 4.6, 4.7)")
    return g, rows


def bouc_wen(g: Any, p_stair: np.ndarray, out: Path) -> tuple[Any, list[Row]]:
    """(4) Bouc-Wen fit under 3.5 kg with G1 fixed and (5) its check under 7 kg."""
    y35 = open_loop(mm.VirtualRig(load_kg=3.5, Ts=TS_DATA, mode="pressure", seed=1), p_stair)
    y7 = open_loop(mm.VirtualRig(load_kg=7.0, Ts=TS_DATA, mode="pressure", seed=1), p_stair)
    bw = fit_hysteresis_arx(p_stair, y35, g, x0=TABLE_4_3)
    thesis = dict(TABLE_4_3, n=1)
    tag = "4 Bouc-Wen 3.5 kg"
    rows = [_row(tag, k, bw.params[k], f"{thesis[k]:g} (Table 4.3)")
            for k in ("A", "alpha", "beta", "gamma", "n")]
    rows += [_row(tag, "class (Table 4.1)", bw.bibo_class, "I"),
             _row(tag, "free-run fit [%]", bw.fit_percent, "- (Fig. 4.11: good)"),
             _row(tag, "G1 alone, free-run fit [%]",
                  fit_percent(y35, g.simulate(p_stair, y0=y35[0])), "- (Fig. 4.10: degraded)")]
    y7_bw = np.asarray(bw.model.simulate(p_stair, y0=y7[0]), dtype=float)
    rows += [_row("5 check at 7 kg", "G1 + Bouc-Wen fit [%]", fit_percent(y7, y7_bw),
                  "- (Fig. 4.12: good, parameters unchanged)"),
             _row("5 check at 7 kg", "G1 alone fit [%]",
                  fit_percent(y7, g.simulate(p_stair, y0=y7[0])), "-")]
    for load, yr in ((3.5, y35), (7.0, y7)):
        plotting.plot_hysteresis(
            {f"rig, {load:g} kg": (p_stair, yr),
             "G1 + Bouc-Wen fitted at 3.5 kg": (p_stair, bw.model.simulate(p_stair, y0=yr[0])),
             "G1 alone": (p_stair, g.simulate(p_stair, y0=yr[0]))},
            out / f"bw_load{str(load).replace('.', 'p')}",
            title=f"staircase under {load:g} kg (Fig. {'4.11' if load == 3.5 else '4.12'})")
    return bw, rows


def main(duration: float = 600.0, out: str | Path = "out/identification") -> dict[str, Any]:
    """Run the five steps, print the thesis | project table and write the figures."""
    out = Path(out)
    Tr, rows = step_test(out)
    rec = max(float(duration), 20.0)     # PRBS record [s]
    p_stair = staircase_pressure(min(100.0, rec / 2), hold=min(5.0, rec / 40))
    y_stair0 = open_loop(mm.VirtualRig(Ts=TS_DATA, mode="pressure", seed=1), p_stair)
    _, r_rule = identify_g1(Tr / 7.0, rec, p_stair, y_stair0, None)
    g, r_12 = identify_g1(min(THESIS_BIT, rec / 20), rec, p_stair, y_stair0, out)
    bw, r_bw = bouc_wen(g, p_stair, out)
    rows += r_rule + r_12 + r_bw
    print(f"{'step':<20} {'quantity':<34} {'project':>10}  | thesis")
    for r in rows:
        v = r["project"]
        txt = f"{v:>10.4g}" if isinstance(v, float) and math.isfinite(v) else f"{v!s:>10}"
        print(f"{r['step']:<20} {r['quantity']:<34} {txt}  | {r['thesis']}")
    print(f"PRBS 0 / 0.25 MPa, record {rec:g} s at {TS_DATA:g} s (first half fit, second half "
          f"validation); Bouc-Wen: IPOPT {bw.status}, {bw.time:.1f} s")
    if bw.params["alpha"] > 1.0 - 1e-3:
        print("alpha = 1: the fit drops the hysteresis term (Eq. 4.20), so A, beta, gamma have "
              "no effect and stay near their start (Table 4.3)")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--out", default="out/identification")
    a = ap.parse_args()
    main(a.duration, a.out)

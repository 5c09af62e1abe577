"""Hysteresis loops of the no-load and loaded models vs the rig at 0, 3.5, 7 kg.

Fig. 4.9-4.12. Run: ``python studies/hysteresis_loops.py [--duration S] [--out DIR]``.
The rig holds a 5 s
staircase of pressures 0 .. 0.25 .. 0 MPa (``mode="pressure"``, Ts 0.1 s); the identified model
G1 (Eq. 4.17), G1 + Bouc-Wen with Table 4.2 (no load) and with Table 4.3 (3.5 kg) are driven by
the same pressures. Table: loop area [mm MPa], maximum displacement [mm], RMS model error [mm].
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting

LEVELS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.20, 0.15, 0.10, 0.05)
LOADS = (0.0, 3.5, 7.0)
TS = 0.1


def pressures(duration: float, hold: float = 5.0) -> np.ndarray:
    """Staircase p(k) [MPa], ``hold`` s per level, repeated over ``duration`` s."""
    n = int(round(duration / TS))
    k = np.arange(n)
    return np.array(LEVELS)[(k * TS // hold).astype(int) % len(LEVELS)]


def loop_area(p: np.ndarray, l: np.ndarray) -> float:
    """|closed-path area| of (p, l) [mm MPa] (shoelace over the samples)."""
    return float(abs(np.sum(p[:-1] * l[1:] - p[1:] * l[:-1])) / 2.0)


def main(duration: float = 100.0, out: str | Path = "out/hysteresis_loops") -> dict[str, Any]:
    """Print the loop table and write one loop figure per load."""
    p = pressures(duration, hold=min(5.0, duration / (2 * len(LEVELS))))
    models = {"G1 (Eq. 4.17)": mm.catalog.load("thesis-g1"),
              "G1+BW, Table 4.2": mm.catalog.load("thesis-g1-bw"),
              "G1+BW, Table 4.3 (3.5 kg)": mm.catalog.load("thesis-g1-bw-load")}
    rows = []
    for load in LOADS:
        rig = mm.VirtualRig(load_kg=load, Ts=TS, mode="pressure", seed=1)
        rig.reset(1)
        l_rig = np.array([rig.step(float(v)).displacement for v in p])
        l0 = l_rig[0]
        loops = {f"rig, {load:g} kg": (p, l_rig)}
        rows.append({"load": load, "source": "rig", "area": loop_area(p, l_rig),
                     "max": float(l_rig.max()), "rms": 0.0})
        for name, m in models.items():
            y = np.asarray(m.simulate(p, y0=l0), dtype=float)
            loops[name] = (p, y)
            rows.append({"load": load, "source": name, "area": loop_area(p, y),
                         "max": float(y.max()), "rms": float(np.sqrt(np.mean((y - l_rig) ** 2)))})
        plotting.plot_hysteresis(loops, Path(out) / f"hysteresis_load{load:g}".replace(".", "p"),
                                 title=f"displacement - pressure, staircase, load {load:g} kg")
    print(f"{'load':>5} {'source':<26} {'area [mm MPa]':>13} {'max [mm]':>9} {'RMS err [mm]':>12}")
    for r in rows:
        print(f"{r['load']:>5g} {r['source']:<26} {r['area']:>13.3f} {r['max']:>9.1f} "
              f"{r['rms']:>12.1f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--out", default="out/hysteresis_loops")
    a = ap.parse_args()
    main(a.duration, a.out)

"""PI at Ts 0.01 and 0.1 s, and under 3.5 kg with both gain sets (Fig. 5.2-5.5).

Run: ``python studies/pi_ts_and_load.py [--duration S] [--out DIR]``. The thesis PI (Kp 0.65,
Ki 12.12) at Ts 0.01 s (Fig. 5.2) and at Ts 0.1 s (Fig. 5.3), no load, thesis sine 0.2 Hz
(95 +/- 25 mm); under 3.5 kg (75 +/- 25 mm) with the same gains (Fig. 5.4) and the retuned
gains (Kp 1.363, Ki 0.431, Fig. 5.5), at 0.1 Hz as in the figures and at 0.2 Hz (Table 5.2).
Table: mean / max / RMS abs error [mm] and valve-mode switches (the oscillation the thesis saw
under load shows as switching).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mpc_muscle import configs, plotting
from mpc_muscle import experiments as ex

#: (label, configuration, Ts [s], load [kg], reference frequency [Hz], thesis)
CASES = (
    ("PI Ts 0.01", "PI", 0.01, 0.0, 0.2, "1.588 / 4.370 (Fig. 5.2, Table 5.2)"),
    ("PI Ts 0.1", "PI", 0.1, 0.0, 0.2, "- (Fig. 5.3: 'cannot track', worse than Ts 0.01)"),
    ("PI 0.65/12.12", "PI", 0.01, 3.5, 0.1, "- (Fig. 5.4: oscillates about the reference)"),
    ("PI 1.363/0.431", "PI-retuned", 0.01, 3.5, 0.1, "- (Fig. 5.5: retuned, better than 5.4)"),
    ("PI 0.65/12.12", "PI", 0.01, 3.5, 0.2, "3.389 / 8.097 (Table 5.2, 'PI (with load)')"),
    ("PI 1.363/0.431", "PI-retuned", 0.01, 3.5, 0.2, "-"),
)


def main(duration: float = 40.0, out: str | Path = "out/pi_ts_and_load") -> dict[str, Any]:
    """Print the PI table (thesis | project) and write one tracking figure per group."""
    rows: list[dict[str, Any]] = []
    skip = min(ex.SKIP, duration / 2)
    groups: dict[str, dict[str, Any]] = {}
    for label, name, Ts, load, f, thesis in CASES:
        conf = configs.resolve(name, Ts=Ts)
        run = ex.run_configuration(conf, load, duration,
                                   reference=ex.thesis_sine(load, frequency=f))
        m = run.metrics(skip=skip)
        rows.append({"case": label, "Ts": Ts, "load": load, "frequency": f,
                     "mean": m["mean_abs_error"], "max": m["max_abs_error"],
                     "rms": m["rms_error"], "switches": m["switches"], "thesis": thesis})
        key = "no load" if load == 0 else f"3.5 kg, {f:g} Hz"
        groups.setdefault(key, {})[f"{label}, Ts {Ts:g} s"] = run
    for key, runs in groups.items():
        stem = Path(out) / ("pi_" + key.replace(" ", "").replace(",", "_").replace(".", "p"))
        plotting.plot_tracking(runs, stem, title=f"PI on the virtual rig, {key}")
    print(f"{'case':<15} {'Ts':>5} {'load':>5} {'f':>5} {'mean':>7} {'max':>7} {'RMS':>7} "
          f"{'switch':>6}  | thesis mean / max [mm]")
    for r in rows:
        print(f"{r['case']:<15} {r['Ts']:>5g} {r['load']:>5g} {r['frequency']:>5g} "
              f"{r['mean']:>7.2f} {r['max']:>7.2f} {r['rms']:>7.2f} {r['switches']:>6d}  "
              f"| {r['thesis']}")
    print("Ts [s], load [kg], f [Hz], errors [mm], switch: valve-mode changes after the start-up")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--out", default="out/pi_ts_and_load")
    a = ap.parse_args()
    main(a.duration, a.out)

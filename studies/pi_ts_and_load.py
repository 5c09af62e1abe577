"""PI at Ts 0.01 and 0.1 s, and under 3.5 kg with both gain sets (Fig. 5.2-5.5).

Run: ``python studies/pi_ts_and_load.py [--duration S] [--out DIR]``. The scorecard rows of
section 5.2 (``mm.thesis``), then from the same runs: the thesis PI (Kp 0.65, Ki 12.12) at Ts
0.01 s (Fig. 5.2) and 0.1 s (Fig. 5.3), no load, thesis sine 0.2 Hz (95 +/- 25 mm); under
3.5 kg (75 +/- 25 mm) with the same gains (Fig. 5.4) and the retuned gains (Kp 1.363, Ki
0.431, Fig. 5.5), at 0.1 Hz as in the figures and at 0.2 Hz (Table 5.2). Table: mean / max /
RMS abs error [mm], the oscillation index (RMS of the error above 1 Hz [mm]) and valve-mode
switches.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("5.2.1-contraction-faster", "table5.2-pi", "table5.2-pi-load", "fig5.3-pi-ts0.1",
        "fig5.4-pi-oscillates-load", "fig5.5-retuned-pi-better")
#: (label, controller, load [kg], reference frequency [Hz])
CASES = (("PI Ts 0.01", "PI", 0.0, 0.2), ("PI Ts 0.1", "PI Ts 0.1", 0.0, 0.2),
         ("PI 0.65/12.12", "PI", 0.0, 0.1), ("PI 0.65/12.12", "PI", 3.5, 0.1),
         ("PI 1.363/0.431", "PI-retuned", 3.5, 0.1), ("PI 0.65/12.12", "PI", 3.5, 0.2),
         ("PI 1.363/0.431", "PI-retuned", 3.5, 0.2))


def main(duration: float | None = None, out: str | Path = "out/pi_ts_and_load"
         ) -> dict[str, Any]:
    """Print the scorecard rows and the PI table; write one tracking figure per group."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows: list[dict[str, Any]] = []
    groups: dict[str, dict[str, Any]] = {}
    for label, name, load, f in CASES:
        run = mm.thesis.closed_loop(ctx, name, load, frequency=f)
        m = run.metrics(skip=ctx.skip)
        sel = run.t >= ctx.skip
        rows.append({"case": label, "Ts": run.Ts, "load": load, "frequency": f,
                     "mean": m["mean_abs_error"], "max": m["max_abs_error"],
                     "rms": m["rms_error"], "oscillation": mm.thesis.oscillation_index(
                         run.t[sel], run.error[sel]),
                     "switches": m["switches"]})
        key = "no load" if load == 0 else f"3.5 kg, {f:g} Hz"
        groups.setdefault(key, {})[f"{label}, {f:g} Hz, Ts {run.Ts:g} s"] = run
    for key, runs in groups.items():
        stem = Path(out) / ("pi_" + key.replace(" ", "").replace(",", "_").replace(".", "p"))
        plotting.plot_tracking(runs, stem, title=f"PI on the virtual rig, {key}")
    print(f"\n{'case':<15} {'Ts':>5} {'load':>5} {'f':>5} {'mean':>7} {'max':>7} {'RMS':>7} "
          f"{'osc.':>6} {'switch':>6}  ({ctx.describe()})")
    for r in rows:
        print(f"{r['case']:<15} {r['Ts']:>5g} {r['load']:>5g} {r['frequency']:>5g} "
              f"{r['mean']:>7.2f} {r['max']:>7.2f} {r['rms']:>7.2f} {r['oscillation']:>6.3f} "
              f"{r['switches']:>6d}")
    print("Ts [s], load [kg], f [Hz], errors [mm], osc.: RMS of the error above 1 Hz [mm]")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/pi_ts_and_load")
    a = ap.parse_args()
    main(a.duration, a.out)

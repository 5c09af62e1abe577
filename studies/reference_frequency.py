"""Reference frequency 0.1 / 0.2 / 0.3 / 0.5 Hz under 3.5 kg (Fig. 5.37-5.42).

Run: ``python studies/reference_frequency.py [--duration S] [--out DIR]``. The scorecard row of
Figs. 5.37-5.38 (``mm.thesis``), then from the same runs: the AMPC with the thesis's
rectangular-window RLS (G3 initial, Hp = Hu = 5, Ts 0.1 s), the fixed MPC and PI, 3.5 kg, sine
75 +/- 25 mm.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mpc_muscle as mm
from mpc_muscle import plotting

ROWS = ("fig5.38-ampc-0.5hz",)
FREQUENCIES = (0.1, 0.2, 0.3, 0.5)


def main(duration: float | None = None, out: str | Path = "out/reference_frequency"
         ) -> dict[str, Any]:
    """Print the scorecard row and mean / max abs error [mm] per frequency; write figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    rows = []
    bars: dict[str, dict[str, float]] = {}
    for f in FREQUENCIES:
        runs = {n: mm.thesis.closed_loop(ctx, n, 3.5, frequency=f) for n in ("AMPC", "MPC", "PI")}
        for name, run in runs.items():
            m = run.metrics(skip=ctx.skip)
            rows.append({"controller": name, "frequency": f, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"]})
            bars.setdefault(f"{f:g} Hz", {})[name] = m["mean_abs_error"]
        plotting.plot_tracking(runs, Path(out) / f"frequency_{f:g}Hz".replace(".", "p"),
                               title=f"3.5 kg, sine {f:g} Hz", t_max=min(ctx.duration, 20.0))
    plotting.plot_bars(bars, Path(out) / "frequency_errors",
                       title="mean abs. error vs reference frequency, 3.5 kg")
    print(f"\n{'controller':<10} {'f [Hz]':>6} {'mean':>7} {'max':>7}  [mm]  ({ctx.describe()})")
    for r in rows:
        print(f"{r['controller']:<10} {r['frequency']:>6g} {r['mean']:>7.2f} {r['max']:>7.2f}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/reference_frequency")
    a = ap.parse_args()
    main(a.duration, a.out)

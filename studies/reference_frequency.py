"""Reference frequency 0.1 / 0.2 / 0.3 / 0.5 Hz under 3.5 kg (Fig. 5.37-5.42).

Run: ``python studies/reference_frequency.py [--duration S] [--out DIR]``. AMPC (G3 initial,
Hp = Hu = 5, Ts 0.1 s), the fixed MPC and PI, 3.5 kg, sine 75 +/- 25 mm.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mpc_muscle import experiments as ex
from mpc_muscle import plotting

FREQUENCIES = (0.1, 0.2, 0.3, 0.5)


def main(duration: float = 30.0, out: str | Path = "out/reference_frequency") -> dict[str, Any]:
    """Print mean / max abs error [mm] per frequency and write the figures."""
    rows = []
    skip = min(ex.SKIP, duration / 2)
    bars: dict[str, dict[str, float]] = {}
    for f in FREQUENCIES:
        runs = {}
        for name in ("AMPC", "MPC", "PI"):
            run = ex.run_configuration(name, 3.5, duration,
                                       reference=ex.thesis_sine(3.5, frequency=f))
            runs[name] = run
            m = run.metrics(skip=skip)
            rows.append({"controller": name, "frequency": f, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"]})
            bars.setdefault(f"{f:g} Hz", {})[name] = m["mean_abs_error"]
        plotting.plot_tracking(runs, Path(out) / f"frequency_{f:g}Hz".replace(".", "p"),
                               title=f"3.5 kg, sine {f:g} Hz", t_max=min(duration, 20.0))
    plotting.plot_bars(bars, Path(out) / "frequency_errors",
                       title="mean abs. error vs reference frequency, 3.5 kg")
    print(f"{'controller':<10} {'f [Hz]':>6} {'mean':>7} {'max':>7}  [mm]")
    for r in rows:
        print(f"{r['controller']:<10} {r['frequency']:>6g} {r['mean']:>7.2f} {r['max']:>7.2f}")
    return {"rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/reference_frequency")
    a = ap.parse_args()
    main(a.duration, a.out)

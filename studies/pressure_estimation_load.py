"""Pressure-based displacement estimation without and with 3.5 kg, vs the flowmeters (Fig. 6.10).

Run: ``python studies/pressure_estimation_load.py [--duration S] [--out DIR]``. Section 6.3.2:
the thesis PI (Ts 0.01 s) makes the muscle follow the same sine (75 +/- 25 mm, 0.2 Hz, reachable
with and without load) at 0 and 3.5 kg, and the no-load valve commands are also replayed open
loop under 3.5 kg. Compared: the measured muscle pressure (Fig. 6.10) and the displacement it
would give. A pressure-to-displacement model (ARX 1/1/1 from pressure, the structure of G1,
Eq. 4.17, at the run's Ts) is fitted on the no-load run and run free on the pressure of every
run; method II (flowmeters FM1 / FM2, Eq. 6.1-6.3), calibrated on the same no-load run, for
contrast. Errors against the true displacement after the start-up [mm]. First the scorecard
row of Fig. 6.10 (``mm.thesis``), measured on the same closed-loop runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import configs, plotting
from mpc_muscle.estimation import FlowDisplacementEstimator, estimate_series
from mpc_muscle.ident import fit_arx, predict
from mpc_muscle.references import Sine

ROWS = ("fig6.10-pressure-same-under-load",)
CONTROLLER = configs.THESIS["PI"]
LOAD = 3.5
THESIS = {"dp": "almost the same with and without load (Fig. 6.10)",
          "pressure": "'estimation by supply pressure is difficult when loads exist'",
          "flow": "good agreement with / without load (Fig. 6.8, 6.9)"}


class Replay:
    """A controller that applies recorded commands u(0), u(1), .. [V] (open loop)."""

    def __init__(self, commands: np.ndarray, Ts: float) -> None:
        self.commands = np.asarray(commands, dtype=float)
        self.Ts = Ts
        self.reset()

    def reset(self) -> None:
        """Start from the first command again."""
        self._k = 0

    def step(self, y: float, r: Any) -> float:
        """Return the next recorded command [V] (``y``, ``r`` ignored)."""
        u = float(self.commands[min(self._k, self.commands.size - 1)])
        self._k += 1
        return u


def main(duration: float | None = None, out: str | Path = "out/pressure_estimation"
         ) -> dict[str, Any]:
    """Print the scorecard row, pressure and estimation errors per run; write the figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    ref = Sine(75.0, 25.0, 0.2)
    skip = ctx.skip
    Ts = CONTROLLER.Ts
    runs = {f"{load:g} kg, closed loop": mm.thesis.closed_loop(ctx, "PI", load, reference=ref,
                                                               keep=True)
            for load in (0.0, LOAD)}
    base = runs["0 kg, closed loop"]
    rig = ctx.rig(load_kg=LOAD, Ts=Ts)
    runs[f"{LOAD:g} kg, 0 kg commands"] = mm.simulate(rig, Replay(base.command, Ts), ref,
                                                      ctx.duration, seed=ctx.seed,
                                                      keep_measurements=True)
    g1p = fit_arx(base.pressure, base.measured, na=1, nb=1, nk=1, Ts=Ts, input_unit="MPa",
                  name="pressure -> l, no load").model
    flow = FlowDisplacementEstimator.calibrate(base.measurements, base.measured)
    rows: list[dict[str, Any]] = []
    estimates: dict[str, dict[str, np.ndarray]] = {}
    sel = base.t >= skip
    for name, run in runs.items():
        est_p = predict(g1p, run.pressure, run.measured, None)
        est_f = estimate_series(flow, run.measurements)
        estimates[name] = {"pressure (ARX 1/1/1)": est_p, "flowmeters (method II)": est_f}
        e_p, e_f = est_p[sel] - run.true[sel], est_f[sel] - run.true[sel]
        rows.append({"run": name, "p_mean": float(np.mean(run.pressure[sel])),
                     "dp": float(np.mean(np.abs(run.pressure[sel] - base.pressure[sel]))),
                     "dl": float(np.mean(np.abs(run.true[sel] - base.true[sel]))),
                     "p_err": float(np.mean(np.abs(e_p))), "p_bias": float(np.mean(e_p)),
                     "f_err": float(np.mean(np.abs(e_f))), "f_bias": float(np.mean(e_f))})
    out = Path(out)
    plotting.plot_compare(base.t, base.pressure,
                          {k: r.pressure for k, r in runs.items() if r is not base},
                          out / "pressure_load.png", y_label="muscle pressure p [MPa]",
                          title="measured pressure without (black) and with 3.5 kg (Fig. 6.10)")
    for name, run in runs.items():
        stem = name.replace(" ", "_").replace(",", "").replace(".", "p")
        plotting.plot_compare(run.t, run.true, estimates[name], out / f"estimate_{stem}.png",
                              title=f"displacement estimates, {name}")
    print(f"\n{'run':<22} {'p mean':>7} {'|dp|':>7} {'|dl|':>6} {'p-est':>7} {'bias':>7} "
          f"{'flow-est':>8} {'bias':>7}  | thesis")
    for i, r in enumerate(rows):
        th = "- (reference run)" if i == 0 else "p almost the same (Fig. 6.10); p-est fails"
        print(f"{r['run']:<22} {r['p_mean']:>7.3f} {r['dp']:>7.3f} {r['dl']:>6.1f} "
              f"{r['p_err']:>7.2f} {r['p_bias']:>+7.2f} {r['f_err']:>8.2f} {r['f_bias']:>+7.2f}"
              f"  | {th}")
    print("p mean, |dp| [MPa]: mean pressure and mean |p - p(0 kg)|; |dl| [mm]: mean |l - l(0 "
          "kg)|; p-est / flow-est: mean |estimate - l| [mm] of the pressure model and of method "
          "II, both calibrated without load")
    print(f"thesis: pressure {THESIS['dp']}; {THESIS['pressure']} (section 6.3.2); flowmeters "
          f"{THESIS['flow']}")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out", default="out/pressure_estimation")
    a = ap.parse_args()
    main(a.duration, a.out)

"""Sensorless PI sine tracking closed on the flowmeter estimate, and its drift (Fig. 6.17, 6.18).

Run: ``python studies/sensorless_sine_tracking.py [--duration S] [--out DIR]``. The scorecard
rows of Figs. 6.17-6.18 (``mm.thesis``), then the long run: the thesis PI
(Kp 0.65, Ki 12.12, Ts 0.01 s) follows 50 + 50 sin(2 pi 0.25 t + 3/4 pi) mm (section 6.4.3)
without and with 3.5 kg, fed back the displacement estimated from the two pulse flowmeters
FM1 / FM2 (Fig. 6.12): modified method II (Eq. 6.5, the thesis's choice) and method II
(Eq. 6.1-6.3), each calibrated on a 20 s run on the potentiometer (another noise seed). The
``duration`` s sensorless run is repeated operation: the drift is the mean estimation error
(estimate - true) over the last 20 s minus that over the first 20 s after the start-up, and the
slope of a straight line through the estimation error [mm/min].
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import configs, plotting
from mpc_muscle.estimation import FlowDisplacementEstimator, ModifiedFlowEstimator

ROWS = ("fig6.17-sensorless", "fig6.18-sensorless-load", "6.4.3-pi-follows-the-sine")
LOADS = (0.0, 3.5)
PULSE = (1.12, 2.78)   # FM1 (Table 6.3), FM2 (assumed) [mL/pulse], as the scorecard
CONTROLLER = configs.THESIS["PI"]
#: section 6.4.3 reference [mm]: amplitude 50 mm, 0.25 Hz, offset 50 mm, phase 3/4 pi
SINE = mm.thesis.SINE_6_4_3
ESTIMATORS = {"modified II (Eq. 6.5)": ModifiedFlowEstimator,
              "II (Eq. 6.1-6.3)": FlowDisplacementEstimator}
CALIBRATION = 20.0   # [s]
SKIP = 5.0           # start-up left out [s]
WINDOW = 20.0        # drift windows [s]
THESIS = {0.0: "- (Fig. 6.17: estimate in good agreement, tracks without a sensor)",
          3.5: "- (Fig. 6.18: same under 3.5 kg)"}


def calibrated(name: str, load: float, duration: float = CALIBRATION, seed: int = 7) -> Any:
    """Estimator ``name`` calibrated on a PI run on the potentiometer (readings of FM1 / FM2)."""
    rig = mm.VirtualRig(load_kg=load, Ts=CONTROLLER.Ts, seed=seed)
    cal = mm.simulate(rig, CONTROLLER.build(), SINE, duration, keep_measurements=True)
    return ESTIMATORS[name].calibrate(cal.measurements, cal.measured, pulse_ml=PULSE)


def main(duration: float = 300.0, out: str | Path = "out/sensorless_sine") -> dict[str, Any]:
    """Print the scorecard rows and the sensorless table; write the figures."""
    card = mm.thesis.scorecard(rows=ROWS, context=mm.thesis.study_context(duration))
    print(card.table())
    rows: list[dict[str, Any]] = []
    skip = min(SKIP, duration / 4)
    win = min(WINDOW, duration / 4)
    cal_time = min(CALIBRATION, max(5.0, duration))
    for load in LOADS:
        runs = {}
        for name in ESTIMATORS:
            rig = mm.VirtualRig(load_kg=load, Ts=CONTROLLER.Ts, seed=1)
            run = mm.simulate(rig, CONTROLLER.build(), SINE, duration,
                              estimator=calibrated(name, load, cal_time),
                              feedback="estimate")
            runs[f"{name}, {load:g} kg"] = run
            m = run.metrics(skip=skip)
            sel = run.t >= skip
            e_est = run.estimate - run.true
            first = sel & (run.t < skip + win)
            last = run.t >= run.t[-1] - win
            slope = float(np.polyfit(run.t[sel], e_est[sel], 1)[0]) * 60.0
            rows.append({"estimator": name, "load": load,
                         "track_mean": m["mean_abs_error"], "track_max": m["max_abs_error"],
                         "est_mean": float(np.mean(np.abs(e_est[sel]))),
                         "est_max": float(np.max(np.abs(e_est[sel]))),
                         "drift": float(np.mean(e_est[last]) - np.mean(e_est[first])),
                         "slope": slope})
        stem = Path(out) / f"sensorless_load{str(load).replace('.', 'p')}"
        plotting.plot_tracking(runs, stem, t_max=min(duration, 20.0),
                               title=f"PI on the flowmeter estimate, load {load:g} kg (Fig. "
                               f"{'6.17' if load == 0 else '6.18'}), true displacement")
        first_run = next(iter(runs.values()))
        est = {k: r.estimate for k, r in runs.items()}
        plotting.plot_compare(first_run.t, first_run.true, est, Path(str(stem) + "_estimate.png"),
                              title=f"estimates vs true displacement (black, first run) over "
                              f"{duration:g} s, load {load:g} kg")
    print(f"\n{'estimator fed back':<22} {'load':>5} {'|r-l|':>7} {'max':>7} {'|est-l|':>8} "
          f"{'max':>7} {'drift':>7} {'slope':>7}  | thesis")
    for r in rows:
        print(f"{r['estimator']:<22} {r['load']:>5g} {r['track_mean']:>7.2f} "
              f"{r['track_max']:>7.2f} {r['est_mean']:>8.2f} {r['est_max']:>7.2f} "
              f"{r['drift']:>+7.2f} {r['slope']:>+7.2f}  | {THESIS[r['load']]}")
    print(f"[mm]; |r-l|: tracking error of the true displacement, |est-l|: estimation error, "
          f"drift: last {win:g} s - first {win:g} s over {duration:g} s "
          f"({duration * SINE.frequency:.0f} cycles), slope [mm/min]")
    print("thesis on the drift (section 6.3.3): repeated operation should accumulate error; "
          "not measured there")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--out", default="out/sensorless_sine")
    a = ap.parse_args()
    main(a.duration, a.out)

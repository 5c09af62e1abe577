"""Chapter 6 on the virtual rig: displacement without a displacement sensor.

Run: ``python studies/estimation.py [OUT] [--duration S] [--drift S]`` (default ``out/estimation``).

For no load and 3.5 kg (Fig. 6.16-6.18) the muscle follows the sine 0.25 Hz, amplitude 50 mm,
offset 50 mm, phase 3/4 pi under a PI on the potentiometer (Ts = 0.01 s, Kp = Ki = 4: the
thesis gains 0.65 / 12.12 track no better, the rig is flow-limited at 0.25 Hz and saturates the
valves either way, and they chatter more at the turning points, where the meters lose the flow
below 0.5 L/min). A 20 s calibration run (another noise seed) gives the modified method II
polynomial (Eq. 6.5), the rest volume and compliance of the calibrated method II, and the flex
calibration (method I). Then, on the ``duration`` s run, each estimator is replayed on the
readings and scored against the true displacement (mean / max absolute error), with FM1/FM2
pulse meters (Fig. 6.12) and with two FD-M10AY lag meters (Table 6.1). ``drift`` s of the same
contraction / extension give the accumulated error (mean error of the last 20 s minus the first
20 s after the start-up). The sensorless PI (Fig. 6.11): constant 100 mm, supply-only PI on the
calibrated method II estimate, steady-state error of the true displacement. Every loop is
``mm.simulate`` (``estimator=`` for the sensorless one), recorded up to and including the sample
at t = duration. A PNG of estimate vs truth is written to OUT. Beside the compensated pair of
lag meters runs the thesis's own method II (6.3.1, ``mm.thesis.single_meter_method_ii``: ONE
inlet FD-M10AY, no lag compensation, no outlet meter), which sees only the contraction. First
the scorecard rows of chapter 6 (``mm.thesis``: method II on a contraction step as Figs.
6.6-6.9, Fig. 6.11, the displacement-volume loop of Fig. 6.14, modified method II under load).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

import mpc_muscle as mm
from mpc_muscle.estimation import (
    FlexCalibration,
    FlexDisplacementEstimator,
    FlowDisplacementEstimator,
    ModifiedFlowEstimator,
    estimate_series,
)
from mpc_muscle.plotting import save_figure

ROWS = ("fig6.8-method-II", "fig6.9-method-II-no-load", "fig6.11-method-II-control",
        "fig6.14-volume-single-valued", "fig6.16-modified-II-load")
TS = 0.01
KP, KI = 4.0, 4.0
LOADS = (0.0, 3.5)
METERS = {"fig6.12": {"meter": "pulse", "pulse_ml": (1.12, 2.78)},
          "fd-m10ay": {"meter": "lag", "tau": 0.5}}


#: Fig. 6.17/6.18 reference [mm]: 50 + 50 sin(2 pi 0.25 t + 3/4 pi)
SINE = mm.references.Sine(offset=50.0, amplitude=50.0, frequency=0.25, phase=0.75 * math.pi)


def closed_loop(rig: Any, controller: Any, reference: Any, duration: float,
                **kwargs: Any) -> Any:
    """``mm.simulate`` keeping the readings, samples t = 0 .. ``duration`` [s] inclusive."""
    return mm.simulate(rig, controller, reference, duration + TS, keep_measurements=True,
                       **kwargs)


def tracking_run(load: float, duration: float, flowmeters: str = "fig6.12",
                 seed: int = 1) -> Any:
    """PI on the potentiometer following the sine; returns the Run (readings kept)."""
    rig = mm.VirtualRig(load_kg=load, Ts=TS, seed=seed, flowmeters=flowmeters)
    return closed_loop(rig, mm.PI(kp=KP, ki=KI, Ts=TS), SINE, duration)


def calibrated_estimators(load: float, flowmeters: str = "fig6.12") -> dict[str, Any]:
    """Estimators calibrated on a 20 s run with seed 7 (potentiometer as the truth)."""
    kw = METERS[flowmeters]
    cal = tracking_run(load, 20.0, flowmeters, seed=7)
    flex = FlexCalibration.from_displacement([m.flex for m in cal.measurements],
                                             cal.measured)
    single = ({"II (thesis: one inlet meter)": mm.thesis.single_meter_method_ii(
        float(cal.measured[0]))} if flowmeters == "fd-m10ay" else {})
    return {
        **single,
        "II (pair, uncalibrated)": FlowDisplacementEstimator(**kw),
        "II (calibrated)": FlowDisplacementEstimator.calibrate(cal.measurements,
                                                               cal.measured, **kw),
        "modified II": ModifiedFlowEstimator.calibrate(cal.measurements, cal.measured, **kw),
        "modified II (Eq. 6.6)": ModifiedFlowEstimator(**kw),
        "I (flex)": FlexDisplacementEstimator(flex),
    }


def error_table(duration: float, drift: float) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows ``{meters, method, load, mean, max, drift}`` [mm] and the runs kept for plotting."""
    rows: list[dict[str, Any]] = []
    keep: dict[str, Any] = {}
    for fm in METERS:
        for load in LOADS:
            ests = calibrated_estimators(load, fm)
            run = tracking_run(load, max(duration, drift), fm)
            sel = (run.t >= 5.0) & (run.t <= duration + 1e-9)
            for name, est in ests.items():
                e = estimate_series(est, run.measurements) - run.true
                first = (run.t >= 5.0) & (run.t < 25.0)
                last = run.t >= run.t[-1] - 20.0
                rows.append({"meters": fm, "method": name, "load": load,
                             "mean": float(np.mean(np.abs(e[sel]))),
                             "max": float(np.max(np.abs(e[sel]))),
                             "drift": float(np.mean(e[last]) - np.mean(e[first]))})
                if fm == "fig6.12":
                    keep[f"{name}|{load}"] = (run.t, run.true, e + run.true)
    return rows, keep


def sensorless(duration: float = 20.0) -> dict[tuple[float, float], tuple[float, float]]:
    """Fig. 6.11: steady-state error of the true displacement [mm] (mean of the last 1 s).

    Keys ``(load [kg], reference [mm])``: 100 mm (Fig. 6.11) at every load, and 75 mm (the
    loaded operating point, section 5.6.4) under load; values ``(error [mm], share of samples
    whose pressure left the estimator's calibration)``.
    """
    out = {}
    for load in LOADS:
        est = calibrated_estimators(load)["II (calibrated)"]
        for ref in (100.0,) if load == 0.0 else (100.0, 75.0):
            rig = mm.VirtualRig(load_kg=load, Ts=TS, seed=1)
            run = closed_loop(rig, mm.PI(kp=KP, ki=KI, Ts=TS, u_min=0.0), ref, duration,
                              estimator=est)
            last = run.t >= run.t[-1] - 1.0
            status = run.estimate_status or []
            out[(load, ref)] = (float(np.mean(run.reference[last] - run.true[last])),
                                status.count("extrapolated") / max(len(status), 1))
    return out


def main(duration: float = 60.0, out: str | Path = "out/estimation",
         drift: float | None = None) -> dict[str, Any]:
    """Run the comparison, print the table, save ``estimation.png`` in ``out``; return results."""
    card = mm.thesis.scorecard(rows=ROWS, context=mm.thesis.study_context(duration))
    print(card.table())
    drift = duration if drift is None else drift
    rows, keep = error_table(duration, drift)
    ss = sensorless(min(20.0, max(duration, 12.0)))
    print(f"\n{'meters':9s} {'method':28s} {'load':>5s} {'mean':>6s} {'max':>6s} {'drift':>6s}"
          "  [mm], window t >= 5 s")
    for r in rows:
        print(f"{r['meters']:9s} {r['method']:28s} {r['load']:5.1f} {r['mean']:6.2f} "
              f"{r['max']:6.2f} {r['drift']:+6.2f}")
    print(f"drift = mean error of the last 20 s - first 20 s over {max(duration, drift):g} s")
    for (load, ref), (e, share) in ss.items():
        print(f"sensorless PI (calibrated II, {ref:g} mm), load {load:g} kg: steady-state error "
              f"{e:+.2f} mm ({100 * share:.0f} % of samples beyond the calibrated pressures)")
    fig = Figure(figsize=(9, 6.5))  # no pyplot: no backend chosen, no global state
    axes = fig.subplots(2, 1, sharex=True)
    for ax, load in zip(axes, LOADS, strict=True):
        t, true, _ = keep[f"II (calibrated)|{load}"]
        m = t <= min(t[-1], 20.0)
        ax.plot(t[m], true[m], "k-", lw=1.6, label="true")
        for name in ("II (calibrated)", "modified II", "I (flex)"):
            ax.plot(t[m], keep[f"{name}|{load}"][2][m], lw=0.9, label=name)
        ax.set_ylabel("displacement l [mm]")
        ax.set_title(f"estimate vs truth, FM1/FM2 pulse meters, load {load:g} kg", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time t [s]")
    path = save_figure(fig, Path(out) / "estimation.png")
    return {"rows": rows, "sensorless": ss, "figure": path, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/estimation")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--drift", type=float, default=600.0)
    a = ap.parse_args()
    main(a.duration, a.out, a.drift)

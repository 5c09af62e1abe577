"""Scorecard rows of sections 5.2-5.5: PI, MRAC, the one-point MPC and AMPC (Ts 0.01 s)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from ..references import Sine
from .card import Measured, Probe, Row, above, above_row, below, safe_ratio
from .context import Context
from .protocols import (
    OSCILLATION_CUTOFF,
    closed_loop,
    crossing_speed,
    error_ratio,
    label,
    mean_error,
    metrics,
    oscillation_index,
    scaled,
    valve_step,
)
from .registry import register

__all__: list[str] = []

TABLE_5_2 = "studies/table_5_2_pi_vs_mpc.py"
PI_STUDY = "studies/pi_ts_and_load.py"
MRAC_STUDY = "studies/mrac_figs_5_7_5_10.py"
SAT_STUDY = "studies/saturation_figs_5_16_5_17.py"
AMPC1_STUDY = "studies/one_point_ampc_long_term.py"
#: Table 5.2 (mean / max abs error [mm])
T52 = {"PI": (1.588, 4.370), "MPC": (1.176, 3.973), "PI load": (3.389, 8.097),
       "MPC load": (9.223, 22.488)}
SINE = ("thesis sine 0.2 Hz, 25 mm about 95 mm, under 3.5 kg too (5.4.2: the loaded MPC "
        "runs 'the sinusoidal wave same as previous experiment' with 'all experimental conditions"
        " ... not changed'; Fig. 5.4 changes only the frequency; the 75 mm offset is section "
        "5.6.4's, for the AMPC)")
#: Table 5.2's reference, with and without load (see SINE)
T52_SINE = Sine(95.0, 25.0, 0.2)
#: Figs. 5.4-5.5: the same sine at 0.1 Hz
FIG54_SINE = Sine(95.0, 25.0, 0.1)
RUN = "runs of the context's length (30 s, quick 20 s), seed 1, mean abs error of the true " \
      "displacement after 5 s"


Measure = Callable[[Context], Measured]


def _err(name: str, load: float, **kw: object) -> Measure:
    def measure(ctx: Context) -> Measured:
        m = metrics(ctx, name, load, **kw)
        return Measured(m["mean_abs_error"], {"max abs error [mm]": round(m["max_abs_error"], 3),
                                              "switches": m["switches"]})
    return measure


def _speeds(ctx: Context) -> Measured:
    up = valve_step(ctx, 10.0, duration=5.0)
    down = valve_step(ctx, -10.0, duration=5.0, start=(10.0, 10.0))
    vc = crossing_speed(up["t"], up["l"], up["v"], 75.0)
    ve = crossing_speed(down["t"], down["l"], down["v"], 75.0)
    return Measured(safe_ratio(vc, ve), {"contraction at 75 mm [mm/s]": round(vc, 2),
                              "extension at 75 mm [mm/s]": round(ve, 2)})


def _oscillation(ctx: Context) -> Measured:
    out = []
    for load in (0.0, 3.5):
        run = closed_loop(ctx, "PI", load, reference=FIG54_SINE)
        sel = run.t >= ctx.skip
        out.append(oscillation_index(run.t[sel], run.error[sel]))
    return Measured(safe_ratio(out[1], out[0]), {"index 0 kg [mm]": round(out[0], 4),
                                      "index 3.5 kg [mm]": round(out[1], 4)})


def _mrac_ranges(ctx: Context) -> Measured:
    ranges = []
    for load in (0.0, 3.5):
        run = closed_loop(ctx, "MRAC", load)
        if run.theta is None:
            raise RuntimeError("the MRAC run recorded no parameter estimates")
        ranges.append(np.ptp(run.theta[run.t >= ctx.skip], axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):   # a short run: no fluctuation
        r = ranges[1] / ranges[0]
        mean = float(np.exp(np.mean(np.log(r))))
    return Measured(mean,
                    {"range ratio per parameter (a1, a2, b1, b2)": [round(float(x), 3)
                                                                   for x in r]})


def _saturation(ctx: Context, name: str = "MPC-1pt twin-g2") -> Measured:
    run = closed_loop(ctx, name, 3.5, reference=Sine(80.0, 20.0, 0.2))
    u = np.asarray(run.command)[run.t >= ctx.skip]
    frac = float(np.mean(np.abs(u) >= 10.0 * (1.0 - 1e-9)))
    return Measured(frac, {"largest |u| [V]": round(float(np.max(np.abs(u))), 3),
                           "mean abs error [mm]": round(run.metrics(ctx.skip)["mean_abs_error"],
                                                        3)})


def _mpc1(load: float) -> Measure:
    def measure(ctx: Context) -> Measured:
        m = metrics(ctx, "MPC-1pt twin-g2", load, reference=T52_SINE)
        printed = mean_error(ctx, "MPC-1pt thesis-g2", load, reference=T52_SINE)
        return Measured(m["mean_abs_error"],
                        {"max abs error [mm]": round(m["max_abs_error"], 3),
                         "with the printed G2 (unstable) [mm]": round(printed, 3)})
    return measure


def _printed_g2(load: float | None) -> Measure:
    """Return a protocol probe: the one-point MPC on the printed G2 (error, or 3.5 / 0 kg)."""
    def measure(ctx: Context) -> float:
        if load is not None:
            return mean_error(ctx, "MPC-1pt thesis-g2", load, reference=T52_SINE)
        return safe_ratio(mean_error(ctx, "MPC-1pt thesis-g2", 3.5, reference=T52_SINE),
                          mean_error(ctx, "MPC-1pt thesis-g2", 0.0, reference=T52_SINE))
    return measure  # type: ignore[return-value]


def _equal_orifices(P: Any) -> Any:
    return dataclasses.replace(P, discharge_area=P.supply_area)


#: MRAC's one-step law crosses the valves' dead band in one sample where the PI's integrator
#: takes ~0.4 s at each reversal of the sine: the probes change the dead band and the sensor
_MRAC_PROBES = (Probe("valve dead band / 4", rig=scaled(dead_band=0.25)),
                Probe("potentiometer noise x10", rig=scaled(pot_noise=10.0)))

_PI_PROBES = (Probe("potentiometer noise x10", rig=scaled(pot_noise=10.0)),
              Probe("valve dead band x3", rig=scaled(dead_band=3.0)),
              Probe("rig friction x3", rig=scaled(friction_f0=3.0, friction_f1=3.0)))

register(
    __name__,
    Row("5.2.1-contraction-faster", "5.2.1, 5.6.5",
        "contraction speed at +10 V / extension speed at -10 V, at 75 mm", "-",
        "> 1: extension is slower than contraction", _speeds,
        "no load, Ts 0.01 s; contraction: +10 V step from rest, true speed as the displacement "
        "passes 75 mm; extension: -10 V after 10 s at +10 V, speed passing 75 mm", PI_STUDY,
        kind="finding", claim=above(1.0), group="step",
        probes=(Probe("discharge orifice = supply orifice", rig=_equal_orifices),
                Probe("discharge orifice / 2", rig=scaled(discharge_area=0.5)))),
    Row("table5.2-pi", "Table 5.2, 5.2.1", "PI mean abs error, no load", "mm", T52["PI"][0],
        _err("PI", 0.0, reference=T52_SINE),
        f"{label('PI')}; {SINE}; {RUN}; max in detail (thesis "
        f"{T52['PI'][1]} mm)", TABLE_5_2, group="pi", probes=_PI_PROBES),
    Row("table5.2-pi-load", "Table 5.2", "PI mean abs error, 3.5 kg", "mm", T52["PI load"][0],
        _err("PI", 3.5, reference=T52_SINE),
        f"{label('PI')}; {SINE}; {RUN}; max in detail (thesis "
        f"{T52['PI load'][1]} mm)", TABLE_5_2, group="pi", probes=_PI_PROBES),
    Row("table5.2-pi-degradation", "Table 5.2, 5.2.2", "PI error 3.5 kg / no load", "-",
        T52["PI load"][0] / T52["PI"][0], error_ratio(("PI", 3.5), ("PI", 0.0), reference=T52_SINE),
        "table5.2-pi-load / table5.2-pi; claim > 1", TABLE_5_2, claim=above(1.0), group="pi"),
    Row("table5.2-mpc", "Table 5.2, Table 5.1", "one-point MPC mean abs error, no load", "mm",
        T52["MPC"][0], _mpc1(0.0),
        f"{label('MPC-1pt twin-g2')}; {SINE}; {RUN}; the printed G2 run in detail",
        TABLE_5_2, group="mpc1",
        probes=(Probe("the printed G2 instead of twin-g2", measure=_printed_g2(0.0)),)),
    Row("table5.2-mpc-load", "Table 5.2, 5.4.2", "one-point MPC mean abs error, 3.5 kg", "mm",
        T52["MPC load"][0], _mpc1(3.5),
        f"{label('MPC-1pt twin-g2')}, the no-load model under load (the thesis changed "
        f"nothing, 5.4.2); {SINE}; {RUN}", TABLE_5_2, group="mpc1",
        probes=(Probe("the printed G2 instead of twin-g2", measure=_printed_g2(3.5)),)),
    Row("table5.2-mpc-degradation", "Table 5.2, 5.4.3", "one-point MPC error 3.5 kg / no load",
        "-", T52["MPC load"][0] / T52["MPC"][0],
        error_ratio(("MPC-1pt twin-g2", 3.5), ("MPC-1pt twin-g2", 0.0), reference=T52_SINE),
        "table5.2-mpc-load / table5.2-mpc; claim: above PI's ratio (finding (b): the MPC "
        "degrades far more than PI)", TABLE_5_2,
        claim=above_row("table5.2-pi-degradation", "> PI's degradation (table5.2-pi-"
                        "degradation)"), group="mpc1",
        probes=(Probe("the printed G2 instead of twin-g2", measure=_printed_g2(None)),)),
    Row("table5.2-mpc-vs-pi", "Table 5.2, 5.4.3", "one-point MPC / PI error, no load", "-",
        T52["MPC"][0] / T52["PI"][0],
        error_ratio(("MPC-1pt twin-g2", 0.0), ("PI", 0.0), reference=T52_SINE),
        "table5.2-mpc / table5.2-pi against the thesis's own ratio of its numbers (0.74: 'almost "
        "same control performance'), by the numeric rule", TABLE_5_2, group="mpc1"),
    Row("fig5.3-pi-ts0.1", "Fig. 5.3, 5.2.1", "PI error at Ts 0.1 s / at Ts 0.01 s, no load",
        "-", "> 1: at Ts 0.1 s the PI 'cannot track'", error_ratio(("PI Ts 0.1", 0.0), ("PI", 0.0)),
        f"PI Kp 0.65, Ki 12.12 at both Ts; {SINE}; {RUN}", PI_STUDY, kind="finding",
        claim=above(1.0), group="pi"),
    Row("fig5.4-pi-oscillates-load", "Figs. 5.4, 5.5, 5.2.2",
        "PI oscillation index at 3.5 kg / no load, 0.1 Hz", "-",
        "> 1.5: the PI oscillates about the reference under load", _oscillation,
        f"{label('PI')}; thesis sine at 0.1 Hz (as Figs. 5.4-5.5), 95 mm with and without load; "
        f"{RUN}; index "
        f"= RMS of the tracking error above {OSCILLATION_CUTOFF:g} Hz (FFT; assumption: the "
        "thesis shows plots)", PI_STUDY, kind="finding", claim=above(1.5), group="pi",
        probes=(Probe("hanger 10x softer (load sways more)", rig=scaled(hanger_stiffness=0.1)),
                Probe("muscle damping / 5", rig=scaled(damping=0.2)))),
    Row("fig5.5-retuned-pi-better", "Fig. 5.5, 5.4.3",
        "retuned PI / original PI error, 3.5 kg, 0.1 Hz", "-",
        "< 1: the retuned gains track better under load",
        error_ratio(("PI-retuned", 3.5), ("PI", 3.5), reference=FIG54_SINE),
        f"PI 1.363 / 0.431 against 0.65 / 12.12, Ts 0.01 s; sine 95 +- 25 mm at 0.1 Hz (Fig. "
        f"5.4 changes only the frequency); {RUN}",
        PI_STUDY, kind="finding", claim=below(1.0), group="pi",
        probes=(Probe("at 0.2 Hz (Table 5.2's sine)", measure=lambda ctx: safe_ratio(
            mean_error(ctx, "PI-retuned", 3.5, reference=T52_SINE),
            mean_error(ctx, "PI", 3.5, reference=T52_SINE))),)),
    Row("5.3.4-mrac-vs-pi", "5.3.4, Fig. 5.7", "MRAC / PI error, no load", "-",
        "> 1: MRAC's performance is 'not so high'", error_ratio(("MRAC", 0.0), ("PI", 0.0)),
        f"{label('MRAC')} against {label('PI')}; {SINE}; {RUN}", MRAC_STUDY, kind="finding",
        claim=above(1.0), group="mrac", probes=_MRAC_PROBES),
    Row("fig5.10-mrac-ranges-smaller", "Figs. 5.8, 5.10, 5.3.4",
        "range of the MRAC estimates at 3.5 kg / no load", "-",
        "< 1: the estimates fluctuate less under load", _mrac_ranges,
        f"{label('MRAC')}; {SINE}; {RUN}; range = max - min of each estimate after 5 s; the "
        "geometric mean of the four parameters' ratios", MRAC_STUDY, kind="finding",
        claim=below(1.0), group="mrac", probes=_MRAC_PROBES),
    Row("fig5.16-saturation", "Figs. 5.16-5.17, 5.4.3",
        "one-point MPC at 3.5 kg, sine 80 +- 20 mm: share of samples at +-10 V", "-",
        "> 0.01: the valve input saturates", _saturation,
        f"{label('MPC-1pt twin-g2')}, 3.5 kg, sine 80 + 20 sin(2 pi 0.2 t) mm; {RUN}",
        SAT_STUDY, kind="finding", claim=above(0.01), group="mpc1",
        probes=(Probe("the printed G2 instead of twin-g2",
                      measure=lambda ctx: _saturation(ctx, "MPC-1pt thesis-g2")),)),
    Row("fig5.20-ampc-compensates-load", "5.5.3-5.5.4, Fig. 5.20",
        "one-point AMPC / one-point MPC error, 3.5 kg", "-",
        "< 1: RLS compensates the load", error_ratio(("AMPC-1pt twin-g2", 3.5),
                                                ("MPC-1pt twin-g2", 3.5), reference=T52_SINE),
        f"{label('AMPC-1pt twin-g2')} (rectangular window of 5 s = 500 samples: the thesis "
        f"gives no length) against {label('MPC-1pt twin-g2')}; {SINE}; {RUN}", AMPC1_STUDY,
        kind="finding", claim=below(1.0), group="mpc1"),
)


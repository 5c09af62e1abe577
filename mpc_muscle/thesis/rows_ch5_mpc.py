"""Scorecard rows of sections 5.6-5.8: multi-point MPC, AMPC, the model study, On/Off control."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..configs import nominal
from ..ident import compare
from .card import Measured, Probe, Row, above, below, between, safe_ratio, time_constant
from .context import Context
from .protocols import (
    closed_loop,
    error_ratio,
    label,
    mean_error,
    mean_error_of,
    metrics,
    model_one_step,
    model_plant_loop,
)
from .registry import register
from .twin_models import fit_on, record, twin

__all__: list[str] = []

POINTS = "studies/coincident_points.py"
AMPC = "studies/mpc_vs_ampc_load.py"
FREQ = "studies/reference_frequency.py"
MODELS = "studies/model_comparison.py"
ONOFF = "studies/onoff_table_5_4.py"
SAMPLING = "studies/sampling_time.py"
#: Table 5.4: (mean abs error [mm], max abs error [mm], total "On" time [s])
T54 = {"relay": (3.305, 10.75, 10.0), "pred": (1.589, 7.088, 6.4)}
RUN = "runs of the context's length (30 s, quick 20 s), seed 1, mean abs error of the true " \
      "displacement after 5 s"
SINE = "thesis sine 0.2 Hz, 25 mm about 95 mm (75 mm under 3.5 kg, 5.6.4)"
VALIDATION = ("validation record: the identification protocol (twin_models) with seed 2; fit = "
              "100 (1 - |y - yhat| / |y - mean y|) (MATLAB compare)")


def _fit(name: str, horizon: int) -> Any:
    def measure(ctx: Context) -> Measured:
        Ts, valves = (0.1, "onoff") if name == "twin-g4" else (0.1, "proportional")
        d = record(ctx, Ts, valves, seed=ctx.seed + 1)
        own = record(ctx, Ts, valves)
        m = twin(ctx, name)
        return Measured(compare(m, d["u"], d["l"], horizon),
                        {"on the identification record [%]":
                         round(compare(m, own["u"], own["l"], horizon), 2)})
    return measure


def _frequency_ratio(ctx: Context) -> Measured:
    e3 = mean_error(ctx, "AMPC", 3.5, frequency=0.3)
    e5 = mean_error(ctx, "AMPC", 3.5, frequency=0.5)
    return Measured(safe_ratio(e5, e3), {"0.3 Hz [mm]": round(e3, 3), "0.5 Hz [mm]": round(e5, 3)})


def _points(ctx: Context) -> Measured:
    a, b = mean_error(ctx, "MPC-1pt G3 Hp5", 0.0), mean_error(ctx, "MPC", 0.0)
    a1 = mean_error(ctx, "MPC-1pt G3 Hp5", 0.0, frequency=0.1)
    b1 = mean_error(ctx, "MPC", 0.0, frequency=0.1)
    return Measured(safe_ratio(a, b), {"one point Hp 5, 0.2 Hz [mm]": round(a, 3),
                            "five points, 0.2 Hz [mm]": round(b, 3),
                            "ratio at 0.1 Hz (Fig. 5.25)": round(a1 / b1, 3),
                            "one point Hp 4, 0.2 Hz [mm]":
                                round(mean_error(ctx, "MPC-1pt G3 Hp4", 0.0), 3)})


def _hp(ctx: Context) -> Measured:
    a, b = mean_error(ctx, "MPC", 0.0), mean_error(ctx, "MPC Hp4", 0.0)
    a1, b1 = (mean_error(ctx, "MPC", 0.0, frequency=0.1),
              mean_error(ctx, "MPC Hp4", 0.0, frequency=0.1))
    return Measured(safe_ratio(a, b), {"Hp 5 [mm]": round(a, 3), "Hp 4 [mm]": round(b, 3),
                            "ratio at 0.1 Hz": round(a1 / b1, 3)})


def _five_step_on_sine(ctx: Context) -> float:
    """Return twin-g3's five-step fit [%] on the PI's closed-loop run at Ts 0.1 s, no load."""
    run = closed_loop(ctx, "PI Ts 0.1", 0.0)
    return compare(twin(ctx, "twin-g3"), run.command, run.measured, 5)


def _fig5_25_run(ctx: Context) -> Any:
    return closed_loop(ctx, "MPC-1pt G3 Hp5", 0.0, frequency=0.1)


def _k_step_on_fig5_25(ctx: Context) -> Measured:
    """Five-step fit [%] of the experiment's nominal model on its own closed-loop record."""
    run = _fig5_25_run(ctx)
    sel = run.t >= ctx.skip
    if int(np.sum(sel)) < 50:   # a short study run: the whole record
        sel = np.ones_like(sel)
    u, y = run.command[sel], run.measured[sel]
    g3 = nominal("thesis-g3")
    return Measured(compare(g3, u, y, 5), {
        "one-step fit, same record [%]": round(compare(g3, u, y, 1), 2),
        "twin-g3 five-step fit, same record [%]": round(compare(twin(ctx, "twin-g3"), u, y, 5),
                                                        2)})


def _valve_actuations(run: Any, skip: float) -> int:
    """PV1 and PV2 openings and closings (valve actuations) in the metrics window."""
    m = [str(x).lower() for x, t in zip(run.mode, run.t, strict=True) if t >= skip]
    n = 0
    for tag in ("supply", "discharge"):
        on = np.array([x.endswith(tag) for x in m])
        n += int(np.sum(on[1:] != on[:-1]))
    return n


def _fewer_switches(ctx: Context) -> Measured:
    a = _valve_actuations(closed_loop(ctx, "OnOff twin-g4-bw", 0.0), ctx.skip)
    b = _valve_actuations(closed_loop(ctx, "relay", 0.0), ctx.skip)
    ma, mb = metrics(ctx, "OnOff twin-g4-bw"), metrics(ctx, "relay")
    return Measured(safe_ratio(float(a), float(b)), {
        "predictive valve actuations": a, "relay valve actuations": b,
        "valve-mode changes predictive / relay": round(safe_ratio(float(ma["switches"]),
                                                                  float(mb["switches"])), 3),
        "window [s]": f"{ctx.skip:g} .. {ctx.duration:g}"})


def _g4_fit_with_bit(ctx: Context) -> float:
    d = record(ctx, 0.1, "onoff", seed=ctx.seed + 1, bit=1.2)
    return compare(fit_on(ctx, "twin-g4", 1.2), d["u"], d["l"], 1)


def _best_with(ampc: str) -> Any:
    return lambda ctx: _best_under_load(ctx, ampc).value


def _best_under_load(ctx: Context, ampc: str = "AMPC") -> Measured:
    a = mean_error(ctx, ampc, 3.5)
    others = {n: mean_error(ctx, n, 3.5) for n in ("PI", "MPC", "MPC-1pt twin-g2")}
    best = min(others, key=lambda k: others[k])
    return Measured(a / others[best], {"AMPC [mm]": round(a, 3),
                                       **{f"{k} [mm]": round(v, 3) for k, v in others.items()},
                                       "best other": best,
                                       "AMPC with the project's RLS (forgetting 0.98) [mm]":
                                           round(mean_error(ctx, "AMPC forgetting", 3.5), 3)})


def _alpha_fit(ctx: Context) -> Measured:
    f1 = model_one_step(ctx, 1.0)["fit"]
    f935 = model_one_step(ctx, 0.935)["fit"]
    return Measured(safe_ratio(f935, f1), {"one-step fit, alpha 1 [%]": round(f1, 2),
                                "one-step fit, alpha 0.935 [%]": round(f935, 2)})


def _frequency_over_alpha(ctx: Context, frequency: float = 0.5) -> Measured:
    e_a1, e_02, e_05 = (mean_error_of(model_plant_loop(ctx, a, f), ctx)
                        for a, f in ((1.0, 0.2), (0.935, 0.2), (0.935, frequency)))
    d_alpha, d_freq = abs(e_02 - e_a1), abs(e_05 - e_02)
    return Measured(safe_ratio(d_freq, d_alpha),
                    {"alpha 1, 0.2 Hz [mm]": round(e_a1, 3), "alpha 0.935, 0.2 Hz [mm]":
                     round(e_02, 3), f"alpha 0.935, {frequency:g} Hz [mm]": round(e_05, 3)})


#: G3 (Eq. 5.49 / 5.50): 0.1766 z / (z^2 - 1.4406 z + 0.4619), Ts 0.1 s
_G3_DEN = (1.0, -1.4406, 0.4619)
_G3_B = 0.1766
_G3_POLE = max(abs(complex(r)) for r in np.roots(_G3_DEN))
_G3_DC = _G3_B / (_G3_DEN[0] + _G3_DEN[1] + _G3_DEN[2])


def _g3_tau(ctx: Context) -> Measured:
    m = twin(ctx, "twin-g3")
    pole = float(np.max(np.abs(m.poles)))
    return Measured(time_constant(pole, 0.1),
                    {"dominant pole": round(pole, 5),
                     "theta": [round(float(t), 5) for t in m.theta],
                     "y_op [mm]": round(m.y_op, 2), "thesis pole": round(_G3_POLE, 5)})


def _g4_tau(ctx: Context) -> Measured:
    m = twin(ctx, "twin-g4")
    return Measured(time_constant(float(m.theta[0]), 0.1),
                    {"pole": round(float(m.theta[0]), 5), "b1 [mm/V]": round(float(m.theta[1]), 4),
                     "y_op [mm]": round(m.y_op, 2)})


def _onoff(name: str, key: str) -> Any:
    def measure(ctx: Context) -> Measured:
        m = metrics(ctx, name)
        return Measured(m["mean_abs_error"], {"max abs error [mm]": round(m["max_abs_error"], 3),
                                              "thesis max [mm]": T54[key][1],
                                              "Supply time [s]": round(m["supply_time"], 2),
                                              "switches": m["switches"]})
    return measure


def _onoff_ratio(metric: str) -> Any:
    def measure(ctx: Context) -> Measured:
        a, b = metrics(ctx, "OnOff twin-g4-bw"), metrics(ctx, "relay")
        return Measured(safe_ratio(float(a[metric]), float(b[metric])),
                        {f"predictive {metric}": round(float(a[metric]), 3),
                         f"relay {metric}": round(float(b[metric]), 3),
                         "window [s]": f"{ctx.skip:g} .. {ctx.duration:g}"})
    return measure


def _bw_better(ctx: Context) -> Measured:
    a, b = mean_error(ctx, "OnOff twin-g4-bw"), mean_error(ctx, "OnOff twin-g4")
    printed = mean_error(ctx, "OnOff thesis-g4")
    return Measured(safe_ratio(a, b), {"twin-g4-bw [mm]": round(a, 3), "twin-g4 [mm]": round(b, 3),
                            "printed G4 about 95 mm [mm]": round(printed, 3)})


_G4_POLE, _G4_B = 0.9276, 0.3019

register(
    __name__,
    Row("5.6.2-g3-one-step-fit", "5.6.2", "one-step-ahead fit of twin-g3", "%",
        "> 95 %", _fit("twin-g3", 1), f"twin-g3 (twin_models); {VALIDATION}", SAMPLING,
        kind="finding", claim=above(95.0, "> 95 %"), group="ident"),
    Row("5.6.5-five-step-fit", "5.6.5, Fig. 5.43",
        "five-step-ahead fit of the nominal model on the one-point experiment", "%", "< 80 %",
        _k_step_on_fig5_25,
        "the experiment 5.6.5 discusses (Figs. 5.25 and its magnified view 5.43): the one-point "
        "MPC with the printed G3 (Hp 5, Ts 0.1 s), thesis sine at 0.1 Hz, no load; the nominal "
        "model's (printed G3: the thesis cites Eq. 5.36, the nominal model's form) five-step "
        "prediction scored on that closed-loop record after the start-up (MATLAB compare); "
        "one-step and twin-g3 in detail", SAMPLING, kind="finding",
        claim=below(80.0, "< 80 %"), group="ident",
        probes=(Probe("twin-g3 on its identification PRBS record instead",
                      measure=lambda ctx: _fit("twin-g3", 5)(ctx).value),
                Probe("twin-g3 on a PI closed-loop run (thesis sine)",
                      measure=_five_step_on_sine))),
    Row("fig5.25-one-point-fails", "Figs. 5.25-5.30, 5.6.3",
        "one-point MPC (Hp 5) / five-point MPC error at Ts 0.1 s, no load", "-",
        "> 1.5: one point fails at a coarse Ts and a long horizon", _points,
        f"{label('MPC-1pt G3 Hp5')} against {label('MPC')}; {SINE}; {RUN}; 0.1 Hz in detail",
        POINTS, kind="finding", claim=above(1.5), group="mpc"),
    Row("fig5.29-multipoint-hp-insensitive", "Figs. 5.27-5.30, 5.6.5",
        "multi-point MPC error Hp 5 / Hp 4, no load", "-",
        "within x1.5: not degraded from Hp 4 to 5", _hp,
        f"{label('MPC')} against {label('MPC Hp4')}; {SINE}; {RUN}", POINTS,
        kind="finding", claim=between(1 / 1.5, 1.5, "within 0.67 .. 1.5"), group="mpc"),
    Row("5.6.5-mpc-fails-under-load", "5.6.5", "multi-point MPC error 3.5 kg / no load", "-",
        "> 1.5: 'MPC cannot work well' under load", error_ratio(("MPC", 3.5), ("MPC", 0.0)),
        f"{label('MPC')} (no-load model under load); {SINE}; {RUN}", AMPC, kind="finding",
        claim=above(1.5), group="mpc",
        probes=(Probe("7 kg instead of 3.5 kg", measure=lambda ctx: safe_ratio(
            mean_error(ctx, "MPC", 7.0), mean_error(ctx, "MPC", 0.0))),)),
    Row("5.6.5-ampc-best-under-load", "5.6.5, Figs. 5.31-5.36",
        "AMPC error / the best of PI, MPC, one-point MPC at 3.5 kg", "-",
        "< 1: AMPC compensates the load, the others do not", _best_under_load,
        f"{label('AMPC')} against {label('PI')}, {label('MPC')} and "
        f"{label('MPC-1pt twin-g2')}; sine 75 +- 25 mm, 0.2 Hz; {RUN}; the project's AMPC "
        "(forgetting RLS) in detail", AMPC, kind="finding", claim=below(1.0), group="mpc",
        probes=(Probe("the project's RLS (forgetting 0.98, gate) in the AMPC",
                      measure=_best_with("AMPC forgetting")),)),
    Row("fig5.38-ampc-0.5hz", "Figs. 5.37-5.38, 5.6.5", "AMPC error at 0.5 Hz / at 0.3 Hz, 3.5 kg",
        "-", "> 2: AMPC 'cannot control' at 0.5 Hz",
        _frequency_ratio,
        f"{label('AMPC')}; sine 75 +- 25 mm at 0.3 and 0.5 Hz, 3.5 kg; {RUN}", FREQ,
        kind="finding", claim=above(2.0), group="mpc"),
    Row("5.7-alpha-insensitive", "5.7, Figs. 5.44-5.47",
        "one-step fit of G1 on the alpha 0.935 model / on the alpha 1 model", "-",
        "within x1.5: the one-step estimation is almost the same", _alpha_fit,
        "the thesis's own models, independent of the rig: plant = printed G1 + Table 4.2 "
        "Bouc-Wen with alpha 0.935 or 1, input p = 0.09 + 0.05 sin(2 pi 0.2 t) MPa, Ts 0.1 s; "
        "one-step fit of the printed G1 (the thesis gives plots)", MODELS, kind="finding",
        claim=between(1 / 1.5, 1.5, "within 0.67 .. 1.5"), group="models"),
    Row("5.7-frequency-over-alpha", "5.7, Figs. 5.47-5.51",
        "MPC error change 0.2 -> 0.5 Hz / change alpha 1 -> 0.935", "-",
        "> 1: 'effect of reference frequency is greater than the effect of alpha'",
        _frequency_over_alpha,
        "the thesis's own models, independent of the rig: MPC (printed G1, Hp Hu 5, Q 1, R 0.1, "
        "0 .. 0.3 MPa) on the model plant printed G1 + Table 4.2 Bouc-Wen; sine 95 +- 25 mm; "
        f"{RUN}", MODELS, kind="finding", claim=above(1.0), group="models",
        probes=(Probe("0.001 Hz instead of 0.5 Hz (Fig. 5.50)",
                      measure=lambda ctx: _frequency_over_alpha(ctx, 0.001).value),)),
    Row("eq5.49-g3-time-constant", "Eq. 5.49-5.50, 5.6.2", "G3's dominant time constant "
        "-Ts / ln(pole)", "s", time_constant(_G3_POLE, 0.1), _g3_tau,
        "twin-g3 (twin_models: proportional valves, PRBS +-10 V (the valve's full range; the "
        "thesis gives no amplitude: assumption), 12 s bit (4.4.1), 40 bits, Ts 0.1 s, "
        "ARX(2,1,1) as printed, least squares on detrended data)", SAMPLING, group="ident"),
    Row("eq5.49-g3-dc-gain", "Eq. 5.49-5.50", "G3's DC gain", "mm/V", _G3_DC,
        lambda ctx: float(twin(ctx, "twin-g3").dc_gain), "twin-g3 as eq5.49-g3-time-constant",
        SAMPLING, group="ident"),
    Row("eq5.55-g4-time-constant", "Eq. 5.55", "G4's time constant -Ts / ln(pole)", "s",
        time_constant(_G4_POLE, 0.1), _g4_tau, "twin-g4 (twin_models: On/Off valves, PRBS "
        "+-10 V = Supply / Discharge, 12 s bit, 40 bits, Ts 0.1 s, ARX(1,1,1) detrended)",
        ONOFF, group="ident"),
    Row("eq5.55-g4-dc-gain", "Eq. 5.55", "G4's DC gain", "mm/V", _G4_B / (1.0 - _G4_POLE),
        lambda ctx: float(twin(ctx, "twin-g4").dc_gain), "twin-g4 as eq5.55-g4-time-constant",
        ONOFF, group="ident",
        probes=(Probe("PRBS bit 1.2 s instead of 12 s", measure=lambda ctx: float(
            fit_on(ctx, "twin-g4", 1.2).dc_gain)),)),
    Row("fig5.53-g4-fit", "Fig. 5.53, 5.8.1", "one-step-ahead fit of twin-g4", "%", "> 99 %",
        _fit("twin-g4", 1), f"twin-g4; {VALIDATION} (On/Off valves)", ONOFF, kind="finding",
        claim=above(99.0, "> 99 %"), group="ident",
        probes=(Probe("PRBS bit 1.2 s instead of 12 s", measure=_g4_fit_with_bit),)),
    Row("table5.4-relay", "Table 5.4, 5.8.3", "relay On/Off mean abs error", "mm",
        T54["relay"][0], _onoff("relay", "relay"),
        f"{label('relay')} (the thesis gives no thresholds: assumption); On/Off valves; "
        f"{SINE} (Table 5.4 states no reference: assumption); {RUN}", ONOFF, group="onoff"),
    Row("table5.4-pred", "Table 5.4, 5.8.2", "predictive On/Off mean abs error", "mm",
        T54["pred"][0], _onoff("OnOff twin-g4-bw", "pred"),
        f"{label('OnOff twin-g4-bw')} (the thesis's 'proposed ctrl.' used the Bouc-Wen model, "
        f"Eq. 5.58); {SINE}; {RUN}", ONOFF, group="onoff"),
    Row("table5.4-on-time", "Table 5.4, 5.8.3", "predictive / relay Supply ('On') time", "-",
        T54["pred"][2] / T54["relay"][2], _onoff_ratio("supply_time"),
        "table5.4-pred's and table5.4-relay's runs; Supply time in the metrics window; the "
        "thesis's run length is not stated, so the ratio is compared (absolute seconds in "
        "detail)", ONOFF, claim=below(1.0), group="onoff"),
    Row("table5.4-improvement", "Table 5.4, 5.8.3", "predictive / relay mean abs error", "-",
        T54["pred"][0] / T54["relay"][0], _onoff_ratio("mean_abs_error"),
        "table5.4-pred / table5.4-relay", ONOFF, claim=below(1.0), group="onoff"),
    Row("5.8.3-fewer-switches", "5.8.3", "predictive / relay valve actuations", "-",
        "< 1: undesirable switching is reduced", _fewer_switches,
        "table5.4-pred's and table5.4-relay's runs; switching read as the valves' actuations "
        "(each opening or closing of PV1 or PV2 in the metrics window: 5.8.3 speaks of the "
        "'input signal for the valve' turned On and Off; Supply -> Discharge moves both valves, "
        "Supply -> Keep one); the valve-mode changes in detail",
        ONOFF, kind="finding", claim=below(1.0), group="onoff",
        probes=(Probe("relay thresholds -/+ 1 mm instead of 2 mm", measure=lambda ctx: safe_ratio(
            float(metrics(ctx, "OnOff twin-g4-bw")["switches"]),
            float(metrics(ctx, "relay 1 mm")["switches"]))),)),
    Row("5.8.3-bw-model-better", "5.8.3, Fig. 5.57",
        "predictive On/Off error with twin-g4-bw / with twin-g4", "-",
        "< 1: the Bouc-Wen hybrid improves the prediction", _bw_better,
        f"{label('OnOff twin-g4-bw')} against {label('OnOff twin-g4')}; {SINE}; {RUN}; the "
        "printed G4 in detail", ONOFF, kind="finding", claim=below(1.0), group="onoff"),
)

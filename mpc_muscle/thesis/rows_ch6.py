"""Scorecard rows of chapter 6: displacement from flowmeters, sensorless control.

The thesis's method II (6.3) had ONE inlet flowmeter (FD-M10AY, 0.5 s response, Table 6.1),
no outlet meter and no lag compensation, so it observes only the contraction and its estimate
lags the displacement by the meter's response: :func:`single_meter_method_ii`. The project's
compensated pair (two FD-M10AY, the lag inverted, :mod:`~mpc_muscle.estimation.net_volume`) is
shown beside it in the rows' details. Modified method II (6.4) uses the two pulse meters of
Fig. 6.12 and the polynomial of Eq. 6.5, calibrated on the twin as the thesis fitted Eq. 6.6.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controllers import PI
from ..estimation import (
    FlowDisplacementEstimator,
    ModifiedFlowEstimator,
    NetVolume,
    estimate_series,
)
from ..references import Sine
from ..sim import simulate
from .card import Measured, Probe, Row, below, between, safe_ratio
from .context import Context
from .protocols import DELAY, SINE_6_4_3, closed_loop, scaled, single_meter_method_ii
from .registry import register

Array = NDArray[np.float64]

__all__ = ["loop_gap"]

EST = "studies/estimation.py"
SENSORLESS = "studies/sensorless_sine_tracking.py"
PRESSURE = "studies/pressure_estimation_load.py"
#: the integral interval of Figs. 6.6-6.8 [s]
INTERVAL = 2.5
PULSE = (1.12, 2.78)  # FM1 (Table 6.3), FM2 (assumed) [mL/pulse]
CAL_SEED = 7          # the calibration run's noise seed (another run than the scored one)
CAL_TIME = 20.0       # [s]
#: Fig. 6.10's reference: a sine the rig reaches with and without load [mm]
SINE_75 = Sine(75.0, 25.0, 0.2)


def _readings(run: Any) -> list[Any]:
    """Return the readings a run kept (``keep=True``)."""
    if run.measurements is None:
        raise RuntimeError("the run kept no readings (closed_loop(..., keep=True))")
    return list(run.measurements)


def _signal(run: Any, name: str) -> Array:
    """Return a recorded signal of a run (``pressure``, ``estimate``) as an array."""
    x = getattr(run, name)
    if x is None:
        raise RuntimeError(f"the run recorded no {name}")
    return np.asarray(x, dtype=float)


def _step(ctx: Context, load: float) -> dict[str, Any]:
    """10 V step from rest with the FD-M10AY pair, Ts 0.01 s: readings and true l."""
    def run() -> dict[str, Any]:
        rig = ctx.rig(load_kg=load, Ts=0.01, flowmeters="fd-m10ay")
        ms = [rig.reset()]
        true = [rig.state.displacement]
        for _ in range(round(INTERVAL / 0.01)):
            ms.append(rig.step(10.0))
            true.append(rig.state.displacement)
        return {"m": ms, "l": np.array(true), "t": np.arange(len(ms)) * 0.01}
    return ctx.memo(("method-II-step", float(load)), run)


def _method_ii(load: float) -> Any:
    def measure(ctx: Context) -> Measured:
        d = _step(ctx, load)
        l, t = d["l"], d["t"]
        l0 = float(d["m"][0].displacement)
        est = estimate_series(single_meter_method_ii(l0), d["m"])
        k = round(DELAY / 0.01)
        delayed = np.concatenate([np.full(k, l[0]), l[:-k]])
        span = float(l[-1] - l[0])
        pair = FlowDisplacementEstimator(meter="lag", tau=DELAY, use_outlet=True, l_init=l0)
        e_pair = estimate_series(pair, d["m"])
        return Measured(safe_ratio(float(np.sqrt(np.mean((est - delayed) ** 2))), span),
                        {"contraction in 0 .. 2.5 s [mm]": round(span, 2),
                         "RMS vs undelayed / contraction": round(safe_ratio(
                             float(np.sqrt(np.mean((est - l) ** 2))), span), 4),
                         "compensated pair, RMS vs undelayed / contraction": round(safe_ratio(
                             float(np.sqrt(np.mean((e_pair - l) ** 2))), span), 4),
                         "time [s]": round(float(t[-1]), 2)})
    return measure


def _sensorless_constant(ctx: Context, pair: bool = False) -> Measured:
    def run() -> Any:
        rig = ctx.rig(Ts=0.01, flowmeters="fd-m10ay")
        l0 = float(rig.reset().displacement)
        est = (FlowDisplacementEstimator(meter="lag", tau=DELAY, l_init=l0) if pair else
               single_meter_method_ii(l0))
        return simulate(rig, PI(0.65, 12.12, Ts=0.01, u_min=0.0), 100.0, 20.0, seed=ctx.seed,
                        estimator=est)
    r = ctx.memo(("fig6.11", pair), run)
    last = r.t >= r.t[-1] - 1.0
    true, est = float(np.mean(r.true[last])), float(np.mean(_signal(r, "estimate")[last]))
    return Measured(safe_ratio(true, est), {"true [mm]": round(true, 2),
                                            "estimate [mm]": round(est, 2),
                                            "reference [mm]": 100.0})


def _step_pressure(ctx: Context, load: float) -> tuple[Array, Array]:
    """Measured pressure [MPa] and true displacement [mm] of the method II step at ``load``."""
    d = _step(ctx, load)
    return np.array([m.pressure for m in d["m"]]), d["l"]


def _pressure_same(ctx: Context) -> Measured:
    p0, l0 = _step_pressure(ctx, 0.0)
    p1, l1 = _step_pressure(ctx, 3.5)
    dp = float(np.mean(np.abs(p1 - p0)))
    return Measured(safe_ratio(dp, float(np.mean(p0))),
                    {"mean pressure 0 kg [MPa]": round(float(np.mean(p0)), 4),
                     "mean pressure 3.5 kg [MPa]": round(float(np.mean(p1)), 4),
                     "mean |displacement difference| [mm]":
                         round(float(np.mean(np.abs(l1 - l0))), 2),
                     "closed loop on one sine, |dp| / p": round(_pressure_closed_loop(ctx), 4)})


def _pressure_closed_loop(ctx: Context) -> float:
    """Return mean |p(3.5 kg) - p(0 kg)| / mean p(0 kg) when the PI makes both follow one sine."""
    a = closed_loop(ctx, "PI", 0.0, reference=SINE_75)
    b = closed_loop(ctx, "PI", 3.5, reference=SINE_75)
    sel = a.t >= ctx.skip
    pa, pb = _signal(a, "pressure")[sel], _signal(b, "pressure")[sel]
    return safe_ratio(float(np.mean(np.abs(pb - pa))), float(np.mean(pa)))


def loop_gap(x: Array, l: Array, v: Array, bins: int = 10) -> float:
    """Largest |ascending - descending| mean ``l`` [mm] in one of ``bins`` bins of ``x``.

    ``v`` is the velocity (its sign says the branch); the bins span the 10-90 % range of ``x``.
    """
    lo, hi = np.percentile(x, [10.0, 90.0])
    edges = np.linspace(lo, hi, bins + 1)
    idx = np.digitize(x, edges) - 1
    gap = 0.0
    for i in range(bins):
        up = (idx == i) & (v > 0)
        down = (idx == i) & (v < 0)
        if up.any() and down.any():
            gap = max(gap, abs(float(np.mean(l[down]) - np.mean(l[up]))))
    return gap


def _single_valued(ctx: Context) -> Measured:
    r = closed_loop(ctx, "PI", 0.0, reference=SINE_6_4_3, keep=True)
    sel = r.t >= ctx.skip
    nv = NetVolume("pulse", pulse_ml=PULSE)
    vol = np.array([nv.update(m) for m in _readings(r)])
    v = np.gradient(r.true, r.t)
    g_v = loop_gap(vol[sel], r.measured[sel], v[sel])
    g_p = loop_gap(_signal(r, "pressure")[sel], r.measured[sel], v[sel])
    return Measured(safe_ratio(g_v, g_p), {"gap vs volume [mm]": round(g_v, 3),
                                "gap vs pressure [mm]": round(g_p, 3)})


def _calibrated(ctx: Context, load: float) -> ModifiedFlowEstimator:
    def make() -> ModifiedFlowEstimator:
        cal = closed_loop(ctx, "PI", load, reference=SINE_6_4_3, duration=CAL_TIME, keep=True,
                          seed=CAL_SEED)
        return ModifiedFlowEstimator.calibrate(_readings(cal), cal.measured, pulse_ml=PULSE)
    return ctx.memo(("modified-II", float(load)), make)


def _modified_error(ctx: Context) -> Measured:
    est = _calibrated(ctx, 3.5)
    r = closed_loop(ctx, "PI", 3.5, reference=SINE_6_4_3, keep=True)
    sel = r.t >= ctx.skip
    e = estimate_series(est, _readings(r)) - r.true
    span = float(np.ptp(r.true[sel]))
    return Measured(safe_ratio(float(np.mean(np.abs(e[sel]))), span),
                    {"mean abs estimate error [mm]": round(float(np.mean(np.abs(e[sel]))), 3),
                     "displacement range [mm]": round(span, 2),
                     "coefficients (d1, d2, d3)": [round(c, 5) for c in est.coefficients]})


#: "as with the sensor": the sensorless PI's error at most this multiple of the same PI's on the
#: potentiometer (assumption: the thesis shows plots and says the results "seem to be same")
TRACKS = 1.5


#: "follows": the potentiometer PI's mean abs error below this share of the 6.4.3 amplitude
FOLLOWS = 0.2


def _follows(load: float, frequency: float = SINE_6_4_3.frequency) -> Any:
    """Return the measurement: the potentiometer PI's error / the 6.4.3 sine's amplitude."""
    ref = Sine(SINE_6_4_3.offset, SINE_6_4_3.amplitude, frequency, SINE_6_4_3.phase)

    def measure(ctx: Context) -> Measured:
        run = closed_loop(ctx, "PI", load, reference=ref)
        m = run.metrics(ctx.skip)
        sel = run.t >= ctx.skip
        gain = _g3_gain_at(frequency)
        need = ref.amplitude / gain
        return Measured(m["mean_abs_error"] / ref.amplitude, {
            "mean abs error [mm]": round(m["mean_abs_error"], 3),
            "lowest displacement reached [mm]": round(float(np.min(run.true[sel])), 2),
            "reference range [mm]": f"{ref.offset - ref.amplitude:g} .. "
                                    f"{ref.offset + ref.amplitude:g}",
            "Eq. 5.49's |G3| at the sine's frequency [mm/V]": round(gain, 3)},
            cause=(f"the thesis's own G3 (Eq. 5.49, identified on this muscle with the "
                   f"proportional valves) needs an input amplitude of {need:.3g} V to move "
                   f"{ref.amplitude:g} mm at {frequency:g} Hz (|G3| = {gain:.3g} mm/V there), "
                   f"and the valves give +-10 V: a muscle with the thesis's identified dynamics, "
                   f"as the twin is calibrated to (eq5.49 rows), cannot follow this sine"
                   if need > 10.0 else ""))
    return measure


def _g3_gain_at(frequency: float) -> float:
    """|G3(e^{j w Ts})| of the printed Eq. 5.49 at ``frequency`` [Hz] [mm/V]."""
    from ..configs import nominal

    g3 = nominal("thesis-g3")
    z = np.exp(2j * np.pi * frequency * g3.Ts)
    d = g3.to_dlti()
    return float(abs(np.polyval(d.num, z) / np.polyval(d.den, z)))


def _sensorless(load: float, frequency: float = SINE_6_4_3.frequency) -> Any:
    """Return the measurement: sensorless PI error / amplitude (the potentiometer PI beside)."""
    ref = Sine(SINE_6_4_3.offset, SINE_6_4_3.amplitude, frequency, SINE_6_4_3.phase)

    def measure(ctx: Context) -> Measured:
        est = _calibrated(ctx, load)
        on_est = closed_loop(ctx, "PI", load, reference=ref,
                             estimator=(f"modified-II {load:g}", lambda: est))
        on_pot = closed_loop(ctx, "PI", load, reference=ref)
        a = on_est.metrics(ctx.skip)["mean_abs_error"]
        b = on_pot.metrics(ctx.skip)["mean_abs_error"]
        sel = on_est.t >= ctx.skip
        return Measured(safe_ratio(a, b), {
            "on the estimate [mm]": round(a, 3), "on the potentiometer [mm]": round(b, 3),
            "error on the estimate / amplitude": round(a / ref.amplitude, 3),
            "estimate error [mm]": round(float(np.mean(np.abs(
                _signal(on_est, "estimate")[sel] - on_est.true[sel]))), 3)})
    return measure


register(
    __name__,
    Row("fig6.8-method-II", "Figs. 6.5-6.8, 6.3.1",
        "method II, one inlet meter, 3.5 kg: RMS error vs the displacement delayed 0.5 s / "
        "contraction", "-", "< 0.1: good agreement with the delayed displacement",
        _method_ii(3.5),
        "the thesis's method II: one FD-M10AY (0.5 s response, 0.5 L/min minimum) on the "
        "inlet, no outlet meter, no lag compensation, Eq. 6.1-6.3 with Table 6.2's muscle, "
        "from the rest displacement; 10 V valve step from rest, 3.5 kg, Ts 0.01 s, integral "
        "interval 0 .. 2.5 s (Figs. 6.6-6.7); the compensated pair in detail", EST,
        kind="finding", claim=below(0.1), group="method-II"),
    Row("fig6.9-method-II-no-load", "Fig. 6.9, 6.3.2",
        "method II, one inlet meter, no load: RMS error vs the delayed displacement / "
        "contraction", "-", "< 0.1: good agreement, with or without a load", _method_ii(0.0),
        "as fig6.8-method-II without load", EST, kind="finding", claim=below(0.1),
        group="method-II"),
    Row("fig6.10-pressure-same-under-load", "Fig. 6.10, 6.3.2",
        "mean |pressure at 3.5 kg - at 0 kg| / mean pressure, same valve step", "-",
        "< 0.1: the pressure is 'almost same' with and without load (so it cannot tell the "
        "displacement under load)", _pressure_same,
        "the method II experiments (Figs. 6.6-6.7, which Fig. 6.10 compares: assumption): 10 V "
        "valve step from rest, Ts 0.01 s, 0 .. 2.5 s, at 0 and 3.5 kg; measured muscle "
        "pressure; the displacement difference, and the pressure difference when a PI makes "
        "both loads follow one sine (75 +- 25 mm, 0.2 Hz), in detail", PRESSURE,
        kind="finding", claim=below(0.1), group="method-II",
        probes=(Probe("supply orifice / 2", rig=scaled(supply_area=0.5)),
                Probe("circuit compliance x4", rig=scaled(compliance=4.0)),
                Probe("rubber stiffness x3", rig=scaled(k_contract=3.0)))),
    Row("fig6.11-method-II-control", "Fig. 6.11, 6.3.3",
        "sensorless PI at 100 mm: true / estimated steady displacement", "-",
        "a little below 1: the true displacement is 'little bit smaller' than the estimate",
        _sensorless_constant,
        "thesis PI (0.65, 12.12, Ts 0.01 s), supply only (u >= 0: one-direction meter), fed "
        "back the single-meter method II estimate (fig6.8-method-II's estimator), constant "
        "100 mm, no load, 20 s; last 1 s; claim 0.9 .. 1 (assumption for 'little bit')", EST,
        kind="finding", claim=between(0.9, 1.0, "0.9 .. 1"), group="method-II",
        probes=(Probe("the compensated pair (two FD-M10AY, lag inverted) fed back",
                      measure=lambda ctx: _sensorless_constant(ctx, pair=True).value),)),
    Row("fig6.14-volume-single-valued", "Fig. 6.14, 6.4",
        "displacement-volume loop gap / displacement-pressure loop gap", "-",
        "< 0.2: no hysteresis in displacement - volume", _single_valued,
        "thesis PI on the potentiometer, sine 50 + 50 sin(2 pi 0.25 t + 3/4 pi) mm (6.4.3), no "
        "load, after 5 s; volume = net volume of the pulse meters FM1 / FM2 (Fig. 6.12), "
        "pressure measured; gap = largest |ascending - descending| mean displacement over 10 "
        "bins of the 10-90 % range (branches by the sign of the velocity)", EST,
        kind="finding", claim=below(0.2), group="modified-II"),
    Row("fig6.16-modified-II-load", "Figs. 6.15-6.16, 6.4.1",
        "modified method II at 3.5 kg: mean abs estimate error / displacement range", "-",
        "< 0.05: good agreement under load", _modified_error,
        "thesis PI on the potentiometer, the 6.4.3 sine (0.25 Hz as Fig. 6.16), 3.5 kg; Eq. "
        "6.5 fitted on a 20 s calibration run (noise seed 7) with FM1 / FM2 pulse meters, "
        "scored on the context's run after 5 s", EST, kind="finding", claim=below(0.05),
        group="modified-II"),
    Row("fig6.17-sensorless", "Fig. 6.17, 6.4.3",
        "sensorless PI error / the same PI's on the potentiometer, no load", "-",
        f"< {TRACKS:g}: controlled without a displacement sensor as with it", _sensorless(0.0),
        "thesis PI (0.65, 12.12, Ts 0.01 s) fed back the modified method II estimate "
        "(calibrated as fig6.16 at this load) against the same PI on the potentiometer; sine "
        "50 + 50 sin(2 pi 0.25 t + 3/4 pi) mm, no load; mean abs error of the true "
        "displacement after 5 s. 6.4.3: the results 'seem to be same as the previous "
        "experiment' (the sensor-based Fig. 6.16, whose error to the reference 'is not caused "
        f"by the estimation'): read as a ratio below {TRACKS:g} (assumption); the error over "
        "the 50 mm amplitude in detail (neither loop follows this fast sine closely on the "
        "rig)", SENSORLESS, kind="finding", claim=below(TRACKS),
        group="modified-II",
        probes=(Probe("sine at 0.1 Hz instead of 0.25 Hz",
                      measure=lambda ctx: _sensorless(0.0, 0.1)(ctx).value),)),
    Row("fig6.18-sensorless-load", "Fig. 6.18, 6.4.3",
        "sensorless PI error / the same PI's on the potentiometer, 3.5 kg", "-",
        f"< {TRACKS:g}: controlled without a displacement sensor, also under load",
        _sensorless(3.5), "as fig6.17-sensorless at 3.5 kg", SENSORLESS, kind="finding",
        claim=below(TRACKS), group="modified-II",
        probes=(Probe("sine at 0.1 Hz instead of 0.25 Hz",
                      measure=lambda ctx: _sensorless(3.5, 0.1)(ctx).value),)),
    Row("6.4.3-pi-follows-the-sine", "Figs. 6.16-6.18, 6.4.3",
        "the thesis PI on the potentiometer: mean abs error / the 6.4.3 sine's amplitude, no "
        "load", "-", f"< {FOLLOWS:g}: the loop follows the sine the chapter 6 experiments run",
        _follows(0.0),
        "thesis PI (0.65, 12.12, Ts 0.01 s) on the potentiometer; sine 50 + 50 sin(2 pi 0.25 t "
        "+ 3/4 pi) mm, no load; mean abs error of the true displacement after 5 s over the 50 "
        f"mm amplitude; 'follows' read as below {FOLLOWS:g} (assumption: Figs. 6.16-6.18 show "
        "the displacement near the reference, with 'some error' in Fig. 6.16)", SENSORLESS,
        kind="finding", claim=below(FOLLOWS), group="modified-II",
        probes=(Probe("sine at 0.1 Hz instead of 0.25 Hz",
                      measure=lambda ctx: _follows(0.0, 0.1)(ctx).value),
                Probe("muscle damping / 2 (faster extension)", rig=scaled(damping=0.5)))),
)

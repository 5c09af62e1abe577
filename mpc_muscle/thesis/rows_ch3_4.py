"""Scorecard rows of chapters 3 and 4: statics, isometric force, the step test, G1, hysteresis."""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .card import Claim, Measured, Probe, Row, above, below, safe_ratio, time_constant
from .context import Context
from .protocols import (
    LEVELS,
    STAIR_HOLD,
    hysteresis_fit,
    level_ends,
    loop_area,
    loop_width,
    scaled,
    staircase,
    staircase_input,
    valve_step,
)
from .registry import register
from .twin_models import g1

Array = NDArray[np.float64]

__all__: list[str] = []

STATIC = "studies/static_model_vs_load.py"
IDENT = "studies/identification_workflow.py"
LOOPS = "studies/hysteresis_loops.py"
#: isometric lengths of Figs. 3.4-3.9 [mm]: 540 mm and 5 % steps of contraction
ISOMETRIC = (540.0, 513.0, 486.0, 459.0, 432.0, 405.0)
#: static levels of Figs. 4.2 / 4.3 the tap reaches [MPa] (the thesis went to 0.3 MPa)
STATIC_LEVELS = (0.05, 0.10, 0.15, 0.20, 0.25)
STATIC_LOADS = (3.5, 5.0, 10.0)
STAIR_TEXT = ("pressure staircase 0 .. 0.25 .. 0.05 MPa in 0.05 MPa steps, 5 s per level "
              "(section 4.6.1), pressure mode (the rig's regulator holds the commanded "
              "pressure; the thesis set it with the valves), Ts 0.1 s, from rest")


def _held(ctx: Context, load: float, levels: tuple[float, ...], hold: float) -> list[float]:
    """Contraction rate (l / L0) at the end of each held pressure, rising, from rest."""
    def run() -> list[float]:
        rig = ctx.rig(load_kg=load, Ts=0.1, mode="pressure")
        out = []
        for p in levels:
            for _ in range(round(hold / 0.1)):
                rig.step(float(p))
            out.append(rig.state.displacement / rig.geometry.L0)
        return out
    return ctx.memo(("held", float(load), levels, hold), run)


def _contraction(ctx: Context) -> Measured:
    eta = _held(ctx, 0.0, (0.26,), 10.0)[0]
    return Measured(eta, {"displacement [mm]": eta * 540.0})


def _load_ratio(ctx: Context) -> Measured:
    base = _held(ctx, 0.0, STATIC_LEVELS, 5.0)
    detail: dict[str, Any] = {"contraction 0 kg": [round(v, 4) for v in base]}
    worst = -math.inf
    for load in STATIC_LOADS:
        eta = _held(ctx, load, STATIC_LEVELS, 5.0)
        detail[f"contraction {load:g} kg"] = [round(v, 4) for v in eta]
        for e0, e in zip(base, eta, strict=True):
            if e0 > 0.01:  # a level the unloaded muscle visibly contracts at
                worst = max(worst, e / e0)
    return Measured(worst, detail)


def _isometric(ctx: Context, length: float) -> dict[str, Any]:
    def run() -> dict[str, Any]:
        rig = ctx.rig(Ts=0.01, isometric_length=length)
        f = np.empty(1000)
        for k in range(f.size):
            rig.step(10.0)
            f[k] = rig.state.force
        return {"force": f, "pressure": rig.state.pressure}
    return ctx.memo(("isometric", length), run)


def _force_ratio(ctx: Context) -> Measured:
    forces = [float(np.mean(_isometric(ctx, L)["force"][-100:])) for L in ISOMETRIC]
    decreasing = all(b < a for a, b in pairwise(forces))
    return Measured(safe_ratio(forces[-1], forces[0]), {"lengths [mm]": list(ISOMETRIC),
                                             "force [N]": [round(v, 2) for v in forces],
                                             "decreasing": decreasing})


def _force_delay(ctx: Context) -> Measured:
    f = _isometric(ctx, 540.0)["force"]
    f0 = float(f[0])
    rise = float(np.mean(f[-100:])) - f0
    k = int(np.argmax(f - f0 >= 0.1 * rise))
    return Measured(0.01 * (k + 1), {"final force [N]": round(f0 + rise, 2)})


def _settling(ctx: Context) -> Measured:
    d = valve_step(ctx, 10.0, Ts=0.01, duration=15.0)
    t, y = d["t"], d["l"]
    y0, yf = float(y[0]), float(y[-1])
    dy = yf - y0
    outside = np.nonzero(np.abs(y - yf) > 0.05 * abs(dy))[0]
    t95 = float(t[outside[-1] + 1]) if outside.size else 0.0

    def first(frac: float) -> float:
        return float(t[int(np.argmax((y - y0) >= frac * dy))])
    return Measured(first(0.632), {"95 % settling [s]": round(t95, 3),
                                   "10-90 % rise [s]": round(first(0.9) - first(0.1), 3),
                                   "final displacement [mm]": round(yf, 2)})


def _g1_tau(ctx: Context) -> Measured:
    m = g1(ctx)
    return Measured(time_constant(float(m.theta[0]), 0.1),
                    {"pole": round(float(m.theta[0]), 5),
                     "b1 [mm/MPa]": round(float(m.theta[1]), 3),
                     "y_op [mm]": round(m.y_op, 2), "u_op [MPa]": round(m.u_op, 4)})


def _g1_dc(ctx: Context) -> Measured:
    m = g1(ctx)
    return Measured(float(m.dc_gain), {"at 0.26 MPa from rest [mm]": round(0.26 * m.dc_gain, 1)})


def _stair(ctx: Context, load: float) -> dict[str, Array]:
    return staircase(ctx, load, 1)


def _rms(a: Array, b: Array) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _bw_error(ctx: Context, fit_load: float, on_load: float) -> float:
    d = _stair(ctx, on_load)
    y = hysteresis_fit(ctx, fit_load).model.simulate(d["p"], y0=float(d["l"][0]))
    return _rms(y, d["l"])


def _loop_width(ctx: Context) -> Measured:
    d = _stair(ctx, 0.0)
    width = loop_width(level_ends(d["l"], 1)[0])
    span = float(np.ptp(d["l"]))
    return Measured(safe_ratio(width, span), {"width [mm]": round(width, 2),
                                              "range [mm]": round(span, 2),
                                   "Table 4.2 model's width [mm]":
                                       round(_thesis_loop_width(), 2)})


def _thesis_loop_width() -> float:
    """Loop width of the Table 4.2 model (thesis-g1-bw) on the same staircase [mm]."""
    from ..configs import nominal

    m = nominal("thesis-g1-bw")
    return loop_width(level_ends(m.simulate(staircase_input(1), y0=0.0), 1)[0])


def _thesis_loop(name: str, cycles: int) -> dict[str, float]:
    """Return a thesis model's last-cycle loop area [MPa mm] and width [mm] on the staircase."""
    from ..configs import nominal

    m = nominal(name)
    ends = level_ends(m.simulate(staircase_input(cycles), y0=0.0), cycles)[-1]
    return {"area": loop_area(ends), "width": loop_width(ends)}


#: the staircase cycles the loop-area row reads its last cycle from (quick: 3)
_AREA_CYCLES = 5
#: the Table 4.2 model's loop area on the staircase [MPa mm]: computed from the catalogue's
#: thesis-g1-bw (printed G1 + Table 4.2), not typed
_TABLE_4_2_AREA = _thesis_loop("thesis-g1-bw", _AREA_CYCLES)["area"]


def _loop_area(ctx: Context) -> Measured:
    cycles = 3 if ctx.quick else _AREA_CYCLES
    ends = level_ends(staircase(ctx, 0.0, cycles)["l"], cycles)[-1]
    t43 = _thesis_loop("thesis-g1-bw-load", cycles)
    return Measured(loop_area(ends), {"rig's loop width [mm]": round(loop_width(ends), 2),
                                      "Table 4.2 model's loop width [mm]": round(
                                          _thesis_loop("thesis-g1-bw", cycles)["width"], 2),
                                      "Table 4.3 model's loop area [MPa mm]": round(
                                          t43["area"], 3)})


def _repeat(ctx: Context) -> Measured:
    cycles = 3 if ctx.quick else 5
    d = staircase(ctx, 0.0, cycles)
    ends = level_ends(d["l"], cycles)
    diff = float(np.max(np.abs(np.diff(ends[1:], axis=0))))
    span = float(np.ptp(d["l"]))
    return Measured(safe_ratio(diff, span), {"cycles": cycles,
                                             "largest difference [mm]": round(diff, 3),
                                  "range [mm]": round(span, 2),
                                  "loop width per cycle [mm]":
                                      [round(loop_width(e), 2) for e in ends]})


def _overshoot(ctx: Context) -> Measured:
    d = _stair(ctx, 0.0)
    y_lin = g1(ctx).simulate(d["p"], y0=float(d["l"][0]), u0=float(d["p"][0]))
    y_bw = hysteresis_fit(ctx, 0.0).model.simulate(d["p"], y0=float(d["l"][0]))
    top = float(d["l"].max())
    return Measured(safe_ratio(float(np.max(y_lin)), top),
                    {"G1 max [mm]": round(float(np.max(y_lin)), 1), "rig max [mm]": round(top, 1),
                     "G1 + BW fit max / rig max": round(float(np.max(y_bw)) / top, 3)})


def _weight(ctx: Context, load: float) -> Measured:
    f = hysteresis_fit(ctx, load)
    if not f.success:
        # where an unconverged fit stops is not a measurement: its digits depend on the machine
        return Measured(math.nan, {"IPOPT": f.status, "iterations": f.iterations},
                        cause=f"the Bouc-Wen fit did not converge (IPOPT: {f.status} after "
                              f"{f.iterations} iterations), so it gives no hysteretic weight")
    flat = abs(f.params["beta"]) + abs(f.params["gamma"]) < 1e-6
    none = ("the fit ended with beta = gamma = 0: a Bouc-Wen without hysteresis (w just "
            "follows l), so its 'hysteretic weight' only rescales G1's pole; " if flat else "")
    return Measured(1.0 - f.params["alpha"],
                    {**{k: round(v, 5) for k, v in f.params.items()},
                     "fit [%]": round(f.fit_percent, 2), "class": f.bibo_class},
                    cause=none + _WEIGHT_CAUSE)


#: why a fitted hysteretic weight cannot describe the rig's loop (row eq4.26-loop-orientation)
_WEIGHT_CAUSE = ("with 0 <= alpha < 1, a1 > 0, b > 0 and a class I Bouc-Wen the hybrid's "
                 "quasi-static loop area is -a1 (1 - alpha) / b times the Bouc-Wen loop's "
                 "(which class I makes positive): its loop runs ascending above descending, "
                 "the opposite way round to the rig's passive friction loop "
                 "(eq4.26-loop-orientation), so the fit can lower alpha only for what is not "
                 "the loop (the chord of G1 and its offset), never for the loop itself")


def _degrades(ctx: Context) -> Measured:
    e0, e35 = _bw_error(ctx, 0.0, 0.0), _bw_error(ctx, 0.0, 3.5)
    return Measured(safe_ratio(e35, e0), {"RMS 0 kg [mm]": round(e0, 2),
                                          "RMS 3.5 kg [mm]": round(e35, 2)})


def _refit(ctx: Context, on_load: float) -> Measured:
    e_re, e_nl = _bw_error(ctx, 3.5, on_load), _bw_error(ctx, 0.0, on_load)
    return Measured(safe_ratio(e_re, e_nl), {"RMS 3.5 kg refit [mm]": round(e_re, 2),
                                  "RMS no-load model [mm]": round(e_nl, 2)})


def _g1_tau_with(bit: float = 12.0, amplitude: float = 10.0) -> Any:
    """Return a protocol probe: G1's time constant [s] with another PRBS bit / amplitude."""
    return lambda ctx: time_constant(float(g1(ctx, bit, amplitude).theta[0]), 0.1)


def _overshoot_with(bit: float) -> Any:
    def measure(ctx: Context) -> float:
        d = _stair(ctx, 0.0)
        y = g1(ctx, bit).simulate(d["p"], y0=float(d["l"][0]), u0=float(d["p"][0]))
        return safe_ratio(float(np.max(y)), float(d["l"].max()))
    return measure


def _weight_holding(name: str, load: float) -> Any:
    """Return a protocol probe: the hysteretic weight with the catalogue model ``name`` held."""
    def measure(ctx: Context) -> Measured:
        f = hysteresis_fit(ctx, load, name)
        if not f.success:
            return Measured(math.nan, cause=f"the Bouc-Wen fit did not converge (IPOPT: "
                                            f"{f.status})")
        return Measured(1.0 - f.params["alpha"], {"fit [%]": round(f.fit_percent, 2)})
    return measure


def _weight_probes(load: float) -> tuple[Probe, ...]:
    return (Probe("rig friction (Bouc-Wen f0, f1) x2", rig=scaled(friction_f0=2.0,
                                                                 friction_f1=2.0)),
            Probe("rig friction / 2", rig=scaled(friction_f0=0.5, friction_f1=0.5)),
            Probe("the printed G1 (Eq. 4.17, DC gain 1044 mm/MPa) held instead of the twin's",
                  measure=_weight_holding("thesis-g1", load)))


def _overshoot_printed(ctx: Context) -> float:
    d = _stair(ctx, 0.0)
    from ..configs import nominal

    y = nominal("thesis-g1").simulate(d["p"], y0=float(d["l"][0]), u0=float(d["p"][0]))
    return safe_ratio(float(np.max(y)), float(d["l"].max()))


_TABLE_4_2_ALPHA = 0.9350
_TABLE_4_3_ALPHA = 0.980
_G1_POLE, _G1_B = 0.9356, 67.22

register(
    __name__,
    Row("eq3.3-contraction", "Eq. 3.3, 3.3.5", "contraction rate at 0.26 MPa held, no load",
        "-", 0.25, _contraction,
        "pressure mode (regulator), 0.26 MPa held 10 s from rest, no load, Ts 0.1 s; "
        "contraction rate (L0 - L) / L0 of the true length (Eq. 3.2)", STATIC,
        group="statics"),
    Row("fig4.2-load-less-contraction", "Figs. 1.3, 4.2, 4.3; 4.6.2",
        "largest contraction under load / without, over the held levels", "-",
        "< 1: a load makes the contraction rate smaller", _load_ratio,
        "pressure mode, rising levels 0.05 .. 0.25 MPa (the tap's 0.27 MPa supply cannot hold "
        "the thesis's 0.3 MPa), 5 s each from rest; loads 3.5, 5 (Fig. 4.2) and 10 kg "
        "(Fig. 4.3) against no load, at the levels where the unloaded muscle contracts more "
        "than 1 %; the largest ratio", STATIC, kind="finding", claim=below(1.0),
        group="statics"),
    Row("fig3.10-force-vs-contraction", "3.3.3, Figs. 3.4-3.10",
        "isometric force at 405 mm / at 540 mm", "-",
        "< 1: force largest at natural length, decreasing with contraction", _force_ratio,
        "isometric at 540, 513, 486, 459, 432 and 405 mm (5 % steps, Figs. 3.4-3.9), 10 V "
        "valve step from 0 MPa, Ts 0.01 s, force = mean of the 9-10 s true tension; claim: "
        "ratio < 1 and decreasing at every step", STATIC, kind="finding",
        claim=Claim("< 1, decreasing at every 5 % step", lambda v, ctx: v < 1.0 and bool(
            ctx.measured("fig3.10-force-vs-contraction").detail["decreasing"])),
        group="isometric"),
    Row("fig3.4-force-delay", "3.3.3, Fig. 3.4",
        "isometric force delay at 540 mm: time to 10 % of the force rise", "s",
        "< 1 s ('a time delay less than 1 s')", _force_delay,
        "isometric at 540 mm (natural length), 10 V valve step from 0 MPa at t = 0, Ts 0.01 s, "
        "true tension; delay = first time the force passes 10 % of its rise (the thesis gives "
        "no definition: assumption)", STATIC, kind="finding", claim=below(1.0, "< 1 s"),
        group="isometric"),
    Row("fig4.4-step-settling", "Fig. 4.4, 4.4.1", "T_r of a 10 V step, read as its time "
        "constant (63 %)", "s", 1.83, _settling,
        "10 V valve step from rest, no load, Ts 0.01 s, 15 s; T_r = first time the true "
        "displacement passes 63.2 % of its final change. The thesis names no definition; it "
        "calls T_r a settling time, writes it with the rise-time symbol and uses it to choose "
        "a sampling period (Eq. 4.16). Read as a 95 % settling time it conflicts with G3's "
        "2.4 s time constant (Eq. 5.50) on the same muscle and valves; read as the time "
        "constant both hold (assumption). The 95 % settling and 10-90 % rise in the detail",
        IDENT, group="step",
        probes=(Probe("supply orifice x2", rig=scaled(supply_area=2.0)),
                Probe("circuit compliance / 2", rig=scaled(compliance=0.5)),
                Probe("proportional valve lag / 2", rig=scaled(tau_proportional=0.5)))),
    Row("eq4.17-g1-time-constant", "Eq. 4.17, 4.4.2", "G1's time constant -Ts / ln(pole)", "s",
        time_constant(_G1_POLE, 0.1), _g1_tau,
        "G1 = ARX(1,1,1) measured pressure [MPa] -> displacement [mm], least squares on "
        "detrended data, Ts 0.1 s, from the valve PRBS +-10 V with a 12 s bit, 40 bits, seed 1, "
        "no load (the thesis drove the valve and took the pressure as G1's input, 4.4.2)",
        IDENT, group="ident",
        probes=(Probe("PRBS bit 1.2 s instead of 12 s", measure=_g1_tau_with(bit=1.2)),
                Probe("PRBS +-7 V instead of +-10 V", measure=_g1_tau_with(amplitude=7.0)))),
    Row("eq4.17-g1-dc-gain", "Eq. 4.17 vs Eq. 3.3 / Fig. 3.13", "G1's DC gain", "mm/MPa",
        _G1_B / (1.0 - _G1_POLE), _g1_dc,
        "G1 as eq4.17-g1-time-constant; its DC gain. The thesis contradicts itself: Eq. 4.17's "
        "gain predicts 0.26 MPa x 1044 = 271 mm from rest, Eq. 3.3 measures 0.25 x 540 = "
        "135 mm at 0.26 MPa (a secant of at most 519 mm/MPa)", IDENT, kind="conflicting",
        citations=(("Eq. 4.17: 67.22 / (1 - 0.9356)", _G1_B / (1.0 - _G1_POLE)),
                   ("Eq. 3.3: 0.25 x 540 mm / 0.26 MPa", 0.25 * 540.0 / 0.26)),
        group="ident"),
    Row("fig4.8-loop-width", "Fig. 4.8, 4.4.2, 4.6.1",
        "displacement-pressure loop width / displacement range on the staircase", "-",
        "> 0.05: the hysteresis is 'strong', descending above ascending", _loop_width,
        STAIR_TEXT + ", no load; width = largest (descending - ascending) displacement at one "
        "level, ends of the holds, first cycle; 'strong' read as more than 5 % of the range "
        "(assumption: the thesis gives a plot). The Table 4.2 model (printed G1 + Bouc-Wen, as "
        "the catalogue reads Eq. 4.25) on the same staircase in detail", LOOPS,
        kind="finding", claim=above(0.05), group="stair"),
    Row("eq4.26-loop-orientation", "Eq. 4.19-4.26, Table 4.2 vs 4.5, Table 4.1",
        "quasi-static loop area on the staircase, the cyclic trapezoid sum of p dl over the "
        "ends of the holds, last cycle (> 0: descending above ascending, a passive loop)",
        "MPa mm", _TABLE_4_2_AREA, _loop_area,
        STAIR_TEXT + ", no load, 5 cycles (quick: 3), the last one; the thesis value is "
        "the thesis's own model (catalogue thesis-g1-bw: printed G1 + Table 4.2) simulated on "
        "this staircase, not a printed number. The thesis contradicts itself: its hybrid "
        "returns work on every cycle, while section 4.5 chooses class I 'to ensure necessary "
        "and sufficient condition for thermodynamic admissibility'. Eq. 4.19 reads l(k) = "
        "a1 {alpha l(k-1) + (1 - alpha) w(k-1)} + b p(k-1) with a1 = 0.9356 > 0, b = 67.22 > 0, "
        "and w the Bouc-Wen state driven by the displacement increments l(k) - l(k-1) (Eq. "
        "4.24). At rest (l and w constant) it gives (1 - a1 alpha) l = b p + a1 (1 - alpha) w, "
        "so the loop area of p dl over the ends of the holds is -a1 (1 - alpha) / b times that "
        "of w dl, which class I makes positive: every hybrid with 0 <= alpha < 1 runs its "
        "loop ascending above descending, and the muscle would give back more work than the "
        "water did (p dV = p V'(l) dl, V' > 0 on the braid's branch, Eq. 4.4). The relation "
        "is exact at rest; after the 5 s holds the model has not quite settled, so it holds "
        "there only approximately (exactly with 20 s holds), with the same sign. Check: "
        "m = mm.catalog.load('thesis-g1-bw'); l = m.simulate(p, y0=0) with p the staircase "
        "(mm.thesis.protocols.staircase_input(5)); ends = "
        "mm.thesis.protocols.level_ends(l, 5)[-1]; mm.thesis.protocols.loop_area(ends). The "
        "rig's friction loop is passive (> 0); the Table 4.3 model's area in detail",
        LOOPS, kind="conflicting",
        citations=(("Table 4.2 / Eq. 4.26 on the staircase: the thesis's hybrid",
                    _TABLE_4_2_AREA),
                   ("4.5 / Table 4.1: class I for thermodynamic admissibility (a passive loop: "
                    "area >= 0, 0 at the least)", 0.0)),
        group="stair-cycles"),
    Row("fig4.8-loops-repeat", "Fig. 4.8, 4.4.2",
        "largest cycle-to-cycle difference after the first cycle / displacement range", "-",
        "< 0.05: five cycles trace the same loop", _repeat,
        STAIR_TEXT + ", no load, 5 cycles (quick: 3); differences of the ends of the holds "
        "between consecutive cycles after the first", LOOPS, kind="finding",
        claim=below(0.05), group="stair-cycles"),
    Row("fig4.9-linear-overshoots", "Fig. 4.9, 4.6.1",
        "max displacement of G1 on the staircase / measured max", "-",
        "> 1: the linear model's maximum exceeds the measured one", _overshoot,
        STAIR_TEXT + ", no load; G1 of eq4.17 driven by the measured pressure from the "
        "measured start; the G1 + Bouc-Wen fit's ratio in detail (thesis: almost the same as "
        "measured)", LOOPS, kind="finding", claim=above(1.0), group="stair",
        probes=(Probe("G1 from a 1.2 s PRBS bit", measure=_overshoot_with(1.2)),
                Probe("the printed G1 (Eq. 4.17, DC gain 1044 mm/MPa: eq4.17-g1-dc-gain) "
                      "instead of the twin's", measure=_overshoot_printed))),
    Row("table4.2-hysteretic-weight", "Table 4.2, 4.6", "hysteretic weight 1 - alpha, no load",
        "-", 1.0 - _TABLE_4_2_ALPHA, lambda ctx: _weight(ctx, 0.0),
        STAIR_TEXT + ", no load; G1 of eq4.17 held, Bouc-Wen (n = 1, class I) fitted by output "
        "error (the thesis tuned Table 4.2 by trial and error)", IDENT, group="stair",
        probes=_weight_probes(0.0)),
    Row("table4.3-hysteretic-weight-load", "Table 4.3, 4.6.2",
        "hysteretic weight 1 - alpha refitted at 3.5 kg", "-", 1.0 - _TABLE_4_3_ALPHA,
        lambda ctx: _weight(ctx, 3.5),
        STAIR_TEXT + ", 3.5 kg; the no-load G1 held, Bouc-Wen refitted (as table4.2)", IDENT,
        group="stair", probes=_weight_probes(3.5)),
    Row("fig4.10-no-load-model-degrades", "Fig. 4.10, 4.6.2",
        "RMS error of the no-load G1 + BW at 3.5 kg / at 0 kg", "-",
        "> 1: the no-load model is worse under load", _degrades,
        STAIR_TEXT + "; the table4.2 fit driven by each run's measured pressure", LOOPS,
        kind="finding", claim=above(1.0), group="stair"),
    Row("fig4.11-refit-better", "Fig. 4.11, 4.6.2",
        "RMS error at 3.5 kg: 3.5 kg refit / no-load model", "-",
        "< 1: the model refitted under load agrees better", lambda ctx: _refit(ctx, 3.5),
        STAIR_TEXT + "; table4.3's fit against table4.2's on the 3.5 kg staircase", LOOPS,
        kind="finding", claim=below(1.0), group="stair"),
    Row("fig4.12-refit-robust-7kg", "Fig. 4.12, 4.6.2",
        "RMS error at 7 kg: 3.5 kg refit / no-load model", "-",
        "< 1: the loaded identification is robust to the load change", lambda ctx: _refit(ctx, 7.0),
        STAIR_TEXT + "; table4.3's fit (unchanged) against table4.2's on the 7 kg staircase",
        LOOPS, kind="finding", claim=below(1.0), group="stair"),
)

# what the staircase is, for the studies
STAIRCASE = {"levels [MPa]": LEVELS, "hold [s]": STAIR_HOLD}

"""The experiments the scorecard rows share, each run once per :class:`Context`.

Closed loops of the thesis controllers (:func:`closed_loop`, the controllers by name in
:data:`CONTROLLERS`), open-loop valve steps (:func:`valve_step`), the pressure staircase of
Figs. 4.8-4.12 (:func:`staircase`), and the identification records and models of the twin
(:mod:`~mpc_muscle.thesis.twin_models`). Every result is cached in the context under a key of
its settings, so rows that read one run share it.

The thesis's estimator in the adaptive controllers: RLS with a rectangular window (section
5.5.2, and the conclusion: "rectangular windows are used to implement an online parameter
identification") with ``P(0) = 1e3 I`` (5.5.3). The thesis gives no window length: a window
of one period of the 0.2 Hz thesis sine (:data:`RLS_WINDOW` = 5 s, 50 samples at Ts 0.1 s,
500 at 0.01 s) is assumed; the sign of ``b1`` is kept (at least 10 % of its initial size) so the
one-point law never divides by about zero. No innovation gate (the thesis has none).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import controllers as ctl
from ..configs import RELAY_BAND, THESIS, nominal
from ..estimation import RLS, FlowDisplacementEstimator
from ..references import Sine, thesis_sine
from ..sim import Run, simulate
from .card import Measured, safe_ratio
from .context import Context
from .rig_runs import open_loop, quiet_solver

__all__ = ["CONTROLLERS", "DELAY", "LEVELS", "RLS_WINDOW", "STAIR_HOLD", "closed_loop",
           "error_ratio", "hysteresis_fit", "label", "mean_error_of", "model_one_step",
           "model_plant_loop", "open_loop", "oscillation_index", "quiet_solver", "scaled",
           "single_meter_method_ii", "staircase", "thesis_rls", "valve_step"]

Array = NDArray[np.float64]

#: rectangular-window length of the thesis's RLS [s] (assumption, module docstring)
RLS_WINDOW = 5.0
#: the staircase of Figs. 4.8-4.12 [MPa]: 0 .. 0.25 .. 0.05, one level every STAIR_HOLD s
LEVELS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.20, 0.15, 0.10, 0.05)
#: the staircase's hold per level [s] (section 4.6.1: "its time interval is five seconds")
STAIR_HOLD = 5.0


def thesis_rls(model: Any) -> RLS:
    """Return the thesis's RLS for ``model``: window :data:`RLS_WINDOW`, P0 1e3, b1 sign kept."""
    b1 = float(model.theta[model.na])
    L = max(round(RLS_WINDOW / float(model.Ts)), model.na + model.nb)
    return RLS(model.theta, P0=1e3, window=L, sign_index=model.na, min_abs=0.1 * abs(b1))


#: the FD-M10AY's response time [s] (Table 6.1), the delay of Fig. 6.8
DELAY = 0.5


def single_meter_method_ii(l_init: float = 0.0) -> FlowDisplacementEstimator:
    """Return the thesis's method II (6.3.1, Figs. 6.5-6.9): ONE inlet FD-M10AY, uncompensated.

    Eq. 6.1-6.3 on the integrated reading of one lagged inlet meter (``tau`` 0.5 s, no lag
    compensation, no outlet meter: only the contraction is observable), from ``l_init`` [mm].
    The project's compensated pair is ``FlowDisplacementEstimator(meter="lag")``.
    """
    return FlowDisplacementEstimator(meter="lag", tau=DELAY, lag_compensation=False,
                                     use_outlet=False, l_init=l_init)


def _thesis_config(name: str) -> Callable[[Context], Any]:
    return lambda ctx: THESIS[name].build()


def _one_point(model_name: str, Hp: int) -> Callable[[Context], Any]:
    def make(ctx: Context) -> Any:
        model = _model(ctx, model_name)
        return ctl.OneCoincidentMPC(model, Hp=Hp)
    return make


def _mpc(model_name: str, Hp: int) -> Callable[[Context], Any]:
    return lambda ctx: ctl.MPC(_model(ctx, model_name), Hp=Hp, Hu=Hp, Q=1.0, R=0.1)


def _ampc(model_name: str) -> Callable[[Context], Any]:
    def make(ctx: Context) -> Any:
        m = _model(ctx, model_name)
        return ctl.AdaptiveMPC(m, Hp=5, Hu=5, Q=1.0, R=0.1, rls=thesis_rls(m))
    return make


def _one_point_ampc(model_name: str, Hp: int = 4) -> Callable[[Context], Any]:
    """Section 5.5's AMPC: the one-point law (Hu 1, weight on r(k+Hp) only) on the RLS model."""
    def make(ctx: Context) -> Any:
        m = _model(ctx, model_name)
        Q = np.zeros(Hp)
        Q[-1] = 1.0
        return ctl.AdaptiveMPC(m, Hp=Hp, Hu=1, Q=Q, R=0.0, rls=thesis_rls(m))
    return make


def _predictive(model_name: str) -> Callable[[Context], Any]:
    return lambda ctx: ctl.PredictiveOnOff(_model(ctx, model_name), horizon=4, method="bnb")


def _model(ctx: Context, name: str) -> Any:
    """Return a ``twin-...`` model identified on the context's rig, else the catalogue's."""
    if name.startswith("twin-"):
        from .twin_models import twin

        return twin(ctx, name)
    return nominal(name)


#: controller name -> (factory(ctx), Ts [s], valves, description); the thesis's settings
CONTROLLERS: dict[str, tuple[Callable[[Context], Any], float, str, str]] = {
    "PI": (_thesis_config("PI"), 0.01, "proportional", THESIS["PI"].label),
    "PI Ts 0.1": (lambda ctx: ctl.PI(0.65, 12.12, Ts=0.1), 0.1, "proportional",
                  "PI, Kp 0.65, Ki 12.12, Ts 0.1 s (Fig. 5.3)"),
    "PI-retuned": (_thesis_config("PI-retuned"), 0.01, "proportional",
                   THESIS["PI-retuned"].label),
    "MRAC": (_thesis_config("MRAC"), 0.01, "proportional", THESIS["MRAC"].label),
    "MPC-1pt twin-g2": (_one_point("twin-g2", 4), 0.01, "proportional",
                        "one-point MPC, twin-g2 (identified on the rig at Ts 0.01 s: the "
                        "printed G2 is unstable), Hp 4, Ts 0.01 s (Table 5.1)"),
    "MPC-1pt thesis-g2": (_one_point("thesis-g2", 4), 0.01, "proportional",
                          "one-point MPC, printed G2 (unstable), Hp 4, Ts 0.01 s"),
    "MPC-1pt thesis-g2-signfix": (_one_point("thesis-g2-signfix", 4), 0.01, "proportional",
                                  "one-point MPC, sign-corrected G2 (a hypothesis about a "
                                  "printing error), Hp 4, Ts 0.01 s"),
    "AMPC-1pt twin-g2": (_one_point_ampc("twin-g2"), 0.01, "proportional",
                         "one-point AMPC (section 5.5): twin-g2 initial, rectangular-window "
                         "RLS, P0 1e3, Hp 4, Ts 0.01 s"),
    "MPC-1pt G3 Hp5": (_one_point("thesis-g3", 5), 0.1, "proportional",
                       "one-point MPC, G3 about 95 mm, Hp 5, Ts 0.1 s (Figs. 5.25-5.26)"),
    "MPC-1pt G3 Hp4": (_one_point("thesis-g3", 4), 0.1, "proportional",
                       "one-point MPC, G3 about 95 mm, Hp 4, Ts 0.1 s"),
    "MPC": (_mpc("thesis-g3", 5), 0.1, "proportional",
            "MPC 5 coincident points, G3 about 95 mm, Hp Hu 5, Q 1, R 0.1, Ts 0.1 s"),
    "MPC Hp4": (_mpc("thesis-g3", 4), 0.1, "proportional",
                "MPC 4 coincident points, G3 about 95 mm, Hp Hu 4, Q 1, R 0.1, Ts 0.1 s"),
    "MPC twin-g3": (_mpc("twin-g3", 5), 0.1, "proportional",
                    "MPC 5 coincident points, twin-g3, Hp Hu 5, Q 1, R 0.1, Ts 0.1 s"),
    "AMPC": (_ampc("thesis-g3"), 0.1, "proportional",
             "AMPC: G3 initial, rectangular-window RLS (5 s), P0 1e3, Hp Hu 5, Q 1, R 0.1, "
             "Ts 0.1 s"),
    "AMPC forgetting": (_thesis_config("AMPC"), 0.1, "proportional",
                        THESIS["AMPC"].label + " (the project's RLS: forgetting 0.98, gate)"),
    "relay": (lambda ctx: ctl.RelayOnOff(band=RELAY_BAND, Ts=0.1), 0.1, "onoff",
              THESIS["OnOff-relay"].label),
    "relay 1 mm": (lambda ctx: ctl.RelayOnOff(band=1.0, Ts=0.1), 0.1, "onoff",
                   "On/Off relay, thresholds r -/+ 1 mm, Ts 0.1 s"),
    "relay 3 mm": (lambda ctx: ctl.RelayOnOff(band=3.0, Ts=0.1), 0.1, "onoff",
                   "On/Off relay, thresholds r -/+ 3 mm, Ts 0.1 s"),
    "relay 3-state": (lambda ctx: ctl.RelayOnOff(band=1.0, three_state=True, Ts=0.1), 0.1,
                      "onoff", "three-state relay (Keep within r -/+ 1 mm), Ts 0.1 s"),
    "OnOff twin-g4-bw": (_predictive("twin-g4-bw"), 0.1, "onoff",
                         "predictive On/Off, twin-g4-bw, P 4, Keep holds, Ts 0.1 s"),
    "OnOff twin-g4": (_predictive("twin-g4"), 0.1, "onoff",
                      "predictive On/Off, twin-g4, P 4, Keep holds, Ts 0.1 s"),
    "OnOff thesis-g4": (_predictive("thesis-g4"), 0.1, "onoff", THESIS["OnOff-pred"].label),
}


def closed_loop(ctx: Context, name: str, load: float = 0.0, *, frequency: float = 0.2,
                reference: Any = None, duration: float | None = None,
                flowmeters: str = "fig6.12", estimator: Any = None,
                keep: bool = False, seed: int | None = None) -> Run:
    """Run controller ``name`` of :data:`CONTROLLERS` on the context's rig (cached).

    Parameters
    ----------
    ctx : Context
    name : str
        Key of :data:`CONTROLLERS`.
    load : float
        Hanging load [kg].
    frequency : float
        Frequency of the thesis sine [Hz] (offset 95 mm, 75 mm under load, amplitude 25 mm),
        used when ``reference`` is None.
    reference : Reference, optional
        Another reference (a frozen dataclass, so it keys the cache).
    duration : float, optional
        Run length [s] (default: the context's).
    flowmeters : {"fig6.12", "fd-m10ay"}
        The rig's flowmeters.
    estimator : (str, callable), optional
        ``(key, make)``: an estimator fed back instead of the potentiometer (sensorless).
    keep : bool
        Keep the readings (``run.measurements``).
    seed : int, optional
        Rig noise seed (default: the context's).
    """
    make, Ts, valves, _ = CONTROLLERS[name]
    ref = thesis_sine(load, frequency=frequency) if reference is None else reference
    dur = ctx.duration if duration is None else float(duration)
    sd = ctx.seed if seed is None else int(seed)
    est_key = None if estimator is None else estimator[0]
    key = ("loop", name, float(load), repr(ref), dur, flowmeters, est_key, bool(keep), sd)

    def run() -> Run:
        rig = ctx.rig(load_kg=load, Ts=Ts, valves=valves, flowmeters=flowmeters, seed=sd)
        est = None if estimator is None else estimator[1]()
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # reach warnings: the thesis's references
            return simulate(rig, make(ctx), ref, dur, seed=sd, estimator=est,
                            keep_measurements=keep)
    return ctx.memo(key, run)


def mean_error(ctx: Context, name: str, load: float = 0.0, **kwargs: Any) -> float:
    """Mean abs error [mm] of :func:`closed_loop` after the context's start-up skip."""
    run = closed_loop(ctx, name, load, **kwargs)
    return float(run.metrics(skip=ctx.skip)["mean_abs_error"])


def mean_error_of(run: Run, ctx: Context) -> float:
    """Return the mean abs error [mm] of ``run`` after the context's start-up skip."""
    return float(run.metrics(skip=ctx.skip)["mean_abs_error"])


def model_plant_loop(ctx: Context, alpha: float, frequency: float) -> Run:
    """Return section 5.7's simulation: MPC on G1 against G1 + Table 4.2 Bouc-Wen (cached).

    The thesis's own models, independent of the rig: plant ``HysteresisARX(printed G1, Table
    4.2, alpha)`` as a :class:`~mpc_muscle.rig.ModelPlant` (pressure 0 .. 0.3 MPa, from 95 mm),
    MPC on the printed G1 (Hp = Hu = 5, Q 1, R 0.1), sine 95 +- 25 mm at ``frequency`` [Hz],
    the context's run length.
    """
    def run() -> Run:
        from ..dynamics import HysteresisARX
        from ..rig import ModelPlant

        g1 = nominal("thesis-g1")
        bw = nominal("thesis-g1-bw").boucwen
        plant = ModelPlant(HysteresisARX(g1, bw, alpha=alpha), y0=95.0, u_min=0.0, u_max=0.3)
        ctrl = ctl.MPC(g1, Hp=5, Hu=5, Q=1.0, R=0.1, u_min=0.0, u_max=0.3)
        return simulate(plant, ctrl, Sine(95.0, 25.0, frequency), ctx.duration)
    return ctx.memo(("5.7", float(alpha), float(frequency), ctx.duration), run)


def model_one_step(ctx: Context, alpha: float) -> dict[str, Any]:
    """Return the one-step estimation of printed G1 on G1 + Table 4.2 Bouc-Wen (Fig. 5.44).

    Input ``p = 0.09 + 0.05 sin(2 pi 0.2 t)`` MPa over the context's run length, Ts 0.1 s:
    ``t``, ``p``, the model plant's ``y``, G1's one-step ``yhat`` and the ``fit`` [%].
    """
    def run() -> dict[str, Any]:
        from ..dynamics import HysteresisARX
        from ..ident import compare, predict

        g1 = nominal("thesis-g1")
        bw = nominal("thesis-g1-bw").boucwen
        t = np.arange(round(ctx.duration / 0.1)) * 0.1
        p = 0.09 + 0.05 * np.sin(2 * math.pi * 0.2 * t)
        y = np.asarray(HysteresisARX(g1, bw, alpha=alpha).simulate(p), dtype=float)
        return {"t": t, "p": p, "y": y, "yhat": predict(g1, p, y, 1),
                "fit": compare(g1, p, y, 1)}
    return ctx.memo(("5.7 one-step", float(alpha), ctx.duration), run)


#: cut-off of the oscillation index [Hz]: 10x the 0.1 Hz reference of Figs. 5.4-5.5
OSCILLATION_CUTOFF = 1.0


def oscillation_index(t: Array, e: Array, cutoff: float = OSCILLATION_CUTOFF) -> float:
    """RMS [mm] of the part of the error ``e(t)`` above ``cutoff`` [Hz] (FFT, uniform ``t``)."""
    e = np.asarray(e, dtype=float) - float(np.mean(e))
    E = np.fft.rfft(e)
    f = np.fft.rfftfreq(e.size, float(t[1] - t[0]))
    E[f < cutoff] = 0.0
    return float(np.sqrt(np.mean(np.fft.irfft(E, e.size) ** 2)))


def scaled(**factors: float) -> Callable[[Any], Any]:
    """Return a rig probe: the named :class:`~mpc_muscle.rig.RigParameters` fields x factor."""
    import dataclasses

    return lambda P: dataclasses.replace(
        P, **{k: float(getattr(P, k)) * f for k, f in factors.items()})


def label(name: str) -> str:
    """Return the description of controller ``name`` of :data:`CONTROLLERS`."""
    return CONTROLLERS[name][3]


def error_ratio(num: tuple[str, float], den: tuple[str, float], **kwargs: Any
                ) -> Callable[[Context], Measured]:
    """Return a row measurement: mean abs error of ``(controller, load)`` ``num`` / ``den``."""
    def measure(ctx: Context) -> Measured:
        a = mean_error(ctx, num[0], num[1], **kwargs)
        b = mean_error(ctx, den[0], den[1], **kwargs)
        return Measured(safe_ratio(a, b), {f"{num[0]}, {num[1]:g} kg [mm]": round(a, 3),
                                f"{den[0]}, {den[1]:g} kg [mm]": round(b, 3)})
    return measure


def metrics(ctx: Context, name: str, load: float = 0.0, **kwargs: Any) -> dict[str, float]:
    """All run metrics of :func:`closed_loop` after the context's start-up skip."""
    return closed_loop(ctx, name, load, **kwargs).metrics(skip=ctx.skip)


def valve_step(ctx: Context, volts: float = 10.0, *, Ts: float = 0.01, duration: float = 10.0,
               load: float = 0.0, start: Any = None, valves: str = "proportional"
               ) -> dict[str, Array]:
    """Open-loop valve step from rest: ``t``, true ``l`` [mm], ``v`` [mm/s] after each step.

    ``start``: ``(volts0, hold [s])`` applied first (e.g. to start from full contraction);
    samples then cover the step only, ``t`` from 0 at the step.
    """
    key = ("step", float(volts), Ts, duration, float(load), start, valves)

    def run() -> dict[str, Array]:
        rig = ctx.rig(load_kg=load, Ts=Ts, valves=valves)
        if start is not None:
            for _ in range(round(start[1] / Ts)):
                rig.step(float(start[0]))
        n = round(duration / Ts)
        l0 = rig.state.displacement
        t, y, v = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
        t[0], y[0], v[0] = 0.0, l0, rig.state.velocity
        for k in range(n):
            rig.step(float(volts))
            st = rig.state
            t[k + 1], y[k + 1], v[k + 1] = (k + 1) * Ts, st.displacement, st.velocity
        return {"t": t, "l": y, "v": v}
    return ctx.memo(key, run)


def staircase_input(cycles: int, hold: float = STAIR_HOLD, Ts: float = 0.1) -> Array:
    """Return the pressure staircase [MPa] of :data:`LEVELS`, ``cycles`` times, then back to 0."""
    n = round(hold / Ts)
    return np.concatenate([np.repeat(np.tile(LEVELS, cycles), n), np.zeros(n)])


def staircase(ctx: Context, load: float = 0.0, cycles: int = 1) -> dict[str, Array]:
    """Return the staircase run, pressure mode, Ts 0.1 s: ``p_cmd``, measured ``p``, ``l``."""
    def run() -> dict[str, Array]:
        p_cmd = staircase_input(cycles)
        y, p = open_loop(ctx.rig(load_kg=load, Ts=0.1, mode="pressure"), p_cmd)
        return {"p_cmd": p_cmd, "p": p, "l": y}
    return ctx.memo(("staircase", float(load), int(cycles)), run)


def hysteresis_fit(ctx: Context, load: float, held: str | None = None) -> Any:
    """Return G1 + Bouc-Wen fitted on the staircase at ``load`` [kg] (the twin's G1 held).

    :func:`mpc_muscle.ident.fit_hysteresis_arx` (n = 1, class I, output error) on the
    measured pressure and displacement of :func:`staircase` (one cycle), G1 of
    :func:`~mpc_muscle.thesis.twin_models.g1` (or the catalogue model ``held``, e.g.
    ``"thesis-g1"``, the printed Eq. 4.17); a :class:`~mpc_muscle.ident.BoucWenFit`. IPOPT
    from the best 3 points of a coarse grid (the quick protocol: from the best one).
    """
    def make() -> Any:
        import warnings

        from ..configs import nominal
        from ..ident import fit_hysteresis_arx
        from .twin_models import g1

        d = staircase(ctx, load, 1)
        arx = g1(ctx) if held is None else nominal(held)
        with warnings.catch_warnings(), quiet_solver():
            warnings.simplefilter("ignore")
            return fit_hysteresis_arx(d["p"], d["l"], arx, y0=float(d["l"][0]),
                                      n_grid_starts=1 if ctx.quick else 3)
    key = ("bw-fit", float(load)) if held is None else ("bw-fit", float(load), held)
    return ctx.memo(key, make)


def level_ends(x: Array, cycles: int, hold: float = STAIR_HOLD, Ts: float = 0.1) -> Array:
    """Values of ``x`` at the end of each held level, shape ``(cycles, len(LEVELS))``."""
    n = round(hold / Ts)
    idx = np.arange(cycles * len(LEVELS)) * n + n - 1
    ends: Array = np.asarray(x)[idx].reshape(cycles, len(LEVELS))
    return ends


def loop_width(l_ends: Array) -> float:
    """Largest descending-minus-ascending gap at one pressure level [mm] of one cycle."""
    up = {lv: l_ends[i] for i, lv in enumerate(LEVELS[:6])}
    gaps = [l_ends[6 + j] - up[lv] for j, lv in enumerate(LEVELS[6:])]
    return float(max(gaps))


def loop_area(l_ends: Array) -> float:
    """Signed area of one cycle's quasi-static loop, the cyclic trapezoid sum of p dl [MPa mm].

    ``l_ends`` are the displacements at the ends of the holds of one cycle of :data:`LEVELS`
    (:func:`level_ends`); the loop is closed from the last level back to the first. Positive:
    the descending branch lies above the ascending one, the water does work on the muscle over
    the cycle (``p dV = p V'(l) dl`` with ``V' > 0`` on the braid's monotone branch, Eq. 4.4):
    a passive, dissipative loop. Negative: the muscle would return more work than it took. A
    single-valued curve gives 0 (the trapezoid sum of a closed path through the same points).
    """
    p = np.asarray(LEVELS, dtype=float)
    x = np.asarray(l_ends, dtype=float)
    if x.shape != p.shape:
        raise ValueError(f"l_ends must hold one value per level ({p.size}), got shape {x.shape}")
    return float(np.sum(0.5 * (p + np.roll(p, -1)) * (np.roll(x, -1) - x)))


def crossing_speed(t: Array, l: Array, v: Array, level: float) -> float:
    """|velocity| [mm/s] where ``l`` first crosses ``level`` (linear interpolation; NaN: never)."""
    s = np.sign(l - level)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    f = (level - l[k]) / (l[k + 1] - l[k]) if l[k + 1] != l[k] else 0.0
    return float(abs(v[k] + f * (v[k + 1] - v[k])))


SINE_6_4_3 = Sine(offset=50.0, amplitude=50.0, frequency=0.25, phase=0.75 * math.pi)
"""Section 6.4.3's reference [mm]: 50 + 50 sin(2 pi 0.25 t + 3/4 pi)."""

"""Published responses of the thesis's rig as weighted targets: the physical-only version.

This is the layer-2 calibration: rig experiments only, no scorecard. Its identification
targets use short PRBS bits (:data:`BIT_PERIODS`: 0.1-1 s at Ts 0.1 s), which the thesis does
not prescribe (section 4.4.1 chooses a 12 s bit), and the identified DC gain depends on the
bit. The default rig is calibrated with :func:`mpc_muscle.thesis.calibrate_twin` instead: the
scorecard's own rows with the thesis's protocol (the step, G1 / G3 / G4 from a 12 s bit, the
contraction rate, the hysteresis loop, contraction faster than extension, the fixed PI and
relay errors), with a report of the rows that pull against each other. The thesis gives no
rig parameters; it gives responses. Each target here runs an experiment on the virtual rig
with candidate :class:`RigParameters` and compares the outcome with the published number:

* ``g3``: a +-10 V PRBS at Ts = 0.1 s (bit periods :data:`BIT_PERIODS` samples), an
  ARX(2,2,1) fitted about the mean (the thesis's detrended identification, Eq. 5.49); its
  dominant time constant ``-Ts / ln(pole)`` and DC gain against G3's (Eq. 5.50: pole 0.959,
  i.e. 2.4 s, and 8.29 mm/V), as log ratios;
* ``operating_point``: the mean displacement during those experiments against the 95 mm the
  catalogue records as G3's operating point (relative);
* ``g4``: the same with the On/Off valves and an ARX(1,1,1) against G4 (Eq. 5.55);
* ``settling``: the 95 % settling time of a 10 V step from rest, no load (section 4.4.1,
  Fig. 4.4: 1.83 s), relative;
* ``contraction``: the contraction rate at 0.26 MPa held, no load (Eq. 3.3: 0.25), in units
  of 0.01.

:func:`thesis_residuals` returns them weighted (:data:`DEFAULT_WEIGHTS`);
:func:`thesis_report` the raw figures. With these short bits G3's time constant (2.4 s, pole
0.959 at 0.1 s) and the 1.83 s settling pull against each other; the weights say which wins
(the identification models: they are what the controllers were designed on).
:func:`mpc_muscle.thesis.tension_report` measures which targets pull against each other
with the thesis's protocol.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..dynamics.arx import ARX
from ..ident import fit_arx, prbs
from .parameters import RigParameters
from .plant import VirtualRig

__all__ = ["BIT_PERIODS", "DEFAULT_WEIGHTS", "THESIS_FIGURES",
           "IdentifiedOnRig", "identify_on_rig", "settling_time", "thesis_report",
           "thesis_residuals"]

Array = NDArray[np.float64]

#: PRBS bit periods [samples] of the identification targets
BIT_PERIODS: tuple[int, ...] = (1, 2, 3, 5, 7, 10)
#: PRBS length [samples] per identification experiment (80 s at Ts = 0.1 s)
PRBS_SAMPLES = 800
#: the published numbers the targets compare with
THESIS_FIGURES: dict[str, float] = {
    "settling_time": 1.83,       # s, 95 % of a 10 V step, no load (Fig. 4.4)
    "contraction_rate": 0.25,    # -, at 0.26 MPa, no load (Eq. 3.3)
    "g3_pole": 0.9589,           # dominant pole of G3 (Eq. 5.50)
    "g3_dc_gain": 8.29,          # mm/V
    "g4_pole": 0.9276,           # G4 (Eq. 5.55)
    "g4_dc_gain": 4.17,          # mm/V
    "operating_point": 95.0,     # mm, mean displacement of the identification (catalogue y_op)
}
#: weights of the residual groups (see the module docstring)
DEFAULT_WEIGHTS: dict[str, float] = {"g3": 1.0, "operating_point": 0.5, "g4": 0.5,
                                     "settling": 0.3, "contraction": 1.0}


@dataclass(frozen=True)
class IdentifiedOnRig:
    """An ARX model identified on the rig with a +-10 V PRBS (:func:`identify_on_rig`)."""

    bit_period: int
    pole: float            # dominant pole modulus [-]
    dc_gain: float         # [mm/V]
    model: ARX             # the identified model (about the mean: y_op, u_op)
    y_min: float           # displacement range during the experiment [mm]
    y_max: float
    y_mean: float


def identify_on_rig(params: RigParameters | None, bit_period: int, *, valves: str = "proportional",
                    n: int = PRBS_SAMPLES, seed: int = 0, load_kg: float = 0.0,
                    orders: tuple[int, int, int] | None = None) -> IdentifiedOnRig:
    """Identify an ARX model on the rig with a +-10 V PRBS at Ts = 0.1 s, about the mean.

    Parameters
    ----------
    params : RigParameters or None
        Rig parameters (None: the shipped ones).
    bit_period : int
        PRBS bit period [samples], ``>= 1``.
    valves : {"proportional", "onoff"}
        Proportional valves (ARX(2,2,1), as G3) or On/Off valves (ARX(1,1,1), as G4).
    n : int
        Samples of the experiment.
    seed : int
        Seed of the PRBS and of the sensor noise.
    load_kg : float
        Hanging load [kg].
    orders : (na, nb, nk), optional
        ARX orders (default by ``valves``, above).
    """
    rig = VirtualRig(load_kg=load_kg, Ts=0.1, valves=valves, seed=seed, params=params)
    u = prbs(n, bit_period=bit_period, seed=seed)
    y = np.empty(n)
    m = rig.reset()
    for k in range(n):
        y[k] = m.displacement
        m = rig.step(float(u[k]))
    na, nb, nk = orders or ((2, 2, 1) if valves == "proportional" else (1, 1, 1))
    model = fit_arx(u, y, na, nb, nk, 0.1, remove_mean=True).model
    return IdentifiedOnRig(bit_period=bit_period, pole=float(np.max(np.abs(model.poles))),
                           dc_gain=float(model.dc_gain), model=model, y_min=float(y.min()),
                           y_max=float(y.max()), y_mean=float(y.mean()))


def settling_time(params: RigParameters | None = None, volts: float = 10.0,
                  duration: float = 10.0, Ts: float = 0.01) -> float:
    """95 % settling time [s] of a ``volts`` step from rest, no load (Fig. 4.4)."""
    rig = VirtualRig(Ts=Ts, params=params)
    y0 = rig.state.displacement
    n = round(duration / Ts)
    y = np.empty(n)
    for k in range(n):
        rig.step(volts)
        y[k] = rig.state.displacement
    yf = y[-1]
    outside = np.nonzero(np.abs(y - yf) > 0.05 * abs(yf - y0))[0]
    return float(Ts * (outside[-1] + 2)) if outside.size else Ts


def contraction_rate(params: RigParameters | None = None, pressure: float = 0.26,
                     hold: float = 10.0) -> float:
    """Contraction rate ``l / L0`` [-] after holding ``pressure`` [MPa], no load (Eq. 3.3)."""
    rig = VirtualRig(mode="pressure", Ts=0.1, params=params)
    for _ in range(round(hold / 0.1)):
        rig.step(pressure)
    return float(rig.state.displacement / rig.geometry.L0)


def thesis_residuals(params: RigParameters | None = None,
                     weights: Mapping[str, float] | None = None,
                     bit_periods: Sequence[int] = BIT_PERIODS) -> dict[str, Array]:
    """Weighted residuals of each target group (module docstring), dimensionless.

    Parameters
    ----------
    params : RigParameters or None
        Candidate rig parameters (None: the shipped ones).
    weights : mapping, optional
        Weights by group (``g3``, ``g4``, ``settling``, ``contraction``); a group with weight
        0 is not computed. Default :data:`DEFAULT_WEIGHTS`.
    bit_periods : sequence of int
        PRBS bit periods of the identification targets [samples].
    """
    w = dict(DEFAULT_WEIGHTS if weights is None else weights)
    unknown = sorted(set(w) - set(DEFAULT_WEIGHTS))
    if unknown:
        raise ValueError(f"weights: unknown target groups {unknown} (known: "
                         f"{sorted(DEFAULT_WEIGHTS)})")
    out: dict[str, Array] = {}
    for group, valves in (("g3", "proportional"), ("g4", "onoff")):
        if w.get(group, 0.0) > 0.0:
            pole, dc = THESIS_FIGURES[f"{group}_pole"], THESIS_FIGURES[f"{group}_dc_gain"]
            res, means = [], []
            for bp in bit_periods:
                m = identify_on_rig(params, bp, valves=valves)
                means.append(m.y_mean)
                # dominant time constant and DC gain, as log ratios to the thesis model's
                res += [math.log(max(m.dc_gain, 1e-3) / dc),
                        math.log(math.log(pole) / math.log(min(max(m.pole, 1e-6), 1 - 1e-9)))]
            out[group] = w[group] * np.array(res) / math.sqrt(len(bit_periods))
            if group == "g3" and w.get("operating_point", 0.0) > 0.0:
                y_op = THESIS_FIGURES["operating_point"]
                out["operating_point"] = w["operating_point"] * (
                    np.array(means) - y_op) / y_op / math.sqrt(len(bit_periods))
    if w.get("settling", 0.0) > 0.0:
        ts = settling_time(params)
        out["settling"] = w["settling"] * np.array(
            [ts / THESIS_FIGURES["settling_time"] - 1.0])
    if w.get("contraction", 0.0) > 0.0:
        eta = contraction_rate(params)
        out["contraction"] = w["contraction"] * np.array(
            [(eta - THESIS_FIGURES["contraction_rate"]) / 0.01])
    return out


def thesis_report(params: RigParameters | None = None,
                  bit_periods: Sequence[int] = tuple(range(1, 11)),
                  seeds: Sequence[int] = (0,)) -> dict[str, object]:
    """Return the published figures' counterparts on the rig: settling, contraction, G3 / G4.

    Returns a dict with ``settling_time`` [s], ``contraction_rate`` [-] and, per bit period,
    the dominant pole and DC gain [mm/V] of ARX(2,2,1) (proportional valves) and ARX(1,1,1)
    (On/Off valves) identified on the rig (means over ``seeds``).
    """
    rows = []
    for bp in bit_periods:
        g3 = [identify_on_rig(params, bp, seed=s) for s in seeds]
        g4 = [identify_on_rig(params, bp, valves="onoff", seed=s) for s in seeds]
        rows.append({"bit_period": bp,
                     "g3_pole": float(np.mean([r.pole for r in g3])),
                     "g3_dc_gain": float(np.mean([r.dc_gain for r in g3])),
                     "g4_pole": float(np.mean([r.pole for r in g4])),
                     "g4_dc_gain": float(np.mean([r.dc_gain for r in g4])),
                     "y_range": (min(r.y_min for r in g3), max(r.y_max for r in g3))})
    return {"settling_time": settling_time(params), "contraction_rate": contraction_rate(params),
            "identified": rows}


@dataclass(frozen=True)
class ThesisCalibration:
    """Result of :func:`calibrate_to_thesis`: the parameters and the weighted cost."""

    parameters: RigParameters
    values: dict[str, float]
    prior: dict[str, float]
    cost: float
    prior_cost: float
    evaluations: int
    weights: dict[str, float]


def calibrate_to_thesis(parameters: Sequence[str] = ("supply_area", "discharge_area"),
                        prior: RigParameters | None = None,
                        weights: Mapping[str, float] | None = None, *,
                        max_evaluations: int = 60, span: float = 3.0) -> ThesisCalibration:
    """Fit rig parameters to the thesis's published responses (:func:`thesis_residuals`).

    The physical-only fit of layer 2 (short PRBS bits, module docstring); the default rig is
    calibrated against the whole scorecard with :func:`mpc_muscle.thesis.calibrate_twin`.
    Nelder-Mead on the weighted sum of squares in ``log(value)`` within ``value / span ..
    value * span`` of the prior: the identification targets refit an ARX model to a saturating
    random walk, which is piecewise smooth in the parameters, so a derivative-free search is
    used rather than finite-difference least squares (which stalled at its first step, measured).

    Parameters
    ----------
    parameters : sequence of str
        :class:`RigParameters` fields to fit.
    prior : RigParameters, optional
        Start values (default: the shipped ones).
    weights : mapping, optional
        Target group weights (:data:`DEFAULT_WEIGHTS`).
    max_evaluations : int
        Budget of target evaluations (each runs every experiment, ~1-2 s).
    span : float
        Search range factor around the prior, ``> 1``.
    """
    from dataclasses import fields, replace

    from scipy.optimize import minimize

    P0 = RigParameters.load() if prior is None else prior
    known = {f.name for f in fields(RigParameters)}
    bad = [p for p in parameters if p not in known]
    if bad:
        raise ValueError(f"parameters: {bad} are not RigParameters fields")
    if not span > 1.0:
        raise ValueError(f"span must be > 1 (a factor), got {span!r}")
    x0 = np.array([float(getattr(P0, p)) for p in parameters])
    lim = math.log(span)

    def params(z: Array) -> RigParameters:
        z = np.clip(z, -lim, lim)
        return replace(P0, **{p: float(v) for p, v in zip(parameters, x0 * np.exp(z), strict=True)})

    def cost(z: Array) -> float:
        r = thesis_residuals(params(z), weights)
        return float(sum(float(v @ v) for v in r.values()))

    c0 = cost(np.zeros(x0.size))
    sol = minimize(cost, np.zeros(x0.size), method="Nelder-Mead",
                   options={"maxfev": int(max_evaluations), "xatol": 0.01, "fatol": 1e-4,
                            "initial_simplex": np.vstack([np.zeros(x0.size),
                                                          -0.5 * np.eye(x0.size)])})
    P = params(sol.x)
    return ThesisCalibration(parameters=P, values={p: float(getattr(P, p)) for p in parameters},
                             prior=dict(zip(parameters, map(float, x0), strict=True)),
                             cost=float(sol.fun),
                             prior_cost=c0, evaluations=int(sol.nfev),
                             weights=dict(DEFAULT_WEIGHTS if weights is None else weights))

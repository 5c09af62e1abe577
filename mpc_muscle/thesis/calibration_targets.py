"""What the twin calibration fits: its targets, its free parameters, the residual rule.

A :class:`Target` is one scorecard row (its id; measured by the row's own ``measure`` in a
:class:`~.context.Context`, so the calibration and the scorecard never disagree) with a
weight, and either a value (the thesis's printed number by default, or any value: a hidden
rig's in a test) or, for a stated finding, the claim's threshold (``above`` / ``below``).
Two quantities the calibration needs have no scorecard row (yet): G3's time constant and DC
gain (Eq. 5.49), measured on ``twin-g3`` as the scorecard's G3 rows would be
(:data:`QUANTITIES`); a scorecard row with the same id takes over.

The residual of a target (dimensionless; the cost is the sum of the squared weighted ones):

* a value ``t``: ``e = ln(project / t) / ln(band)``, ``band`` 1.5 by default, so a row the
  scorecard calls reproduced has ``|e| <= 1``;
* a finding ``project > a``: ``e = max(0, ln(m a / project)) / ln(m)`` with the margin
  ``m`` = :data:`HINGE_MARGIN`: 0 once the claim holds with 10 % to spare, 1 at the claim's
  threshold, so again the claim holds iff ``e < 1``; ``project < b`` mirrored;
* a failed measurement (NaN, or a non-positive value a log cannot take) counts :data:`CAP`,
  and every ``|e|`` is capped there (a candidate far off cannot dominate the simplex).

The free parameters (:class:`Free`) are :class:`~mpc_muscle.rig.RigParameters` fields fitted
in log space within physical bounds, and one derived parameter, ``bw_travel`` = ``A / (beta +
gamma)`` [mm], the Bouc-Wen friction's travel to saturation (``beta`` and ``gamma`` scaled
together, their ratio kept). :func:`apply` makes the candidate rig; when the targets hold the
contraction row and ``k_contract`` is not free, :func:`solve_k_contract` re-solves
``k_contract`` (brentq) so that row is met exactly in every evaluation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..rig import RigParameters
from .card import time_constant
from .context import SEED, Context
from .registry import row, rows

__all__ = ["CAP", "CONTRACTION", "CONTRACTION_TOL", "DEFAULT_FREE", "DEFAULT_TARGETS",
           "HINGE_MARGIN", "QUANTITIES", "Free", "Target", "apply", "as_free", "as_targets",
           "current", "measure_targets", "residual", "solve_k_contract", "target_value",
           "thesis_value"]

#: cap of a single unweighted residual (and the residual of a failed measurement)
CAP = 10.0
#: a finding's residual is 0 once its claim holds by this factor (module docstring)
HINGE_MARGIN = 1.1
#: the contraction row that ``k_contract`` is re-solved to meet (module docstring)
CONTRACTION = "eq3.3-contraction"
#: the contraction row is met when within this [-] (5 um of the 540 mm muscle)
CONTRACTION_TOL = 1e-5
#: the derived free parameter: the Bouc-Wen friction's travel to saturation [mm]
BW_TRAVEL = "bw_travel"


def _g3(ctx: Context) -> Any:
    from .twin_models import twin

    return twin(ctx, "twin-g3")


def _printed_g3() -> Any:
    from ..catalog import load

    return load("thesis-g3")


def _g3_tau(model: Any) -> float:
    pole = max(abs(complex(p)) for p in model.poles)
    return time_constant(float(pole), float(model.Ts))


#: calibration quantities without a scorecard row: id -> (source, quantity, unit,
#: thesis value (callable, evaluated on use), measure(ctx))
QUANTITIES: dict[str, tuple[str, str, str, Callable[[], float], Callable[[Context], float]]] = {
    "eq5.49-g3-time-constant": (
        "Eq. 5.49-5.50", "twin-g3's dominant time constant -Ts / ln(pole)", "s",
        lambda: _g3_tau(_printed_g3()), lambda ctx: _g3_tau(_g3(ctx))),
    "eq5.49-g3-dc-gain": (
        "Eq. 5.49-5.50", "twin-g3's DC gain", "mm/V",
        lambda: float(_printed_g3().dc_gain), lambda ctx: float(_g3(ctx).dc_gain)),
}


def _is_row(row_id: str) -> bool:
    return any(r.id == row_id for r in rows())


def _known(row_id: str) -> bool:
    return row_id in QUANTITIES or _is_row(row_id)


@dataclass(frozen=True)
class Target:
    """One calibration target (module docstring).

    Attributes
    ----------
    row : str
        Scorecard row id (or a :data:`QUANTITIES` id).
    weight : float
        Weight of the residual, ``> 0``.
    value : float, optional
        Target value in the row's unit, ``> 0`` (None: the thesis's value of a numeric row;
        a finding needs ``above`` or ``below`` instead).
    above, below : float, optional
        A finding's claim ``project > above`` / ``project < below`` (the row's claim).
    band : float
        Factor of a value target at which ``|e| = 1``, ``> 1``.
    name : str
        Label (default ``row``); two targets on one row need distinct names.
    why : str
        The reason for the weight (the report prints it).
    """

    row: str
    weight: float = 1.0
    value: float | None = None
    above: float | None = None
    below: float | None = None
    band: float = 1.5
    name: str = ""
    why: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.row, str) or not _known(self.row):
            known = [r.id for r in rows()] + list(QUANTITIES)
            raise ValueError(f"targets: unknown row {self.row!r} (scorecard rows and "
                             f"{sorted(QUANTITIES)}; rows: {', '.join(known)})")
        if not self.name:
            object.__setattr__(self, "name", self.row)
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (
                math.isfinite(w) and w > 0):
            raise ValueError(f"targets[{self.name!r}].weight must be a finite number > 0 "
                             f"[-], got {w!r}")
        given = [k for k in ("value", "above", "below") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"targets[{self.name!r}]: give one of value, above, below, got "
                             f"{given}")
        for k in given:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0):
                raise ValueError(f"targets[{self.name!r}].{k} must be a finite number > 0 "
                                 f"(in the row's unit; a log residual), got {v!r}")
        if not given:
            t = thesis_value(self.row)
            if t is None:
                raise ValueError(f"targets[{self.name!r}]: row {self.row!r} is a "
                                 f"{row(self.row).kind} row without one thesis value: give "
                                 f"value=, above= or below=")
            if not t > 0:
                raise ValueError(f"targets[{self.name!r}]: the thesis value {t!r} is not > 0 "
                                 f"(a log residual): give value=")
        if not (isinstance(self.band, (int, float)) and math.isfinite(self.band)
                and self.band > 1.0):
            raise ValueError(f"targets[{self.name!r}].band must be a factor > 1, got "
                             f"{self.band!r}")

    @property
    def goal(self) -> float:
        """The value the residual compares with (``value``, ``above``, ``below`` or thesis)."""
        for k in ("value", "above", "below"):
            v = getattr(self, k)
            if v is not None:
                return float(v)
        return float(thesis_value(self.row))  # type: ignore[arg-type]

    @property
    def hinge(self) -> str:
        """``"above"``, ``"below"`` or ``""`` (a value target)."""
        return "above" if self.above is not None else "below" if self.below is not None else ""

    def error(self, project: float) -> float:
        """Unweighted residual ``e`` of a project value (module docstring)."""
        return residual(project, self.goal, self.hinge, self.band)

    def describe(self) -> str:
        """Return the goal in words: ``"1.83"``, ``"> 0.05"``, ``"< 1"``."""
        sign = {"above": "> ", "below": "< ", "": ""}[self.hinge]
        return f"{sign}{self.goal:.4g}"


def thesis_value(row_id: str) -> float | None:
    """Return the thesis's value of a numeric row or quantity (None for a finding)."""
    if _is_row(row_id):
        r = row(row_id)
        return float(r.thesis) if r.kind == "number" else None
    return float(QUANTITIES[row_id][3]())


def residual(project: float, goal: float, hinge: str = "", band: float = 1.5) -> float:
    """Unweighted residual of ``project`` against ``goal`` (module docstring).

    Parameters
    ----------
    project : float
        The measured value (NaN: a failed measurement).
    goal : float
        Target value or a finding's threshold, ``> 0``.
    hinge : {"", "above", "below"}
        A value target, or a finding's claim ``project > goal`` / ``project < goal``.
    band : float
        Factor at which a value target's ``|e|`` is 1.
    """
    if not math.isfinite(project):
        return CAP
    if hinge == "below":
        if project <= 0.0:
            return 0.0
        return min(CAP, max(0.0, math.log(HINGE_MARGIN * project / goal)) / math.log(
            HINGE_MARGIN))
    if project <= 0.0:
        return CAP if hinge == "above" else -CAP
    if hinge == "above":
        return min(CAP, max(0.0, math.log(HINGE_MARGIN * goal / project)) / math.log(
            HINGE_MARGIN))
    return max(-CAP, min(CAP, math.log(project / goal) / math.log(band)))


def _t(row_id: str, weight: float, why: str, *, above: float | None = None,
       below: float | None = None, band: float = 1.5) -> Target:
    return Target(row_id, weight, above=above, below=below, band=band, why=why)


#: the default targets: the scorecard's physical responses and the model-free closed loops
#: (the controller rows follow from the calibrated rig as a prediction)
DEFAULT_TARGETS: tuple[Target, ...] = (
    _t("fig4.4-step-settling", 1.0, "the step test the thesis starts its identification with"),
    _t("eq4.17-g1-time-constant", 0.5, "G1 is identified from the measured pressure; its lag "
       "is the muscle's, but its PRBS record is the same as G3's (half weight)"),
    _t("eq5.49-g3-time-constant", 2.0, "G3 is the model the Ts 0.1 s MPCs are designed on: "
       "its dynamics count double"),
    _t("eq5.49-g3-dc-gain", 1.0, "G3's gain (the MPCs' model)"),
    _t("eq5.55-g4-time-constant", 1.0, "G4 is the predictive On/Off's model"),
    _t("eq5.55-g4-dc-gain", 0.2, "G4's 4.17 mm/V is below what full strokes give (135 mm "
       "over 20 V: 6.8 mm/V), so a fifth of the weight"),
    _t(CONTRACTION, 1.0, "the static fact (Eq. 3.3); k_contract is re-solved to meet it",
       band=1.04),
    _t("fig4.8-loop-width", 1.0, "the strong hysteresis loop (Fig. 4.8)", above=0.05),
    _t("fig4.8-loops-repeat", 1.0, "the loop is rate-independent: cycles repeat", below=0.05),
    _t("5.2.1-contraction-faster", 1.0, "contraction faster than extension (5.2.1, 5.6.5)",
       above=1.0),
    _t("table5.2-pi", 1.0, "the fixed PI needs no model: a physical closed-loop response"),
    _t("table5.2-pi-load", 1.0, "the fixed PI under 3.5 kg (sees the assumed hanger)"),
    _t("table5.4-relay", 1.0, "the relay On/Off needs no model"),
)


@dataclass(frozen=True)
class Free:
    """A free parameter: a :class:`RigParameters` field or ``"bw_travel"``, with bounds.

    Attributes
    ----------
    name : str
    lo, hi : float
        Bounds in the parameter's unit, ``0 < lo < hi`` (the fit is in ``ln(value)``).
    """

    name: str
    lo: float
    hi: float

    def __post_init__(self) -> None:
        names = {f.name for f in dataclasses.fields(RigParameters)} | {BW_TRAVEL}
        if self.name not in names:
            from .._validate import close_names

            near = close_names(str(self.name), sorted(names))
            hint = f" (did you mean {' or '.join(near)}?)" if near else ""
            raise ValueError(f"parameters: unknown rig parameter {self.name!r}{hint}")
        lo, hi = self.lo, self.hi
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in (lo, hi)) or not 0.0 < lo < hi:
            raise ValueError(f"parameters[{self.name!r}]: bounds must be finite with 0 < lo < "
                             f"hi (a log-space fit), got ({lo!r}, {hi!r})")


#: default free parameters and their physical bounds (units of models/virtual-rig.toml)
DEFAULT_FREE: tuple[Free, ...] = (
    Free("supply_area", 2.0, 15.0), Free("discharge_area", 2.0, 30.0),
    Free("valve_area", 5.0, 200.0), Free("dead_band", 0.1, 6.0), Free("damping", 0.02, 2.0),
    Free("tau_proportional", 0.01, 0.2), Free("onoff_area", 2.0, 30.0),
    Free("friction_f0", 0.5, 30.0), Free("friction_f1", 5.0, 300.0),
    Free(BW_TRAVEL, 0.5, 20.0), Free("compliance", 1.0, 50.0),
)
_BOUNDS = {f.name: f for f in DEFAULT_FREE}


def current(P: RigParameters, name: str) -> float:
    """Return the value of free parameter ``name`` on rig ``P``."""
    if name == BW_TRAVEL:
        return float(P.bw_A / (P.bw_beta + P.bw_gamma))
    return float(getattr(P, name))


def as_free(parameters: Sequence[str | Free], prior: RigParameters) -> tuple[Free, ...]:
    """Free parameters from names or :class:`Free`, checked against the prior rig.

    A name takes its bounds from :data:`DEFAULT_FREE`, or a factor 4 about the prior value
    when it has none there. ValueError naming the parameter: unknown field, a name given
    twice, ``bw_travel`` with ``bw_beta`` / ``bw_gamma``, a prior value not > 0 (a log-space
    fit) or outside its bounds.
    """
    if isinstance(parameters, (str, Free)) or not isinstance(parameters, Sequence) or not \
            parameters or not all(isinstance(p, (str, Free)) for p in parameters):
        raise ValueError(f"parameters must be a non-empty sequence of names or Free, got "
                         f"{parameters!r}")
    out = []
    for p in parameters:
        if isinstance(p, str) and p not in _BOUNDS:
            Free(p, 1.0, 2.0)  # validates the name
            v = current(prior, p)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"parameters[{p!r}]: the prior value {v!r} is not > 0 (a "
                                 f"log-space fit)")
            p = Free(p, v / 4.0, v * 4.0)
        f = _BOUNDS[p] if isinstance(p, str) else p
        v = current(prior, f.name)
        if not f.lo <= v <= f.hi:
            raise ValueError(f"parameters[{f.name!r}]: the prior value {v:g} is outside the "
                             f"bounds {f.lo:g} .. {f.hi:g}")
        out.append(f)
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        raise ValueError(f"parameters: {names} names a parameter twice")
    if BW_TRAVEL in names and {"bw_beta", "bw_gamma"} & set(names):
        raise ValueError("parameters: bw_travel scales bw_beta and bw_gamma; give one or the "
                         "other")
    return tuple(out)


def apply(P: RigParameters, values: Mapping[str, float]) -> RigParameters:
    """Rig ``P`` with free parameters set (``bw_travel`` scales ``bw_beta``, ``bw_gamma``)."""
    kw = {k: float(v) for k, v in values.items() if k != BW_TRAVEL}
    if BW_TRAVEL in values:
        s = float(P.bw_A) / float(values[BW_TRAVEL])
        share = P.bw_beta / (P.bw_beta + P.bw_gamma)
        kw["bw_beta"], kw["bw_gamma"] = share * s, (1.0 - share) * s
    return dataclasses.replace(P, **kw)


def solve_k_contract(P: RigParameters, value: float = 0.25, *, quick: bool = True,
                     seed: int = SEED, lo: float = 0.02, hi: float = 5.0) -> RigParameters:
    """Rig ``P`` with ``k_contract`` [N/mm] such that the contraction row equals ``value``.

    ``P`` itself when it meets the row within :data:`CONTRACTION_TOL` (so a calibration
    starts from its prior as given); else brentq on ``lo .. hi`` N/mm (the row is monotone in
    the rubber's stiffness). ValueError when no ``k_contract`` there meets it (the rest of the
    rig cannot reach ``value``).
    """
    from scipy.optimize import brentq

    def f(k: float) -> float:
        Pk = dataclasses.replace(P, k_contract=float(k))
        return Context(Pk, quick=quick, seed=seed).value(CONTRACTION) - value

    if abs(f(P.k_contract)) <= CONTRACTION_TOL:
        return P
    f_lo, f_hi = f(lo), f(hi)
    if not (math.isfinite(f_lo) and math.isfinite(f_hi)) or f_lo * f_hi > 0.0:
        raise ValueError(f"k_contract: no value in {lo:g} .. {hi:g} N/mm gives the contraction "
                         f"rate {value:g} on this rig")
    k = brentq(f, lo, hi, xtol=1e-5, rtol=1e-6)
    return dataclasses.replace(P, k_contract=float(k))


def target_value(ctx: Context, target_row: str) -> float:
    """Return the project value of a target's row in ``ctx`` (NaN if it gave none)."""
    if _is_row(target_row):
        return ctx.value(target_row)
    v = float(QUANTITIES[target_row][4](ctx))
    return v if math.isfinite(v) else math.nan


def measure_targets(targets: Sequence[Target | str], params: RigParameters | None = None, *,
                    quick: bool = True, seed: int = SEED) -> dict[str, float]:
    """Project values ``{name: value}`` of targets (or row ids) on one rig, in one context.

    With row ids the result is a ``targets=`` mapping for :func:`calibrate_twin` (a hidden
    rig's values).
    """
    ctx = Context(params, quick=quick, seed=seed)
    out = {}
    for t in targets:
        name, rid = (t.name, t.row) if isinstance(t, Target) else (str(t), str(t))
        if not _known(rid):
            raise ValueError(f"targets: unknown row {rid!r}")
        out[name] = target_value(ctx, rid)
    return out


def as_targets(targets: Sequence[Target] | Mapping[str, float]) -> tuple[Target, ...]:
    """Return targets from :class:`Target` objects, or from ``{row id: value}``.

    A mapping's targets take the weight and band of the :data:`DEFAULT_TARGETS` entry of
    their row (else 1 and 1.5). ValueError for anything else, or two targets of one name.
    """
    if isinstance(targets, Mapping):
        w = {t.row: t for t in DEFAULT_TARGETS}
        out = tuple(Target(k, w[k].weight if k in w else 1.0, value=v,
                           band=w[k].band if k in w else 1.5,
                           why=(w[k].why if k in w else "")) for k, v in targets.items())
    elif isinstance(targets, Sequence) and not isinstance(targets, str) and all(
            isinstance(t, Target) for t in targets):
        out = tuple(targets)
    else:
        raise ValueError(f"targets must be a sequence of Target or a mapping row -> value, "
                         f"got {targets!r}")
    if not out:
        raise ValueError("targets must not be empty")
    names = [t.name for t in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"targets: names {dup} appear twice (give distinct name=)")
    return out

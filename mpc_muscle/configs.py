"""Controller configurations as frozen, validated data: the one source of the thesis settings.

A :class:`ControllerConfig` names a controller kind, its constructor settings (plain data),
its sampling period, the valves it needs and the catalogue model it predicts with.
:data:`THESIS` holds the thesis's configurations (chapter 5) under the names every front end
uses -- ``mpc-muscle compare --controllers``, ``simulate --controller``, ``sweep --grid
controller=...``, ``export``, the studies and the fault campaign -- so "the thesis defaults"
exist once. :func:`resolve` accepts those names (any case) and the controller kinds
(``mpc``, ``pi`` ...: the kind's thesis configuration).

Nominal models are the catalogue's, in deviation variables about the operating point each
catalogue entry records (``[model.operating_point]``; 95 mm for G2-G4,
:data:`NOMINAL_Y_OP`), loaded by :func:`nominal` exactly as ``mm.catalog.load(name)`` does.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ._validate import finite_float, one_of, positive_int

__all__ = ["KINDS", "NOMINAL_Y_OP", "THESIS", "ControllerConfig", "nominal", "resolve",
           "suggestions"]

#: operating point [mm] the catalogue records for G2-G4 (the no-load point of the thesis
#: experiments; ``models/thesis-g3.toml``); kept as a name for the studies' tables
NOMINAL_Y_OP = 95.0
#: relay thresholds r -/+ RELAY_BAND [mm]; the thesis gives no value (assumption, section 5.8)
RELAY_BAND = 2.0

#: kind -> (constructor keywords it accepts, needs a model, valves); typed here so that the
#: cheap checks import no controller, held equal to the constructors' signatures by
#: tests/test_configs.py
KINDS: dict[str, tuple[frozenset[str], bool, str]] = {
    "pi": (frozenset({"kp", "ki", "u_min", "u_max", "anti_windup"}), False, "proportional"),
    "mrac": (frozenset({"lam", "eps", "min_gain", "ref_pole", "u_min", "u_max", "adapt",
                        "b1_min"}), True, "proportional"),
    "one-point": (frozenset({"Hp", "Tref", "u_min", "u_max"}), True, "proportional"),
    "mpc": (frozenset({"Hp", "Hu", "Q", "R", "u_min", "u_max", "constrained", "solver",
                       "du_min", "du_max", "y_min", "y_max", "soft_weight", "disturbance",
                       "disturbance_gain", "solver_settings"}), True, "proportional"),
    "ampc": (frozenset({"Hp", "Hu", "Q", "R", "u_min", "u_max", "constrained", "solver",
                        "du_min", "du_max", "y_min", "y_max", "soft_weight", "disturbance",
                        "disturbance_gain", "solver_settings"}), True, "proportional"),
    "relay": (frozenset({"band", "three_state"}), False, "onoff"),
    "predictive-onoff": (frozenset({"horizon", "keep", "method", "switch_penalty",
                                    "supply_penalty"}), True, "onoff"),
}


def nominal(name: str, y_op: float | None = None) -> Any:
    """Catalogue model ``name`` about ``y_op`` [mm] (default: the entry's operating point).

    ``mm.catalog.load(name, y_op)`` with the printed G2's instability warning silenced
    (deviation 3); ``y_op=0`` gives the printed model read literally.
    """
    from . import catalog

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the printed G2 is unstable (deviation 3)
        return catalog.load(name, y_op=y_op)


@dataclass(frozen=True)
class ControllerConfig:
    """One controller with its settings (SPEC sections 6, 11), validated on construction.

    Attributes
    ----------
    name : str
        Configuration name (CLI, JSON, CSV), e.g. ``"MPC"``.
    kind : str
        Controller kind, a key of :data:`KINDS`.
    Ts : float
        Sampling period [s] (the controller's, and the rig's unless a plant says otherwise).
    params : tuple of (str, value)
        Constructor keywords (plain data), e.g. ``(("Hp", 5), ("R", 0.1))``.
    model : str or None
        Catalogue model the controller predicts with (kinds that need one).
    valves : str
        ``"proportional"`` or ``"onoff"`` (default: the kind's).
    label : str
        Human-readable description with the thesis settings.
    source : str
        Thesis section / table.
    """

    name: str
    kind: str
    Ts: float
    params: tuple[tuple[str, Any], ...] = ()
    model: str | None = None
    valves: str = ""
    label: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        one_of("kind", self.kind, sorted(KINDS))
        allowed, needs_model, valves = KINDS[self.kind]
        if not (isinstance(self.Ts, (int, float)) and math.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"Ts must be a number > 0 [s], got {self.Ts!r}")
        params = dict(self.params)
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise ValueError(f"{self.name}: unknown {self.kind} settings {unknown}; allowed: "
                             f"{sorted(allowed)}")
        if needs_model and not isinstance(self.model, str):
            raise ValueError(f"{self.name}: kind {self.kind!r} needs a catalogue model name, "
                             f"got {self.model!r}")
        object.__setattr__(self, "params", tuple(sorted(params.items())))
        object.__setattr__(self, "valves", self.valves or valves)
        one_of("valves", self.valves, ("proportional", "onoff"))
        if not self.label:
            object.__setattr__(self, "label", self.name)

    @property
    def settings(self) -> dict[str, Any]:
        """The constructor keywords as a dict (a copy)."""
        return dict(self.params)

    def with_params(self, name: str | None = None, **changes: Any) -> ControllerConfig:
        """Return a copy with some settings changed (``model=``, ``Ts=``, ``valves=`` too)."""
        top = {k: changes.pop(k) for k in ("model", "Ts", "valves") if k in changes}
        return dataclasses.replace(self, name=name or self.name,
                                   params=tuple({**self.settings, **changes}.items()), **top)

    def build(self, y_op: float | None = None) -> Any:
        """Build the controller; its nominal model about ``y_op`` [mm] (default: catalogue's)."""
        from . import controllers as c

        kw = self.settings
        if self.kind == "pi":
            return c.PI(Ts=self.Ts, **kw)
        if self.kind == "relay":
            band = kw.pop("band", RELAY_BAND)
            return c.RelayOnOff(tuple(band) if isinstance(band, list) else band, Ts=self.Ts,
                                **kw)
        model = nominal(str(self.model), y_op)
        if abs(float(model.Ts) - self.Ts) > 1e-12 * self.Ts:
            raise ValueError(f"{self.name}: Ts = {self.Ts:g} s but model {self.model!r} has "
                             f"Ts = {model.Ts:g} s")
        cls = {"mpc": c.MPC, "ampc": c.AdaptiveMPC, "one-point": c.OneCoincidentMPC,
               "mrac": c.MRAC, "predictive-onoff": c.PredictiveOnOff}[self.kind]
        return cls(model, **kw)

    def check(self, model_Ts: Callable[[str], float] | None = None) -> None:
        """Check the settings' types and ranges and the model, building nothing (cheap).

        Horizons are integers >= 1 (``Hu <= Hp``), weights numbers >= 0 (or one per step),
        bounds finite with ``u_min < u_max``, the solver a known name, flags booleans; the
        model a catalogue entry sampled at this configuration's ``Ts`` (``model_Ts(name)``
        [s], default: the catalogue entry's). ``ValueError`` naming the setting. The
        constructor (:meth:`build`) checks the rest.
        """
        from ._validate import input_bounds

        kw = self.settings
        for key, value in kw.items():
            rule = _SETTING_CHECKS.get(key)
            if rule is not None and not (value is None and key in _OPTIONAL):
                rule(key, value)
        if isinstance(kw.get("Hu"), int) and isinstance(kw.get("Hp"), int):
            positive_int("Hu", kw["Hu"], maximum=kw["Hp"])
        if self.kind in ("mpc", "ampc", "one-point", "pi", "mrac"):
            input_bounds(kw.get("u_min", -10.0), kw.get("u_max", 10.0))
        if self.model is not None and KINDS[self.kind][1]:
            from . import catalog

            Ts = catalog.entry(self.model).Ts if model_Ts is None else model_Ts(self.model)
            if abs(float(Ts) - self.Ts) > 1e-12 * self.Ts:
                raise ValueError(f"{self.name}: Ts = {self.Ts:g} s but model {self.model!r} "
                                 f"has Ts = {Ts:g} s")

    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON-able) of this configuration."""
        return {"name": self.name, "kind": self.kind, "Ts": self.Ts, "model": self.model,
                "valves": self.valves, **self.settings}


def _weights(name: str, value: Any) -> None:
    from .qp.condensing import weights

    if isinstance(value, (str, bytes, bool)) or (
            isinstance(value, (list, tuple)) and any(isinstance(v, (str, bytes, bool))
                                                     for v in value)):
        raise ValueError(f"{name} must be a weight >= 0 or a list of them (one per step), "
                         f"got {value!r}")
    try:
        weights(name, value, max(1, len(value)) if isinstance(value, (list, tuple)) else 1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a weight >= 0 or a list of them (one per step), "
                         f"got {value!r}") from None


def _flag(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")


def _text(name: str, value: Any) -> None:
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a name (a string), got {value!r}")


def _solver(name: str, value: Any) -> None:
    from .qp.backend import parse_solver

    parse_solver(value)


def _real(unit: str, lo: float = -math.inf) -> Any:
    def rule(name: str, value: Any) -> None:
        if isinstance(value, (bool, str, bytes)):
            raise ValueError(f"{name} must be a real number [{unit}], got {value!r}")
        finite_float(name, value, unit, lo=lo)
    return rule


#: cheap checks (types, ranges) of the settings every kind shares, by name
_SETTING_CHECKS: dict[str, Any] = {
    "Hp": positive_int, "Hu": positive_int, "horizon": positive_int,
    "Q": _weights, "R": _weights,
    "kp": _real("V/mm", 0.0), "ki": _real("V/(mm s)", 0.0), "Tref": _real("s", 0.0),
    "u_min": _real("V"), "u_max": _real("V"), "du_min": _real("V"), "du_max": _real("V"),
    "y_min": _real("mm"), "y_max": _real("mm"),
    "switch_penalty": _real("-", 0.0), "supply_penalty": _real("-", 0.0),
    "constrained": _flag, "three_state": _flag, "disturbance": _flag, "adapt": _flag,
    "solver": _solver, "method": _text, "keep": _text, "anti_windup": _text,
}
#: settings for which None means "the default" (or "none")
_OPTIONAL = frozenset({"Hu", "du_min", "du_max", "y_min", "y_max"})


def _thesis() -> dict[str, ControllerConfig]:
    C = ControllerConfig
    confs = (
        C("PI", "pi", 0.01, (("kp", 0.65), ("ki", 12.12)),
          label="PI, Kp 0.65, Ki 12.12, Ts 0.01 s", source="5.2, Table 5.2"),
        # the same PI at the model-based controllers' 0.1 s: the thesis ran it to compare
        # with MRAC and MPC (5.2.1: at 0.1 s it 'cannot make the muscle displacement track')
        C("PI-Ts0.1", "pi", 0.1, (("kp", 0.65), ("ki", 12.12)),
          label="PI, Kp 0.65, Ki 12.12, Ts 0.1 s (the rate of MPC, AMPC and On/Off)",
          source="5.2.1, Fig. 5.3"),
        C("PI-retuned", "pi", 0.01, (("kp", 1.363), ("ki", 0.431)),
          label="PI retuned for 3.5 kg, Kp 1.363, Ki 0.431, Ts 0.01 s", source="5.2, Fig. 5.5"),
        C("MRAC", "mrac", 0.01, (), "thesis-g2",
          label="MRAC projection algorithm, G2 initial, Ts 0.01 s", source="5.3"),
        # the printed G2 is unstable (a pole at 1.31): the one-point MPC predicts with G2
        # identified on the twin by the thesis's procedure (mpc_muscle.thesis.twin_models)
        C("MPC-1pt", "one-point", 0.01, (("Hp", 4),), "twin-g2",
          label="MPC one coincident point, G2 identified on the twin (twin-g2), Hp 4, Ts 0.01 s",
          source="5.4, Table 5.1, 5.2"),
        # Hu None: the control horizon follows Hp (all points coincident, section 5.6)
        C("MPC", "mpc", 0.1, (("Hp", 5), ("Hu", None), ("Q", 1.0), ("R", 0.1)), "thesis-g3",
          label="MPC 5 coincident points, G3, Hp Hu 5, Q 1, R 0.1, Ts 0.1 s", source="5.6"),
        C("AMPC", "ampc", 0.1, (("Hp", 5), ("Hu", None), ("Q", 1.0), ("R", 0.1)), "thesis-g3",
          label="adaptive MPC (RLS), G3 initial, Hp Hu 5, Q 1, R 0.1, Ts 0.1 s",
          source="5.5, 5.6.4"),
        C("OnOff-relay", "relay", 0.1, (("band", RELAY_BAND),),
          label=f"On/Off relay, thresholds r -/+ {RELAY_BAND:g} mm, Ts 0.1 s",
          source="5.8, Table 5.4"),
        C("OnOff-pred", "predictive-onoff", 0.1, (("horizon", 4), ("method", "bnb")),
          "thesis-g4", label="predictive On/Off, G4, P 4, Keep holds, Ts 0.1 s",
          source="5.8, Table 5.4"),
        # the Bouc-Wen hybrid identified on the twin by the thesis's procedure: Table 5.3's
        # printed parameters make the forward difference of Eq. 4.24 diverge for the
        # one-sample changes the rig's muscle makes (> 12 mm at Ts 0.1 s)
        C("OnOff-pred-BW", "predictive-onoff", 0.1, (("horizon", 4), ("method", "bnb")),
          "twin-g4-bw", label="predictive On/Off, G4 + Bouc-Wen identified on the twin "
          "(twin-g4-bw), P 4, Ts 0.1 s", source="5.8, Eq. 5.58, Table 5.3"),
    )
    return {c.name: c for c in confs}


#: the thesis configurations, by name (``compare`` runs all but MRAC)
THESIS: dict[str, ControllerConfig] = _thesis()
#: kind -> name of its thesis configuration
KIND_DEFAULT = {"pi": "PI", "mrac": "MRAC", "one-point": "MPC-1pt", "mpc": "MPC",
                "ampc": "AMPC", "relay": "OnOff-relay", "predictive-onoff": "OnOff-pred"}


def resolve(name: str | ControllerConfig, **changes: Any) -> ControllerConfig:
    """Return the configuration called ``name``, with ``changes`` applied.

    ``name`` is a :data:`THESIS` name in any case, or a kind of :data:`KINDS`; ``ValueError``
    listing the names if unknown.
    """
    if isinstance(name, ControllerConfig):
        return name.with_params(**changes) if changes else name
    if not isinstance(name, str):
        raise ValueError(f"controller must be a configuration name, got {name!r}")
    low = {k.lower(): k for k in THESIS}
    key = low.get(name.lower()) or KIND_DEFAULT.get(name.lower())
    if key is None:
        near = suggestions(name)
        hint = f"did you mean {' or '.join(near)}? " if near else ""
        raise ValueError(f"unknown controller {name!r}; {hint}choose from {', '.join(THESIS)} "
                         f"(or a kind: {', '.join(KINDS)})")
    conf = THESIS[key]
    return conf.with_params(**changes) if changes else conf


def suggestions(name: Any, n: int = 3) -> list[str]:
    """Return up to ``n`` configuration names or kinds close to the unknown ``name``.

    :func:`difflib.get_close_matches` over the :data:`THESIS` names and the :data:`KINDS`,
    in any case, with ``_`` and spaces read as ``-``
    (``predictive_onoff`` -> ``predictive-onoff``, ``"OnOff pred"`` -> ``OnOff-pred``).
    """
    import difflib

    if not isinstance(name, str):
        return []
    names = {c.lower(): c for c in [*KINDS, *THESIS]}
    key = re.sub(r"[_\s]+", "-", name.strip()).lower()
    return [names[k] for k in difflib.get_close_matches(key, list(names), n=n, cutoff=0.6)]


def settings_of(config: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword settings of a plain-data controller section (``kind`` and ``name`` removed)."""
    return {k: v for k, v in config.items() if k not in ("kind", "name")}

"""Sweep configurations as plain data: axes, thesis defaults, validation, object building.

A configuration is plain data (so it pickles and is rebuilt in any worker)::

    {"controller": {"kind": "mpc", "model": "thesis-g3", "Hp": 5, "Hu": 5, "Q": 1.0, "R": 0.1},
     "plant": {"kind": "rig", "load_kg": 3.5, "Ts": 0.1},
     "reference": {"kind": "sine", "frequency": 0.2},
     "duration": 30.0, "seed": 0, "skip": 0.0}

:func:`normalize` fills in the thesis defaults and checks the keys, :func:`build` makes the
plant, controller and reference of one configuration, :func:`config_row` is its columns in the
tidy CSV. Grids of configurations: :mod:`~.grid`; the cheap checks before a sweep runs:
:mod:`~.checks`.
"""

from __future__ import annotations

import copy
import json
import re
import warnings
from collections.abc import Mapping
from typing import Any

from .._validate import one_of
from ..metrics import metric_keys
from ..references import REFERENCE_KINDS, thesis_offset

__all__ = ["ALIASES", "CONTROLLER_DEFAULTS", "METRIC_COLUMNS", "RESULT_COLUMNS", "SECTIONS",
           "TIMING_COLUMNS", "TOP_LEVEL", "build", "build_reference", "config_row",
           "default_config", "default_skip", "flatten", "normalize", "parse_literal"]

#: columns that measure time on the machine and so differ between otherwise identical runs
TIMING_COLUMNS = ("wall_time", *metric_keys("timing"))

#: metric columns, in the order of :meth:`~mpc_muscle.sim.Run.metrics` (the one table,
#: :data:`mpc_muscle.metrics.METRICS`)
METRIC_COLUMNS = metric_keys()

#: columns of a row that are results, not the configuration
RESULT_COLUMNS = ("index", "status", *METRIC_COLUMNS, "wall_time", "error")

SECTIONS = ("controller", "plant", "reference")
TOP_LEVEL = ("duration", "seed", "skip", "label")

#: short axis names accepted by :func:`grid` and ``--grid`` -> (section, key); any other
#: parameter is given with its dotted path, e.g. ``controller.du_max`` or ``plant.noise_std``
ALIASES: dict[str, tuple[str | None, str]] = {
    "controller": ("controller", "kind"),
    "model": ("controller", "model"),
    "Hp": ("controller", "Hp"),
    "Hu": ("controller", "Hu"),
    "Q": ("controller", "Q"),
    "R": ("controller", "R"),
    "solver": ("controller", "solver"),
    "constrained": ("controller", "constrained"),
    "kp": ("controller", "kp"),
    "ki": ("controller", "ki"),
    "Tref": ("controller", "Tref"),
    "horizon": ("controller", "horizon"),
    "method": ("controller", "method"),
    "band": ("controller", "band"),
    "plant": ("plant", "kind"),
    "load": ("plant", "load_kg"),
    "load_kg": ("plant", "load_kg"),
    "Ts": ("plant", "Ts"),
    "valves": ("plant", "valves"),
    "supply_pressure": ("plant", "supply_pressure"),
    "noise_std": ("plant", "noise_std"),
    "reference": ("reference", "kind"),
    "offset": ("reference", "offset"),
    "amplitude": ("reference", "amplitude"),
    "frequency": ("reference", "frequency"),
    "phase": ("reference", "phase"),
    "duration": (None, "duration"),
    "seed": (None, "seed"),
    "skip": (None, "skip"),
    "label": (None, "label"),
}

def _controller_defaults() -> dict[str, dict[str, Any]]:
    """Return kind -> the settings of its thesis configuration (:mod:`mpc_muscle.configs`)."""
    from ..configs import KIND_DEFAULT, THESIS

    out = {}
    for kind, name in KIND_DEFAULT.items():
        c = THESIS[name]
        out[kind] = {**({"model": c.model} if c.model else {}), **c.settings}
    return out


#: the settings each controller kind gets by default: its thesis configuration's, from the
#: one table of :data:`mpc_muscle.configs.THESIS` (the same as ``compare``)
CONTROLLER_DEFAULTS: dict[str, dict[str, Any]] = _controller_defaults()
PLANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "rig": {"load_kg": 0.0},
    "model": {"model": "thesis-g3"},
}
REFERENCE_DEFAULTS: dict[str, dict[str, Any]] = {
    "sine": {"offset": None, "amplitude": 25.0, "frequency": 0.2, "phase": 0.0},
    **{k: {} for k in REFERENCE_KINDS if k != "sine"},
}


# -- configurations --------------------------------------------------------------------------
def default_config() -> dict[str, Any]:
    """Return the base configuration: thesis MPC on the virtual rig, thesis sine, 30 s, seed 0."""
    return {"controller": {"kind": "mpc"}, "plant": {"kind": "rig"},
            "reference": {"kind": "sine"}, "duration": 30.0, "seed": 0}


def normalize(config: Mapping[str, Any]) -> dict[str, Any]:
    """Return a complete copy of ``config``: kinds and thesis defaults filled in, keys checked.

    The sine offset ``None`` becomes 95 mm without load and 75 mm under load; the rig's valves
    default to ``"onoff"`` for the On/Off controllers, else ``"proportional"``; ``skip``
    (default 0) ``None`` becomes :func:`default_skip` of the duration.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"a configuration must be a dict, got {type(config).__name__}")
    unknown = set(config) - set(SECTIONS) - set(TOP_LEVEL)
    if unknown:
        raise ValueError(f"unknown configuration keys {sorted(unknown)}; allowed: "
                         f"{list(SECTIONS) + list(TOP_LEVEL)}")
    from ..configs import resolve

    cfg: dict[str, Any] = {}
    sec = config.get("controller") or {}
    if not isinstance(sec, Mapping):
        raise ValueError(f"controller must be a dict with a 'kind', got {sec!r}")
    # the controller: a configuration name or a kind, validated by its frozen configuration
    conf = resolve(sec.get("kind", "mpc"), **{k: copy.deepcopy(v) for k, v in sec.items()
                                              if k not in ("kind", "name")})
    cfg["controller"] = {"kind": conf.kind, "name": conf.name,
                         **({"model": conf.model} if conf.model else {}), **conf.settings}
    for section, table, default_kind in (("plant", PLANT_DEFAULTS, "rig"),
                                         ("reference", REFERENCE_DEFAULTS, "sine")):
        sec = config.get(section) or {}
        if not isinstance(sec, Mapping):
            raise ValueError(f"{section} must be a dict with a 'kind', got {sec!r}")
        kind = sec.get("kind", default_kind)
        one_of(f"{section} kind", kind, sorted(table))
        cfg[section] = {"kind": kind, **table[kind],
                        **{k: copy.deepcopy(v) for k, v in sec.items() if k != "kind"}}
    plant, ref = cfg["plant"], cfg["reference"]
    if plant["kind"] == "rig":
        plant.setdefault("valves", conf.valves)
        plant.setdefault("Ts", conf.Ts)
    if ref["kind"] == "sine" and ref.get("offset") is None:
        ref["offset"] = thesis_offset(float(plant.get("load_kg", 0.0) or 0.0))
    cfg["duration"] = config.get("duration", 30.0)
    cfg["seed"] = config.get("seed", 0)
    cfg["skip"] = config.get("skip", 0.0)
    if cfg["skip"] is None:          # the default window of compare and simulate
        d = cfg["duration"]
        cfg["skip"] = (default_skip(d) if isinstance(d, (int, float)) and not isinstance(d, bool)
                       else 0.0)
    if "label" in config:
        cfg["label"] = config["label"]
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return cfg


def default_skip(duration: float) -> float:
    """Return the start-up left out of the metrics [s]: ``min(5, duration / 2)``.

    The window of ``mpc-muscle compare`` and ``simulate``, so that a sweep's numbers are theirs.
    """
    return min(5.0, float(duration) / 2.0)


def _model(name: Any) -> Any:
    from .. import catalog

    if not isinstance(name, str):
        raise ValueError(f"model must be a catalogue name (see `mpc-muscle models`), got "
                         f"{name!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unstable catalogue models warn on load
        return catalog.load(name)


def _build_plant(p: dict[str, Any], seed: int) -> Any:
    from ..rig import ModelPlant, VirtualRig

    kw = {k: v for k, v in p.items() if k != "kind"}
    if p["kind"] == "rig":
        return VirtualRig(**kw, seed=seed)
    return ModelPlant(_model(kw.pop("model")), **kw, seed=seed)


def _build_controller(c: dict[str, Any], Ts: float) -> Any:
    from ..configs import resolve

    conf = resolve(c["name"], **{k: v for k, v in c.items() if k not in ("kind", "name")})
    if conf.kind in ("pi", "relay") and abs(conf.Ts - Ts) > 1e-12 * Ts:
        conf = conf.with_params(Ts=Ts)         # model-free: it runs at the plant's period
    return conf.build()


def build_reference(r: dict[str, Any]) -> Any:
    """Return the reference of a normalised reference section (``kind`` and its keywords)."""
    from ..references import make_reference

    return make_reference(r["kind"], **{k: v for k, v in r.items() if k != "kind"})


def build(config: Mapping[str, Any]) -> tuple[Any, Any, Any, float, int]:
    """Objects of one configuration: ``(plant, controller, reference, duration [s], seed)``.

    Controller kinds: ``mpc`` (:class:`~mpc_muscle.MPC`), ``ampc``
    (:class:`~mpc_muscle.AdaptiveMPC`), ``one-point`` (:class:`~mpc_muscle.OneCoincidentMPC`),
    ``pi``, ``mrac``, ``predictive-onoff``, ``relay``; other keys are the constructor's
    keywords, ``model`` a catalogue name, and PI / relay take the plant's ``Ts`` unless given.
    Plant kinds: ``rig`` (:class:`~mpc_muscle.VirtualRig` keywords) and ``model``
    (:class:`~mpc_muscle.ModelPlant` of a catalogue ``model``). Reference kinds: ``sine``,
    ``rectangle``, ``step``, ``staircase``, ``prbs``, ``constant`` (the
    :mod:`~mpc_muscle.references` classes' keywords) and ``csv`` (``path``, ``time``,
    ``column``).
    """
    cfg = normalize(config)
    plant = _build_plant(cfg["plant"], cfg["seed"])
    controller = _build_controller(cfg["controller"], float(plant.Ts))
    reference = build_reference(cfg["reference"])
    return plant, controller, reference, float(cfg["duration"]), int(cfg["seed"])


def flatten(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Return a configuration as one flat row: ``controller.Hp``, ``plant.load_kg``, ..."""
    row: dict[str, Any] = {}
    for section in SECTIONS:
        sec = cfg.get(section)
        if isinstance(sec, Mapping):
            for k, v in sec.items():
                row[f"{section}.{k}"] = v
        elif sec is not None:
            row[section] = sec
    for k, v in cfg.items():
        if k not in SECTIONS:
            row[k] = v
    return row


def config_row(config: Any) -> dict[str, Any]:
    """Return the configuration columns of ``config``'s row: :func:`flatten` of it normalised.

    A configuration that does not normalise is flattened as given (a non-dict: its ``repr``
    under ``config``), so that its error row still says what it was.
    """
    try:
        return flatten(normalize(config))
    except Exception:  # its error is the row's; here only its columns
        return flatten(config) if isinstance(config, Mapping) else {"config": repr(config)}


_INT = re.compile(r"[+-]?\d+")


def parse_literal(s: str, containers: str = "[", strict: bool = True) -> Any:
    """Return the number, JSON container or plain string that the text ``s`` spells.

    An ``int`` for an integer literal, else a ``float`` when ``float`` reads it; text opening
    with one of ``containers`` is read as JSON: when that fails, ``strict`` raises
    ``ValueError`` and otherwise ``s`` comes back as it is. Anything else stays the string.
    The grid values of :func:`parse_grid` and the cells of :func:`~.tidy.read_csv` are read so.
    """
    if _INT.fullmatch(s):
        return int(s)
    try:
        return float(s)
    except ValueError:
        pass
    if s.startswith(tuple(containers)):
        try:
            return json.loads(s)
        except ValueError:
            if strict:
                raise ValueError(f"bad list value {s!r} (write it as JSON, e.g. "
                                 "[1,1,2])") from None
    return s

"""Sweep configurations as plain data: axes, thesis defaults, validation, object building.

A configuration is plain data (so it pickles and is rebuilt in any worker)::

    {"controller": {"kind": "mpc", "model": "thesis-g3", "Hp": 5, "Hu": 5, "Q": 1.0, "R": 0.1},
     "plant": {"kind": "rig", "load_kg": 3.5, "Ts": 0.1},
     "reference": {"kind": "sine", "frequency": 0.2},
     "duration": 30.0, "seed": 0, "skip": 0.0}

:func:`grid` builds the cartesian product of a few axes over a base configuration,
:func:`normalize` fills in the thesis defaults and checks the keys, :func:`build` makes the
plant, controller and reference of one configuration.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ..references import REFERENCE_KINDS, thesis_offset

__all__ = ["ALIASES", "CONTROLLER_DEFAULTS", "METRIC_COLUMNS", "SECTIONS", "TIMING_COLUMNS",
           "TOP_LEVEL", "build", "check", "default_config",
           "default_skip", "flatten", "grid", "normalize", "parse_grid", "parse_literal"]

#: columns that measure time on the machine and so differ between otherwise identical runs
TIMING_COLUMNS = ("wall_time", "step_time_median", "step_time_p99")

#: metric columns, in the order of :meth:`~mpc_muscle.sim.Run.metrics`
METRIC_COLUMNS = ("mean_abs_error", "max_abs_error", "rms_error", "supply_time", "switches",
                  "step_time_median", "step_time_p99", "fallbacks")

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


def _axis_path(name: str) -> tuple[str | None, str]:
    if name in ALIASES:
        return ALIASES[name]
    if "." in name:
        section, key = name.split(".", 1)
        if section in SECTIONS and key:
            return section, key
    raise ValueError(f"unknown sweep axis {name!r}: use one of {sorted(ALIASES)} or a dotted "
                     f"path such as 'controller.du_max', 'plant.noise_std', "
                     f"'reference.amplitude'")


def grid(base: Mapping[str, Any] | None = None, **axes: Any) -> list[dict[str, Any]]:
    """Cartesian product of ``axes`` over ``base``: one configuration per grid point.

    Parameters
    ----------
    base : dict, optional
        Configuration every point starts from (default :func:`default_config`).
    **axes : sequence or scalar
        Axis name -> values. Names are the short aliases of :data:`ALIASES` (``Hp``, ``R``,
        ``load`` [kg], ``frequency`` [Hz], ``controller`` (kind), ``seed`` ...) or dotted
        paths (``controller.du_max``). A scalar (or a string) is a one-value axis.

    Returns
    -------
    list of dict
        ``prod(len(values))`` configurations; the last axis varies fastest. A kind axis
        (``controller``, ``plant``, ``reference``) starts its section afresh, so parameters of
        the base's kind do not leak into another kind.

    Examples
    --------
    >>> len(grid(Hp=[4, 5, 6], R=[0.01, 0.1, 1.0], load=[0.0, 3.5]))
    18
    """
    base_cfg = default_config() if base is None else copy.deepcopy(dict(base))
    names = list(axes)
    paths = {name: _axis_path(name) for name in names}
    # kinds are applied first at every point so that they start their section afresh
    apply_order = sorted(range(len(names)), key=lambda i: paths[names[i]][1] != "kind")
    values = []
    for n in names:
        v = axes[n]
        if isinstance(v, (str, bytes)) or not isinstance(v, Iterable):
            v = [v]
        v = list(v)
        if not v:
            raise ValueError(f"sweep axis {n!r} has no values")
        values.append(v)
    out = []
    for point in itertools.product(*values):
        cfg = copy.deepcopy(base_cfg)
        for i in apply_order:
            section, key = paths[names[i]]
            v = copy.deepcopy(point[i])
            if section is None:
                cfg[key] = v
                continue
            sec = dict(cfg.get(section) or {})
            if key == "kind" and sec.get("kind") != v:
                sec = {}
            sec[key] = v
            cfg[section] = sec
        out.append(cfg)
    return out


def normalize(config: Mapping[str, Any]) -> dict[str, Any]:
    """Return a complete copy of ``config``: kinds and thesis defaults filled in, keys checked.

    The sine offset ``None`` becomes 95 mm without load and 75 mm under load; the rig's valves
    default to ``"onoff"`` for the On/Off controllers, else ``"proportional"``.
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
        if kind not in table:
            raise ValueError(f"{section} kind must be one of {sorted(table)}, got {kind!r}")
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


def _number(cfg: Mapping[str, Any], key: str) -> float:
    v = cfg[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{key} must be a finite number [s], got {v!r}")
    return float(v)


def check(config: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``normalize(config)`` once its plant and controller build; ``ValueError`` if not.

    What a sweep checks of every configuration before it runs any: the keys and settings,
    ``duration`` > 0 and 0 <= ``skip`` < ``duration`` [s], the plant and the controller built
    (e.g. ``Hp='x'`` fails here), the controller's period equal to the plant's, the reference
    built (a CSV reference: its file present, not read). Only the simulation (and reading a
    CSV reference) is left to the run.
    """
    from pathlib import Path

    cfg = normalize(config)
    duration, skip = _number(cfg, "duration"), _number(cfg, "skip")
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration:g}")
    if not 0 <= skip < duration:
        raise ValueError(f"skip must be >= 0 s and below the duration {duration:g} s, "
                         f"got {skip:g}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unstable catalogue models warn on load
            plant = _build_plant(cfg["plant"], cfg["seed"])
            controller = _build_controller(cfg["controller"], float(plant.Ts))
    except Exception as exc:  # e.g. a TypeError of a setting of the wrong type: a bad value
        if isinstance(exc, ValueError):
            raise
        raise ValueError(f"{type(exc).__name__}: {exc}") from None
    Ts, cts = float(plant.Ts), getattr(controller, "Ts", None)
    if cts is not None and abs(float(cts) - Ts) > 1e-12 * Ts:
        raise ValueError(f"controller {cfg['controller']['name']} runs at Ts = {float(cts):g} s "
                         f"but the plant at Ts = {Ts:g} s")
    ref = cfg["reference"]
    if ref["kind"] != "csv":
        _build_reference(ref)
    elif not Path(str(ref.get("path", ""))).exists():  # not read here: it may be a FIFO
        raise ValueError(f"reference.path: no such file {str(ref.get('path', ''))!r}")
    return cfg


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


def _build_reference(r: dict[str, Any]) -> Any:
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
    reference = _build_reference(cfg["reference"])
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


_INT = re.compile(r"[+-]?\d+")


def _split_top(s: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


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


def _value(s: str) -> Any:
    low = s.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    return parse_literal(s)


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    """``["Hp=4,5,6", "R=0.01,0.1"]`` -> ``{"Hp": [4, 5, 6], "R": [0.01, 0.1]}``.

    Values are ints, floats, ``true``/``false``, ``none``, JSON lists (``Q=[1,1,2],[1,1,1]``)
    or strings; the names are checked against :data:`ALIASES` / dotted paths.
    """
    axes: dict[str, list[Any]] = {}
    for spec in specs:
        name, sep, vals = spec.partition("=")
        name = name.strip()
        if not sep or not name or not vals.strip():
            raise ValueError(f"bad --grid item {spec!r}: write NAME=V1,V2,... "
                             f"(e.g. Hp=4,5,6)")
        _axis_path(name)
        if name in axes:
            raise ValueError(f"--grid axis {name!r} given twice")
        axes[name] = [_value(v) for v in _split_top(vals)]
    return axes

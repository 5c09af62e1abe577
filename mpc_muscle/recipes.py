"""A run's recipe: everything that determines it, as JSON data :func:`decode` rebuilds it from.

:func:`~mpc_muscle.sim.simulate` (and :func:`~mpc_muscle.record.record`) store in
``run.config["recipe"]`` everything that determines the run, as plain JSON data: the plant
with every constructor argument (a virtual rig's load, valves, supply pressure, seed and all
of its :class:`~mpc_muscle.rig.RigParameters`), the controller with its settings and its
model (a catalogue model by name and operating point ``y_op`` / ``u_op``, with the full model
beside it to detect a changed catalogue), the reference, the estimator, the seed, the
duration, the feedback and the preview. The versions of the libraries are in
``config["versions"]``.

Objects are recorded by their constructor: a dataclass by its fields, another class of the
package by the public attributes named like its ``__init__`` parameters; arrays with their
dtype, tuples as tuples. What cannot be recorded this way (a user's Python function
``r(t)``, an object from outside the package, a constructor argument the object does not
expose) is recorded as *unrecordable* with the reason: the run itself is unaffected, and
:func:`mpc_muscle.recording.rerun` refuses it, naming what is missing, rather than
producing a different run.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import math
import operator
import warnings
from typing import Any

import numpy as np

from .exceptions import MpcMuscleError

__all__ = ["RECIPE_VERSION", "RerunMismatchError", "decode", "describe", "encode", "missing",
           "recipe", "unrecordable"]

#: version of the recipe format in ``config["recipe"]["format"]``
RECIPE_VERSION = 1
_TAG = "$"

#: constructor arguments read from another public attribute (class name, argument) -> reader
_READERS: dict[tuple[str, str], Any] = {
    ("AdaptiveMPC", "model"): lambda o: o.nominal,          # ``model`` is the current estimate
    ("RelayOnOff", "band"): lambda o: (o.below, o.above),
    ("VirtualRig", "valves"): lambda o: o.valves_kind,      # ``valves`` is the valve model
    ("BoucWen", "A"): lambda o: o.A_bw,                     # ``A`` is the state matrix
    ("BoucWen", "allow_class_v"): lambda o: o.bibo_class == "V",   # only checked when built
    # an estimator's configuration is its frozen settings (the others are attributes)
    **{("RLS", name): operator.attrgetter(f"settings.{name}")
       for name in ("theta0", "P0", "on_trace", "sign_index", "min_abs", "projection",
                    "innovation_gate", "compiled", "refactor_every")},
}


class RerunMismatchError(MpcMuscleError):
    """A rerun did not reproduce the saved run (a signal differs), or the record is incomplete."""


class _Unrecordable(Exception):
    """Raised inside :func:`encode` for a value the recipe cannot hold."""


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def encode(obj: Any, where: str = "value") -> Any:
    """Return ``obj`` as JSON data :func:`decode` rebuilds it from (module docstring).

    Raises
    ------
    ValueError
        ``obj`` holds something that cannot be recorded (the message names it by ``where``).
    """
    try:
        return _encode(obj, where)
    except _Unrecordable as exc:
        raise ValueError(str(exc)) from None


def _encode(obj: Any, where: str) -> Any:
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if type(obj) is int:
        return obj
    if type(obj) is float:
        return obj if math.isfinite(obj) else {_TAG: "float", "value": repr(obj)}
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise _Unrecordable(f"{where}: an array of dtype {obj.dtype} cannot be recorded")
        return {_TAG: "array", "dtype": obj.dtype.str, "shape": list(obj.shape),
                "data": [_encode(x, where) for x in obj.ravel().tolist()]}
    if isinstance(obj, np.generic):
        return {_TAG: "scalar", "dtype": obj.dtype.str, "value": _encode(obj.item(), where)}
    if isinstance(obj, (list, tuple)):
        items = [_encode(x, f"{where}[{i}]") for i, x in enumerate(obj)]
        return items if type(obj) is list else {_TAG: "tuple", "items": items}
    if type(obj) is dict:
        if not all(isinstance(k, str) for k in obj):
            raise _Unrecordable(f"{where}: a dict with keys that are not str")
        return {_TAG: "dict", "items": {k: _encode(v, f"{where}[{k!r}]")
                                        for k, v in obj.items()}}
    cls = type(obj)
    if not cls.__module__.startswith("mpc_muscle."):
        what = "a Python function" if callable(obj) else f"a {cls.__qualname__}"
        raise _Unrecordable(f"{where}: {what} ({_shown(obj)}) from outside mpc_muscle cannot "
                            "be recorded")
    if isinstance(obj, enum.Enum):
        return {_TAG: "enum", "class": _class_name(cls), "name": obj.name}
    if getattr(cls, "recordable", True) is False:       # e.g. a Python reference function
        raise _Unrecordable(f"{where}: {getattr(obj, 'unrecordable_reason', cls.__name__)}")
    entry = getattr(obj, "catalog_entry", None)
    full = {_TAG: "object", "class": _class_name(cls), "args": _arguments(obj, where)}
    if entry is not None and isinstance(getattr(entry, "name", None), str):
        arx = getattr(obj, "arx", obj)
        return {_TAG: "catalog", "name": entry.name, "y_op": _encode(arx.y_op, where),
                "u_op": _encode(arx.u_op, where), "model": full}
    return full


def _class_name(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _arguments(obj: Any, where: str) -> dict[str, Any]:
    """Return the constructor arguments of ``obj`` (a package object), each encoded."""
    cls = type(obj)
    name = cls.__name__
    if dataclasses.is_dataclass(obj):
        return {f.name: _encode(getattr(obj, f.name), f"{where}.{f.name}")
                for f in dataclasses.fields(obj) if f.init}
    out: dict[str, Any] = {}
    for pname in _parameters(cls):
        reader = _READERS.get((name, pname))
        if reader is not None:
            value = reader(obj)
        elif pname.startswith("_") or not hasattr(obj, pname):
            raise _Unrecordable(f"{where}: {name}({pname}=...) is not recorded: a {name} does "
                                f"not expose its {pname!r} argument")
        else:
            value = getattr(obj, pname)
        if inspect.ismethod(value):
            raise _Unrecordable(f"{where}: {name}.{pname} is a method, not its argument")
        out[pname] = _encode(value, f"{where}.{pname}")
    return out


def _parameters(cls: type) -> dict[str, inspect.Parameter]:
    """``__init__`` parameters of ``cls``; ``**kwargs`` forwarded to a base: the base's too."""
    params: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        sig = inspect.signature(init)
        more = False
        for pname, p in list(sig.parameters.items())[1:]:
            if p.kind is p.VAR_KEYWORD:
                more = True
            elif p.kind is not p.VAR_POSITIONAL and pname not in params:
                if klass is cls or p.kind is p.KEYWORD_ONLY:
                    params[pname] = p
        if not more:
            break
    return params


def _resolve(name: str) -> type:
    """Return the class ``module:qualname``; only classes of the package are rebuilt."""
    mod, _, qual = name.partition(":")
    if not (mod == "mpc_muscle" or mod.startswith("mpc_muscle.")) or not qual:
        raise RerunMismatchError(f"recipe: class {name!r} is not one of mpc_muscle's")
    obj: Any = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part, None)
    if not isinstance(obj, type):
        raise RerunMismatchError(f"recipe: no class {name!r} in this version of mpc_muscle")
    return obj


def decode(data: Any) -> Any:
    """Rebuild what :func:`encode` recorded."""
    if isinstance(data, list):
        return [decode(x) for x in data]
    if not isinstance(data, dict):
        return data
    tag = data.get(_TAG)
    if tag == "float":
        return float(data["value"])
    if tag == "array":
        flat = [decode(x) for x in data["data"]]
        return np.array(flat, dtype=np.dtype(data["dtype"])).reshape(data["shape"])
    if tag == "scalar":
        return np.dtype(data["dtype"]).type(decode(data["value"]))
    if tag == "tuple":
        return tuple(decode(x) for x in data["items"])
    if tag == "dict":
        return {k: decode(v) for k, v in data["items"].items()}
    if tag == "enum":
        return getattr(_resolve(data["class"]), data["name"])
    if tag == "object":
        cls = _resolve(data["class"])
        return cls(**{k: decode(v) for k, v in data["args"].items()})
    if tag == "catalog":
        return _catalogue_model(data)
    if tag == "unrecordable":
        raise RerunMismatchError(f"the run cannot be rerun: {data['reason']}")
    raise RerunMismatchError(f"recipe: unknown entry {_shown(data)}")


def _catalogue_model(data: dict[str, Any]) -> Any:
    """Return the catalogue model the recipe names if unchanged, else the recorded one."""
    from . import catalog

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # e.g. the printed G2 is unstable
            model = catalog.load(data["name"], y_op=decode(data["y_op"]),
                                 u_op=decode(data["u_op"]))
        if _encode(model, "model")["model"] == data["model"]:
            return model
    except (ValueError, _Unrecordable):
        pass
    warnings.warn(f"catalogue model {data['name']!r} is not the one the run used (catalogue "
                  "changed): the run's recorded model is used", stacklevel=3)
    return decode(data["model"])


def describe(obj: Any) -> dict[str, Any]:
    """Return a short summary of a plant or controller for run metadata (the recipe: all).

    Type, the scalar settings it exposes (``Ts``, ``Hp``, ``load_kg``, ``valves`` ...), ``Q``,
    ``R`` and its model: ``model`` (catalogue name), ``model_theta``, ``model_y_op`` [mm] and
    ``model_u_op`` (the operating point the model is read about).
    """
    d: dict[str, Any] = {"type": type(obj).__name__}
    for k in ("Ts", "Hp", "Hu", "kp", "ki", "horizon", "method", "keep", "load_kg", "valves",
              "supply_pressure", "seed", "solver", "constrained", "Tref", "u_min", "u_max"):
        v = getattr(obj, k, None)
        if isinstance(v, (int, float, str, bool)):
            d[k] = v
    for k in ("valves_kind", "mode", "flowmeters"):   # a rig's valves, command mode, meters
        v = getattr(obj, k, None)
        if isinstance(v, str):
            d["valves" if k == "valves_kind" else k] = v
    for k in ("Q", "R"):
        v = getattr(obj, k, None)
        if isinstance(v, np.ndarray):
            d[k] = v.tolist()
    model = getattr(obj, "model", None)
    if model is not None and hasattr(model, "theta"):
        d["model_theta"] = np.asarray(model.theta).tolist()
        entry = getattr(model, "catalog_entry", None)
        if entry is not None:
            d["model"] = entry.name
        arx = getattr(model, "arx", model)
        for k in ("y_op", "u_op"):
            v = getattr(arx, k, None)
            if isinstance(v, (int, float)):
                d[f"model_{k}"] = float(v)
    return d


def unrecordable(reason: str) -> dict[str, Any]:
    """Return a recipe entry that :func:`rerun` refuses, with ``reason``."""
    return {_TAG: "unrecordable", "reason": reason}


def _entry(obj: Any, where: str) -> Any:
    """``encode(obj)``, or an unrecordable entry naming why (never an error for the run)."""
    try:
        return _encode(obj, where)
    except _Unrecordable as exc:
        return unrecordable(str(exc))
    except (AttributeError, TypeError, ValueError) as exc:   # an object that cannot be read
        return unrecordable(f"{where}: cannot be read ({type(exc).__name__}: {exc})")


def recipe(kind: str, **parts: Any) -> dict[str, Any]:
    """Return the recipe of a run: ``kind`` (``"simulate"`` / ``"record"``) and its encoded parts.

    Objects that cannot be recorded become unrecordable entries (module docstring).
    """
    return {"format": RECIPE_VERSION, "kind": kind,
            **{k: _entry(v, k) for k, v in parts.items()}}


def missing(data: Any, found: list[str] | None = None) -> list[str]:
    """Return the reasons of every unrecordable entry in the recipe ``data`` (empty: none)."""
    found = [] if found is None else found
    if isinstance(data, dict):
        if data.get(_TAG) == "unrecordable":
            found.append(str(data["reason"]))
        else:
            for v in data.values():
                missing(v, found)
    elif isinstance(data, list):
        for v in data:
            missing(v, found)
    return found

"""The checks of a sweep's configurations before any runs: types and ranges, nothing built.

Building a configuration (its plant and controller: an MPC's condensed QP) takes milliseconds
to minutes, so it happens in the worker, under the sweep's timeout. Before a sweep starts,
:func:`check` looks only at what is cheap to look at, and :class:`Checker` remembers the
verdict per distinct section, so a grid of 10^6 points costs one check per distinct
controller, plant and reference, not 10^6 builds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

from .config import normalize

__all__ = ["Checker", "check"]


def _number(cfg: Mapping[str, Any], key: str) -> float:
    v = cfg[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{key} must be a finite number [s], got {v!r}")
    return float(v)


def _times(cfg: Mapping[str, Any]) -> None:
    duration, skip = _number(cfg, "duration"), _number(cfg, "skip")
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration:g}")
    if not 0 <= skip < duration:
        raise ValueError(f"skip must be >= 0 s and below the duration {duration:g} s, "
                         f"got {skip:g}")


def _plant(p: Mapping[str, Any]) -> float:
    """Check a plant section's keywords; return its sampling period [s]."""
    from ..rig import VirtualRig

    kw = {k: v for k, v in p.items() if k != "kind"}
    if p["kind"] == "rig":
        return float(VirtualRig.check_arguments(**kw)["Ts"])
    name = kw.get("model")
    if not isinstance(name, str):
        raise ValueError(f"model must be a catalogue name (see `mpc-muscle models`), got "
                         f"{name!r}")
    return _model_Ts(name)


def _model_Ts(name: str) -> float:
    """Return the sampling period [s] of catalogue model ``name``."""
    from .. import catalog

    return float(catalog.entry(name).Ts)


def _controller(c: Mapping[str, Any], Ts: float, model_Ts: Any = _model_Ts) -> None:
    """Check a controller section against the plant's period ``Ts`` [s]."""
    from ..configs import resolve

    conf = resolve(c["name"], **{k: v for k, v in c.items() if k not in ("kind", "name")})
    conf.check(model_Ts)
    if conf.kind not in ("pi", "relay") and abs(conf.Ts - Ts) > 1e-12 * Ts:
        raise ValueError(f"controller {conf.name} runs at Ts = {conf.Ts:g} s but the plant at "
                         f"Ts = {Ts:g} s")


def _reference(r: Mapping[str, Any]) -> None:
    from .config import build_reference

    if r["kind"] != "csv":
        build_reference(dict(r))
    elif not Path(str(r.get("path", ""))).exists():  # not read here: it may be a FIFO
        raise ValueError(f"reference.path: no such file {str(r.get('path', ''))!r}")


def _guarded(fn: Any, *args: Any) -> Any:
    """``fn(*args)`` with any other error of a bad value (a TypeError) as a ValueError."""
    try:
        return fn(*args)
    except ValueError:
        raise
    except Exception as exc:  # e.g. a setting of the wrong type
        raise ValueError(f"{type(exc).__name__}: {exc}") from None


def check(config: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``normalize(config)`` once its values pass the cheap checks; ``ValueError`` if not.

    What a sweep checks of every configuration before it runs any, building nothing: the keys
    and settings (:meth:`mpc_muscle.configs.ControllerConfig.check`: types, ranges, the
    model's period), ``duration`` > 0 and 0 <= ``skip`` < ``duration`` [s], the plant's
    keywords (:meth:`mpc_muscle.rig.VirtualRig.check_arguments`: the load within what the
    muscle lifts, ``Ts`` within the rig's range), the controller's period equal to the
    plant's, the reference (a CSV reference: its file present, not read). Building the plant
    and controller, and what only their constructors check, is left to the run.
    """
    return Checker()(config)


def _key(section: Any) -> str:
    return json.dumps(section, sort_keys=True, default=repr)


class Checker:
    """:func:`check`, remembering the verdict of each distinct section it has seen."""

    def __init__(self) -> None:
        self._memo: dict[tuple[str, str], tuple[bool, Any]] = {}

    def _once(self, what: str, key: str, fn: Any, *args: Any) -> Any:
        k = (what, key)
        if k not in self._memo:
            try:
                self._memo[k] = (True, _guarded(fn, *args))
            except ValueError as exc:
                self._memo[k] = (False, str(exc) or type(exc).__name__)
        ok, value = self._memo[k]
        if not ok:
            raise ValueError(value)
        return value

    def _model_Ts(self, name: str) -> float:
        return float(self._once("model", name, _model_Ts, name))

    def __call__(self, config: Mapping[str, Any]) -> dict[str, Any]:
        """Check one configuration (see :func:`check`); return it normalised."""
        cfg = _guarded(normalize, config)
        _times(cfg)
        Ts = self._once("plant", _key(cfg["plant"]), _plant, cfg["plant"])
        self._once("controller", f"{Ts!r} {_key(cfg['controller'])}", _controller,
                   cfg["controller"], Ts, self._model_Ts)
        self._once("reference", _key(cfg["reference"]), _reference, cfg["reference"])
        return cast("dict[str, Any]", cfg)

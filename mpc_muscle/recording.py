"""Run records: :func:`record`, an open-loop experiment as a log; :func:`rerun`, a run again.

Identification starts from a log of a known input, e.g. a PRBS (:func:`mpc_muscle.ident.prbs`)
applied to the rig open loop. :func:`record` runs it on any plant with the simulation's
interface (the virtual rig, a model plant) and returns a :class:`~mpc_muscle.sim.Run` whose
CSV (``run.save``) carries the rig's settings in its header (``# load_kg = 3.5``,
``# Ts = 0.1``: :mod:`mpc_muscle.ident.header`), so ``mpc-muscle identify`` and ``calibrate``
read the load from the file. The run records its recipe like a closed-loop run.

:func:`rerun` rebuilds a saved run's plant, controller, reference and estimator from its recipe
(:mod:`mpc_muscle.recipes`), runs again and compares every recorded signal (all but the
wall-clock ``step_time``) with the saved CSV; any difference is a
:class:`~mpc_muscle.recipes.RerunMismatchError` naming the signal, the sample and the library
versions that differ, never a silently different run.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ._validate import finite_array, finite_float, same_Ts
from .metrics import valve_mode_of
from .recipes import RECIPE_VERSION, RerunMismatchError, decode, describe, missing, recipe
from .sim import Run, dead_band_of, simulate, true_reader, versions
from .valve_mode import ValveMode

__all__ = ["record", "rerun"]


def _commands(u: Any) -> tuple[list[Any], Any]:
    """Return ``(the commands, what the recipe records)`` of ``u`` (volts or valve modes)."""
    if isinstance(u, (list, tuple)) and u and all(isinstance(m, ValveMode) for m in u):
        return list(u), tuple(u)
    arr = finite_array("u", u, "V", min_len=1)
    return [float(x) for x in arr], arr


def record(plant: Any, u: Any, Ts: float | None = None, *, seed: int | None = None,
           config: dict[str, Any] | None = None) -> Run:
    """Apply the commands ``u`` to ``plant`` open loop and return the log as a run.

    ``measurement(0) = plant.reset(seed)``, then ``measurement(k+1) = plant.step(u(k))``
    for every k: the command ``u(k)`` is applied from ``t(k)`` to ``t(k+1)`` after the
    reading at ``t(k)`` (SPEC section 11).

    Parameters
    ----------
    plant : VirtualRig, ModelPlant or any object with ``reset(seed)`` and
        ``step(command) -> Measurement``
        The plant; its settings (load [kg], valves, supply pressure [MPa]) go into the run.
    u : array_like or sequence of ValveMode
        Commands [V], shape ``(N,)``, finite (e.g. ``mm.ident.prbs(...)``), or valve modes.
    Ts : float, optional
        Sample period [s]; default the plant's ``Ts`` (and it must equal it when both exist).
    seed : int, optional
        Passed to ``plant.reset`` (sensor noise).
    config : dict, optional
        Extra entries for the run metadata.

    Returns
    -------
    Run
        ``command`` = ``u`` [V], ``measured`` / ``true`` [mm], ``pressure`` [MPa]; no
        reference (NaN) and ``status`` ``"open-loop"``.

    Raises
    ------
    ValueError
        ``u`` empty or not finite, ``Ts`` not > 0 or unlike the plant's.
    """
    cmds, recorded = _commands(u)
    Ts_plant = getattr(plant, "Ts", None)
    if Ts is None and Ts_plant is None:
        raise ValueError("Ts: the plant states no sample period; give Ts [s] > 0")
    Ts_ = finite_float("Ts", Ts if Ts is not None else Ts_plant, "s", lo=0.0, lo_open=True)
    if Ts_plant is not None:
        same_Ts("plant", float(Ts_plant), "Ts", Ts_)
    n = len(cmds)
    made = recipe("record", plant=plant, u=recorded, seed=seed,
                  extra_config=sorted(config or {}))
    meas = plant.reset(seed) if seed is not None else plant.reset()
    dead_band, true_of = dead_band_of(plant), true_reader(plant)
    measured, true, pres, volts = (np.empty(n) for _ in range(4))
    modes: list[str] = []
    for k, cmd in enumerate(cmds):
        y = measured[k] = meas.displacement
        pres[k] = getattr(meas, "pressure", math.nan)
        true[k] = true_of(y)
        volts[k] = float(getattr(cmd, "voltage", cmd))
        modes.append(valve_mode_of(cmd, dead_band).name)
        meas = plant.step(cmd)
    cfg = {"Ts": Ts_, "duration": n * Ts_, "seed": seed, "kind": "record",
           "plant": describe(plant), "controller": None, "reference": None,
           "versions": versions(), "recipe": made, **(config or {})}
    return Run(t=np.arange(n, dtype=np.float64) * Ts_, reference=np.full(n, np.nan),
               measured=measured, true=true, estimate=np.full(n, np.nan), command=volts, mode=modes,
               step_time=np.zeros(n), status=["open-loop"] * n,
               fallback=np.zeros(n, dtype=bool), iterations=np.zeros(n, dtype=np.int64),
               config=cfg, pressure=pres)


_SIGNALS = ("t", "reference", "measured", "true", "estimate", "command", "pressure", "theta")


def _compare(saved: Any, new: Any, where: str) -> None:
    """Raise :class:`RerunMismatchError` at the first signal of ``new`` unlike ``saved``."""
    for name in (*_SIGNALS, "mode", "status", "fallback", "iterations"):
        a, b = getattr(saved, name), getattr(new, name)
        if a is None or b is None:
            if (a is None) != (b is None):
                only = "the rerun" if a is None else "the saved run"
                raise RerunMismatchError(f"{where}: {name} is in {only} only")
            continue
        if name in _SIGNALS or name in ("fallback", "iterations"):
            aa, bb = np.asarray(a), np.asarray(b)
            if aa.shape != bb.shape:
                raise RerunMismatchError(f"{where}: {name} has shape {bb.shape} in the rerun, "
                                         f"{aa.shape} in the saved run")
            same = (aa == bb) | (np.isnan(aa) & np.isnan(bb)) if aa.dtype.kind == "f" \
                else aa == bb
            if not np.all(same):
                k = int(np.argmin(same.reshape(aa.shape[0], -1).all(axis=1)))
                raise RerunMismatchError(f"{where}: {name} differs from sample {k} on "
                                         f"(saved {aa[k].tolist()!r}, rerun "
                                         f"{bb[k].tolist()!r})")
        elif list(a) != list(b):
            k = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y),
                     min(len(a), len(b)))
            was, now = (v[k] if k < len(v) else "(none)" for v in (a, b))
            raise RerunMismatchError(f"{where}: {name} differs from sample {k} on (saved "
                                     f"{was!r}, rerun {now!r})")


def rerun(path: str | os.PathLike[str], *, check: bool = True) -> Run:
    """Reproduce the run saved at ``path`` (``Run.save``'s stem, .csv or .json) from its record.

    The plant, controller, reference and estimator are rebuilt from ``config["recipe"]`` and
    the run is simulated again with the recorded seed, duration, feedback and preview.

    Parameters
    ----------
    path : path-like
        A run written by :meth:`mpc_muscle.sim.Run.save`.
    check : bool
        Compare every recorded signal of the rerun with the saved run (default).

    Returns
    -------
    Run
        The new run; with ``check``, equal to the saved one in every signal but the wall-clock
        ``step_time``.

    Raises
    ------
    RerunMismatchError
        The record lacks a recipe (a run saved before recipes were recorded), holds something
        that could not be recorded (the message names it, e.g. a Python reference function), or
        the rerun differs from the saved run (the message names the signal, the sample and any
        library versions that differ from the run's).
    """
    saved = Run.load(path)
    rec = saved.config.get("recipe")
    where = f"rerun {os.fspath(path)!r}"
    if not isinstance(rec, dict) or rec.get("format") != RECIPE_VERSION:
        raise RerunMismatchError(f"{where}: the run records no recipe of format "
                                 f"{RECIPE_VERSION} (saved by an older mpc_muscle?)")
    gaps = missing(rec)
    if gaps:
        raise RerunMismatchError(f"{where}: the run cannot be reproduced from its record: "
                                 + "; ".join(gaps))
    extra = {k: saved.config[k] for k in rec.get("extra_config", []) if k in saved.config}
    if rec["kind"] == "record":
        run = record(decode(rec["plant"]), decode(rec["u"]), seed=decode(rec["seed"]),
                     config=extra)
    else:
        run = simulate(decode(rec["plant"]), decode(rec["controller"]),
                       decode(rec["reference"]), decode(rec["duration"]),
                       seed=decode(rec["seed"]), estimator=decode(rec["estimator"]),
                       feedback=decode(rec["feedback"]), preview=decode(rec["preview"]),
                       config=extra)
    if check:
        now, then = versions(), saved.config.get("versions", {})
        differ = {k: (then.get(k), v) for k, v in now.items() if then.get(k) != v}
        try:
            _compare(saved, run, where)
        except RerunMismatchError as exc:
            note = (f"; versions differ from the run's: {differ}" if differ else
                    "; same library versions")
            raise RerunMismatchError(str(exc) + note) from None
    return run

"""One configuration's row: :func:`run_one` builds and simulates it; the error rows; identity.

A row is the configuration's columns (:func:`~.config.config_row`) with the results
(``status``, metrics, ``wall_time``, ``error``). :func:`config_key` names a configuration by
its columns, so that a resumed sweep (``run_sweep(resume=)``) can tell whether a row of a
partial file is that of the configuration at its index.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Mapping
from typing import Any

from .config import RESULT_COLUMNS, config_row, normalize

__all__ = ["config_key", "error_row", "one_line", "row_key", "run_one"]


def one_line(exc: BaseException) -> str:
    """Return ``"Type: message"`` of ``exc`` on one line."""
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def run_one(config: Mapping[str, Any]) -> dict[str, Any]:
    """Build and simulate one configuration; never raises for a failing configuration.

    Returns
    -------
    dict
        The normalised configuration flattened (``controller.Hp``, ``plant.load_kg``, ...),
        ``status`` (``"ok"`` or ``"error"``), the metrics over ``t >= skip`` (missing on
        error), ``wall_time`` [s] (build + simulation + metrics) and ``error`` (one line,
        ``"Type: message"``; ``None`` when ok).
    """
    from ..sim import simulate
    from .checks import check
    from .config import build

    t0 = time.perf_counter()
    try:
        cfg = normalize(config)
    except Exception as exc:  # recorded, the sweep goes on
        return {**config_row(config), "status": "error", "wall_time": time.perf_counter() - t0,
                "error": one_line(exc)}
    row = config_row(cfg)
    try:
        check(cfg)       # the cheap checks first: their messages name the value and range
        plant, controller, reference, duration, seed = build(cfg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = simulate(plant, controller, reference, duration, seed=seed)
        metrics = run.metrics(skip=float(cfg["skip"]))
    except Exception as exc:  # recorded, the sweep goes on
        return {**row, "status": "error", "wall_time": time.perf_counter() - t0,
                "error": one_line(exc)}
    return {**row, "status": "ok", **metrics, "wall_time": time.perf_counter() - t0,
            "error": None}


def error_row(config: Any, message: str, wall_time: float = float("nan")) -> dict[str, Any]:
    """Return the row of ``config`` that failed with ``message`` (timeout, dead worker ...)."""
    return {**config_row(config), "status": "error", "wall_time": wall_time, "error": message}


def _canonical(columns: Mapping[str, Any]) -> str:
    """Return the columns as JSON text, as a partial file holds them (blank cells left out)."""
    plain = json.loads(json.dumps(dict(columns), default=repr))
    return json.dumps({k: v for k, v in plain.items() if v is not None}, sort_keys=True)


def config_key(config: Any) -> str:
    """Return the identity of ``config``: its row's configuration columns as JSON text."""
    return _canonical(config_row(config))


def row_key(row: Mapping[str, Any]) -> str:
    """Return the identity of the configuration a row was made of (see :func:`config_key`)."""
    return _canonical({k: v for k, v in row.items() if k not in RESULT_COLUMNS})

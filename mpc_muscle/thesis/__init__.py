"""The thesis scorecard: what the thesis states, measured on the virtual rig.

One row per numbered experiment of thesis chapters 3-6 (tables, figures with values, stated
findings): where it is in the text, the thesis's value, the project's value measured now with
the thesis's protocol (its Ts, reference, load, controller and identification input; every
assumption where the thesis is silent written in the row), the ratio and a verdict
(``"reproduced"``, ``"direction"``, ``"not reproduced"``, ``"conflicting"``; the rule is
:func:`verdict`).

>>> import mpc_muscle as mm
>>> card = mm.thesis.scorecard(quick=True, rows=["eq3.3-contraction"])   # doctest: +SKIP
>>> card.rows[0]["verdict"], card.counts()["reproduced"]                  # doctest: +SKIP

``mpc-muscle thesis [--quick] [--json]`` prints it; ``docs/findings.md`` is generated from it.
:func:`calibrate_twin` fits the rig to the rows that are physical responses (the controller
rows then follow as a prediction) and reports which rows pull against each other
(``python -m mpc_muscle.thesis.calibrate``).
For a calibration, :func:`measure` and :func:`evaluate` give the project values of some rows on
a candidate :class:`~mpc_muscle.rig.RigParameters`, sharing their runs. The models the rows
identify on the rig are the catalogue's ``twin-...`` entries (:mod:`.twin_models`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .card import VERDICTS, Claim, Measured, Probe, Row, verdict
from .context import DURATION, SKIP, Context, params_digest, study_context
from .protocols import (
    CONTROLLERS,
    RLS_WINDOW,
    SINE_6_4_3,
    closed_loop,
    hysteresis_fit,
    label,
    model_one_step,
    model_plant_loop,
    oscillation_index,
    single_meter_method_ii,
    staircase,
    thesis_rls,
    valve_step,
)
from .registry import row, rows
from .render import HEADLINES
from .scorecard import Scorecard, evaluate, measure, scorecard

if TYPE_CHECKING:  # pragma: no cover - imported on first use (_LAZY)
    from .calibrate import TwinCalibration, calibrate_twin, tension_report
    from .calibration_targets import DEFAULT_FREE, DEFAULT_TARGETS, Free, Target

__all__ = ["CONTROLLERS", "DEFAULT_FREE", "DEFAULT_TARGETS", "DURATION", "HEADLINES",
           "RLS_WINDOW", "SINE_6_4_3", "SKIP", "VERDICTS", "Claim", "Context", "Free", "Measured",
           "Probe", "Row", "Scorecard", "Target", "TwinCalibration", "calibrate_twin",
           "closed_loop", "evaluate", "hysteresis_fit", "label", "measure", "model_one_step",
           "model_plant_loop", "oscillation_index", "params_digest", "row", "rows",
           "scorecard", "single_meter_method_ii", "staircase", "study_context", "tension_report",
           "thesis_rls", "twin", "twin_models", "valve_step", "verdict"]


#: names imported on first use, by module (``python -m`` then runs the module once)
_LAZY = {"calibrate": ("TwinCalibration", "calibrate_twin", "tension_report"),
         "calibration_targets": ("DEFAULT_FREE", "DEFAULT_TARGETS", "Free", "Target")}


def __getattr__(name: str) -> Any:
    """Import ``twin_models`` (and ``twin``) and the calibration on first use."""
    import importlib

    if name == "findings":          # the findings page's renderer and cache key, a submodule
        return importlib.import_module(".findings", __name__)
    if name in ("twin_models", "twin"):
        mod = importlib.import_module(".twin_models", __name__)
        return mod if name == "twin_models" else mod.twin
    for module, names in _LAZY.items():
        if name in names:
            return getattr(importlib.import_module(f".{module}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

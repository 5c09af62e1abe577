"""The thesis scorecard: what the thesis states, measured on the virtual rig (issue 24).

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
For a calibration, :func:`measure` and :func:`evaluate` give the project values of some rows on
a candidate :class:`~mpc_muscle.rig.RigParameters`, sharing their runs. The models the rows
identify on the rig are the catalogue's ``twin-...`` entries (:mod:`.twin_models`).
"""

from __future__ import annotations

from typing import Any

from .card import VERDICTS, Claim, Measured, Row, verdict
from .context import Context, params_digest
from .protocols import RLS_WINDOW, single_meter_method_ii, thesis_rls
from .registry import row, rows
from .render import HEADLINES
from .scorecard import Scorecard, evaluate, measure, scorecard

__all__ = ["HEADLINES", "RLS_WINDOW", "VERDICTS", "Claim", "Context", "Measured", "Row",
           "Scorecard", "evaluate", "measure", "params_digest", "row", "rows", "scorecard",
           "single_meter_method_ii", "thesis_rls", "twin_models", "verdict"]


def __getattr__(name: str) -> Any:
    """Import ``twin_models`` on first use (``python -m`` then runs it once)."""
    if name == "twin_models":
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""The search plan of predictive On/Off control: which exact search runs, over which blocks.

:class:`SearchPlan` is the frozen description :class:`~.predictive.PredictiveOnOff` builds
once from its method, horizon, model and penalties (:attr:`PredictiveOnOff.search_plan
<.predictive.PredictiveOnOff.search_plan>`): its step chooses the search by
:attr:`SearchPlan.rule` and :class:`~.search.SequenceSearch` walks the blocks recorded here,
and the C export (:mod:`mpc_muscle.codegen.emitters.onoff_predictive`) renders the same
choice and the same blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["AUTO_BNB_FROM", "AUTO_ENUMERATE_UP_TO", "RULES", "SearchPlan", "auto_rule"]

#: ``method="auto"``: horizons up to this use the enumeration (faster while tracking) ...
AUTO_ENUMERATE_UP_TO = 7
#: ... and from this on branch-and-bound always; in between (first-order models) branch-and-bound
#: only when the reference is out of reach at the root (then it resolves in one node).
AUTO_BNB_FROM = 11
#: what a step runs: always the enumeration, always branch-and-bound, or branch-and-bound
#: exactly when the reachable-interval bound is attained at the root (else the enumeration)
RULES = ("enumerate", "bnb", "reach")


def auto_rule(method: str, horizon: int, hybrid: bool, nx: int) -> str:
    """Return the :data:`RULES` entry of ``method`` for this horizon and model (``"auto"``).

    ``"enumerate"`` / ``"bnb"`` as given; ``"auto"``: the enumeration up to
    :data:`AUTO_ENUMERATE_UP_TO` and for the Bouc-Wen hybrid, branch-and-bound from
    :data:`AUTO_BNB_FROM` and for models with more than one state, else (first-order ARX,
    P = 8-10) ``"reach"``.
    """
    if method != "auto":
        return method
    if horizon <= AUTO_ENUMERATE_UP_TO or hybrid:
        return "enumerate"
    if horizon >= AUTO_BNB_FROM or nx > 1:
        return "bnb"
    return "reach"


@dataclass(frozen=True)
class SearchPlan:
    """How one predictive On/Off controller searches (module docs). Frozen.

    Attributes
    ----------
    horizon : int
        P [samples].
    method : str
        As configured: ``"auto"``, ``"enumerate"`` or ``"bnb"``.
    rule : str
        What each step runs (:data:`RULES`, :func:`auto_rule`).
    enum_blocks : tuple of int
        Levels per block of the enumeration (sum P): affine predictors enumerate a flat first
        block from tables, then level by level.
    bnb_blocks : tuple of int
        Levels per block of branch-and-bound (sum P).
    penalty : ndarray, shape ``(3, 3)``, or None
        ``penalty[prev, m]``: cost of applying mode ``m`` after ``prev`` [mm^2] (switch plus
        supply penalty, read-only); None without penalties.
    compiled_first_order : bool
        Branch-and-bound runs the compiled first-order search
        (:func:`~.bnb_kernel.bnb_first_order`: first-order affine maps, all increasing, with a
        reachable-interval bound); else the block search of numpy.
    prune_rtol : float
        Relative slack of the pruning test (rounding in a bound never prunes the optimum).
    """

    horizon: int
    method: str
    rule: str
    enum_blocks: tuple[int, ...]
    bnb_blocks: tuple[int, ...]
    penalty: NDArray[np.float64] | None
    compiled_first_order: bool
    prune_rtol: float

    @property
    def may_enumerate(self) -> bool:
        """Some step may run the enumeration."""
        return self.rule != "bnb"

    @property
    def may_bnb(self) -> bool:
        """Some step may run branch-and-bound."""
        return self.rule != "enumerate"

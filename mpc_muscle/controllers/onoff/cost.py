"""Cost of one mode sequence of predictive On/Off control (Eq. 5.55-5.59, Table 5.5).

:func:`sequence_cost` steps the nominal model through one sequence of valve modes and adds up
``(r(k+i) - lhat(k+i))^2`` and the optional switch and supply penalties: the definition of
the cost the exact searches (:mod:`.search`) minimise over all 3^P sequences.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..._validate import one_of
from ...dynamics.arx import ARX
from ...dynamics.hybrid import HysteresisARX
from ...valve_mode import ValveMode
from ..base import reference_preview
from .modes import KEEP_MODELS

__all__ = ["sequence_cost"]


def sequence_cost(model: ARX | HysteresisARX, x: Sequence[float], modes: Sequence[Any],
                  r: ArrayLike, keep: str = "hold", prev: Any = ValveMode.KEEP,
                  switch_penalty: float = 0.0, supply_penalty: float = 0.0) -> float:
    """Cost (Eq. 5.59 + penalties) of one mode sequence from a model state, step by step.

    ``J = sum_{i=1..P} (r(k+i) - lhat(k+i))^2 + switch_penalty * (mode changes, the first one
    from ``prev``) + supply_penalty * (Supply steps)``, with ``lhat`` the model's own step
    (:meth:`~mpc_muscle.dynamics.discrete.DiscreteModel.step_numpy`, the hybrid's w kept within
    ``model.boucwen.bibo_bound()``) and Keep = hold ``l(k+1) = l(k)`` (and w unchanged) unless
    ``keep="zero-input"``. This is the cost
    :class:`~.predictive.PredictiveOnOff` minimises, written without its vectorised search.

    Parameters
    ----------
    model : ARX or HysteresisARX
        Nominal model, input the valve voltage [V], output the displacement [mm].
    x : array_like, shape ``(nx,)``
        Model state in deviation variables [mm, V] (plus w [mm] for the hybrid).
    modes : sequence of ValveMode (or mode names / +10, -10, 0 V), shape ``(P,)``
        Mode applied from k+i-1 to k+i, first step first.
    r : array_like, shape ``(P,)``
        Reference r(k+1) .. r(k+P) [mm] (absolute; a scalar is a constant reference).
    keep : {"hold", "zero-input"}
        Prediction of Keep.
    prev : ValveMode
        Mode applied from k-1 to k (for the switch penalty).
    switch_penalty, supply_penalty : float
        Cost per valve switch / per Supply step [mm^2].

    Returns
    -------
    float
        The cost [mm^2].
    """
    one_of("keep", keep, KEEP_MODELS)
    seq = [ValveMode.coerce(m) for m in modes]
    rr = reference_preview(r, len(seq))
    xs = np.array(x, dtype=float)
    # the hybrid's w stays within its Bouc-Wen bound, as in the predictions of the search
    W = model.boucwen.bibo_bound() if isinstance(model, HysteresisARX) else None
    J = 0.0
    p = ValveMode.coerce(prev)
    for m, rj in zip(seq, rr, strict=True):
        xn = model.step_numpy(xs, m.voltage - model.u_op)
        if m is ValveMode.KEEP and keep == "hold":
            xn[0] = xs[0]
            if isinstance(model, HysteresisARX):
                xn[-1] = xs[-1]
        elif W is not None:
            xn[-1] = min(max(float(xn[-1]), -W), W)
        xs = xn
        J += (rj - (xs[0] + model.y_op)) ** 2
        J += switch_penalty * (m is not p) + supply_penalty * (m is ValveMode.SUPPLY)
        p = m
    return float(J)

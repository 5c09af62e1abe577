"""The Bouc-Wen hybrid of predictive On/Off control (Eq. 5.56-5.58) as C.

The mode step is the model's CasADi Function (:func:`~mpc_muscle.codegen.casadi_c.casadi_source`,
the same operations in the same order as ``HybridPredictor.children``); Keep = hold keeps l
and w. The measured w follows Eq. 5.58 behind the jump gate of ``PredictiveOnOff`` (an
:class:`~mpc_muscle.estimation.outliers.InnovationGate`, ``templates/gate.c.jinja``). Both methods
walk the tree depth first (see :mod:`.onoff_predictive`) with Python's per-level cost ``(g +
e e) + penalty``; branch-and-bound adds Python's warm-start sequences, whose costs Python sums
as ``e = r - l; J += e e`` (``SequenceSearch._eval_seqs``; no ``** 2``, whose libm ``pow`` or
numpy's square is a library's choice). Plain IEEE operations in Python's order, built with
``-ffp-contract=off``: the costs are Python's to the bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...controllers.onoff.modes import MODE_ORDER
from ...controllers.onoff.predictive import W_PERSIST, PredictiveOnOff
from ...dynamics.hybrid import HysteresisARX
from ..casadi_c import casadi_source

__all__ = ["hybrid_context"]


def hybrid_context(ctrl: PredictiveOnOff) -> tuple[dict[str, Any], int]:
    """Context of ``onoff_hybrid.c.jinja`` (the Bouc-Wen hybrid) and its table bytes."""
    model = ctrl.model
    assert isinstance(model, HysteresisARX)
    params = np.asarray(model.params, dtype=float)
    ctx = {"body": "onoff_hybrid.c.jinja", "cs": casadi_source(model.casadi_function),
           "params": params, "udev": [m.voltage - model.u_op for m in MODE_ORDER],
           "jump_gate": ctrl.jump_gate, "w_max": float(ctrl.state_bound[-1]),
           "w_persist": W_PERSIST, "bw": model.boucwen}
    return ctx, 8 * (params.size + 3)

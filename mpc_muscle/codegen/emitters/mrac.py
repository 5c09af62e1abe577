"""MRAC (thesis section 5.3) as C: the projection update, b_1 projection and innovation gate.

The C step (``templates/mrac.c.jinja``) is ``MRAC.step`` statement by statement: the same
regressor, the same order of the sums (left to right, as the Python loops, ``sum`` and
:func:`mpc_muscle._ordered.dot` add), the a(k) rule of Eq. 5.8, the projection of the input
gain onto its nominal sign and ``b1_min``, the
:class:`~mpc_muscle.estimation.outliers.InnovationGate` (``templates/gate.c.jinja``, shared
with the Bouc-Wen hybrid of the On/Off emitter) and the control law of Eq. 5.9, all from the
public :class:`~mpc_muscle.controllers.mrac.MRACLaw` and model. Every operation is an IEEE
double operation in the Python order (no BLAS, no fused multiply-add: the build uses
``-ffp-contract=off``), so the commands are equal to the bit.
"""

from __future__ import annotations

from ...controllers.mrac import MRAC
from ..generated import Generated, emit

__all__ = ["emit_mrac"]


@emit.register(MRAC)
def emit_mrac(ctrl: MRAC) -> Generated:
    """C of an :class:`~mpc_muscle.controllers.mrac.MRAC` (tables: theta(0))."""
    m = ctrl.model
    if m.nk != 1 or m.n_past_u != m.nb - 1:   # MRAC requires nk = 1; the regressor assumes it
        raise ValueError(f"controller: MRAC with input delay nk = {m.nk} cannot be exported "
                         f"(the C regressor is written for nk = 1)")
    ctx = {"law": ctrl.law, "na": m.na, "nb": m.nb, "nx": m.nx, "npu": m.n_past_u,
           "theta0": m.theta, "y_op": m.y_op, "u_op": m.u_op, "Ts": ctrl.Ts,
           "gate": ctrl.innovation_gate}
    return Generated(template="mrac", context=ctx, preview=1, table_bytes=8 * (m.na + m.nb),
                     doc="MRAC, projection algorithm (thesis 5.3)",
                     solver="closed form (Eq. 5.8, 5.9)", safe="s->cmd")

"""Adaptive MPC (thesis 5.5, 5.6.4) as C: RLS, innovation gate, CasADi rebuild, exact box QP.

The generated ``step`` is :meth:`AdaptiveMPC.step <mpc_muscle.controllers.adaptive.AdaptiveMPC.
step>` in the same order: the RLS update with exponential forgetting of the regressor
``phi(k-1)`` and l(k) (the non-finite / overflow rejection, the :class:`~mpc_muscle.estimation.
outliers.InnovationGate` on the a-priori error, the covariance guards: reset when the
denominator is not positive, the ``trace(P)`` bound by rescaling or reset, the blow-up
reset, then the sign projection of the input gain), the replacement of a refused spike by the
model's prediction (for the MPC and the regressor history alike), the re-synchronisation
after a persistent change, and the MPC step of :mod:`~mpc_muscle.codegen.emitters.mpc`.

After an accepted update the box QP of the new estimate, ``theta -> (P_v, F_v)`` (the
condensing of :class:`~mpc_muscle.qp.condensing.StepResponseCondenser` followed by
:func:`~mpc_muscle.qp.box_warm.input_space_qp`), is evaluated by C that CasADi generates from
a symbolic (SX) graph (:func:`~mpc_muscle.codegen.casadi_c.casadi_source`); the box QP is then
solved exactly, warm-started from the last active set.

The C is ``templates/mpc_adaptive.c.jinja``, rendered from the public ``AdaptiveMPC.law``,
:attr:`RLS.settings <mpc_muscle.estimation.rls.RLS.settings>` and the model's
``ARX.theta_layout``, with the MPC step of ``mpc_common.c.jinja``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ...controllers.adaptive import AdaptiveMPC
from ...estimation.rls_support import RLSSettings
from ...qp.box_warm import input_space_qp
from ...qp.condensing import step_response_condense
from ..casadi_c import casadi_source
from ..generated import Generated, emit
from .mpc import check_exportable, check_tables, qp_sizes

__all__ = ["emit_adaptive_mpc", "rebuild_function"]


def rebuild_function(ctrl: AdaptiveMPC) -> ca.Function:
    """CasADi Function ``theta -> (vec P_v^T, vec F_v^T)``: the box QP of an ARX estimate.

    The Python rebuild's own functions on a symbolic ``theta``: the ARX-form ``(A, B)``
    (:meth:`ThetaLayout.write <mpc_muscle.dynamics.arx_layout.ThetaLayout.write>`), the lean
    condensing (:func:`~mpc_muscle.qp.condensing.step_response_condense`) and the box QP in
    ``v = u(k-1) 1 + L dU`` (:func:`~mpc_muscle.qp.box_warm.input_space_qp`); outputs
    row-major.
    """
    m, law = ctrl.nominal, ctrl.law
    lay = law.layout
    th = ca.SX.sym("theta", m.na + m.nb)
    A = ca.SX.zeros(m.nx, m.nx)
    B = ca.SX.zeros(m.nx, 1)
    m.theta_layout.write(th, A, B)
    _, _, _, H, ThQE = step_response_condense(A, B, ca.DM(m.C), law.Q, law.R, law.Hu,
                                              lay.n_p, lay.ix, lay.iu)
    Pv, Fv = input_space_qp(2.0 * H, -2.0 * ThQE, lay.iu)
    return ca.Function("rebuild", [th], [ca.vec(Pv.T), ca.vec(Fv.T)])


def _check_rls(ctrl: AdaptiveMPC) -> RLSSettings:
    """Return the RLS of ``ctrl`` if exportable (ValueError naming the setting otherwise)."""
    rls = ctrl.rls.settings
    if rls.window is not None:
        raise ValueError("rls: a rectangular window (window=...) cannot be exported to C "
                         "(the QR of the stacked window has no C emitter); use forgetting")
    if rls.projection is not None:
        raise ValueError("rls: a projection callable cannot be exported to C (arbitrary "
                         "Python); use sign_index / min_abs")
    if np.any(ctrl.R <= 0):
        raise ValueError("R: every move weight must be > 0 to export an adaptive MPC (the "
                         "rebuilt Hessian must be positive definite for any estimate)")
    if ctrl.law.has_rate or ctrl.law.has_soft:
        raise ValueError("du_min / du_max / y_min / y_max: rate and soft output bounds of an "
                         "adaptive MPC cannot be exported (the C rebuilds the input-bounded "
                         "box QP only)")
    return rls


@emit.register(AdaptiveMPC)
def emit_adaptive_mpc(ctrl: AdaptiveMPC) -> Generated:
    """C of an :class:`~mpc_muscle.controllers.adaptive.AdaptiveMPC` (RLS + box QP)."""
    check_exportable(ctrl)
    rls = _check_rls(ctrl)
    m, law = ctrl.nominal, ctrl.law
    cs = casadi_source(rebuild_function(ctrl))
    tables = {"P0": rls.P0, "TH0": rls.theta0, "THN": np.asarray(m.theta, dtype=float)}
    nbytes = check_tables(tables)
    ctx = {"law": law, "rls": rls, "gate": rls.innovation_gate,
           "max_trace": rls.max_trace if math.isfinite(rls.max_trace) else None,
           "sign_index": -1 if rls.sign_index is None else int(rls.sign_index),
           "cs": cs, "layout": m.theta_layout, "na": m.na, "nb": m.nb, "nk": m.nk,
           "nx": m.nx, "npu": m.n_past_u, "Ts": ctrl.Ts, "tables": tables,
           "table_bytes": nbytes, "qp": qp_sizes(law.Hu, 2 * law.Hu, box=True)}
    return Generated(template="mpc_adaptive", context=ctx, preview=ctrl.Hp, table_bytes=nbytes,
                     doc=f"adaptive MPC Hp {ctrl.Hp} Hu {ctrl.Hu} (RLS, thesis 5.5)",
                     solver="RLS + CasADi rebuild + exact box active set",
                     safe="s->u_last")

"""MPC (thesis 5.6) and one-coincident-point MPC (5.4) as C: the Python step, solved exactly.

The generated ``step`` keeps the parameter vector ``p = [T(k+1..k+Hp); x(k); u(k-1); 1]`` of
:class:`~mpc_muscle.controllers.mpc.MPC` in its state, updated exactly as the Python step does
(at rest at the first measurement, a bad measurement replaced by the model's one-step
prediction in the history and the last command held, deviations from the operating point),
and computes the command from constant tables of the condensed QP:

* input bounds only: the box QP in the absolute future inputs ``v = u(k-1) 1 + L dU``
  (:func:`~mpc_muscle.qp.box_warm.input_space_qp`), the unconstrained law ``v = K_v p`` first,
  else the exact warm-started box active-set method
  (:mod:`~mpc_muscle.codegen.emitters.qp_dense`);
* rate and soft output bounds: the fast-path test of the unconstrained optimum
  (``C_chk p`` within its bounds), else the QP in ``z = [dU; s]`` over the constant
  ``P_qp, A_qp`` with ``l0 - L_b p <= A_qp z <= u0 - L_b p``, solved exactly by the dual
  active-set method of Goldfarb & Idnani;
* ``constrained=False``: the unconstrained law, clipped.

Whatever the Python solver (OSQP certified to 1e-6 V, DAQP, the active-set or explicit box
solvers), the C computes the exact QP solution.

The C is ``templates/mpc.c.jinja`` (one-point: ``mpc_one_point.c.jinja``), rendered from the
public ``MPC.law`` (:class:`~mpc_muscle.qp.mpc_law.MPCLaw`; ``OneCoincidentMPC.law``) and
the constant tables computed here; the pieces the adaptive MPC shares (the history, the
prelude up to the solve, ``clip`` / ``dot`` / ``hold``, the QP solvers) are the macros of
``mpc_common.c.jinja``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...controllers.mpc import MPC
from ...controllers.one_point import OneCoincidentMPC
from ...qp.box_warm import input_space_qp
from ...qp.mpc_qp import BIG, MPCQPData
from ..generated import Generated, emit
from .qp_dense import QP_TOL

Array = NDArray[np.float64]

__all__ = ["MAX_HU", "MAX_TABLE_BYTES", "check_exportable", "check_tables", "emit_mpc",
           "emit_one_point", "qp_sizes"]

#: largest control horizon exported [samples] (the solvers' stack arrays grow as Hu^2)
MAX_HU = 24
#: largest constant tables of one exported controller [bytes]
MAX_TABLE_BYTES = 64 * 1024


def check_exportable(ctrl: Any) -> None:
    """Raise ValueError naming a setting of the MPC ``ctrl`` that cannot be exported."""
    if getattr(ctrl, "disturbance", False):
        raise ValueError("disturbance=True cannot be exported to C: the output-disturbance "
                         "observer (innovation-gated) has no C emitter; export the MPC "
                         "with disturbance=False (the thesis setting)")
    if ctrl.Hu > MAX_HU:
        raise ValueError(f"Hu = {ctrl.Hu} exceeds the exportable control horizon "
                         f"{MAX_HU} (the QP solver's fixed-size arrays grow as Hu^2)")
    if ctrl.Hp + ctrl.nx + 2 > 400:
        raise ValueError(f"Hp = {ctrl.Hp}: the parameter vector would have "
                         f"{ctrl.Hp + ctrl.nx + 2} entries; at most 400 are exported")


def check_tables(tables: dict[str, Any]) -> int:
    """Bytes of the constant ``tables``; ValueError beyond :data:`MAX_TABLE_BYTES`."""
    nbytes = int(sum(8 * max(np.asarray(v).size, 1) for v in tables.values()))
    if nbytes > MAX_TABLE_BYTES:
        raise ValueError(f"the horizon needs {nbytes} bytes of constant tables, more than the "
                         f"{MAX_TABLE_BYTES} bytes (64 KiB) exported; shorten Hp or Hu")
    return nbytes


def qp_sizes(n: int, m: int, box: bool) -> dict[str, Any]:
    """Context of ``mpc_common.c.jinja``'s ``qp_solvers``: ``n`` variables, ``m >= 2 n`` rows.

    The variables of ``qp_dense.c.jinja`` (see
    :func:`~mpc_muscle.codegen.emitters.qp_dense.qp_source`); ``box``: with ``qp_box``.
    """
    return {"n": n, "m": m, "box": box, "tol": QP_TOL}


def _one_sided(d: MPCQPData) -> tuple[Array, Array, Array]:
    """``(A_c, L_c, b_c0)``: the QP rows as ``A_c z >= b_c0 - L_c p`` (finite sides only)."""
    Aq, Lb, l0, u0 = d.Aqp, d.Lb, d.l0, d.u0
    rows_a, rows_l, rows_b = [], [], []
    for i in range(Aq.shape[0]):
        if l0[i] > -BIG:
            rows_a.append(Aq[i])
            rows_l.append(Lb[i])
            rows_b.append(l0[i])
        if u0[i] < BIG:
            rows_a.append(-Aq[i])
            rows_l.append(-Lb[i])
            rows_b.append(-u0[i])
    return np.array(rows_a), np.array(rows_l), np.array(rows_b)


@emit.register(MPC)
def emit_mpc(ctrl: MPC) -> Generated:
    """C of an :class:`~mpc_muscle.controllers.mpc.MPC` (input, rate and soft output bounds)."""
    check_exportable(ctrl)
    law = ctrl.law
    tables: dict[str, Any] = {"A0": law.A0}
    ctx: dict[str, Any] = {}
    if not law.constrained:
        kind, solver, qp = "unconstrained", "unconstrained law, clipped", None
        tables["K0"] = law.K0
    elif not (law.has_rate or law.has_soft):
        kind, solver = "box", "exact box active set (input bounds)"
        Pv, Fv = input_space_qp(law.qp.P, law.qp.Fq, law.layout.iu)
        tables.update(PV=Pv, FV=Fv, KV=-np.linalg.solve(Pv, Fv))
        qp = qp_sizes(law.Hu, 2 * law.Hu, box=True)
    else:
        kind, solver = "qp", "exact dual active set, Goldfarb-Idnani (rate / soft bounds)"
        q = law.qp
        Ac, Lc, bc0 = _one_sided(q)
        tables.update(K0=law.K0, CCHK=law.Cchk, CLO=q.clo, CHI=q.chi, FQ=q.Fq, PQP=q.Pqp,
                      AC=Ac, LC=Lc, BC0=bc0)
        ctx.update(nz=q.Pqp.shape[0], mc=Ac.shape[0], nr=q.clo.size)
        qp = qp_sizes(ctx["nz"], max(ctx["mc"], 2 * ctx["nz"]), box=False)
    nbytes = check_tables(tables)
    ctx.update(law=law, kind=kind, solver=solver, Ts=ctrl.Ts, tables=tables,
               table_bytes=nbytes, qp=qp)
    return Generated(template="mpc", context=ctx, preview=ctrl.Hp, table_bytes=nbytes,
                     doc=f"MPC Hp {ctrl.Hp} Hu {ctrl.Hu} ({kind}, thesis 5.6)", solver=solver,
                     safe="s->u_last", extra={"kind": kind})


@emit.register(OneCoincidentMPC)
def emit_one_point(ctrl: OneCoincidentMPC) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.one_point.OneCoincidentMPC` (Eq. 5.13)."""
    if ctrl.Hp > 400:
        raise ValueError(f"Hp = {ctrl.Hp}: at most 400 preview samples are exported")
    law = ctrl.law
    nbytes = check_tables({"W": law.w, "A0": law.A0})
    ctx = {"law": law, "Hp": ctrl.Hp, "Tref": ctrl.Tref, "u_min": ctrl.u_min,
           "u_max": ctrl.u_max, "u_op": ctrl.u_op, "y_op": ctrl.y_op,
           "npu": law.nx - law.na, "table_bytes": nbytes}
    return Generated(template="mpc_one_point", context=ctx, preview=ctrl.Hp,
                     table_bytes=nbytes, doc=f"MPC one coincident point Hp {ctrl.Hp} (thesis 5.4)",
                     solver="closed form (Eq. 5.13)", safe="s->u_last")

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
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...controllers.base import MAX_MEASUREMENT
from ...controllers.mpc import MPC
from ...controllers.one_point import OneCoincidentMPC
from ...qp.box_warm import input_space_qp
from ...qp.mpc_law import MPCLaw
from ...qp.mpc_qp import BIG, MPCQPData
from ..cwriter import c_array, c_double
from ..generated import Generated, emit
from .qp_dense import qp_source

__all__ = ["MAX_HU", "MAX_TABLE_BYTES", "MPC_PRELUDE", "emit_mpc", "emit_one_point",
           "history_source"]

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


def tables_source(tables: dict[str, Any]) -> str:
    """Return ``static const double`` definitions of ``tables`` (name -> array), exact."""
    return "".join(c_array("double", k, v) for k, v in tables.items())


def history_source(na: int, npu: int, u_op: float) -> str:
    """C of the ARX-form history (``ARXHistory.start`` / ``push``) on ``double *x``."""
    shift_y = "".join(f"    x[{i}] = x[{i - 1}];\n" for i in range(na - 1, 0, -1))
    shift_u = "".join(f"    x[{na + i}] = x[{na + i - 1}];\n" for i in range(npu - 1, 0, -1))
    push_u = f"{shift_u}    x[{na}] = ud;\n" if npu > 0 else "    (void)ud;\n"
    start_u = (f"    for (i = {na}; i < {na + npu}; ++i) {{\n        x[i] = {c_double(-u_op)};\n"
               f"    }}\n") if npu > 0 else ""
    return f"""
/* ARXHistory.start: at rest at the first measurement (past inputs 0 V) */
static void hist_start(double *x, double yd)
{{
    int i;
    for (i = 0; i < {na}; ++i) {{
        x[i] = yd;
    }}
{start_u}}}

/* ARXHistory.push: y(k) - y_op = yd, u(k-1) - u_op = ud */
static void hist_push(double *x, double yd, double ud)
{{
{shift_y}    x[0] = yd;
{push_u}}}
"""


def common_defines(law: MPCLaw) -> str:
    """``#define`` lines shared by the MPC sources (sizes, bounds, operating point)."""
    d, lay = c_double, law.layout
    return (f"#define HP {lay.Hp}\n#define HU {law.Hu}\n#define NX {lay.nx}\n"
            f"#define NP {lay.n_p}\n#define IX {lay.ix}\n#define IU {lay.iu}\n"
            f"#define UMIN {d(law.u_min)}\n#define UMAX {d(law.u_max)}\n"
            f"#define UOP {d(law.u_op)}\n#define YOP {d(law.y_op)}\n"
            f"#define YMAX {d(MAX_MEASUREMENT)}\n")


C_HELPERS = """
static double clip(double u) { return u < UMIN ? UMIN : (u > UMAX ? UMAX : u); }

static double dot(const double *a, const double *b, int n)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        s += a[i] * b[i];
    }
    return s;
}

/* hold the last command (clipped), flagged */
static double hold(double *u_last, int *status, int code)
{
    double u = clip(*u_last);
    *u_last = u;
    *status = code;
    return u;
}
"""

#: MPC.step up to the solve, shared by the fixed and the adaptive MPC: the preview into p,
#: the history (a bad y replaced by the one-step prediction a0 x + b0 u(k-1)), u(k-1) and the
#: operating point; returns 1 when the step holds the last command (a bad measurement)
MPC_PRELUDE = """
static int mpc_prelude(@P@_state *s, double y, const double *r, const double *a0, double b0,
                       double *u_prev)
{
    double *p = s->p;
    int i, bad = !(y >= -YMAX && y <= YMAX);
    for (i = 0; i < HP; ++i) {
        p[i] = r[i];
    }
    if (bad && !s->started) {
        return 1;
    }
    *u_prev = s->u_last - UOP;
    if (!s->started) {
        hist_start(p + IX, y - YOP);
        s->started = 1;
    } else {
        hist_push(p + IX, bad ? dot(a0, p + IX, NX) + b0 * *u_prev : y - YOP, *u_prev);
    }
    p[IU] = *u_prev;
    if (YOP != 0.0) {
        for (i = 0; i < HP; ++i) {
            p[i] -= YOP;
        }
    }
    return bad;
}
"""

#: the MPC step (MPC.step): the prelude, then ``solve`` (defined by the variant)
_STEP = MPC_PRELUDE + """
static double step_core(@P@_state *s, double y, const double *r, int *status)
{
    double u_prev = 0.0, u;
    if (mpc_prelude(s, y, r, A0, B0, &u_prev)) {
        return hold(&s->u_last, status, @P@_STATUS_BAD_MEASUREMENT);
    }
    u = solve(s, u_prev, status);
    if (u != u) {
        return hold(&s->u_last, status, @P@_STATUS_FALLBACK);
    }
    s->u_last = u;
    return u;
}
"""

_SOLVE_UNC = """
static double solve(@P@_state *s, double u_prev, int *status)
{
    *status = @P@_STATUS_UNCONSTRAINED;
    return clip(u_prev + dot(K0, s->p, NP) + UOP);
}
"""

_SOLVE_BOX = """
static double solve(@P@_state *s, double u_prev, int *status)
{
    double v[HU], q[HU], lo[HU], hi[HU];
    int i, fast = 1, any = 0;
    (void)u_prev;
    for (i = 0; i < HU; ++i) {              /* the unconstrained law v = K_v p */
        v[i] = dot(KV + i * NP, s->p, NP);
        if (!(v[i] <= VHI + QP_TOL && -v[i] <= -VLO + QP_TOL)) {
            fast = 0;
        }
    }
    if (fast) {
        for (i = 0; i < HU; ++i) {
            s->key[i] = 0;
        }
        *status = @P@_STATUS_FAST_PATH;
        return clip(v[0] + UOP);
    }
    for (i = 0; i < HU; ++i) {
        q[i] = dot(FV + i * NP, s->p, NP);
        lo[i] = VLO;
        hi[i] = VHI;
    }
    if (!(dot(q, q, HU) <= 1e300)) {
        return 0.0 / 0.0;                   /* non-finite data: the caller holds */
    }
    if (qp_box(HU, PV, q, lo, hi, s->key, v) == 0) {
        return 0.0 / 0.0;
    }
    for (i = 0; i < HU; ++i) {
        any |= s->key[i] != 0;
    }
    *status = any ? @P@_STATUS_SOLVED : @P@_STATUS_FAST_PATH;
    return clip(v[0] + UOP);
}
"""

_SOLVE_QP = """
static double solve(@P@_state *s, double u_prev, int *status)
{
    const double *p = s->p;
    double z[NZ], q[NZ], b[MC];
    int W[NZ], nw = 0, i, j, fast = 1;
    for (i = 0; i < NR; ++i) {              /* the fast path: the unconstrained optimum */
        double c = dot(CCHK + i * NP, p, NP);
        if (!(c >= CLO[i] && c <= CHI[i])) {
            fast = 0;
        }
    }
    if (fast) {
        *status = @P@_STATUS_FAST_PATH;
        return clip(u_prev + dot(K0, p, NP) + UOP);
    }
    for (i = 0; i < HU; ++i) {
        q[i] = dot(FQ + i * NP, p, NP);
    }
    for (i = HU; i < NZ; ++i) {
        q[i] = QSOFT;
    }
    for (j = 0; j < MC; ++j) {
        b[j] = BC0[j] - dot(LC + j * NP, p, NP);
    }
    if (!(dot(q, q, NZ) + dot(b, b, MC) <= 1e300)) {
        return 0.0 / 0.0;
    }
    if (qp_dual(NZ, MC, PQP, q, AC, b, z, W, &nw) == 0) {
        /* infeasible (or not solved): the saturated unconstrained move, flagged */
        *status = @P@_STATUS_FALLBACK;
        return clip(u_prev + dot(K0, p, NP) + UOP);
    }
    *status = @P@_STATUS_SOLVED;
    return clip(u_prev + z[0] + UOP);
}
"""


def _one_sided(d: MPCQPData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    d = c_double
    tables: dict[str, Any] = {"A0": law.A0, "K0": law.K0}
    defines = common_defines(law) + f"#define B0 {d(law.B0)}\n"
    lo_u, hi_u = law.u_min - law.u_op, law.u_max - law.u_op
    fields = ("    double p[NP_];     /* [T(k+1..k+Hp) ; x(k) ; u(k-1) ; 1], deviations */\n"
              "    double u_last;     /* last command [V] */\n"
              "    int started;       /* a first good measurement was seen */\n")
    qp = ""
    if not law.constrained:
        kind, solve, solver = "unconstrained", _SOLVE_UNC, "unconstrained law, clipped"
    elif not (law.has_rate or law.has_soft):
        q = law.qp
        Pv, Fv = input_space_qp(q.P, q.Fq, law.layout.iu)
        del tables["K0"]
        tables.update(PV=Pv, FV=Fv, KV=-np.linalg.solve(Pv, Fv))
        defines += f"#define VLO {d(lo_u)}\n#define VHI {d(hi_u)}\n"
        kind, solve, solver = "box", _SOLVE_BOX, "exact box active set (input bounds)"
        fields += "    signed char key[HU_]; /* active set of the last box QP */\n"
        qp = qp_source(law.Hu, 2 * law.Hu, box=True)
    else:
        q = law.qp
        Ac, Lc, bc0 = _one_sided(q)
        nz = q.Pqp.shape[0]
        tables.update(CCHK=law.Cchk, CLO=q.clo, CHI=q.chi, FQ=q.Fq, PQP=q.Pqp, AC=Ac, LC=Lc,
                      BC0=bc0)
        defines += (f"#define NZ {nz}\n#define MC {Ac.shape[0]}\n#define NR {q.clo.size}\n"
                    f"#define QSOFT {d(q.q_soft)}\n")
        kind, solve = "qp", _SOLVE_QP
        solver = "exact dual active set, Goldfarb-Idnani (rate / soft bounds)"
        qp = qp_source(nz, max(Ac.shape[0], 2 * nz), box=False)
    nbytes = check_tables(tables)
    history = history_source(law.layout.na, law.layout.nx - law.layout.na, law.u_op)
    fields = fields.replace("NP_", str(ctrl.n_p)).replace("HU_", str(ctrl.Hu))
    reset_key = "    for (i = 0; i < HU; ++i) {\n        s->key[i] = 0;\n    }\n" \
        if kind == "box" else ""
    src = f"""/* @P@.c: MPC ({kind}), Hp {ctrl.Hp}, Hu {ctrl.Hu}, Ts {ctrl.Ts:g} s,
 * u in [{ctrl.u_min:g}, {ctrl.u_max:g}] V; {solver}. mpc_muscle.codegen */
#include <math.h>
#include "@P@.h"

{defines}
{tables_source(tables)}
size_t @P@_table_bytes(void) {{ return {nbytes}; }}

void @P@_reset(@P@_state *s)
{{
    int i;
    for (i = 0; i < NP; ++i) {{
        s->p[i] = 0.0;
    }}
    s->p[NP - 1] = 1.0;
    s->u_last = 0.0;
    s->started = 0;
{reset_key}}}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}
{C_HELPERS}{history}{qp}{solve}{_STEP}"""
    return Generated(src, fields, preview=ctrl.Hp, table_bytes=nbytes,
                     doc=f"MPC Hp {ctrl.Hp} Hu {ctrl.Hu} ({kind}, thesis 5.6)", solver=solver,
                     safe="s->u_last", extra={"kind": kind})


_ONE_POINT = """
static double step_core(@P@_state *s, double y, const double *r, int *status)
{
    double *z = s->z;
    double s_first = r[0], s_end = r[HP - 1], u_prev, yd = 0.0, s_k, u;
    int bad = !(y >= -YMAX && y <= YMAX);
    if (bad && !s->started) {
        return hold(&s->u_last, status, @P@_STATUS_BAD_MEASUREMENT);
    }
    u_prev = s->u_last - UOP;
    if (!s->started) {
        yd = y - YOP;
        hist_start(z, yd);
        s->started = 1;
    } else {
        yd = bad ? s->y_pred : y - YOP;
        hist_push(z, yd, u_prev);
    }
    z[NX] = u_prev;
    s_k = s->have_s ? s->s_now : s_first;
    s->s_now = s_first;
    s->have_s = 1;
    if (bad) {
        u = clip(s->u_last);
        *status = @P@_STATUS_BAD_MEASUREMENT;
    } else {
        double r_traj = s_end - YOP - LAM * (s_k - YOP - yd);
        double du = (r_traj - dot(W, z, NX + 1)) / S;
        u = u_prev + du + UOP;
        if (u != u) {
            u = clip(s->u_last);
            *status = @P@_STATUS_FALLBACK;
        } else {
            u = clip(u);
            *status = @P@_STATUS_OK;
        }
    }
    s->u_last = u;
    s->y_pred = dot(A0, z, NX) + B0 * (u - UOP);
    return u;
}
"""


@emit.register(OneCoincidentMPC)
def emit_one_point(ctrl: OneCoincidentMPC) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.one_point.OneCoincidentMPC` (Eq. 5.13)."""
    d = c_double
    if ctrl.Hp > 400:
        raise ValueError(f"Hp = {ctrl.Hp}: at most 400 preview samples are exported")
    law = ctrl.law
    tables = {"W": law.w, "A0": law.A0}
    nbytes = check_tables(tables)
    src = f"""/* @P@.c: MPC with one coincident point, Hp {ctrl.Hp}, Tref {ctrl.Tref:g} s,
 * u in [{ctrl.u_min:g}, {ctrl.u_max:g}] V (thesis 5.4, Eq. 5.13). mpc_muscle.codegen */
#include "@P@.h"

#define HP {ctrl.Hp}
#define NX {ctrl.nx}
#define S {d(law.S)}
#define LAM {d(law.lam)}
#define B0 {d(law.B0)}
#define UMIN {d(ctrl.u_min)}
#define UMAX {d(ctrl.u_max)}
#define UOP {d(ctrl.u_op)}
#define YOP {d(ctrl.y_op)}
#define YMAX {d(MAX_MEASUREMENT)}

{tables_source(tables)}
size_t @P@_table_bytes(void) {{ return {nbytes}; }}

void @P@_reset(@P@_state *s)
{{
    int i;
    for (i = 0; i <= NX; ++i) {{
        s->z[i] = 0.0;
    }}
    s->u_last = 0.0;
    s->s_now = 0.0;
    s->y_pred = 0.0;
    s->have_s = 0;
    s->started = 0;
}}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}
{C_HELPERS}{history_source(ctrl.na, ctrl.nx - ctrl.na, ctrl.u_op)}{_ONE_POINT}"""
    fields = (f"    double z[{ctrl.nx + 1}];  /* [x(k) ; u(k-1)], deviations */\n"
              "    double u_last;   /* last command [V] */\n"
              "    double s_now;    /* r(k) as previewed at k-1 [mm] */\n"
              "    double y_pred;   /* one-step prediction of the next output (deviation) */\n"
              "    int have_s;\n    int started;\n")
    return Generated(src, fields, preview=ctrl.Hp, table_bytes=nbytes,
                     doc=f"MPC one coincident point Hp {ctrl.Hp} (thesis 5.4)",
                     solver="closed form (Eq. 5.13)", safe="s->u_last")

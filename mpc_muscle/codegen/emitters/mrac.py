"""MRAC (thesis section 5.3) as C: the projection update, b_1 projection and innovation gate.

The C step is ``MRAC.step`` statement by statement: the same regressor, the same order of the
sums (left to right, as the Python loops, ``sum`` and :func:`mpc_muscle._ordered.dot` add), the
a(k) rule of Eq. 5.8, the projection of the input gain onto its nominal sign and ``b1_min``, the
:class:`~mpc_muscle.estimation.outliers.InnovationGate` (:func:`gate_c`, shared with the
Bouc-Wen hybrid of the On/Off emitter) and the control law of Eq. 5.9. Every operation is an
IEEE double operation in the Python order (no BLAS, no fused multiply-add: the build uses
``-ffp-contract=off``), so the commands are equal to the bit.
"""

from __future__ import annotations

import math

from ...controllers.base import MAX_MEASUREMENT
from ...controllers.mrac import MRAC
from ...estimation.outliers import InnovationGate
from ..cwriter import c_array, c_double
from ..generated import Generated, emit

__all__ = ["emit_mrac", "gate_c", "gate_fields"]


def gate_fields(name: str) -> str:
    """Return the state members of one innovation gate called ``name``."""
    return (f"    double {name}_scale;  /* EWMA of accepted |e| */\n"
            f"    long {name}_n;        /* accepted samples */\n"
            f"    long {name}_run;      /* rejections in a row */\n"
            f"    long {name}_rejected; /* rejections so far */\n"
            f"    int {name}_restarted;\n")


def gate_c(name: str, gate: InnovationGate) -> str:
    """Return C of ``InnovationGate.accept`` / ``reset`` for the gate ``name`` (static functions).

    ``static int NAME_accept(@P@_state *s, double e)`` and ``static void NAME_reset(@P@_state
    *s)``, the gate's settings as constants.
    """
    d = c_double
    kmad = gate.k * math.sqrt(math.pi / 2.0)   # as InnovationGate.threshold: (k * 1.2533) * s
    return f"""
static void {name}_reset(@P@_state *s)
{{
    s->{name}_scale = 0.0; s->{name}_n = 0; s->{name}_run = 0; s->{name}_rejected = 0;
    s->{name}_restarted = 0;
}}

/* InnovationGate.accept: k {gate.k:g}, floor {gate.floor:g}, persist {gate.persist},
 * alpha {gate.alpha:g}, warmup {gate.warmup} */
static int {name}_accept(@P@_state *s, double e)
{{
    double a = fabs(e), thr, t;
    s->{name}_restarted = 0;
    if (!(a - a == 0.0)) {{
        s->{name}_rejected += 1;
        return 0;
    }}
    if (s->{name}_n >= {gate.warmup}L) {{
        t = {d(kmad)} * s->{name}_scale;
        thr = t > {d(gate.floor)} ? t : {d(gate.floor)};
        if (a > thr) {{
            s->{name}_run += 1;
            if (s->{name}_run <= {gate.persist}L) {{
                s->{name}_rejected += 1;
                return 0;
            }}
            s->{name}_scale = a;
            if (s->{name}_n < {gate.warmup}L) s->{name}_n = {gate.warmup}L;
            s->{name}_restarted = 1;
        }}
    }}
    s->{name}_run = 0;
    s->{name}_scale = s->{name}_n == 0 ? a
        : {d(1.0 - gate.alpha)} * s->{name}_scale + {d(gate.alpha)} * a;
    s->{name}_n += 1;
    return 1;
}}
"""


@emit.register(MRAC)
def emit_mrac(ctrl: MRAC) -> Generated:
    """C of an :class:`~mpc_muscle.controllers.mrac.MRAC` (tables: theta(0))."""
    d = c_double
    m = ctrl.model
    na, nb = m.na, m.nb
    nth = na + nb
    nx = m.nx
    npu = m.n_past_u
    if m.nk != 1 or npu != nb - 1:      # MRAC requires nk = 1; the regressor below assumes it
        raise ValueError(f"controller: MRAC with input delay nk = {m.nk} cannot be exported "
                         f"(the C regressor is written for nk = 1)")
    gate = ctrl.innovation_gate
    ib = na
    push_u = ("" if npu == 0 else
              "    for (i = NX - 1; i > NA; --i) s->x[i] = s->x[i - 1];\n"
              "    s->x[NA] = s->u1;\n")
    # regressor phi = [x_0 .. x_{na-1}, u1, x_na .. x_{na+nb-2}]
    phi = [f"    phi[{i}] = s->x[{i}];" for i in range(na)]
    phi.append(f"    phi[{na}] = s->u1;")
    phi += [f"    phi[{na + j}] = s->x[{na + j - 1}];" for j in range(1, nb)]
    rest2 = "".join(f"    r2 += th[{na + j}] * s->x[{na + j - 1}];\n" for j in range(1, nb))
    gate_src = gate_c("gate", gate) if gate is not None else ""
    gate_reset = "    gate_reset(s);\n" if gate is not None else ""
    outlier = ("isfinite_(e) && !gate_accept(s, e)" if gate is not None else "0")
    src = f"""/* @P@.c: MRAC, projection algorithm (thesis 5.3, Eq. 5.6-5.9),
 * ARX na {na} nb {nb} nk 1,
 * Ts {ctrl.Ts:g} s, lambda {ctrl.lam:g}, min_gain {ctrl.min_gain:g} mm/V, b1_min {ctrl.b1_min:g}
 * mm/V, ref_pole {ctrl.ref_pole:g}, adapt {int(ctrl.adapt)}, gate {gate is not None}.
 * mpc_muscle.codegen */
#include <math.h>
#include "@P@.h"

#define NTH {nth}
#define NX {nx}
#define NA {na}
#define IB {ib}
#define YMAX {d(MAX_MEASUREMENT)}
#define Y_OP {d(m.y_op)}
#define U_OP {d(m.u_op)}
#define UMIN {d(ctrl.u_min)}
#define UMAX {d(ctrl.u_max)}
#define LAM {d(ctrl.lam)}
#define MIN_GAIN {d(ctrl.min_gain)}
#define B1_MIN {d(ctrl.b1_min)}
#define B1_SIGN {d(ctrl._b1_sign)}
#define REF_POLE {d(ctrl.ref_pole)}
#define ADAPT {int(ctrl.adapt)}
/* one term of mpc_muscle._ordered.dot: a rounded multiply, then a rounded add */
#define DOT_STEP(a, b, acc) ((acc) + (a) * (b))

{c_array("double", "THETA0", m.theta)}
size_t @P@_table_bytes(void) {{ return sizeof THETA0; }}

static int isfinite_(double v) {{ return v - v == 0.0; }}
{gate_src}
void @P@_reset(@P@_state *s)
{{
    int i;
    for (i = 0; i < NTH; ++i) s->theta[i] = THETA0[i];
    for (i = 0; i < NX; ++i) s->x[i] = 0.0;
    s->started = 0;
    s->u1 = -U_OP;
    s->have_lstar = 0;
    s->l_star = 0.0;
    s->cmd = 0.0;
    s->a = 0.0;
    s->outlier = 0;
{gate_reset}}}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}

static double step_core(@P@_state *s, double y, const double *r, int *status)
{{
    double phi[NTH], cand[NTH], gain[NTH], yk, e, pp, den, a_k, l_star, rest, r2, b1, target;
    double u_dev, u, u_sat, t;
    const double *th;
    int i, outlier, finite;
    if (!(y >= -YMAX && y <= YMAX)) {{      /* NaN, inf, absurd: hold the last command */
        *status = @P@_STATUS_BAD_MEASUREMENT;
        return s->cmd;
    }}
    yk = y - Y_OP;
    if (!s->started) {{                      /* at rest at the first measurement */
        for (i = 0; i < NA; ++i) s->x[i] = yk;
        for (i = NA; i < NX; ++i) s->x[i] = -U_OP;
        s->started = 1;
    }}
    a_k = 0.0;
{chr(10).join(phi)}
    t = 0.0;
    for (i = 0; i < NTH; ++i) t = DOT_STEP(phi[i], s->theta[i], t);
    e = yk - t;
    outlier = {outlier};
    if (ADAPT && !outlier) {{
        pp = 0.0;
        for (i = 0; i < NTH; ++i) pp = DOT_STEP(phi[i], phi[i], pp);
        den = 1.0 + pp;
        for (i = 0; i < NTH; ++i) gain[i] = phi[i] / den;
        a_k = 1.0;
        for (i = 0; i < NTH; ++i) cand[i] = s->theta[i] + gain[i] * e;
        if (fabs(cand[IB]) < MIN_GAIN) {{         /* a(k) rule of Eq. 5.8 */
            a_k = LAM;
            for (i = 0; i < NTH; ++i) cand[i] = s->theta[i] + LAM * gain[i] * e;
            if (fabs(cand[IB]) < MIN_GAIN) {{
                a_k = 0.0;
                for (i = 0; i < NTH; ++i) cand[i] = s->theta[i];
            }}
        }}
        if (B1_SIGN * cand[IB] < B1_MIN) cand[IB] = B1_SIGN * B1_MIN;   /* projection */
        finite = 1;
        for (i = 0; i < NTH; ++i) finite = finite && isfinite_(cand[i]);
        if (finite) for (i = 0; i < NTH; ++i) s->theta[i] = cand[i];
    }}
    if (!s->have_lstar) {{ s->l_star = yk + Y_OP; s->have_lstar = 1; }}
    l_star = REF_POLE * s->l_star + (1.0 - REF_POLE) * r[0];
    s->l_star = l_star;
    /* history to time k */
    for (i = NA - 1; i > 0; --i) s->x[i] = s->x[i - 1];
    s->x[0] = yk;
{push_u}    th = s->theta;
    rest = 0.0;
    for (i = 0; i < NA; ++i) rest += th[i] * s->x[i];
    r2 = 0.0;
{rest2}    rest = rest + r2;
    b1 = th[IB];
    target = l_star - Y_OP;
    if (fabs(b1) >= MIN_GAIN) {{
        u_dev = (target - rest) / b1;
    }} else {{
        t = (target - rest) * (b1 != 0.0 ? b1 : 1.0);
        u_dev = copysign(HUGE_VAL, t);
    }}
    u = u_dev + U_OP;
    if (!isfinite_(u)) u = u > 0.0 ? UMAX : UMIN;
    u_sat = u > UMIN ? u : UMIN;
    u_sat = u_sat < UMAX ? u_sat : UMAX;
    s->u1 = u_sat - U_OP;
    s->cmd = u_sat;
    s->a = a_k;
    s->outlier = outlier;
    *status = @P@_STATUS_OK;
    return u_sat;
}}
"""
    fields = (f"    double theta[{nth}];  /* [a_1 .. a_na, b_1 .. b_nb] */\n"
              f"    double x[{nx}];      /* ARX-form history x(k-1) (deviations) */\n"
              "    double u1;        /* u(k-1) - u_op [V] */\n"
              "    double l_star;    /* reference model output [mm] */\n"
              "    double cmd;       /* last command [V] */\n"
              "    double a;         /* a(k) of the last update */\n"
              "    int started;\n"
              "    int have_lstar;\n"
              "    int outlier;\n"
              + (gate_fields("gate") if gate is not None else ""))
    return Generated(src, fields, preview=1, table_bytes=8 * nth,
                     doc="MRAC, projection algorithm (thesis 5.3)",
                     solver="closed form (Eq. 5.8, 5.9)", safe="s->cmd")

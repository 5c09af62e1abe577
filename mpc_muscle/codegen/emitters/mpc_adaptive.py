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
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ...controllers.adaptive import AdaptiveMPC
from ...estimation.outliers import MAD_TO_STD
from ...estimation.rls_support import RLSSettings
from ...qp.box_warm import input_space_qp
from ...qp.condensing import step_response_condense
from ..casadi_c import casadi_source
from ..cwriter import c_double
from ..generated import Generated, emit
from .mpc import (
    C_HELPERS,
    MPC_PRELUDE,
    check_exportable,
    check_tables,
    common_defines,
    history_source,
    tables_source,
)
from .qp_dense import qp_source

__all__ = ["emit_adaptive_mpc", "rebuild_function"]

_PLACEHOLDER = "ZZPREFIXZZ"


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


def _regressor_c(m: Any) -> str:
    """C filling ``phi`` from the history ``x`` and ``u1`` (``ARX.regressor``)."""
    out = [f"    phi[{i}] = x[{i}];\n" for i in range(m.na)]
    if m.nk > 1:
        out.append("    (void)u1;\n")
    for j in range(m.nb):
        k = m.nk - 1 + j                       # us = [u1, x[na:]]
        out.append(f"    phi[{m.na + j}] = {'u1' if k == 0 else f'x[{m.na + k - 1}]'};\n")
    return "".join(out)


def _model_row_c(m: Any) -> str:
    """C setting ``a0`` (first row of the ARX-form A) and ``b0`` from ``th``."""
    out = [f"    a0[{i}] = 0.0;\n" for i in range(m.nx)]
    tl = m.theta_layout
    out += [f"    a0[{j}] = th[{idx}];\n" for j, idx in enumerate(tl.a0_index) if idx >= 0]
    out.append(f"    *b0 = {f'th[{tl.b0_index}]' if tl.b0_index >= 0 else '0.0'};\n")
    return "".join(out)


_STEP = """
/* the box QP data of th (CasADi); 0 (and nothing changed) when not finite */
static int rebuild(@P@_state *s, const double *th)
{
    const double *arg[RB_ARG];
    double *res[RB_RES], pv[HU * HU], fv[HU * NP], w[RB_W];
    int iw[RB_IW], i;
    arg[0] = th;
    res[0] = pv;
    res[1] = fv;
    @P@_rebuild(arg, res, iw, w, 0);
    if (!(dot(pv, pv, HU * HU) + dot(fv, fv, HU * NP) <= 1e300)) {
        return 0;
    }
    for (i = 0; i < HU * HU; ++i) {
        s->pv[i] = pv[i];
    }
    for (i = 0; i < HU * NP; ++i) {
        s->fv[i] = fv[i];
    }
    for (i = 0; i < NTH; ++i) {
        s->th_hat[i] = th[i];
    }
    model_row(th, s->a0, &s->b0);
    return 1;
}

static void regressor(const double *x, double u1, double *phi)
{
@REGRESSOR@}

/* InnovationGate.accept */
static int gate_accept(@P@_state *s, double e)
{
    double a = fabs(e);
    s->g_restarted = 0;
    if (!(a <= HUGE_VAL)) {
        return 0;
    }
    if (s->g_n >= G_WARMUP && a > (G_K * G_MAD * s->g_scale > G_FLOOR
                                   ? G_K * G_MAD * s->g_scale : G_FLOOR)) {
        s->g_run += 1;
        if (s->g_run <= G_PERSIST) {
            return 0;
        }
        s->g_scale = a;
        if (s->g_n < G_WARMUP) {
            s->g_n = G_WARMUP;
        }
        s->g_restarted = 1;
    }
    s->g_run = 0;
    s->g_scale = s->g_n == 0 ? a : (1.0 - G_ALPHA) * s->g_scale + G_ALPHA * a;
    if (s->g_n <= G_WARMUP) {
        s->g_n += 1;                        /* only n >= warmup and n == 0 matter */
    }
    return 1;
}

/* RLS.update (standard form, forgetting); returns RLS_OK, RLS_REJECTED, RLS_OUTLIER,
 * RLS_RESTART or RLS_RESET; th_out is the projected estimate after an RLS_OK. */
static int rls_update(@P@_state *s, const double *phi, double y, double *th_out)
{
    double Pphi[NTH], v[NTH], den = LAMBDA, eps = y, sq = 0.0, tr, sd;
    int i, j;
    for (i = 0; i < NTH; ++i) {
        sq += (phi[i] * 1e-160) * phi[i];
    }
    if (!(sq <= 1e150 * 1e-160 && y - y == 0.0)) {
        return RLS_REJECTED;
    }
    for (i = 0; i < NTH; ++i) {
        Pphi[i] = dot(s->P + i * NTH, phi, NTH);
    }
    den += dot(phi, Pphi, NTH);
    eps -= dot(phi, s->th, NTH);
    if (!(den - den == 0.0 && eps - eps == 0.0)) {
        return RLS_REJECTED;
    }
    if (!(den > 0.0)) {
        for (i = 0; i < NTH * NTH; ++i) {
            s->P[i] = P0[i];
        }
        return RLS_RESET;
    }
    if (HAS_GATE) {
        int ok = gate_accept(s, eps);
        if (!ok) {
            return RLS_OUTLIER;
        }
        if (s->g_restarted) {
            return RLS_RESTART;
        }
    }
    sd = 1.0 / sqrt(den);
    for (i = 0; i < NTH; ++i) {
        s->th[i] += Pphi[i] * (eps / den);
        v[i] = Pphi[i] * sd;
    }
    for (i = 0; i < NTH; ++i) {
        for (j = 0; j < NTH; ++j) {
            s->P[i * NTH + j] -= v[i] * v[j];
        }
    }
    if (LAMBDA != 1.0) {
        tr = 0.0;
        for (i = 0; i < NTH * NTH; ++i) {
            s->P[i] *= INV_LAMBDA;
        }
        for (i = 0; i < NTH; ++i) {
            tr += s->P[i * NTH + i];
        }
        if (CHECK_TRACE) {
            if (tr > MAX_TRACE) {
                for (i = 0; i < NTH * NTH; ++i) {
                    s->P[i] = ON_RESET ? P0[i] : s->P[i] * (MAX_TRACE / tr);
                }
            }
        } else if (!(tr <= 1e100)) {
            for (i = 0; i < NTH * NTH; ++i) {
                s->P[i] = P0[i];
            }
        }
    }
    for (i = 0; i < NTH; ++i) {
        th_out[i] = s->th[i];
    }
    if (SIGN_INDEX >= 0 && th_out[SIGN_AT] * SIGN < MIN_ABS) {
        th_out[SIGN_AT] = MIN_ABS > 0.0 ? SIGN * MIN_ABS : 0.0;
    }
    return RLS_OK;
}

/* MPC.step on the current box QP (s->pv, s->fv) */
static double mpc_step(@P@_state *s, double y, const double *r, int *status)
{
    double *p = s->p;
    double u_prev = 0.0, u, v[HU], q[HU], lo[HU], hi[HU];
    int i, any = 0;
    if (mpc_prelude(s, y, r, s->a0, s->b0, &u_prev)) {
        return hold(&s->u_last, status, @P@_STATUS_BAD_MEASUREMENT);
    }
    for (i = 0; i < HU; ++i) {
        q[i] = dot(s->fv + i * NP, p, NP);
        lo[i] = CONSTRAINED ? VLO : -HUGE_VAL;
        hi[i] = CONSTRAINED ? VHI : HUGE_VAL;
    }
    if (!(dot(q, q, HU) <= 1e300) || qp_box(HU, s->pv, q, lo, hi, s->key, v) == 0) {
        return hold(&s->u_last, status, @P@_STATUS_FALLBACK);
    }
    for (i = 0; i < HU; ++i) {
        any |= s->key[i] != 0;
    }
    *status = !CONSTRAINED ? @P@_STATUS_UNCONSTRAINED
        : (any ? @P@_STATUS_SOLVED : @P@_STATUS_FAST_PATH);
    u = clip(v[0] + UOP);
    s->u_last = u;
    return u;
}

static double step_core(@P@_state *s, double y, const double *r, int *status)
{
    double phi[NTH], th[NTH], yk, u, y_meas = y;
    int good = y >= -YMAX && y <= YMAX, started = s->hx_started, i;
    yk = good ? y - YOP : 0.0;
    if (good && started) {
        int st;
        regressor(s->hx, s->u1, phi);
        st = rls_update(s, phi, yk, th);
        if (st == RLS_OK) {
            rebuild(s, th);                 /* a non-finite estimate keeps the model */
        } else if (st == RLS_OUTLIER) {
            yk = dot(phi, s->th_hat, NTH);  /* the spike replaced by the model's value */
            y = yk + YOP;
        } else if (st == RLS_RESTART) {
            for (i = 0; i < NX; ++i) {
                s->hx[i] = s->hxm[i];
            }
        }
    }
    if (!started) {
        if (!good) {
            return mpc_step(s, y, r, status);
        }
        hist_start(s->hx, yk);
        hist_start(s->hxm, yk);
        s->hx_started = 1;
        u = mpc_step(s, y, r, status);
    } else {
        if (!good) {
            regressor(s->hx, s->u1, phi);
            yk = dot(phi, s->th_hat, NTH);
        }
        u = mpc_step(s, y, r, status);
        hist_push(s->hxm, good ? y_meas - YOP : yk, s->u1);
        hist_push(s->hx, yk, s->u1);
    }
    s->u1 = u - UOP;
    return u;
}
"""


@emit.register(AdaptiveMPC)
def emit_adaptive_mpc(ctrl: AdaptiveMPC) -> Generated:
    """C of an :class:`~mpc_muscle.controllers.adaptive.AdaptiveMPC` (RLS + box QP)."""
    check_exportable(ctrl)
    rls = _check_rls(ctrl)
    m = ctrl.nominal
    d = c_double
    nth = m.na + m.nb
    fn = rebuild_function(ctrl)
    cs = casadi_source(fn, _PLACEHOLDER)
    gate = rls.innovation_gate
    tables = {"P0": rls.P0, "TH0": rls.theta0, "THN": np.asarray(m.theta, dtype=float)}
    nbytes = check_tables(tables)
    sign_index = -1 if rls.sign_index is None else int(rls.sign_index)
    mt = rls.max_trace
    law = ctrl.law
    defines = (common_defines(law)
               + f"#define NTH {nth}\n#define CONSTRAINED {int(ctrl.constrained)}\n"
               f"#define VLO {d(law.u_min - law.u_op)}\n#define VHI {d(law.u_max - law.u_op)}\n"
               f"#define LAMBDA {d(rls.forgetting)}\n#define INV_LAMBDA {d(rls.inv_forgetting)}\n"
               f"#define CHECK_TRACE {int(rls.check_trace)}\n"
               f"#define MAX_TRACE {d(mt) if math.isfinite(mt) else '1e308'}\n"
               f"#define ON_RESET {int(rls.on_trace == 'reset')}\n"
               f"#define SIGN_INDEX {sign_index}\n#define SIGN_AT {max(sign_index, 0)}\n"
               f"#define SIGN {d(rls.sign)}\n#define MIN_ABS {d(rls.min_abs)}\n"
               f"#define HAS_GATE {int(gate is not None)}\n"
               f"#define G_K {d(gate.k if gate else 1.0)}\n#define G_MAD {d(MAD_TO_STD)}\n"
               f"#define G_FLOOR {d(gate.floor if gate else 1.0)}\n"
               f"#define G_PERSIST {gate.persist if gate else 0}\n"
               f"#define G_ALPHA {d(gate.alpha if gate else 1.0)}\n"
               f"#define G_WARMUP {gate.warmup if gate else 0}\n"
               "#define RLS_OK 0\n#define RLS_REJECTED 1\n#define RLS_OUTLIER 2\n"
               "#define RLS_RESTART 3\n#define RLS_RESET 4\n"
               f"#define RB_ARG {max(cs.sz_arg, 1)}\n#define RB_RES {max(cs.sz_res, 2)}\n"
               f"#define RB_IW {max(cs.sz_iw, 1)}\n#define RB_W {max(cs.sz_w, 1)}\n")
    casadi_text = cs.text.replace(_PLACEHOLDER, "@P@")
    step = _STEP.replace("@REGRESSOR@", _regressor_c(m))
    lam = rls.forgetting
    src = f"""/* @P@.c: adaptive MPC (RLS, forgetting {lam:g}), Hp {ctrl.Hp}, Hu {ctrl.Hu},
 * Ts {ctrl.Ts:g} s, u in [{ctrl.u_min:g}, {ctrl.u_max:g}] V; the box QP of each estimate from
 * CasADi-generated C, solved exactly. mpc_muscle.codegen */
#include <math.h>
#include "@P@.h"

{casadi_text}
{defines}
{tables_source(tables)}
size_t @P@_table_bytes(void) {{ return {nbytes}; }}
{C_HELPERS}{history_source(m.na, m.n_past_u, m.u_op)}{qp_source(ctrl.Hu, 2 * ctrl.Hu, box=True)}
{MPC_PRELUDE}static void model_row(const double *th, double *a0, double *b0)
{{
{_model_row_c(m)}}}

static int rebuild(@P@_state *s, const double *th);

void @P@_reset(@P@_state *s)
{{
    int i;
    for (i = 0; i < NP; ++i) {{
        s->p[i] = 0.0;
    }}
    s->p[NP - 1] = 1.0;
    s->u_last = 0.0;
    s->started = 0;
    for (i = 0; i < HU; ++i) {{
        s->key[i] = 0;
    }}
    for (i = 0; i < NTH; ++i) {{
        s->th[i] = TH0[i];
    }}
    for (i = 0; i < NTH * NTH; ++i) {{
        s->P[i] = P0[i];
    }}
    s->g_scale = 0.0;
    s->g_n = 0;
    s->g_run = 0;
    s->g_restarted = 0;
    for (i = 0; i < NX; ++i) {{
        s->hx[i] = 0.0;
        s->hxm[i] = 0.0;
    }}
    s->hx_started = 0;
    s->u1 = -UOP;
    rebuild(s, THN);
}}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}
{step}"""
    hu, n_p, nx = ctrl.Hu, ctrl.n_p, ctrl.nx
    fields = (f"    double p[{n_p}];      /* [T ; x(k) ; u(k-1) ; 1] of the MPC, deviations */\n"
              "    double u_last;      /* last command [V] */\n"
              "    int started;\n"
              f"    signed char key[{hu}]; /* active set of the last box QP */\n"
              f"    double pv[{hu * hu}];    /* box QP of the current estimate */\n"
              f"    double fv[{hu * n_p}];\n"
              f"    double a0[{nx}];      /* first row of A, and B[0], of the estimate */\n"
              "    double b0;\n"
              f"    double th_hat[{nth}]; /* the estimate the model uses (projected) */\n"
              f"    double th[{nth}];     /* RLS least-squares estimate */\n"
              f"    double P[{nth * nth}];      /* RLS covariance */\n"
              "    double g_scale;     /* innovation gate: EWMA of |e|, counters */\n"
              "    int g_n;\n    int g_run;\n    int g_restarted;\n"
              f"    double hx[{nx}];      /* regressor history (outliers replaced) */\n"
              f"    double hxm[{nx}];     /* ... as measured */\n"
              "    int hx_started;\n"
              "    double u1;          /* u(k-1) - u_op [V] */\n")
    return Generated(src, fields, preview=ctrl.Hp, table_bytes=nbytes,
                     doc=f"adaptive MPC Hp {ctrl.Hp} Hu {ctrl.Hu} (RLS, thesis 5.5)",
                     solver="RLS + CasADi rebuild + exact box active set",
                     safe="s->u_last", extra={"casadi": cs.name})

"""The Bouc-Wen hybrid of predictive On/Off control (Eq. 5.56-5.58) as C.

The mode step is the model's CasADi Function (:func:`~mpc_muscle.codegen.casadi_c.casadi_source`,
the same operations in the same order as ``HybridPredictor.children``); Keep = hold keeps l
and w. The measured w follows Eq. 5.58 behind the jump gate of ``PredictiveOnOff`` (an
:class:`~mpc_muscle.estimation.outliers.InnovationGate`, :func:`.mrac.gate_c`). Both methods
walk the tree depth first (see :mod:`.onoff_predictive`) with Python's per-level cost ``(g +
e e) + penalty``; branch-and-bound adds Python's warm-start sequences, whose costs Python sums
as ``e = r - l; J += e e`` (``SequenceSearch._eval_seqs``; no ``** 2``, whose libm ``pow`` or
numpy's square is a library's choice). Plain IEEE operations in Python's order, built with
``-ffp-contract=off``: the costs are Python's to the bit.
"""

from __future__ import annotations

import numpy as np

from ...controllers.onoff.modes import MODE_ORDER
from ...controllers.onoff.predictive import W_PERSIST, PredictiveOnOff
from ...dynamics.hybrid import HysteresisARX
from ..casadi_c import casadi_source
from ..cwriter import c_array, c_double
from .mrac import gate_c

__all__ = ["hybrid_source"]


def hybrid_source(ctrl: PredictiveOnOff) -> tuple[str, int]:
    """CasADi mode step, jump gate, w update and the depth-first search of the hybrid."""
    d = c_double
    model = ctrl.model
    assert isinstance(model, HysteresisARX)
    cs = casadi_source(model.casadi_function, "PFXQQ")
    step_name = cs.name.replace("PFXQQ", "@P@")
    bw = model.boucwen
    if bw.n == 1.0:
        wn1, wn = "1.0", "aw"
    else:
        wn1, wn = f"pow(aw, {d(bw.n - 1.0)})", f"pow(aw, {d(bw.n)})"
    beta = f"{d(bw.beta)} * fabs(dl) * {wn1} * w" if bw.form == "wen" \
        else f"{d(bw.beta)} * fabs(dl) * {wn1}"
    params = np.asarray(model.params, dtype=float)
    udev = [m.voltage - model.u_op for m in MODE_ORDER]
    src = cs.text.replace("PFXQQ", "@P@") + f"""
{c_array("double", "PARAMS", params)}
{c_array("double", "UDEV", udev)}
{gate_c("jump", ctrl._jump_gate)}
#define SZ_ARG {max(cs.sz_arg, 3)}
#define WMAX {d(float(ctrl.state_bound[-1]))}  /* Bouc-Wen bound of |w| (BoucWen.bibo_bound) [mm] */
#define W_PERSIST {W_PERSIST}  /* samples in a row at the bound that make a fault */
#define SZ_W {max(cs.sz_w, 1)}
#define SZ_IW {max(cs.sz_iw, 1)}

/* HybridPredictor.children for one mode: the CasADi step (Keep = hold: l and w stay) */
static void child(const double *x, int m, double *xn)
{{
    const double *arg[SZ_ARG];
    double *res[{max(cs.sz_res, 1)}];
    double w[SZ_W], u = UDEV[m];
    int iw[SZ_IW];
    if (m == 0 && HOLD) {{ xn[0] = x[0]; xn[1] = x[1]; return; }}
    arg[0] = x; arg[1] = &u; arg[2] = PARAMS;
    res[0] = xn;
    {step_name}(arg, res, iw, w, 0);
    xn[1] = xn[1] < -WMAX ? -WMAX : (xn[1] > WMAX ? WMAX : xn[1]);   /* w within its bound */
}}

/* BoucWen.increment (Eq. 4.24) */
static double bw_increment(double w, double dl)
{{
    double aw = fabs(w);
    (void)aw;
    return {d(bw.A_bw)} * dl - {beta} - {d(bw.gamma)} * dl * {wn};
}}

static void update_state(@P@_state *s, double ly)
{{
    double dl, w;
    if (!s->started) {{ s->x[0] = ly; s->x[1] = 0.0; s->started = 1; return; }}
    dl = ly - s->x[0];
    s->outlier = 0;
    if (!jump_accept(s, dl)) {{                /* a jump: the model's prediction stands in */
        stand_in(s);
        s->outlier = 1;
        return;
    }}
    s->x[0] = ly;
    w = s->x[1] + bw_increment(s->x[1], dl);
    if (!(w >= -WMAX && w <= WMAX)) {{         /* beyond the model's bound: held at it */
        s->wclip += 1;
        if (s->wclip >= W_PERSIST) s->fault = 1;   /* held there: a diverging estimate */
        w = w > 0.0 ? WMAX : -WMAX;
    }} else {{
        s->wclip = 0;
    }}
    s->x[1] = w;
}}

static void dfs(const double *r, int j, const double *x, double g, int last, long code,
                double *best, long *bcode, long *nodes)
{{
    double xn[NX], e, v;
    int m;
    if (g > *best) return;                       /* costs only grow along a path */
    for (m = 0; m < 3; ++m) {{
        child(x, m, xn);
        *nodes += 1;
        e = r[j] - xn[0];
        v = g + e * e;
        if (USE_PEN) v += PEN[last * 3 + m];
        if (j + 1 == PH) {{
            if (v < *best || (v == *best && code * 3 + m < *bcode)) {{
                *best = v; *bcode = code * 3 + m;
            }}
        }} else {{
            dfs(r, j + 1, xn, v, m, code * 3 + m, best, bcode, nodes);
        }}
    }}
}}

static double search_enum(@P@_state *s, const double *r, int prev, long *code)
{{
    double best = HUGE_VAL;
    long bcode = 0, nodes = 0;
    dfs(r, 0, s->x, 0.0, prev, 0, &best, &bcode, &nodes);
    s->nodes = nodes;
    *code = bcode;
    return best;
}}

/* Python's branch-and-bound returns the best of the warm-start sequences (costs as
 * SequenceSearch._eval_seqs: e = r - l, J += e * e) and of the tree (the walk above) */
static double search_bnb(@P@_state *s, const double *r, int prev, long *code)
{{
    double best = HUGE_VAL, J, e, xa[NX], xb[NX];
    long bcode = 0, nodes = 0, c;             /* all Keep until a finite cost */
    int m, j, k, mm, pm;
    if (s->have_seq) {{
        for (m = 0; m < 3; ++m) {{
            for (k = 0; k < NX; ++k) xa[k] = s->x[k];
            J = 0.0; pm = prev; c = 0;
            for (j = 0; j < PH; ++j) {{
                mm = j + 1 < PH ? s->seq[j + 1] : m;
                child(xa, mm, xb);
                for (k = 0; k < NX; ++k) xa[k] = xb[k];
                e = r[j] - xa[0];
                J += e * e;
                if (USE_PEN) J += PEN[pm * 3 + mm];
                pm = mm;
                c = 3 * c + mm;
            }}
            if (J < best || (J == best && c < bcode)) {{ best = J; bcode = c; }}
        }}
    }}
    dfs(r, 0, s->x, 0.0, prev, 0, &best, &bcode, &nodes);
    s->nodes = nodes;
    *code = bcode;
    return best;
}}

static int use_bnb(const @P@_state *s, const double *r) {{ (void)s; (void)r; return METHOD == 2; }}
"""
    return src, 8 * (params.size + 3)

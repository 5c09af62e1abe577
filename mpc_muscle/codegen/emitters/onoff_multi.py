"""Predictive On/Off control with a two-state ARX model (e.g. thesis-g3) as C.

Python searches a multi-state linear model by blocks of levels with affine tables
(``SequenceSearch._expand``). Every product and sum there is written in a stated order
(:mod:`mpc_muscle._ordered`, numpy elementwise operations, no BLAS / ``einsum``): a prediction
``lhat = (x_0 Y_0 + x_1 Y_1) + y_0`` and end state ``(x_0 E_0 + x_1 E_1) + e_0``
(``affine_rows``), a cost ``g + ((e_1^2 + e_2^2) + ...)`` with the squares of the block added
left to right (``sum_squares``), then ``+ penalty``. The C walk evaluates every continuation of
a block with the very same tables (exact hex literals) and those operations in that order,
compiled with ``-ffp-contract=off`` (no fused multiply-add), so its costs are Python's to the
bit on any numpy, BLAS, thread count or CPU that rounds doubles to nearest. Branch-and-bound
prunes at the block boundaries with Python's incumbent and slack; enumeration is the same walk
without the boundary test. The warm start and a lost sample use the one-step maps ``x' = (F_m0
x_0 + F_m1 x_1) + g_m`` (``LinearPredictor.children``) and ``e = r - l; J += e e``.
"""

from __future__ import annotations

from ...controllers.onoff.modes import MODE_ORDER
from ...controllers.onoff.predictive import AUTO_ENUMERATE_UP_TO, PredictiveOnOff
from ...controllers.onoff.predictors import LinearPredictor
from ..cwriter import c_array, c_double

PRUNE_RTOL = 1e-10     # SequenceSearch's relative pruning slack (tests check they agree)

__all__ = ["multi_source"]


def _blocks(ctrl: PredictiveOnOff) -> tuple[list[int], list[int]]:
    """Block lengths of Python's enumeration and branch-and-bound for this horizon."""
    s = ctrl._searcher
    return list(s._enum_blocks), list(s._blocks)


def multi_source(ctrl: PredictiveOnOff) -> tuple[str, int]:
    """C of the state update and both searches for a two-state ARX model; (text, bytes)."""
    pred = ctrl._pred
    assert isinstance(pred, LinearPredictor) and pred.nx == 2
    arx = ctrl._arx
    P = ctrl.horizon
    enum, bnb = _blocks(ctrl)
    use_enum = ctrl.method == "enumerate" or (ctrl.method == "auto" and P <= AUTO_ENUMERATE_UP_TO)
    use_bnb = ctrl.method == "bnb" or (ctrl.method == "auto" and P > AUTO_ENUMERATE_UP_TO)
    lengths = sorted(set((enum if use_enum else []) + (bnb if use_bnb else [])))
    parts = [c_array("double", "FM", pred.F), c_array("double", "GM", pred.g)]
    nbytes = 8 * (pred.F.size + pred.g.size)
    inits = []
    for L in lengths:
        Yf, y0, Ef, e0 = pred.tables(L)
        for nm, arr in (("YFA", Yf[0]), ("YFB", Yf[1]), ("Y0", y0), ("EFA", Ef[0]),
                        ("EFB", Ef[1]), ("E0", e0)):
            parts.append(c_array("double", f"{nm}{L}", arr))
            nbytes += 8 * arr.size
        inits.append(f"    {{{L}, {3 ** L}L, YFA{L}, YFB{L}, Y0{L}, EFA{L}, EFB{L}, E0{L}}}")
    idx = {L: i for i, L in enumerate(lengths)}
    eb = [idx[L] for L in enum] if use_enum else [0]
    bb = [idx[L] for L in bnb] if use_bnb else [0]
    na, npu = arx.na, arx.n_past_u
    push = "".join(f"    s->x[{i}] = s->x[{i - 1}];\n" for i in range(na - 1, 0, -1))
    push += "    s->x[0] = ly;\n"
    if npu:
        push += "".join(f"    s->x[{na + i}] = s->x[{na + i - 1}];\n"
                        for i in range(npu - 1, 0, -1))
        push += f"    s->x[{na}] = MODE_VOLT[s->prev];\n"
    volts = [m.voltage - arx.u_op for m in MODE_ORDER]
    volt_table = c_array("double", "MODE_VOLT", volts) if npu else ""
    src = "".join(parts) + f"""
{volt_table}typedef struct {{
    int L;
    long N;
    const double *yfa, *yfb, *y0, *efa, *efb, *e0;
}} blk_t;
static const blk_t BLK[{len(lengths)}] = {{
{(","+chr(10)).join(inits)}
}};
static const int ENUM_BL[{len(eb)}] = {{{", ".join(map(str, eb))}}};
static const int BNB_BL[{len(bb)}] = {{{", ".join(map(str, bb))}}};
#define N_ENUM {len(eb)}
#define N_BNB {len(bb)}
#define THR(J) ((J) + {c_double(PRUNE_RTOL)} * (1.0 + fabs(J)))

/* one-step map of mode m: LinearPredictor.children, (F_m0 x0 + F_m1 x1) + g_m */
static void child(const double *x, int m, double *xn)
{{
    xn[0] = (FM[m * 4 + 0] * x[0] + FM[m * 4 + 1] * x[1]) + GM[m * 2 + 0];
    xn[1] = (FM[m * 4 + 2] * x[0] + FM[m * 4 + 3] * x[1]) + GM[m * 2 + 1];
}}

static void update_state(@P@_state *s, double ly)
{{
    int i;
    if (!s->started) {{
        for (i = 0; i < {na}; ++i) s->x[i] = ly;
        for (i = {na}; i < NX; ++i) s->x[i] = {c_double(-arx.u_op)};
        s->started = 1;
        return;
    }}
    s->outlier = 0;
{push}}}

/* SequenceSearch._expand: cost and end state of continuation s of block t (affine_rows,
 * sum_squares: one rounded operation at a time, in Python's order) */
static double blk_eval(const blk_t *t, const double *x, double g, int last, long s,
                       const double *r, double *xe)
{{
    long col, c, div;
    double ss = 0.0, e, lh, gc, pen;
    int l, m, pm;
    for (l = 0; l < t->L; ++l) {{
        col = s * t->L + l;
        lh = (x[0] * t->yfa[col] + x[1] * t->yfb[col]) + t->y0[col];
        e = r[l] - lh;
        ss = l == 0 ? e * e : ss + e * e;
    }}
    gc = g + ss;
    if (USE_PEN) {{
        c = s; div = t->N / 3; pen = 0.0; pm = last;
        for (l = 0; l < t->L; ++l) {{
            m = (int)(c / div); c %= div; div /= 3;
            pen = pen + PEN[pm * 3 + m];
            pm = m;
        }}
        gc += pen;
    }}
    xe[0] = (x[0] * t->efa[s * 2] + x[1] * t->efb[s * 2]) + t->e0[s * 2];
    xe[1] = (x[0] * t->efa[s * 2 + 1] + x[1] * t->efb[s * 2 + 1]) + t->e0[s * 2 + 1];
    return gc;
}}

typedef struct {{
    const double *r;
    const int *bl;
    int nbl;
    double thr, best;
    long bcode, nodes;
}} walk_t;

/* depth first over the blocks to the leaves, in lexicographic order */
static void walk(walk_t *w, int b, int depth, const double *x, double g, int last, long code)
{{
    const blk_t *t;
    double xe[2], gc;
    long sidx;
    if (b > 0 && g > w->thr) return;             /* pruned by Python at this boundary */
    if (g > w->best) return;                     /* cannot hold the minimum leaf */
    t = &BLK[w->bl[b]];
    for (sidx = 0; sidx < t->N; ++sidx) {{
        gc = blk_eval(t, x, g, last, sidx, w->r + depth, xe);
        w->nodes += 1;
        if (b + 1 == w->nbl) {{
            if (gc < w->best || (gc == w->best && code * t->N + sidx < w->bcode)) {{
                w->best = gc; w->bcode = code * t->N + sidx;
            }}
        }} else {{
            walk(w, b + 1, depth + t->L, xe, gc, (int)(sidx % 3), code * t->N + sidx);
        }}
    }}
}}

static double search_enum(@P@_state *s, const double *r, int prev, long *code)
{{
    walk_t w;
    w.r = r; w.bl = ENUM_BL; w.nbl = N_ENUM; w.thr = HUGE_VAL;
    w.best = HUGE_VAL; w.bcode = 0; w.nodes = 0;
    walk(&w, 0, 0, s->x, 0.0, prev, 0);
    s->nodes = w.nodes;
    *code = w.bcode;
    return w.best;
}}

/* greedy dive of SequenceSearch._dive from the first best node after block 0 */
static void dive(const double *r, const double *x0, double g0, int last0, long code0,
                 double *J, long *code, long *nodes)
{{
    double x[2], xe[2], xb[2], g = g0, gc, bg;
    long sidx, bs, c = code0;
    int b, depth = BLK[BNB_BL[0]].L, last = last0;
    x[0] = x0[0]; x[1] = x0[1];
    for (b = 1; b < N_BNB; ++b) {{
        const blk_t *t = &BLK[BNB_BL[b]];
        bg = HUGE_VAL; bs = 0; xb[0] = xb[1] = 0.0;
        for (sidx = 0; sidx < t->N; ++sidx) {{
            gc = blk_eval(t, x, g, last, sidx, r + depth, xe);
            if (gc < bg) {{ bg = gc; bs = sidx; xb[0] = xe[0]; xb[1] = xe[1]; }}
        }}
        *nodes += t->N;
        g = bg; c = c * t->N + bs; last = (int)(bs % 3); x[0] = xb[0]; x[1] = xb[1];
        depth += t->L;
    }}
    *J = g; *code = c;
}}

static double search_bnb(@P@_state *s, const double *r, int prev, long *code)
{{
    walk_t w;
    const blk_t *t0 = &BLK[BNB_BL[0]];
    double inc_J = HUGE_VAL, J, e, xa[2], xb[2], xe[2], gc, bg = HUGE_VAL;
    double bx[2] = {{0.0, 0.0}};
    long inc_code = 0, c, sidx, bs = 0, nodes = 1;    /* all Keep until a finite cost */
    int m, j, mm, pm;
    if (s->have_seq) {{                          /* warm start: SequenceSearch._eval_seqs */
        for (m = 0; m < 3; ++m) {{
            xa[0] = s->x[0]; xa[1] = s->x[1]; J = 0.0; pm = prev; c = 0;
            for (j = 0; j < PH; ++j) {{
                mm = j + 1 < PH ? s->seq[j + 1] : m;
                child(xa, mm, xb);
                xa[0] = xb[0]; xa[1] = xb[1];
                e = r[j] - xa[0];
                J += e * e;
                if (USE_PEN) J += PEN[pm * 3 + mm];
                pm = mm; c = 3 * c + mm;
            }}
            if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
        }}
    }} else if (N_BNB > 1) {{                     /* no warm start: dive after block 0 */
        for (sidx = 0; sidx < t0->N; ++sidx) {{
            gc = blk_eval(t0, s->x, 0.0, prev, sidx, r, xe);
            if (gc < bg) {{ bg = gc; bs = sidx; bx[0] = xe[0]; bx[1] = xe[1]; }}
        }}
        dive(r, bx, bg, (int)(bs % 3), bs, &J, &c, &nodes);
        if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
    }}
    w.r = r; w.bl = BNB_BL; w.nbl = N_BNB; w.thr = THR(inc_J); w.nodes = 0;
    w.best = HUGE_VAL; w.bcode = 0;
    walk(&w, 0, 0, s->x, 0.0, prev, 0);
    if (w.best < inc_J || (w.best == inc_J && w.bcode < inc_code)) {{
        inc_J = w.best; inc_code = w.bcode;
    }}
    s->nodes = nodes + w.nodes;
    *code = inc_code;
    return inc_J;
}}

static int use_bnb(const @P@_state *s, const double *r)
{{
    (void)s; (void)r;
    return METHOD == 2 || (METHOD == 0 && PH > {AUTO_ENUMERATE_UP_TO});
}}
"""
    return src, nbytes

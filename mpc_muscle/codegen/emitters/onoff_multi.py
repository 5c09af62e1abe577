"""Predictive On/Off control with a two-state ARX model (e.g. thesis-g3) as C.

Python searches a multi-state linear model by blocks of levels with affine tables
(``SequenceSearch._expand``): ``lhat = X @ Yf + y0``, ``x_end = X @ Ef + e0``, the squared errors
summed by ``einsum``. The C walk evaluates every continuation of a block with the very same
tables and the arithmetic numpy's BLAS uses for these products, as measured on the machine
the tests run on (OpenBLAS, Haswell kernels, fused multiply-adds): for several rows (``dgemm``)
``fma(x1, Y1, x0 Y0)``; for one row (``dgemv``) ``fma(x0, Y0, x1 Y1)`` on the columns of full
blocks of four and the former on the rest. Which product Python ran depends on how many nodes
survive at a block boundary, so branch-and-bound counts them first (one pruned walk per
boundary, with Python's incumbent and slack), then walks to the leaves; enumeration has one
row at the root and several after it. The warm start and a lost sample use the one-step maps
``x' = F_m x + g_m`` as ``einsum`` does (no fused operation) and ``(r - l) ** 2`` (libm pow).
Another BLAS may round differently in the last bit (then costs differ by an ulp).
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

/* one-step map of mode m, as einsum("mij,nj->nmi", F, X) + g */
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

/* X @ Y for one state row, as numpy's BLAS rounds it (module docs) */
static double mm2(const double *x, const double *a, const double *b, long ncol, long col,
                  int gemv)
{{
    if (gemv && col < (ncol / 4) * 4) return fma(x[0], a[col], x[1] * b[col]);
    return fma(x[1], b[col], x[0] * a[col]);
}}

/* SequenceSearch._expand: cost and end state of continuation s of block t */
static double blk_eval(const blk_t *t, const double *x, double g, int last, long s, int gemv,
                       const double *r, double *xe)
{{
    long nc = t->N * t->L, col, c, div;
    double ev = 0.0, od = 0.0, e, lh, gc, pen;
    int l, m, pm;
    for (l = 0; l < t->L; ++l) {{
        col = s * t->L + l;
        lh = mm2(x, t->yfa, t->yfb, nc, col, gemv) + t->y0[col];
        e = r[l] - lh;
        if (l % 2 == 0) ev = l == 0 ? e * e : ev + e * e;
        else od = l == 1 ? e * e : od + e * e;
    }}
    gc = g + (t->L > 1 ? ev + od : ev);
    if (USE_PEN) {{
        c = s; div = t->N / 3; pen = 0.0; pm = last;
        for (l = 0; l < t->L; ++l) {{
            m = (int)(c / div); c %= div; div /= 3;
            pen = pen + PEN[pm * 3 + m];
            pm = m;
        }}
        gc += pen;
    }}
    xe[0] = mm2(x, t->efa, t->efb, t->N * 2, s * 2, gemv) + t->e0[s * 2];
    xe[1] = mm2(x, t->efa, t->efb, t->N * 2, s * 2 + 1, gemv) + t->e0[s * 2 + 1];
    return gc;
}}

typedef struct {{
    const double *r;
    const int *bl;
    int nbl, target, gemv[PH + 1];
    double thr, best;
    long bcode, count, nodes;
}} walk_t;

/* depth first over the blocks; target < nbl: count the boundary's survivors, else leaves */
static void walk(walk_t *w, int b, int depth, const double *x, double g, int last, long code)
{{
    const blk_t *t;
    double xe[2], gc;
    long sidx;
    if (b > 0 && g > w->thr) return;             /* pruned by Python at this boundary */
    if (b == w->target) {{ w->count += 1; return; }}
    if (g > w->best) return;                     /* cannot hold the minimum leaf */
    t = &BLK[w->bl[b]];
    for (sidx = 0; sidx < t->N; ++sidx) {{
        gc = blk_eval(t, x, g, last, sidx, w->gemv[b], w->r + depth, xe);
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
    int b;
    w.r = r; w.bl = ENUM_BL; w.nbl = N_ENUM; w.target = -1; w.thr = HUGE_VAL;
    w.best = HUGE_VAL; w.bcode = 0; w.count = 0; w.nodes = 0;
    for (b = 0; b <= PH; ++b) w.gemv[b] = b == 0;   /* one row at the root only */
    walk(&w, 0, 0, s->x, 0.0, prev, 0);
    s->nodes = w.nodes;
    *code = w.bcode;
    return w.best;
}}

/* greedy dive of SequenceSearch._dive from the first best node after block 0 (one row) */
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
            gc = blk_eval(t, x, g, last, sidx, 1, r + depth, xe);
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
    double inc_J = HUGE_VAL, J, xa[2], xb[2], xe[2], gc, bg = HUGE_VAL, bx[2] = {{0.0, 0.0}};
    volatile double two = 2.0;
    long inc_code = 0, c, sidx, bs = 0, nodes = 1;    /* all Keep until a finite cost */
    int m, j, mm, pm, b;
    if (s->have_seq) {{                          /* warm start: SequenceSearch._eval_seqs */
        for (m = 0; m < 3; ++m) {{
            xa[0] = s->x[0]; xa[1] = s->x[1]; J = 0.0; pm = prev; c = 0;
            for (j = 0; j < PH; ++j) {{
                mm = j + 1 < PH ? s->seq[j + 1] : m;
                child(xa, mm, xb);
                xa[0] = xb[0]; xa[1] = xb[1];
                J += pow(r[j] - xa[0], two);
                if (USE_PEN) J += PEN[pm * 3 + mm];
                pm = mm; c = 3 * c + mm;
            }}
            if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
        }}
    }} else if (N_BNB > 1) {{                     /* no warm start: dive after block 0 */
        for (sidx = 0; sidx < t0->N; ++sidx) {{
            gc = blk_eval(t0, s->x, 0.0, prev, sidx, 1, r, xe);
            if (gc < bg) {{ bg = gc; bs = sidx; bx[0] = xe[0]; bx[1] = xe[1]; }}
        }}
        dive(r, bx, bg, (int)(bs % 3), bs, &J, &c, &nodes);
        if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
    }}
    w.r = r; w.bl = BNB_BL; w.nbl = N_BNB; w.thr = THR(inc_J); w.nodes = 0;
    w.gemv[0] = 1;
    for (b = 1; b < N_BNB; ++b) {{               /* survivors per boundary: BLAS call kind */
        w.target = b; w.count = 0; w.best = HUGE_VAL; w.bcode = 0;
        walk(&w, 0, 0, s->x, 0.0, prev, 0);
        w.gemv[b] = w.count == 1;
    }}
    w.target = -1; w.best = HUGE_VAL; w.bcode = 0;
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

"""Predictive On/Off control (thesis 5.8, Eq. 5.55-5.59) as C: the exact searches of Python.

The C step mirrors ``PredictiveOnOff.step``: the first-step "at rest" history, the bad
measurement rule (Keep, the model's own prediction stands in for the lost sample), the
Bouc-Wen state estimate w with its jump gate (Eq. 5.58), and the search Python runs for the
model and ``method`` -- with the same arithmetic, so that the optimal costs are equal to the
bit and the modes identical (ties: the lexicographically first sequence, Keep < Supply <
Discharge). Python writes every operation the C repeats in a stated order
(:mod:`mpc_muscle._ordered`: numpy elementwise operations and scalar Python, never BLAS,
``einsum``, ``np.sum`` or ``** 2``) and the C repeats it as plain IEEE operations compiled with
``-ffp-contract=off``, so the equality holds by construction on any numpy, BLAS, thread count
or CPU that rounds doubles to nearest -- not only on the machine that wrote the emitter:

* first-order ARX, enumeration: the affine tables of the first ``min(P, 6)`` levels are
  Python's own (``LinearPredictor.tables``, exact hex literals); their squared errors are
  added left to right along the horizon (``sum_squares``); deeper levels are a depth-first
  walk with the same additions, in lexicographic order, O(P) memory;
* first-order ARX, branch-and-bound: ``bnb_kernel.bnb_first_order`` line by line, after the
  warm start from the previous best sequence (``SequenceSearch._eval_seqs``);
* ``method="auto"``: the same choice as ``PredictiveOnOff._method_for`` (the reachable-interval
  test at the root for P = 8-10);
* second-order ARX (e.g. thesis-g3): Python's blocks of affine tables, :mod:`.onoff_multi`;
* Bouc-Wen hybrid (first-order ARX part, :mod:`.onoff_hybrid`): the mode step is the model's
  CasADi Function as C (:func:`~mpc_muscle.codegen.casadi_c.casadi_source`); both methods
  walk the tree depth first with Python's per-level cost ``(g + e^2) + penalty`` and prune a
  subtree only when its partial cost already exceeds the best leaf (costs only grow along a
  path); branch-and-bound adds Python's warm-start sequences. That returns exactly the
  optimum and code of Python's enumeration and branch-and-bound.

Limits (ValueError when exceeded): at most :data:`MAX_LEAVES` leaves per step for a walk
that may visit all of them (enumeration, the hybrid, multi-state models), tables of at most
:data:`MAX_TABLE_BYTES`. Fixed-size state, no allocation, no I/O; the recursion depth of the
walks is at most P.
"""

from __future__ import annotations

import math

import numpy as np

from ...controllers.base import MAX_MEASUREMENT
from ...controllers.onoff.modes import MODE_ORDER
from ...controllers.onoff.predictive import (
    AUTO_BNB_FROM,
    AUTO_ENUMERATE_UP_TO,
    PredictiveOnOff,
)
from ...controllers.onoff.predictors import LinearPredictor
from ...dynamics.hybrid import HysteresisARX
from ..cwriter import c_array, c_double
from ..generated import Generated, emit
from .mrac import gate_fields
from .onoff_hybrid import hybrid_source
from .onoff_multi import multi_source

__all__ = ["MAX_LEAVES", "MAX_TABLE_BYTES", "PRUNE_RTOL", "emit_predictive_onoff"]

#: most leaves a step may have to visit in C (3^12: about 2-5 ms on a PC)
MAX_LEAVES = 3 ** 12
#: relative slack of the pruning test of ``SequenceSearch`` (its ``_PRUNE_RTOL``; the tests
#: check they agree)
PRUNE_RTOL = 1e-10
#: largest constant tables [bytes]
MAX_TABLE_BYTES = 256 * 1024

assert [m.value for m in MODE_ORDER] == ["keep", "supply", "discharge"]


def _refuse(ctrl: PredictiveOnOff) -> None:
    """Raise ValueError for what the C search does not cover (named, with the reason)."""
    P = ctrl.horizon
    model = ctrl.model
    if isinstance(model, HysteresisARX):
        if model.arx.nx != 1:
            raise ValueError(f"controller: PredictiveOnOff with a Bouc-Wen hybrid whose ARX part "
                             f"has {model.arx.nx} states cannot be exported (the C mode step "
                             f"is written for a first-order ARX part, as thesis-g4-bw)")
    elif ctrl.nx > 2:
        raise ValueError(f"controller: PredictiveOnOff with a {ctrl.nx}-state ARX model cannot "
                         f"be exported (first- and second-order ARX, e.g. thesis-g4 and "
                         f"thesis-g3, and the Bouc-Wen hybrid thesis-g4-bw): the C search is "
                         f"written for one and two states")
    elif ctrl.nx == 2:
        pass
    else:
        s = ctrl._searcher
        may_bnb = ctrl.method == "bnb" or (ctrl.method == "auto" and P > AUTO_ENUMERATE_UP_TO)
        if may_bnb and not s._fo:
            raise ValueError("controller: PredictiveOnOff method 'bnb' for this first-order "
                             "model cannot be exported: Python then runs the vectorised numpy "
                             "search (no numba, or a decreasing mode map), which is not "
                             "mirrored in C")
    enum = (isinstance(model, HysteresisARX) or ctrl.nx > 1 or ctrl.method == "enumerate"
            or (ctrl.method == "auto" and P < AUTO_BNB_FROM))
    if enum and 3 ** P > MAX_LEAVES:
        raise ValueError(f"horizon: P = {P} gives 3^{P} = {3 ** P} mode sequences per step for "
                         f"the exhaustive C search (method {ctrl.method!r}); the export allows "
                         f"at most {MAX_LEAVES} (P <= {round(math.log(MAX_LEAVES, 3))})")


def _lin_source(ctrl: PredictiveOnOff) -> tuple[str, int]:
    """Tables, state update and searches for a first-order ARX model; (C text, table bytes)."""
    d = c_double
    P = ctrl.horizon
    pred = ctrl._pred
    assert isinstance(pred, LinearPredictor) and pred.first_order_maps is not None
    p, q = pred.first_order_maps
    # the enumeration's tables only when Python may enumerate (else a stub of one level)
    enum_used = ctrl.method == "enumerate" or (ctrl.method == "auto" and P < AUTO_BNB_FROM)
    L0 = ctrl._searcher._enum_blocks[0] if enum_used else 1   # Python's flat first block
    Yf, y0, Ef, e0 = pred.tables(L0)
    parts = [c_array("double", "PM", p), c_array("double", "QM", q),
             c_array("double", "YF", Yf[0]), c_array("double", "Y0", y0),
             c_array("double", "EF", Ef[0]), c_array("double", "E0", e0)]
    nbytes = 8 * (6 + Yf[0].size + y0.size + Ef[0].size + e0.size)
    reach = pred._reach
    if reach is not None and reach[0] != "iterate":
        kind, a, U, Lw = reach
        if kind == "hold":
            rc = (f"    hu = du < 0.0 ? du : 0.0; hc = {d(U)} + (du > 0.0 ? du : 0.0);\n"
                  f"    lu = dl > 0.0 ? dl : 0.0; lc = {d(Lw)} + (dl < 0.0 ? dl : 0.0);\n")
        else:
            rc = f"    hu = du; hc = {d(U)}; lu = dl; lc = {d(Lw)};\n"
        reach_fn = f"""
/* LinearPredictor._reach_one: is the bound attained at the root (every r_j beyond the
 * reachable interval on one side)? */
static int reach_attained(double l, const double *r)
{{
    double du = l - {d(U)}, dl = l - {d(Lw)}, hu, hc, lu, lc, aj = 1.0, dh, dlo;
    int j, up = 1, down = 1;
{rc}    for (j = 0; j < PH; ++j) {{
        aj *= {d(a)};
        dh = r[j] - (hc + aj * hu);
        dlo = (lc + aj * lu) - r[j];
        if (dh > 0.0) down = 0;
        else if (dlo > 0.0) up = 0;
        else {{ up = 0; down = 0; }}
    }}
    return up || down;
}}
"""
    else:
        reach_fn = "static int reach_attained(double l, const double *r)\n" \
                   "{ (void)l; (void)r; return 0; }\n"
    src = "".join(parts) + f"""
#define L0 {L0}
#define N0 {3 ** L0}

static void child(const double *x, int m, double *xn) {{ xn[0] = PM[m] * x[0] + QM[m]; }}

static void update_state(@P@_state *s, double ly)
{{
    if (!s->started) {{ s->x[0] = ly; s->started = 1; return; }}
    s->outlier = 0;
    s->x[0] = ly;
}}

/* deeper levels of the enumeration: mode-major in Python, the same additions per path */
static void enum_deep(const double *r, int j, double l, double g, int last, long code,
                      double *best, long *bcode)
{{
    int m;
    double xc, e, v;
    if (g > *best) return;                       /* costs only grow along a path */
    for (m = 0; m < 3; ++m) {{
        xc = PM[m] * l;
        xc += QM[m];
        e = r[j] - xc;
        e *= e;
        if (USE_PEN) v = j == L0 ? (e + g) + PEN[last * 3 + m] : (e + PEN[last * 3 + m]) + g;
        else v = e + g;
        if (j + 1 == PH) {{
            if (v < *best) {{ *best = v; *bcode = code * 3 + m; }}
        }} else {{
            enum_deep(r, j + 1, xc, v, m, code * 3 + m, best, bcode);
        }}
    }}
}}

/* SequenceSearch.solve_enumerate with the first-order maps */
static double search_enum(@P@_state *s, const double *r, int prev, long *code)
{{
    long i, bcode = 0;
    int j, m;
    double best = HUGE_VAL, x0 = s->x[0], e, g = 0.0, pen;
    for (i = 0; i < N0; ++i) {{
        for (j = 0; j < L0; ++j) {{                /* sum_squares: left to right */
            e = r[j] - (YF[i * L0 + j] * x0 + Y0[i * L0 + j]);
            g = j == 0 ? e * e : g + e * e;
        }}
        if (USE_PEN) {{
            long c = i, div = N0 / 3;
            int pm = prev;
            pen = 0.0;
            for (j = 0; j < L0; ++j) {{
                m = (int)(c / div); c %= div; div /= 3;
                pen = pen + PEN[pm * 3 + m];
                pm = m;
            }}
            g += pen;
        }}
        if (L0 == PH) {{
            if (g < best) {{ best = g; bcode = i; }}
        }} else {{
            enum_deep(r, L0, EF[i] * x0 + E0[i], g, (int)(i % 3), i, &best, &bcode);
        }}
    }}
    s->nodes = (NODES_ALL);
    *code = bcode;
    return best;
}}
{reach_fn}
/* warm start (SequenceSearch._eval_seqs) + bnb_kernel.bnb_first_order */
static double search_bnb(@P@_state *s, const double *r, int prev, long *code)
{{
    double cl[PH][3], cg[PH][3], cb[PH][3], inc_J = HUGE_VAL, J, l, e, best, a, lm, gm, lo, hi;
    double nlo, nhi, b, rj, lcur, gcur, slack;
    int order[PH][3], pos[PH], last[PH + 1], d, m, mm, j, i, k, side, pj, bm, unique, attained;
    long ccode[PH + 1], inc_code = 0, c, nodes = 1;   /* all Keep until a finite cost */
    int expand;
    if (s->have_seq) {{
        for (m = 0; m < 3; ++m) {{
            l = s->x[0]; J = 0.0; pj = prev; c = 0;
            for (j = 0; j < PH; ++j) {{
                mm = j + 1 < PH ? s->seq[j + 1] : m;
                l = PM[mm] * l + QM[mm];
                e = r[j] - l;
                J += e * e;
                if (USE_PEN) J += PEN[pj * 3 + mm];
                pj = mm;
                c = 3 * c + mm;
            }}
            if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
        }}
    }}
    for (side = 0; side < 2; ++side) {{
        l = s->x[0]; J = 0.0; c = 0; pj = prev; attained = 1;
        for (j = 0; j < PH; ++j) {{
            best = 0.0; bm = -1; unique = 1;
            for (mm = 0; mm < 3; ++mm) {{
                a = PM[mm] * l + QM[mm];
                if (bm < 0 || (side == 0 ? a > best : a < best)) {{
                    best = a; bm = mm; unique = 1;
                }} else if (a == best) {{
                    unique = 0;
                }}
            }}
            if (!unique || !(side == 0 ? r[j] > best : r[j] < best)) {{ attained = 0; break; }}
            l = best;
            J += (r[j] - l) * (r[j] - l);
            if (USE_PEN) J += PEN[pj * 3 + bm];
            c = 3 * c + bm;
            pj = bm;
        }}
        if (attained) {{
            if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
            if (!USE_PEN) {{ s->nodes = nodes; *code = inc_code; return inc_J; }}
        }}
    }}
    d = 0; ccode[0] = 0; last[0] = prev; lcur = s->x[0]; gcur = 0.0; expand = 1;
    for (;;) {{
        if (expand) {{
            for (m = 0; m < 3; ++m) {{
                lm = PM[m] * lcur + QM[m];
                e = r[d] - lm;
                gm = gcur + e * e;
                if (USE_PEN) gm += PEN[last[d] * 3 + m];
                cl[d][m] = lm; cg[d][m] = gm;
                lo = hi = lm; b = 0.0;
                for (j = d + 1; j < PH; ++j) {{
                    nlo = PM[0] * lo + QM[0];
                    nhi = PM[0] * hi + QM[0];
                    for (mm = 1; mm < 3; ++mm) {{
                        a = PM[mm] * lo + QM[mm]; if (a < nlo) nlo = a;
                        a = PM[mm] * hi + QM[mm]; if (a > nhi) nhi = a;
                    }}
                    lo = nlo; hi = nhi; rj = r[j];
                    if (rj > hi) b += (rj - hi) * (rj - hi);
                    else if (rj < lo) b += (lo - rj) * (lo - rj);
                }}
                cb[d][m] = gm + b;
            }}
            nodes += 3;
            order[d][0] = 0; order[d][1] = 1; order[d][2] = 2;
            for (i = 1; i < 3; ++i) {{
                k = order[d][i]; j = i - 1;
                while (j >= 0 && cb[d][order[d][j]] > cb[d][k]) {{
                    order[d][j + 1] = order[d][j]; --j;
                }}
                order[d][j + 1] = k;
            }}
            pos[d] = 0; expand = 0;
        }}
        if (pos[d] == 3) {{ if (d == 0) break; --d; continue; }}
        m = order[d][pos[d]];
        pos[d] += 1;
        slack = {d(PRUNE_RTOL)} * (1.0 + fabs(inc_J));
        if (cb[d][m] > inc_J + slack) {{ pos[d] = 3; continue; }}
        c = ccode[d] * 3 + m;
        if (d + 1 == PH) {{
            J = cg[d][m];
            if (J < inc_J || (J == inc_J && c < inc_code)) {{ inc_J = J; inc_code = c; }}
            continue;
        }}
        ++d; ccode[d] = c; last[d] = m; lcur = cl[d - 1][m]; gcur = cg[d - 1][m]; expand = 1;
    }}
    s->nodes = nodes;
    *code = inc_code;
    return inc_J;
}}

static int use_bnb(const @P@_state *s, const double *r)
{{
    if (METHOD != 0) return METHOD == 2;
    if (PH <= {AUTO_ENUMERATE_UP_TO}) return 0;
    if (PH >= {AUTO_BNB_FROM}) return 1;
    return reach_attained(s->x[0], r);
}}
"""
    return src, nbytes


@emit.register(PredictiveOnOff)
def emit_predictive_onoff(ctrl: PredictiveOnOff) -> Generated:
    """C of a :class:`~mpc_muscle.controllers.onoff.predictive.PredictiveOnOff` (module docs)."""
    _refuse(ctrl)
    d = c_double
    P = ctrl.horizon
    hybrid = isinstance(ctrl.model, HysteresisARX)
    arx = ctrl._arx
    nx = ctrl.nx
    pen = ctrl._searcher._pen
    use_pen = pen is not None
    pen_tab = pen if pen is not None else np.zeros((3, 3))
    if hybrid:
        body, tbytes = hybrid_source(ctrl)
    elif nx == 2:
        body, tbytes = multi_source(ctrl)
    else:
        body, tbytes = _lin_source(ctrl)
    tbytes += 8 * 9 + 4 * 3
    if tbytes > MAX_TABLE_BYTES:
        raise ValueError(f"horizon: the tables of P = {P} take {tbytes} bytes, more than the "
                         f"export's {MAX_TABLE_BYTES}")
    method = {"auto": 0, "enumerate": 1, "bnb": 2}[ctrl.method]
    nodes_all = (3 ** (P + 1) - 3) // 2
    src = f"""/* @P@.c: predictive On/Off control (thesis 5.8, Eq. 5.55-5.59), P {P},
 * model {type(ctrl.model).__name__} {ctrl.model.name}, Keep {ctrl.keep}, method {ctrl.method},
 * switch penalty {ctrl.switch_penalty:g}, supply penalty {ctrl.supply_penalty:g} mm^2,
 * Ts {ctrl.Ts:g} s. Mode index: 0 Keep, 1 Supply, 2 Discharge (MODE_ORDER). mpc_muscle.codegen */
#include <math.h>
#include "@P@.h"

#define PH {P}
#define NX {nx}
#define YMAX {d(MAX_MEASUREMENT)}
#define Y_OP {d(arx.y_op)}
#define USE_PEN {int(use_pen)}
#define HOLD {int(ctrl.keep == "hold")}
#define METHOD {method}
#define NODES_ALL {nodes_all}L
#define NA_OUT {arx.na}
#define LMAX {d(float(ctrl.state_bound[0]))}

{c_array("double", "PEN", pen_tab)}
static const int MODE_CODE[3] = {{0, 1, -1}};

static int isfinite_(double v) {{ return v - v == 0.0; }}
static void stand_in(@P@_state *s);
{body}
/* PredictiveOnOff._stand_in: the prediction for the applied mode replaces a lost or refused
 * sample, its displacements kept within +-LMAX */
static void stand_in(@P@_state *s)
{{
    double xn[NX];
    int j;
    child(s->x, s->prev, xn);
    for (j = 0; j < NX; ++j) s->x[j] = xn[j];
    for (j = 0; j < NA_OUT; ++j) {{
        s->x[j] = s->x[j] < -LMAX ? -LMAX : (s->x[j] > LMAX ? LMAX : s->x[j]);
    }}
}}

/* a fault of the state estimate or the search: Keep, flagged (PredictiveOnOff._fallback) */
static double fallback(@P@_state *s, double J, int *status)
{{
    s->prev = 0;
    s->have_seq = 0;
    s->cost = J;
    s->nodes = 0;
    *status = @P@_STATUS_FALLBACK;
    return (double)MODE_CODE[0];
}}
size_t @P@_table_bytes(void) {{ return {tbytes}; }}

void @P@_reset(@P@_state *s)
{{
    int i;
    for (i = 0; i < NX; ++i) s->x[i] = 0.0;
    for (i = 0; i < PH; ++i) s->seq[i] = 0;
    s->cost = 0.0 / 1.0;
    s->nodes = 0;
    s->method = 0;
    s->started = 0;
    s->prev = 0;
    s->have_seq = 0;
    s->outlier = 0;
    s->fault = 0;
    s->wclip = 0;
{"    jump_reset(s);" if hybrid else ""}
}}

void @P@_init(@P@_state *s) {{ @P@_reset(s); }}

static double step_core(@P@_state *s, double y, const double *r, int *status)
{{
    double rd[PH], J;
    long code;
    int j, bnb;
    if (!(y >= -YMAX && y <= YMAX)) {{      /* lost sample: Keep, the prediction stands in */
        if (s->started) stand_in(s);
        s->prev = 0;
        s->have_seq = 0;
        s->cost = HUGE_VAL - HUGE_VAL;
        s->nodes = 0;
        *status = @P@_STATUS_BAD_MEASUREMENT;
        return (double)MODE_CODE[0];
    }}
    s->fault = 0;
    update_state(s, y - Y_OP);
    if (s->fault) return fallback(s, HUGE_VAL - HUGE_VAL, status);
    for (j = 0; j < PH; ++j) rd[j] = r[j] - Y_OP;
    bnb = use_bnb(s, rd);
    J = bnb ? search_bnb(s, rd, s->prev, &code) : search_enum(s, rd, s->prev, &code);
    if (!isfinite_(J)) return fallback(s, J, status);   /* impossible within the bounds */
    for (j = PH - 1; j >= 0; --j) {{ s->seq[j] = (int)(code % 3); code /= 3; }}
    s->have_seq = 1;
    s->prev = s->seq[0];
    s->cost = J;
    s->method = bnb ? 2 : 1;
    *status = @P@_STATUS_OK;
    return (double)MODE_CODE[s->seq[0]];
}}
"""
    fields = ("    double cost;     /* optimal cost of the last step [mm^2] (offset 0) */\n"
              "    long nodes;      /* tree nodes evaluated (offset 8) */\n"
              "    int method;      /* search of the last step: 1 enumerate, 2 bnb */\n"
              f"    double x[{nx}];     /* model state, deviations [mm] (hybrid: w last) */\n"
              "    int started;\n"
              "    int prev;        /* mode index applied from k-1 (0 K, 1 S, 2 D) */\n"
              f"    int seq[{P}];     /* best sequence of the last step */\n"
              "    int have_seq;\n"
              "    int outlier;\n"
              "    int fault;       /* the w estimate is held at its bound: a fault */\n"
              "    int wclip;       /* samples in a row with w held at its bound */\n"
              + (gate_fields("jump") if hybrid else ""))
    solver = ("depth-first exhaustive search (CasADi mode step)" if hybrid else
              "enumeration (Python's tables) / branch-and-bound (bnb_kernel), as Python")
    return Generated(src, fields, preview=P, table_bytes=tbytes, output="mode",
                     doc=f"predictive On/Off control, P {P} (thesis 5.8)", solver=solver,
                     extra={"max_leaves": MAX_LEAVES})

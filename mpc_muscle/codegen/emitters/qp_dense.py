"""Exact dense QP solvers in C99 for the generated MPCs (no allocation, fixed sizes).

Two solvers, written as ``static`` functions into a controller's source:

* ``qp_box``: ``min 0.5 v^T P v + q^T v, lo <= v <= hi`` by primal-dual active-set steps
  (Kunisch & Rendl 2003) warm-started from the last active set, the method of
  :func:`~mpc_muscle.qp.box_active_set.solve_box_qp`; should they cycle, the dual method
  below finishes the solve;
* ``qp_dual``: ``min 0.5 z^T P z + q^T z, A z >= b`` (one-sided rows) by the dual active-set
  method of Goldfarb & Idnani (1983; quadprog's), from the unconstrained minimum, with the
  factorisation ``J^T N = [R; 0]`` of the active rows updated by Givens rotations. It needs no
  feasible start, detects an infeasible problem, and handles the degenerate vertices of the
  soft-bounded MPC QPs (many nearly parallel output rows sharing one slack), where a primal
  active-set method with KKT solves cycled in the tests.

Both need a strictly convex ``P`` (the MPC's ``2 H`` with ``R > 0``, or with the soft bound's
slack weight). The sizes are the controller's: ``QP_N`` variables, ``QP_M`` one-sided rows.
"""

from __future__ import annotations

__all__ = ["QP_TOL", "qp_source"]

#: feasibility / multiplier tolerance of the active-set tests (as the Python box solvers)
QP_TOL = 1e-10

_SOURCE = r"""
/* ---- exact dense QP (mpc_muscle.codegen.emitters.qp_dense) ---- */
#define QP_N @N@
#define QP_M @M@
#define QP_TOL 1e-10
#define QP_FEAS 1e-13
#define QP_MAXIT (10 * (QP_N + QP_M) + 20)
@@CHOL@@
/* Solve P[idx, idx] x = rhs (P is n x n, row-major) by Cholesky; rhs becomes x.
 * Returns 0 when the submatrix is not positive definite. */
static int qp_chol_sub(const double *P, int n, const int *idx, int nf, double *rhs)
{
    double L[QP_N * QP_N];
    int i, j, k;
    for (i = 0; i < nf; ++i) {
        for (j = 0; j <= i; ++j) {
            double s = P[idx[i] * n + idx[j]];
            for (k = 0; k < j; ++k) {
                s -= L[i * QP_N + k] * L[j * QP_N + k];
            }
            if (i == j) {
                if (!(s > 0.0)) {
                    return 0;
                }
                L[i * QP_N + i] = sqrt(s);
            } else {
                L[i * QP_N + j] = s / L[j * QP_N + j];
            }
        }
    }
    for (i = 0; i < nf; ++i) {
        double s = rhs[i];
        for (k = 0; k < i; ++k) {
            s -= L[i * QP_N + k] * rhs[k];
        }
        rhs[i] = s / L[i * QP_N + i];
    }
    for (i = nf - 1; i >= 0; --i) {
        double s = rhs[i];
        for (k = i + 1; k < nf; ++k) {
            s -= L[k * QP_N + i] * rhs[k];
        }
        rhs[i] = s / L[i * QP_N + i];
    }
    return 1;
}

@@LU@@/* Goldfarb-Idnani helper: remove active row k (of nq) from R (upper triangular,
 * J^T N = [R; 0]) and restore the triangle by Givens rotations, applied to J's columns. */
static void qp_drop(int n, int nq, int k, double *J, double *R, int *act, double *u)
{
    int i, j, l;
    for (j = k; j < nq - 1; ++j) {
        act[j] = act[j + 1];
        u[j] = u[j + 1];
        for (i = 0; i < nq; ++i) {
            R[i * QP_N + j] = R[i * QP_N + j + 1];
        }
    }
    for (j = k; j < nq - 1; ++j) {
        double a = R[j * QP_N + j], g = R[(j + 1) * QP_N + j], h = hypot(a, g), c, s;
        if (h == 0.0) {
            continue;
        }
        c = a / h;
        s = g / h;
        for (l = j; l < nq - 1; ++l) {
            double t1 = R[j * QP_N + l], t2 = R[(j + 1) * QP_N + l];
            R[j * QP_N + l] = c * t1 + s * t2;
            R[(j + 1) * QP_N + l] = -s * t1 + c * t2;
        }
        for (i = 0; i < n; ++i) {
            double t1 = J[i * QP_N + j], t2 = J[i * QP_N + j + 1];
            J[i * QP_N + j] = c * t1 + s * t2;
            J[i * QP_N + j + 1] = -s * t1 + c * t2;
        }
    }
}

/* Dual active set (Goldfarb & Idnani 1983, the method of quadprog):
 * min 0.5 x'Px + q'x s.t. A_j x >= b_j (j < m), P positive definite (n x n, row-major).
 * From the unconstrained minimum, the most violated row enters; rows whose multiplier would
 * turn negative leave; a row dependent on the active ones is handled by a step in the
 * multipliers alone. Returns the iterations (> 0) at the optimum x (active rows act[0 ..
 * *nact - 1]), 0 for an infeasible problem (or no convergence). */
static int qp_dual(int n, int m, const double *P, const double *q, const double *A,
                   const double *b, double *x, int *act, int *nact)
{
    double J[QP_N * QP_N], R[QP_N * QP_N], u[QP_N], d[QP_N], z[QP_N], r[QP_N];
    signed char in_a[QP_M];
    int i, j, l, k, nq = 0, it = 0, p;
    /* P = L L^T (L in R), J = L^-T */
    for (i = 0; i < n; ++i) {
        for (j = 0; j <= i; ++j) {
            double t = P[i * n + j];
            for (l = 0; l < j; ++l) {
                t -= R[i * QP_N + l] * R[j * QP_N + l];
            }
            if (i == j) {
                if (!(t > 0.0)) {
                    return 0;
                }
                R[i * QP_N + i] = sqrt(t);
            } else {
                R[i * QP_N + j] = t / R[j * QP_N + j];
            }
        }
    }
    for (j = 0; j < n; ++j) {               /* row j of J = L^-T: column j of L^-1 */
        for (i = 0; i < n; ++i) {
            double t = i == j ? 1.0 : 0.0;
            for (l = j; l < i; ++l) {
                t -= R[i * QP_N + l] * J[j * QP_N + l];
            }
            J[j * QP_N + i] = i < j ? 0.0 : t / R[i * QP_N + i];
        }
    }
    for (i = 0; i < n; ++i) {               /* x = -J J^T q */
        double t = 0.0;
        for (l = 0; l < n; ++l) {
            t += J[l * QP_N + i] * q[l];
        }
        d[i] = t;
    }
    for (i = 0; i < n; ++i) {
        double t = 0.0;
        for (l = 0; l < n; ++l) {
            t -= J[i * QP_N + l] * d[l];
        }
        x[i] = t;
    }
    for (j = 0; j < m; ++j) {
        in_a[j] = 0;
    }
    while (it < QP_MAXIT) {
        double smin = 0.0, sp, up = 0.0;
        p = -1;
        for (j = 0; j < m; ++j) {
            double sj = -b[j];
            if (in_a[j]) {
                continue;
            }
            for (l = 0; l < n; ++l) {
                sj += A[j * n + l] * x[l];
            }
            if (sj < -QP_FEAS * (1.0 + fabs(b[j])) && sj < smin) {
                smin = sj;
                p = j;
            }
        }
        if (p < 0) {
            *nact = nq;
            return it + 1;
        }
        sp = smin;
        for (;;) {
            double t1 = HUGE_VAL, t2 = HUGE_VAL, t, zn = 0.0, dn = 0.0;
            if (++it > QP_MAXIT) {
                return 0;
            }
            for (i = 0; i < n; ++i) {       /* d = J^T a_p */
                double v = 0.0;
                for (l = 0; l < n; ++l) {
                    v += J[l * QP_N + i] * A[p * n + l];
                }
                d[i] = v;
                dn += v * v;
            }
            for (i = 0; i < n; ++i) {       /* primal direction z = J2 d2 */
                double v = 0.0;
                for (l = nq; l < n; ++l) {
                    v += J[i * QP_N + l] * d[l];
                }
                z[i] = v;
                zn += v * A[p * n + i];
            }
            for (i = nq - 1; i >= 0; --i) { /* dual direction r = R^-1 d1 */
                double v = d[i];
                for (l = i + 1; l < nq; ++l) {
                    v -= R[i * QP_N + l] * r[l];
                }
                r[i] = v / R[i * QP_N + i];
            }
            k = -1;
            for (j = 0; j < nq; ++j) {
                if (r[j] > 0.0 && u[j] / r[j] < t1) {
                    t1 = u[j] / r[j];
                    k = j;
                }
            }
            if (zn > 1e-24 * dn) {
                t2 = -sp / zn;
            }
            if (k < 0 && !(t2 < HUGE_VAL)) {
                return 0;                   /* infeasible */
            }
            if (!(t2 < HUGE_VAL)) {         /* a_p dependent on the active rows */
                for (j = 0; j < nq; ++j) {
                    u[j] -= t1 * r[j];
                }
                up += t1;
                in_a[act[k]] = 0;
                qp_drop(n, nq, k, J, R, act, u);
                --nq;
                continue;
            }
            t = t1 < t2 ? t1 : t2;
            for (i = 0; i < n; ++i) {
                x[i] += t * z[i];
            }
            for (j = 0; j < nq; ++j) {
                u[j] -= t * r[j];
            }
            up += t;
            if (t2 <= t1) {                 /* full step: a_p joins the active rows */
                for (i = n - 1; i > nq; --i) {
                    double a = d[i - 1], g = d[i], h = hypot(a, g), c, s;
                    if (h == 0.0) {
                        continue;
                    }
                    c = a / h;
                    s = g / h;
                    d[i - 1] = h;
                    d[i] = 0.0;
                    for (l = 0; l < n; ++l) {
                        double v1 = J[l * QP_N + i - 1], v2 = J[l * QP_N + i];
                        J[l * QP_N + i - 1] = c * v1 + s * v2;
                        J[l * QP_N + i] = -s * v1 + c * v2;
                    }
                }
                for (i = 0; i <= nq; ++i) {
                    R[i * QP_N + nq] = d[i];
                }
                act[nq] = p;
                u[nq] = up;
                in_a[p] = 1;
                ++nq;
                break;
            }
            in_a[act[k]] = 0;               /* partial step: row k leaves */
            qp_drop(n, nq, k, J, R, act, u);
            --nq;
            sp = -b[p];
            for (l = 0; l < n; ++l) {
                sp += A[p * n + l] * x[l];
            }
        }
    }
    return 0;
}

@@BOX@@/* Box QP: min 0.5 v'Pv + q'v, lo <= v <= hi (P is n x n), warm-started from key (-1 lower,
 * 0 free, +1 upper; updated to the optimum's). Returns the iterations, 0 on failure. */
static int qp_box(int n, const double *P, const double *q, const double *lo, const double *hi,
                  signed char *key, double *v)
{
    signed char seen[(2 * QP_N + 3) * QP_N];
    int idx[QP_N], W[QP_N];
    double rhs[QP_N], A[2 * QP_N * QP_N], b[2 * QP_N];
    int it, i, j, f, nf, nseen = 0, ok, nw, it2;
    for (it = 1; it <= 2 * n + 2; ++it) {
        for (j = 0; j < nseen; ++j) {
            for (i = 0; i < n && seen[j * n + i] == key[i]; ++i) {
            }
            if (i == n) {
                goto primal;          /* the active sets cycle */
            }
        }
        for (i = 0; i < n; ++i) {
            seen[nseen * n + i] = key[i];
        }
        ++nseen;
        nf = 0;
        for (i = 0; i < n; ++i) {
            if (key[i] == 0) {
                idx[nf++] = i;
            } else {
                v[i] = key[i] > 0 ? hi[i] : lo[i];
            }
        }
        for (f = 0; f < nf; ++f) {
            double t = q[idx[f]];
            for (j = 0; j < n; ++j) {
                if (key[j] != 0) {
                    t += P[idx[f] * n + j] * v[j];
                }
            }
            rhs[f] = -t;
        }
        if (nf > 0 && !qp_chol_sub(P, n, idx, nf, rhs)) {
            return 0;
        }
        for (f = 0; f < nf; ++f) {
            v[idx[f]] = rhs[f];
        }
        ok = 1;
        for (i = 0; i < n; ++i) {
            if (key[i] == 0) {
                if (v[i] > hi[i] + QP_TOL) {
                    key[i] = 1;
                    ok = 0;
                } else if (v[i] < lo[i] - QP_TOL) {
                    key[i] = -1;
                    ok = 0;
                }
            } else {
                double g = q[i];
                for (j = 0; j < n; ++j) {
                    g += P[i * n + j] * v[j];
                }
                if ((double)key[i] * g > QP_TOL) {
                    key[i] = 0;           /* wrong-signed multiplier: release the bound */
                    ok = 0;
                }
            }
        }
        if (ok) {
            return it;
        }
    }
primal:
    /* rows 2i: v_i >= lo_i, 2i + 1: -v_i >= -hi_i */
    for (i = 0; i < 2 * n * n; ++i) {
        A[i] = 0.0;
    }
    for (i = 0; i < n; ++i) {
        A[(2 * i) * n + i] = 1.0;
        A[(2 * i + 1) * n + i] = -1.0;
        b[2 * i] = lo[i];
        b[2 * i + 1] = -hi[i];
    }
    nw = 0;
    it2 = qp_dual(n, 2 * n, P, q, A, b, v, W, &nw);
    if (it2 == 0) {
        return 0;
    }
    for (i = 0; i < n; ++i) {
        key[i] = 0;
    }
    for (j = 0; j < nw; ++j) {
        key[W[j] / 2] = (signed char)(W[j] % 2 == 0 ? -1 : 1);
    }
    return it + it2;
}
"""


def qp_source(n: int, m: int, box: bool) -> str:
    """Return the C of the QP solvers for ``n`` variables and ``m >= 2 n`` one-sided rows.

    ``box``: with ``qp_box`` (and the Cholesky solve it uses); otherwise ``qp_dual`` only
    (a ``static`` function the controller does not call would be a warning).
    """
    if n < 1 or m < 2 * n:
        raise ValueError(f"qp_source: need n >= 1 and m >= 2 n, got n = {n}, m = {m}")
    head, rest = _SOURCE.split("@@CHOL@@")
    chol, rest = rest.split("@@LU@@")
    primal, boxpart = rest.split("@@BOX@@")
    text = head + (chol if box else "") + primal + (boxpart if box else "")
    return text.replace("@N@", str(n)).replace("@M@", str(m))

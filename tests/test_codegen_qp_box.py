"""The C box QP of the exported MPCs (``qp_box`` of ``codegen/templates/qp_dense.c.jinja``).

Each iteration factors the free block by Cholesky, keeping the rows of the factor whose
leading free indices did not change since the last iteration (issue 27 item 5: the exported
step's p99 at H = 20). The references are independent of the C: the KKT point found by
enumerating every active set (small n) and quadprog (Goldfarb-Idnani, large n). Checked: the
optimum to rounding from any warm start (random keys, the previous QP's key along sequences
of related QPs, which exercises the kept rows), the bounds held, no NaN, the returned key the
optimum's active set, the iteration count within the solver's bound, and 0 (failure) for a
free block that is not positive definite.
"""

from __future__ import annotations

import ctypes
import itertools
import subprocess

import numpy as np
import pytest
from codegen_support import needs_cc

import mpc_muscle as mm
from mpc_muscle.codegen.emitters.qp_dense import QP_TOL, qp_source
from mpc_muscle.codegen.export import CFLAGS, find_compiler
from mpc_muscle.qp.box_warm import input_space_qp

DP = ctypes.POINTER(ctypes.c_double)


def _library(tmp_path, n):
    """``qp_box`` for up to ``n`` variables behind an entry point, compiled like an export."""
    src = tmp_path / f"box{n}.c"
    src.write_text("#include <math.h>\n" + qp_source(n, 2 * n, box=True) + """
int box(int n, const double *P, const double *q, const double *lo, const double *hi,
        signed char *key, double *v);
int box(int n, const double *P, const double *q, const double *lo, const double *hi,
        signed char *key, double *v) { return qp_box(n, P, q, lo, hi, key, v); }
""")
    lib = tmp_path / f"libbox{n}.so"
    res = subprocess.run([find_compiler(), *CFLAGS, "-fPIC", "-shared", "-o", str(lib),
                          str(src), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert not res.stderr, res.stderr
    fn = ctypes.CDLL(str(lib)).box
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, DP, DP, DP, DP, ctypes.POINTER(ctypes.c_int8), DP]
    return fn


def _solve(fn, P, q, lo, hi, key):
    """``(iterations, v, key)`` of the C box QP warm-started from ``key``."""
    n = q.size
    P = np.ascontiguousarray(P, dtype=float)
    q, lo, hi = (np.ascontiguousarray(a, dtype=float) for a in (q, lo, hi))
    k = np.ascontiguousarray(key, dtype=np.int8).copy()
    v = np.full(n, np.nan)
    it = fn(n, P.ctypes.data_as(DP), q.ctypes.data_as(DP), lo.ctypes.data_as(DP),
            hi.ctypes.data_as(DP), k.ctypes.data_as(ctypes.POINTER(ctypes.c_int8)),
            v.ctypes.data_as(DP))
    return it, v, k


def _max_iterations(n):
    """The solver's bound: 2 n + 2 primal-dual iterations, then the dual method's limit."""
    return (2 * n + 2) + 10 * (n + 2 * n) + 20


def _enumerated(P, q, lo, hi):
    """The optimum by trying every active set for the one meeting the KKT conditions."""
    n = q.size
    best = None
    for key in itertools.product((-1, 0, 1), repeat=n):
        k = np.array(key)
        v = np.where(k > 0, hi, lo).astype(float)
        F = np.flatnonzero(k == 0)
        A = np.flatnonzero(k != 0)
        if F.size:
            v[F] = np.linalg.solve(P[np.ix_(F, F)], -(q[F] + P[np.ix_(F, A)] @ v[A]))
        g = P @ v + q
        if np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9) and np.all(k[A] * g[A] <= 1e-9):
            obj = 0.5 * v @ P @ v + q @ v
            if best is None or obj < best[0]:
                best = (obj, v)
    assert best is not None
    return best[1]


def _quadprog(P, q, lo, hi):
    import quadprog

    n = q.size
    C = np.vstack([np.eye(n), -np.eye(n)]).T.copy()
    return quadprog.solve_qp(P, -q, C, np.concatenate([lo, -hi]))[0]


def _random_qp(rng, n, cond=1.0):
    M = rng.normal(size=(n, n))
    Q, _ = np.linalg.qr(M)
    ev = np.geomspace(1.0, cond, n) if cond > 1 else rng.uniform(0.5, 2.0, n)
    P = (Q * ev) @ Q.T
    P = 0.5 * (P + P.T)
    q = rng.normal(size=n) * 3 * np.sqrt(ev.max())
    lo, hi = -rng.uniform(0.1, 2, n), rng.uniform(0.1, 2, n)
    return P, q, lo, hi


def _check(it, v, k, ref, P, q, lo, hi, n, tol):
    assert 0 < it <= _max_iterations(n)
    assert np.all(np.isfinite(v))
    assert np.all(v >= lo - QP_TOL)
    assert np.all(v <= hi + QP_TOL)
    assert np.max(np.abs(v - ref)) <= tol * (1 + np.max(np.abs(ref)))
    # the key is the optimum's active set: its bounded entries sit on their bounds (exactly,
    # to the dual fallback's rounding)
    assert np.all(np.abs(v[k > 0] - hi[k > 0]) <= 1e-12)
    assert np.all(np.abs(v[k < 0] - lo[k < 0]) <= 1e-12)


@needs_cc
def test_c_box_qp_equals_the_enumerated_kkt_point_from_any_warm_start(tmp_path):
    fn = _library(tmp_path, 6)
    rng = np.random.default_rng(3)
    for t in range(300):
        n = int(rng.integers(1, 7))
        P, q, lo, hi = _random_qp(rng, n, cond=[1.0, 1e3][t % 2])
        ref = _enumerated(P, q, lo, hi)
        for key in (np.zeros(n), rng.integers(-1, 2, n), -np.sign(ref - 0.5 * (lo + hi))):
            it, v, k = _solve(fn, P, q, lo, hi, key)
            _check(it, v, k, ref, P, q, lo, hi, n, 1e-9)


@needs_cc
@pytest.mark.parametrize("n", [12, 20, 24])
def test_c_box_qp_equals_quadprog_along_warm_started_sequences(tmp_path, n):
    # related QPs, each warm-started from the last one's key: the active sets change by a
    # few indices per iteration, so the kept rows of the factor are exercised
    import quadprog  # noqa: F401  (the reference; skip-free: a dev dependency)

    fn = _library(tmp_path, n)
    rng = np.random.default_rng(n)
    for cond in (1.0, 1e4):
        P, q0, lo, hi = _random_qp(rng, n, cond)
        dq = rng.normal(size=n)
        key = np.zeros(n, dtype=np.int8)
        for j in range(120):
            q = q0 + 4 * np.sqrt(cond) * np.sin(0.1 * j) * dq + 0.3 * rng.normal(size=n)
            ref = _quadprog(P, q, lo, hi)
            it, v, key = _solve(fn, P, q, lo, hi, key)
            _check(it, v, key, ref, P, q, lo, hi, n, 1e-7)


@needs_cc
def test_c_box_qp_on_the_mpc_qp_equals_quadprog_and_converges_in_few_iterations(tmp_path):
    # the MPC's own box QP (G3, Hp = Hu = 20, |u| <= 10 V) along a saturated sine
    ctrl = mm.configs.resolve("MPC", Hp=20, solver="active-set").build()
    law = ctrl.law
    Pv, Fv = input_space_qp(law.qp.P, law.qp.Fq, law.layout.iu)
    n = law.Hu
    lo, hi = np.full(n, -10.0 - law.u_op), np.full(n, 10.0 - law.u_op)
    fn = _library(tmp_path, n)
    rig = mm.VirtualRig(load_kg=3.5, Ts=ctrl.Ts, seed=0)
    m = rig.reset()
    ref_sig = 95 + 25 * np.sin(2 * np.pi * 0.2 * 0.1 * np.arange(400 + n + 1))
    key = np.zeros(n, dtype=np.int8)
    its = []
    for k in range(400):
        u = ctrl.step(m.displacement, ref_sig[k + 1: k + 1 + n])
        q = Fv @ ctrl.last_parameters
        it, v, key = _solve(fn, Pv, q, lo, hi, key)
        _check(it, v, key, _quadprog(Pv, q, lo, hi), Pv, q, lo, hi, n, 1e-9)
        assert abs(min(max(v[0] + law.u_op, -10.0), 10.0) - u) <= 1e-9
        its.append(it)
        m = rig.step(u)
    assert max(its) <= 2 * n + 2        # no fallback to the dual method on the MPC's QPs


@needs_cc
def test_c_box_qp_fails_with_0_on_a_free_block_that_is_not_positive_definite(tmp_path):
    fn = _library(tmp_path, 4)
    P = np.diag([1.0, -1.0, 2.0, 1.0])
    q = np.array([0.1, 0.2, -0.1, 0.0])
    lo, hi = -np.ones(4), np.ones(4)
    it, _, _ = _solve(fn, P, q, lo, hi, np.zeros(4))
    assert it == 0
    P = np.array([[1.0, 2.0], [2.0, 1.0]])           # indefinite, positive diagonal
    it, _, _ = _solve(fn, P, np.array([0.5, -0.5]), -np.ones(2), np.ones(2), np.zeros(2))
    assert it == 0

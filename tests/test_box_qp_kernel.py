"""The compiled warm-started box QP (qp/box_qp_kernel) against its reference, solve_box_qp,
and against an independent exact solver (quadprog); the one-call rebuild against the numpy
condensing and input-space transformation."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.qp.box_active_set import solve_box_qp
from mpc_muscle.qp.box_qp_kernel import (
    CYCLED,
    NONFINITE,
    NOT_PD,
    SOLVED,
    box_qp_kernel,
    compiled_box_qp,
)
from mpc_muscle.qp.box_warm import WarmBoxQP, input_space_qp
from mpc_muscle.qp.condensing import StepResponseCondenser

KERNELS = compiled_box_qp()
needs_numba = pytest.mark.skipif(KERNELS is None, reason="numba not importable")


def _random_qp(rng, n):
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    F = rng.normal(size=(n, n + 3)) * 3
    return P, F, rng.normal(size=n + 3), -np.ones(n), np.ones(n)


@pytest.mark.parametrize("kernel", ["interpreted", "compiled"])
def test_kernel_equals_the_reference_iteration(kernel):
    if kernel == "compiled" and KERNELS is None:
        pytest.skip("numba not importable")
    fn = box_qp_kernel if kernel == "interpreted" else KERNELS[0]
    rng = np.random.default_rng(1)
    cycled = 0
    for _ in range(300 if kernel == "interpreted" else 3000):
        n = int(rng.integers(1, 9))
        P, F, p, lo, hi = _random_qp(rng, n)
        start = tuple(rng.integers(-1, 2, size=n).tolist())
        v_ref, k_ref, it_ref = solve_box_qp(P, F @ p, lo, hi, start)
        key = np.array(start, dtype=np.int64)
        v = np.zeros(n)
        st, it = fn(P, F, p, lo, hi, key, v, 1e-10)
        if st == CYCLED:   # the caller hands these to the reference
            cycled += 1
            assert tuple(key.tolist()) == start
            continue
        assert st == SOLVED
        assert tuple(key.tolist()) == k_ref
        assert it == it_ref
        np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-12)
    assert cycled <= 5


def test_kernel_statuses_for_bad_data():
    P, F, p = np.eye(2), np.ones((2, 3)), np.ones(3)
    lo, hi = -np.ones(2), np.ones(2)
    key = np.zeros(2, dtype=np.int64)
    assert box_qp_kernel(P, F, np.array([1.0, np.nan, 1.0]), lo, hi, key, np.zeros(2),
                         1e-10)[0] == NONFINITE
    assert box_qp_kernel(-P, F, p, lo, hi, key, np.zeros(2), 1e-10)[0] == NOT_PD
    assert key.tolist() == [0, 0]


@needs_numba
def test_warm_box_qp_equals_quadprog_on_mpc_qps():
    # the box QP of an input-bounded MPC, solved warm by the kernel, against quadprog on the
    # same QP in move space (an independent exact method)
    qpsolvers = pytest.importorskip("qpsolvers")
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    cond = StepResponseCondenser(5, 5, np.ones(5), np.full(5, 0.1), 5 + 2 + 2, 5, 7)
    sr = cond.condense(g3.A, g3.B, g3.C)
    wb = WarmBoxQP(5, 7, -10.0, 10.0)
    wb.set_data(sr.H, sr.ThQE)
    rng = np.random.default_rng(5)
    L = np.tril(np.ones((5, 5)))
    for _ in range(200):
        p = np.concatenate([rng.uniform(0, 150, 5), rng.uniform(0, 100, 2),
                            [rng.uniform(-10, 10)], [1.0]])
        v0, _active, _ = wb.solve(p)
        u1 = p[7]
        q = -2.0 * sr.ThQE @ p
        G = np.vstack([L, -L])
        h = np.concatenate([np.full(5, 10.0 - u1), np.full(5, 10.0 + u1)])
        dU = qpsolvers.solve_qp(2.0 * sr.H, q, G, h, solver="quadprog")
        assert v0 == pytest.approx(u1 + dU[0], abs=1e-9)


@needs_numba
def test_one_call_rebuild_equals_the_numpy_condensing():
    rb = KERNELS[1]
    rng = np.random.default_rng(2)
    for na, nb, nk in ((2, 1, 1), (2, 2, 1), (1, 1, 1), (3, 2, 2), (2, 1, 2)):
        m = mm.ARX(rng.normal(size=na + nb) * 0.3, na, nb, nk, 0.1)
        tl = m.theta_layout           # the compiled fill_arx against ARX.fill_matrices
        a0 = np.array(tl.a0_index, dtype=np.int64)
        Hp, Hu = 6, 4
        n_p = Hp + m.nx + 2
        Q, R = rng.uniform(0.5, 2, Hp), rng.uniform(0.05, 1, Hu)
        A, b = np.zeros((m.nx, m.nx)), np.zeros(m.nx)
        # writable arrays, as in the controller (a read-only one compiles another version)
        Psi, S, Theta, H, ThQE, Pv, Fv, ok = rb(
            np.array(m.theta), a0, tl.b0_index, na, m.n_past_u, np.array(m.C[0]),
            Q, R, n_p, Hp, Hp + m.nx, Hu, A, b)
        assert ok
        np.testing.assert_array_equal(A, m.A)
        np.testing.assert_array_equal(b, m.B[:, 0])
        ref = StepResponseCondenser(Hp, Hu, Q, R, n_p, Hp, Hp + m.nx).condense_numpy(
            m.A, m.B, m.C)
        for got, want in ((Psi, ref.Psi), (S, ref.S), (Theta, ref.Theta), (H, ref.H),
                          (ThQE, ref.ThQE)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        Pv_ref, Fv_ref = input_space_qp(2.0 * ref.H, -2.0 * ref.ThQE, Hp + m.nx)
        np.testing.assert_allclose(Pv, Pv_ref, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(Fv, Fv_ref, rtol=1e-12, atol=1e-10)

"""Condensing (Eq. 5.43-5.48) checked against direct simulation of the model."""

from __future__ import annotations

import numpy as np
import pytest

from mpc_muscle.qp.condensing import (
    Condensed,
    output_prediction_matrices,
    prediction_matrices,
    qp_matrices,
    weights,
)

# G3, Eq. 5.50-5.51
A3 = np.array([[1.4406, -0.4619], [1.0, 0.0]])
B3 = np.array([[0.1766], [0.0]])


def simulate_states(A, B, x0, u_prev, dU, Hp):
    """x(k+1..k+Hp) by direct recursion, input held after the control horizon."""
    xs, x, u = [], np.array(x0, float), float(u_prev)
    for i in range(Hp):
        if i < len(dU):
            u = u + dU[i]
        x = A @ x + B[:, 0] * u
        xs.append(x)
    return np.concatenate(xs)


@pytest.mark.parametrize(("nx", "Hp", "Hu"), [(1, 1, 1), (2, 3, 3), (2, 5, 2), (3, 8, 3), (3, 4, 1)])
def test_prediction_matrices_equal_simulation(nx, Hp, Hu):
    rng = np.random.default_rng(nx * 100 + Hp * 10 + Hu)
    A = rng.normal(scale=0.5, size=(nx, nx))
    B = rng.normal(size=(nx, 1))
    Psi, Ups, Th = prediction_matrices(A, B, Hp, Hu)
    assert Psi.shape == (Hp * nx, nx)
    assert Ups.shape == (Hp * nx, 1)
    assert Th.shape == (Hp * nx, Hu)
    for _ in range(5):
        x0, up, dU = rng.normal(size=nx), rng.normal(), rng.normal(size=Hu)
        np.testing.assert_allclose(Psi @ x0 + Ups[:, 0] * up + Th @ dU,
                                   simulate_states(A, B, x0, up, dU, Hp), atol=1e-12)


def test_eq_5_52_for_g3():
    """Hp = Hu = 3 for G3 as printed in Eq. 5.52."""
    Psi, Ups, Th = prediction_matrices(A3, B3, 3, 3)
    I = np.eye(2)
    np.testing.assert_allclose(Psi, np.vstack([A3, A3 @ A3, A3 @ A3 @ A3]))
    np.testing.assert_allclose(Ups, np.vstack([B3, (A3 + I) @ B3, (A3 @ A3 + A3 + I) @ B3]))
    Z = np.zeros((2, 1))
    expected = np.block([[B3, Z, Z], [(A3 + I) @ B3, B3, Z],
                         [(A3 @ A3 + A3 + I) @ B3, (A3 + I) @ B3, B3]])
    np.testing.assert_allclose(Th, expected)


def test_theta_last_block_holds_the_input():
    """Eq. 5.43 (not the printed 5.44): last block is sum_{l=0}^{Hp-Hu} A^l B."""
    Hp, Hu = 6, 2
    _, _, Th = prediction_matrices(A3, B3, Hp, Hu)
    S = sum(np.linalg.matrix_power(A3, l) @ B3 for l in range(Hp - Hu + 1))
    np.testing.assert_allclose(Th[-2:, -1:], S, atol=1e-14)
    assert not np.allclose(Th[-2:, -1:], B3)


def test_output_matrices_apply_C_blockwise():
    rng = np.random.default_rng(7)
    A, B, C = rng.normal(scale=0.5, size=(3, 3)), rng.normal(size=(3, 1)), rng.normal(size=(1, 3))
    Psi, Ups, Th = prediction_matrices(A, B, 4, 2)
    Py, Uy, Ty = output_prediction_matrices(A, B, C, 4, 2)
    Cb = np.kron(np.eye(4), C)
    np.testing.assert_allclose(Py, Cb @ Psi)
    np.testing.assert_allclose(Ty, Cb @ Th)
    np.testing.assert_allclose(Uy, Cb @ Ups)


def test_unconstrained_optimum_is_half_Hinv_G():
    """dU = H^-1 G / 2 (Eq. 5.48) minimises V computed by simulation (per-step weights)."""
    rng = np.random.default_rng(8)
    Hp, Hu = 6, 3
    C = np.array([[1.0, 0.0]])
    Q = rng.uniform(0.0, 2.0, Hp)
    Q[2] = 0.0  # a removed coincidence point
    R = rng.uniform(0.05, 1.0, Hu)
    cd = Condensed.build(A3, B3, C, Hp, Hu, Q, R)
    x0, up, T = rng.normal(size=2), rng.normal(), rng.normal(size=Hp)

    def V(dU):
        y = simulate_states(A3, B3, x0, up, dU, Hp)[0::2]
        return float(np.sum(Q * (y - T) ** 2) + np.sum(R * dU ** 2))

    H, G = qp_matrices(cd.Theta, Q, R, cd.epsilon(T, x0, up))
    dU = 0.5 * np.linalg.solve(H, G)
    np.testing.assert_allclose(dU, cd.unconstrained(T, x0, up), atol=1e-12)
    # independent: weighted least squares on the simulated prediction
    base = simulate_states(A3, B3, x0, up, np.zeros(Hu), Hp)[0::2]
    cols = [simulate_states(A3, B3, x0, up, np.eye(Hu)[j], Hp)[0::2] - base for j in range(Hu)]
    M = np.column_stack(cols)
    lhs = np.vstack([np.sqrt(Q)[:, None] * M, np.diag(np.sqrt(R))])
    rhs = np.concatenate([np.sqrt(Q) * (T - base), np.zeros(Hu)])
    ls = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    np.testing.assert_allclose(dU, ls, atol=1e-10)
    for j in range(Hu):  # and it is a minimum of V
        e = 1e-4 * np.eye(Hu)[j]
        assert V(dU) <= min(V(dU + e), V(dU - e))


@pytest.mark.parametrize(("args", "match"), [
    (("Q", [1.0, 2.0], 3), "Q must be a scalar or have 3"),
    (("Q", [1.0, -1.0, 1.0], 3), "Q must contain finite weights >= 0"),
    (("R", np.nan, 2), "R must contain finite"),
])
def test_weights_reject_bad_values(args, match):
    with pytest.raises(ValueError, match=match):
        weights(*args)


def test_weights_need_one_positive():
    with pytest.raises(ValueError, match="at least one weight > 0"):
        weights("Q", 0.0, 4, need_positive=True)


@pytest.mark.parametrize(("Hp", "Hu", "match"), [(0, 1, "Hp"), (3, 0, "Hu"), (3, 4, "Hu must be in")])
def test_horizons_validated(Hp, Hu, match):
    with pytest.raises(ValueError, match=match):
        prediction_matrices(A3, B3, Hp, Hu)


def test_condensed_build_equals_the_general_block_form():
    """Condensed.build (the step response, the one condensing of the MPCs) against the block
    form of Eq. 5.43-5.47 (prediction_matrices with C on every block, qp_matrices), which
    computes C A^i as C (A A^(i-1)): equal to rounding, H exactly symmetric."""
    import mpc_muscle as mm

    rng = np.random.default_rng(11)
    designs = [(5, 5, 1.0, 0.1), (20, 10, 1.0, 0.1), (4, 1, [0, 0, 0, 1.0], 0.0),
               (6, 3, rng.uniform(0.0, 2.0, 6), rng.uniform(0.05, 1.0, 3))]
    models = [(m.A, m.B, m.C) for m in (mm.catalog.load(n) for n in
                                        ("thesis-g3", "thesis-g2-signfix", "twin-g2"))]
    m = mm.ARX([1.2, -0.35, 0.15, 0.1], 2, 2, 2, 0.1)   # past inputs in the state
    models.append((m.A, m.B, m.C))
    for nx in (1, 2, 4):
        models.append((rng.normal(size=(nx, nx)) * 0.4, rng.normal(size=(nx, 1)),
                       rng.normal(size=(1, nx))))
    for k, (A, B, C) in enumerate(models):
        for Hp, Hu, Q, R in designs:
            cd = Condensed.build(A, B, C, Hp, Hu, Q, R)
            Psi, Ups, Th = output_prediction_matrices(A, B, C, Hp, Hu)
            H, _ = qp_matrices(Th, weights("Q", Q, Hp), weights("R", R, Hu))
            for name, got, want in (("Psi", cd.Psi, Psi), ("Upsilon", cd.Upsilon, Ups),
                                    ("Theta", cd.Theta, Th), ("H", cd.H, H)):
                assert got.shape == want.shape, name
                np.testing.assert_allclose(got, want, rtol=1e-12,
                                           atol=1e-13 * max(1.0, np.abs(want).max()),
                                           err_msg=f"model {k} Hp {Hp} Hu {Hu} {name}")
            assert np.array_equal(cd.H, cd.H.T)


def test_condensed_build_refuses_a_model_that_is_not_siso():
    with pytest.raises(ValueError, match="SISO"):
        Condensed.build(A3, np.hstack([B3, B3]), [[1.0, 0.0]], 3, 2, 1.0, 0.1)
    with pytest.raises(ValueError, match="SISO"):
        Condensed.build(A3, B3, np.eye(2), 3, 2, 1.0, 0.1)


def test_compiled_step_response_condensing_equals_numpy():
    """The adaptive MPC's compiled condensing (qp/step_response_kernel) against the numpy one."""
    from mpc_muscle.qp.condensing import StepResponseCondenser
    from mpc_muscle.qp.step_response_kernel import compiled_condense
    if compiled_condense() is None:
        pytest.skip("numba missing")
    rng = np.random.default_rng(3)
    for nx, Hp, Hu in ((1, 4, 4), (2, 5, 5), (3, 10, 4), (4, 12, 1), (2, 30, 7)):
        A = rng.normal(size=(nx, nx)) * 0.4
        B = rng.normal(size=(nx, 1))
        C = rng.normal(size=(1, nx))
        Q, R = rng.uniform(0.5, 2.0, Hp), rng.uniform(0.01, 1.0, Hu)
        cd = StepResponseCondenser(Hp, Hu, Q, R, Hp + nx + 2, Hp, Hp + nx)
        a, b = cd.condense(A, B, C), cd.condense_numpy(A, B, C)
        for f in ("Psi", "S", "Theta", "H", "ThQE"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.shape == y.shape, f
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(y).max()))
        assert cd.condense(A * np.inf, B, C) is None


def test_compiled_box_data_equals_input_space_qp():
    from mpc_muscle.qp.box_warm import input_space_qp
    from mpc_muscle.qp.step_response_kernel import compiled_box_data
    kernel = compiled_box_data()
    if kernel is None:
        pytest.skip("numba missing")
    rng = np.random.default_rng(5)
    for n, m in ((1, 4), (5, 9), (7, 20)):
        A = rng.normal(size=(n, n))
        H, T = A @ A.T + np.eye(n), rng.normal(size=(n, m))
        Pv, Fv = input_space_qp(2.0 * H, -2.0 * T, m - 2)
        Pk, Fk = kernel(H, T, m - 2)
        np.testing.assert_allclose(Pk, Pv, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(Fk, Fv, rtol=1e-13, atol=1e-12)

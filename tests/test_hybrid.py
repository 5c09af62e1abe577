"""Hysteresis-ARX hybrid (Eq. 4.19-4.26, 5.56)."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm


@pytest.fixture
def g1():
    return mm.ARX.from_tf([67.22], [1.0, -0.9356], 0.1, input_unit="MPa")


@pytest.fixture
def bw42():
    return mm.BoucWen(A=1.0, beta=0.004, gamma=-0.0002, n=1)  # Table 4.2


def staircase(levels, hold=50):
    return np.repeat(np.asarray(levels, dtype=float), hold)


def test_alpha_one_equals_plain_arx_exactly(g1, bw42):
    rng = np.random.default_rng(0)
    for arx in (g1, mm.catalog.load("thesis-g3"), mm.catalog.load("thesis-g2-signfix")):
        h = mm.HysteresisARX(arx, bw42, alpha=1.0)
        u = rng.uniform(0, 0.3, 1000) if arx is g1 else rng.uniform(-10, 10, 1000)
        Xh = h.rollout(u)
        Xa = arx.rollout(u)
        assert np.array_equal(Xh[:, :-1], Xa)           # bit for bit
        np.testing.assert_allclose(h.simulate(u), arx.simulate(u), rtol=1e-12, atol=1e-10)


def test_hybrid_equation_by_hand(g1, bw42):
    h = mm.HysteresisARX(g1, bw42, alpha=0.935)
    u = [0.1, 0.2, 0.2, 0.0]
    y, w = h.simulate(u, return_w=True)
    # l(k) = 0.9356 {alpha l(k-1) + (1 - alpha) w(k-1)} + 67.22 p(k-1)   (Eq. 4.19, 4.26 sign)
    l1 = 67.22 * 0.1
    w1 = 1.0 * l1 - 0.004 * abs(l1) * 0.0 + 0.0002 * l1 * 0.0
    assert y[1] == pytest.approx(l1)
    assert w[1] == pytest.approx(w1)
    l2 = 0.9356 * (0.935 * l1 + 0.065 * w1) + 67.22 * 0.2
    dl = l2 - l1
    w2 = w1 + dl - 0.004 * abs(dl) * w1 + 0.0002 * dl * abs(w1)
    assert y[2] == pytest.approx(l2, rel=1e-14)
    assert w[2] == pytest.approx(w2, rel=1e-14)


def test_casadi_numpy_mapaccum_agree_1000_steps():
    rng = np.random.default_rng(42)
    models = [mm.catalog.load("thesis-g1-bw"), mm.catalog.load("thesis-g1-bw-load"),
              mm.HysteresisARX(mm.catalog.load("thesis-g3"),
                               mm.BoucWen(A=1.0, beta=0.02, gamma=0.01, n=1.5), alpha=0.9)]
    for m in models:
        u = rng.uniform(0.0, 0.3, 1000) if m.arx.input_unit == "MPa" else rng.uniform(-5, 5, 1000)
        X = m.rollout(u)
        Xc = m.rollout(u, backend="casadi")
        scale = np.max(np.abs(X))
        assert np.max(np.abs(Xc - X)) <= 1e-12 * scale
        # stepping the CasADi Function one call at a time equals the mapaccum rollout
        f, p = m.casadi_function, m.params
        x = np.zeros(m.nx)
        for k in range(50):
            x = np.asarray(f(x, u[k], p)).ravel()
            np.testing.assert_allclose(x, Xc[k + 1], rtol=1e-14, atol=1e-12)
        y = m.simulate(u)
        assert np.max(np.abs(y - m.arx.y_op - X[:-1, 0])) <= 1e-12 * scale  # states are deviations


def test_hysteresis_loop_has_area(g1, bw42):
    h = mm.HysteresisARX(g1, bw42, alpha=0.935)
    p = staircase([0, .05, .1, .15, .2, .26, .2, .15, .1, .05, 0] * 2)
    y = h.simulate(p)
    # end of the 0.15 MPa steps, rising and falling
    up, down = y[50 * 3 - 1], y[50 * 7 - 1]
    assert abs(up - down) > 1.0
    assert abs(up - g1.simulate(p)[50 * 3 - 1]) > 1.0


def test_g4_bw_small_signal_unstable():
    # Table 5.3 with A = 10: lag-1 coefficient 0.9276 (0.98 + 0.02 * 10) = 1.0946 > 1
    m = mm.catalog.load("thesis-g4-bw")
    lin = m.small_signal_arx()
    assert lin.theta[0] == pytest.approx(0.9276 * 1.18)
    assert not lin.is_stable
    assert m.small_signal_arx is not None
    assert mm.catalog.load("thesis-g1-bw").small_signal_arx().is_stable


@pytest.mark.parametrize("alpha", [-0.1, 1.1, np.nan])
def test_alpha_range(g1, bw42, alpha):
    with pytest.raises(ValueError, match="alpha"):
        mm.HysteresisARX(g1, bw42, alpha=alpha)


def test_mismatched_Ts_raises(g1):
    bw = mm.BoucWen(A=1.0, beta=0.004, gamma=-0.0002, Ts=0.01)
    with pytest.raises(ValueError, match="Ts"):
        mm.HysteresisARX(g1, bw, alpha=0.9)

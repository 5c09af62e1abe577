"""ARX model: thesis facts (SPEC section 2), conversions, simulation paths, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

import mpc_muscle as mm
from mpc_muscle.dynamics.arx import ARX

G3 = ([0.1766, 0.0], [1.0, -1.4406, 0.4619], 0.1)   # Eq. 5.49
G4 = ([0.3019], [1.0, -0.9276], 0.1)               # Eq. 5.55
G2 = ([0.2564, 0.1995], [1.0, -1.1209, -0.2517], 0.01)  # Eq. 5.1 as printed


def test_g3_poles_and_dc_gain():
    # SPEC section 2: G3 poles 0.9589 and 0.4817, DC gain 8.29 mm/V
    m = ARX.from_tf(*G3)
    np.testing.assert_allclose(m.poles.real, [0.9589, 0.4817], atol=5e-5)
    assert m.dc_gain == pytest.approx(8.29, abs=5e-3)
    assert m.is_stable
    assert (m.na, m.nb, m.nk, m.nx) == (2, 1, 1, 2)
    np.testing.assert_allclose(m.theta, [1.4406, -0.4619, 0.1766])
    # Eq. 5.50: x(k) = [l(k), l(k-1)], no past inputs in the state
    np.testing.assert_allclose(m.A, [[1.4406, -0.4619], [1.0, 0.0]])
    np.testing.assert_allclose(m.B.ravel(), [0.1766, 0.0])


def test_g4_and_g1():
    m4 = ARX.from_tf(*G4)
    assert m4.poles[0].real == pytest.approx(0.9276)
    assert m4.dc_gain == pytest.approx(4.17, abs=5e-3)
    m1 = ARX.from_tf([67.22], [1.0, -0.9356], 0.1)
    assert m1.poles[0].real == pytest.approx(0.9356)


@pytest.mark.parametrize(("spec", "poles"), [
    (G2, [1.3126, -0.1917]),
    (([0.0051, 0.1497], [1.0, -1.1633, -0.6872], 0.01), [1.5943, -0.4310]),
])
def test_printed_g2_g2r_unstable(spec, poles):
    m = ARX.from_tf(*spec)
    np.testing.assert_allclose(m.poles.real, poles, atol=5e-5)
    assert not m.is_stable
    assert m.dc_gain < 0


def test_g2_state_holds_past_input():
    m = ARX.from_tf(*G2)
    assert m.nx == 3
    assert m.n_past_u == 1
    np.testing.assert_allclose(m.A[0], [1.1209, 0.2517, 0.1995])
    np.testing.assert_allclose(m.B.ravel(), [0.2564, 0.0, 1.0])


def test_from_tf_theta_roundtrip_and_dlti():
    rng = np.random.default_rng(3)
    for _ in range(20):
        na, nb, nk = rng.integers(1, 4), rng.integers(1, 4), rng.integers(1, 3)
        theta = rng.normal(size=na + nb) * 0.3
        m = ARX.from_theta(theta, na, nb, nk, 0.05)
        m2 = ARX.from_dlti(m.to_dlti())
        assert (m2.nk, m2.nb) == (nk, nb)
        np.testing.assert_allclose(m2.theta[: m2.na][:na], theta[:na], atol=1e-14)
        np.testing.assert_allclose(m2.theta[m2.na:], theta[na:], atol=1e-14)
        # the state-space realisation has the transfer function's poles (plus zeros for delays)
        ev = np.linalg.eigvals(m.A)
        for p in m.poles:
            assert np.min(np.abs(ev - p)) < 1e-6


def test_simulate_matches_lfilter_and_state_space():
    rng = np.random.default_rng(0)
    for spec in (G3, G4, G2):
        m = ARX.from_tf(*spec)
        u = rng.uniform(-10, 10, 500)
        y = m.simulate(u)
        ref = sig.lfilter(m.num, m.den, u)  # independent: scipy with zero initial state
        np.testing.assert_allclose(y, ref, rtol=1e-10, atol=1e-9)
        X = m.rollout(u)
        np.testing.assert_allclose(X[:-1, 0], y, rtol=1e-10, atol=1e-9)
        Xc = m.rollout(u, backend="casadi")
        np.testing.assert_allclose(Xc, X, rtol=1e-12, atol=1e-12)


def test_simulate_from_rest_and_one_step():
    m = ARX.from_tf(*G3)
    y = m.simulate(np.zeros(50), y0=30.0)
    # from rest at 30 mm with zero input the model decays towards 0 but starts at 30
    assert y[0] == 30.0
    assert y[1] == pytest.approx((1.4406 - 0.4619) * 30.0)
    u = np.random.default_rng(1).normal(size=200)
    y = m.simulate(u)
    np.testing.assert_allclose(m.predict_one_step(u, y), y, atol=1e-12)


def test_step_response_and_dc_gain():
    m = ARX.from_tf(*G3)
    s = m.step_response(400)
    assert s[0] == pytest.approx(0.1766)
    assert s[-1] == pytest.approx(m.dc_gain, rel=1e-6)


def test_operating_point():
    m = ARX.from_tf(*G3, y_op=95.0, u_op=2.0)
    y = m.simulate(np.full(300, 2.0))
    np.testing.assert_allclose(y, 95.0)
    y = m.simulate(np.full(2000, 3.0))
    assert y[-1] == pytest.approx(95.0 + m.dc_gain, rel=1e-6)


def test_casadi_function_signature():
    f = ARX.from_tf(*G3).casadi_function
    assert f.name_in() == ["x", "u", "p"]
    assert f.name_out() == ["x_next"]
    out = np.asarray(f([1.0, 2.0], 3.0, [1.4406, -0.4619, 0.1766])).ravel()
    np.testing.assert_allclose(out, [1.4406 - 2 * 0.4619 + 3 * 0.1766, 1.0])


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(num=[1.0], den=[0.0, 1.0, -0.5], Ts=0.1), "den"),
    (dict(num=[np.nan], den=[1.0, -0.5], Ts=0.1), "num"),
    (dict(num=[1.0], den=[1.0, np.inf], Ts=0.1), "den"),
    (dict(num=[1.0, 0.0], den=[1.0, -0.5], Ts=0.1), "strictly proper"),
    (dict(num=[0.0], den=[1.0, -0.5], Ts=0.1), "num"),
    (dict(num=[1.0], den=[1.0, -0.5], Ts=0.0), "Ts"),
    (dict(num=[1.0], den=[1.0, -0.5], Ts=-1.0), "Ts"),
])
def test_from_tf_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ARX.from_tf(**kwargs)


@pytest.mark.parametrize(("args", "match"), [
    (([1.0, 2.0], 1, 1, 0, 0.1), "nk"),
    (([1.0, 2.0], 0, 2, 1, 0.1), "na"),
    (([1.0, 2.0, 3.0], 1, 1, 1, 0.1), "theta"),
    (([0.5, 0.0], 1, 1, 1, 0.1), "input coefficients"),
])
def test_from_theta_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        ARX.from_theta(*args)


def test_top_level_name():
    assert mm.ARX is ARX

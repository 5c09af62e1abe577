"""PI (section 5.2) and MRAC projection algorithm (section 5.3, Eq. 5.8-5.9)."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.controllers.mrac import MRAC
from mpc_muscle.controllers.pi import PI


def closed_loop(plant, ctrl, r, n):
    y = plant.reset().displacement
    ys, us = [], []
    for k in range(n):
        u = ctrl.step(y, r[k + 1: k + 6])
        us.append(u)
        y = plant.step(u).displacement
        ys.append(y)
    return np.array(ys), np.array(us)


def sine(offset, amp, f, Ts, n):
    return offset + amp * np.sin(2 * np.pi * f * Ts * np.arange(n + 6))


def test_pi_by_hand_and_saturation():
    c = PI(kp=0.65, ki=12.12, Ts=0.01)
    u1 = c.step(10.0, 12.0)                     # e = 2 mm
    assert u1 == pytest.approx(0.65 * 2 + 12.12 * 0.01 * 2)
    u2 = c.step(11.0, 12.0)                     # e = 1 mm
    assert u2 == pytest.approx(0.65 * 1 + 12.12 * 0.01 * 3)
    assert c.step(0.0, 1000.0) == 10.0
    assert c.step(0.0, -1000.0) == -10.0


def test_pi_anti_windup_limits_overshoot():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    r = np.full(400, 60.0)
    res = {}
    for aw in ("clamp", "none"):
        ys, us = closed_loop(mm.ModelPlant(g3), PI(kp=0.3, ki=0.8, Ts=0.1, anti_windup=aw), r, 300)
        res[aw] = ys.max() - 60.0
        assert np.all(np.abs(us) <= 10.0)
    assert res["clamp"] < res["none"]
    assert abs(ys[-1] - 60.0) < 0.5  # integral action removes the offset


def test_mrac_tracks_reachable_sine_on_g3():
    # 30 +/- 15 mm, 0.2 Hz on G3 (DC gain 8.29 mm/V: reachable with |u| <= 10 V)
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    n = 600
    r = sine(30.0, 15.0, 0.2, 0.1, n)
    c = MRAC(g3.with_theta([1.2, -0.3, 0.5]))   # start away from the truth
    plant = mm.ModelPlant(g3)
    y = plant.reset().displacement
    ys, gains = [], []
    for k in range(n):
        u = c.step(y, r[k + 1])
        gains.append(c.theta[2])
        y = plant.step(u).displacement
        ys.append(y)
    err = np.abs(np.array(ys[300:]) - r[301:n + 1])
    assert err.mean() < 0.5
    assert np.min(np.abs(gains)) > 0.05           # the input-gain estimate never reaches 0


def test_mrac_exact_model_is_deadbeat():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    r = sine(30.0, 15.0, 0.2, 0.1, 200)
    ys, us = closed_loop(mm.ModelPlant(g3), MRAC(g3), r, 200)
    assert np.all(np.abs(us[:3]) == 10.0)  # starts saturated (30 mm away)
    np.testing.assert_allclose(ys[50:], r[51:201], atol=1e-9)


def test_mrac_a_rule_avoids_zero_gain():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    c = MRAC(g3.with_theta([1.4406, -0.4619, 0.01]), min_gain=5e-3, lam=0.5)
    # drive the estimate: measurements that push b_1 towards 0 along phi
    y = 0.0
    for k in range(200):
        c.step(y, 5.0)
        y = -50.0 * (k % 2)
        assert abs(c.theta[2]) >= 5e-3


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(lam=1.0), "lam"), (dict(lam=2.5), "lam"), (dict(eps=0.0), "eps"),
    (dict(ref_pole=1.0), "ref_pole"), (dict(u_min=1.0, u_max=0.0), "u_min"),
])
def test_mrac_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MRAC(mm.catalog.load("thesis-g3", y_op=0.0), **kwargs)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(kp=-1.0, ki=1.0, Ts=0.01), "kp"), (dict(kp=1.0, ki=np.nan, Ts=0.01), "ki"),
    (dict(kp=1.0, ki=1.0, Ts=0.0), "Ts"), (dict(kp=1.0, ki=1.0, Ts=0.01, anti_windup="x"),
                                            "anti_windup"),
])
def test_pi_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PI(**kwargs)


@pytest.mark.parametrize("make", [
    lambda: PI(kp=0.65, ki=12.12, Ts=0.01),
    lambda: MRAC(mm.catalog.load("thesis-g3", y_op=0.0)),
])
def test_random_measurements_never_break_bounds(make):
    rng = np.random.default_rng(5)
    c = make()
    ys = rng.normal(50, 200, 10_000)
    ys[rng.random(10_000) < 0.05] = np.nan
    ys[rng.random(10_000) < 0.02] = np.inf
    ys[rng.random(10_000) < 0.02] = -np.inf
    for y in ys:
        u = c.step(y, rng.uniform(-50, 150))
        assert np.isfinite(u)
        assert -10.0 <= u <= 10.0

"""Bouc-Wen hysteresis: Table 4.1 classes, forms, discrete vs continuous, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import trapezoid  # np.trapezoid is numpy >= 2.0 only

import mpc_muscle as mm
from mpc_muscle.exceptions import HysteresisClassWarning


@pytest.mark.parametrize(("params", "table"), [
    (dict(A=1.0, beta=0.004, gamma=-0.0002, n=1), "4.2"),
    (dict(A=0.965, beta=0.063, gamma=0.050, n=1), "4.3"),
    (dict(A=10.0, beta=0.085, gamma=-0.084, n=1), "5.3"),
])
def test_thesis_tables_are_class_I(params, table):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mm.BoucWen(**params).bibo_class == "I", table


@pytest.mark.parametrize(("A", "beta", "gamma", "cls"), [
    (1.0, 0.1, 0.05, "I"), (1.0, 0.1, -0.05, "I"), (1.0, 0.1, -0.1, "V"), (1.0, 0.1, 0.2, "II"),
    (-1.0, 0.2, 0.1, "III"), (0.0, 0.2, 0.1, "IV"), (1.0, -0.2, 0.1, "V"),
    (-1.0, 0.1, 0.2, "V"), (0.0, 0.1, -0.2, "V"),
])
def test_classification(A, beta, gamma, cls):
    assert mm.dynamics.bibo_class(A, beta, gamma) == cls


def test_class_v_raises_and_ii_iv_warn():
    with pytest.raises(ValueError, match="class V"):
        mm.BoucWen(A=1.0, beta=-0.2, gamma=0.1)
    assert mm.BoucWen(A=1.0, beta=-0.2, gamma=0.1, allow_class_v=True).bibo_class == "V"
    with pytest.warns(HysteresisClassWarning, match="class II"):
        mm.BoucWen(A=1.0, beta=0.1, gamma=0.2)
    with pytest.warns(HysteresisClassWarning, match="class IV"):
        mm.BoucWen(A=0.0, beta=0.2, gamma=0.1)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(n=0.5), "n"), (dict(A=np.nan), "A"), (dict(beta=np.inf), "beta"),
    (dict(form="thesis"), "form"), (dict(gamma="x"), "gamma"),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mm.BoucWen(**{**dict(A=1.0, beta=0.1, gamma=0.05), **kwargs})


def test_wen_and_printed_forms_differ_only_in_beta_term():
    bw = mm.BoucWen(A=1.0, beta=0.1, gamma=0.05, n=1)
    pr = mm.BoucWen(A=1.0, beta=0.1, gamma=0.05, n=1, form="printed")
    w, dl = 3.0, 0.5
    assert bw.increment(w, dl) == pytest.approx(dl - 0.1 * dl * w - 0.05 * dl * w)
    assert pr.increment(w, dl) == pytest.approx(dl - 0.1 * dl - 0.05 * dl * w)
    assert bw.increment(0.0, dl) == pytest.approx(dl)


def test_wen_form_saturates_at_its_bound():
    # class I, n = 1: under monotone loading w -> A / (beta + gamma)
    bw = mm.BoucWen(A=1.0, beta=0.06, gamma=0.04, n=1)
    w = bw.response(np.linspace(0, 500, 50001))
    assert w[-1] == pytest.approx(bw.w_bound, rel=1e-3)
    assert np.all(w <= bw.w_bound + 1e-9)


def test_loop_has_area_and_discrete_converges_to_continuous():
    bw = mm.BoucWen(A=1.0, beta=0.05, gamma=0.01, n=1.5)
    t = np.linspace(0, 2, 200001)
    l = 20 * np.sin(2 * np.pi * t)
    w = bw.response(l)
    second = t >= 1.0
    area = abs(trapezoid(w[second], l[second]))
    assert area > 1.0
    # forward-difference (Eq. 4.24) vs explicit integration of the continuous form at dt -> 0
    ldot = 40 * np.pi * np.cos(2 * np.pi * t)
    wc = np.zeros_like(t)
    for k in range(t.size - 1):
        wc[k + 1] = wc[k] + (t[1] - t[0]) * float(bw.derivative(wc[k], ldot[k]))
    assert np.max(np.abs(w - wc)) < 1e-2 * np.max(np.abs(w))


def test_casadi_and_numpy_paths_agree():
    bw = mm.BoucWen(A=1.0, beta=0.05, gamma=0.01, n=1.7)
    l = np.cumsum(np.random.default_rng(0).normal(size=1000))
    X = bw.rollout(l)
    Xc = bw.rollout(l, backend="casadi")
    np.testing.assert_allclose(Xc, X, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(X[1:, 0], bw.response(np.concatenate([[0.0], l]))[1:],
                               rtol=1e-12, atol=1e-12)

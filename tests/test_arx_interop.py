"""ARX <-> python-control (``ARX.from_control`` / ``to_control``, ``from_dlti``)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import ARX

control = pytest.importorskip("control")


def _random_models(n=25, seed=4):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        na, nb, nk = (int(v) for v in (rng.integers(1, 4), rng.integers(1, 4),
                                       rng.integers(1, 4)))
        theta = rng.normal(size=na + nb) * 0.3
        theta[na] = theta[na] or 0.1        # b_1 != 0 and a_na != 0: the orders are minimal
        yield ARX(theta, na, nb, nk, float(rng.choice([0.01, 0.1])),
                  y_op=float(rng.normal() * 50), u_op=float(rng.normal()))


def test_round_trip_keeps_theta_orders_operating_point_and_names():
    for m in _random_models():
        tf = m.to_control()
        assert isinstance(tf, control.TransferFunction)
        assert tf.dt == m.Ts
        back = ARX.from_control(tf)
        assert (back.na, back.nb, back.nk, back.Ts) == (m.na, m.nb, m.nk, m.Ts)
        np.testing.assert_array_equal(back.theta, m.theta)
        assert (back.y_op, back.u_op) == (m.y_op, m.u_op)
        # through a state-space realisation: equal to the conversion's round-off
        back_ss = ARX.from_control(control.ss(tf))
        assert (back_ss.na, back_ss.nb, back_ss.nk) == (m.na, m.nb, m.nk)
        np.testing.assert_allclose(back_ss.theta, m.theta, rtol=1e-9, atol=1e-12)


def test_catalogue_model_keeps_its_signal_names_and_name():
    g3 = mm.catalog.load("thesis-g3")
    tf = g3.to_control()
    assert tf.input_labels == ["u"]
    assert tf.output_labels == ["l"]
    assert tf.name == g3.name
    assert (tf.y_op, tf.u_op) == (95.0, 0.0)
    back = ARX.from_control(tf)
    assert (back.name, back.input_name, back.output_name) == (g3.name, "u", "l")
    np.testing.assert_array_equal(back.theta, g3.theta)
    assert back.to_control().output_labels == ["l"]
    named = control.tf([0.2], [1, -0.8], 0.1, inputs=["p"], outputs=["force"], name="muscle")
    m = ARX.from_control(named, y_op=3.0, output_unit="N")
    assert (m.name, m.input_name, m.output_name, m.y_op, m.output_unit) == (
        "muscle", "p", "force", 3.0, "N")
    plain = ARX.from_control(control.tf([0.2], [1, -0.8], 0.1))   # generated names: defaults
    assert (plain.name, plain.input_name, plain.output_name, plain.y_op) == ("arx", "u", "y", 0)


def test_orders_can_be_padded_but_not_cut():
    tf = ARX([1.4406, -0.4619, 0.1766], 2, 1, 1, 0.1).to_control()
    m = ARX.from_control(tf, na=3, nb=2)
    np.testing.assert_array_equal(m.theta, [1.4406, -0.4619, 0.0, 0.1766, 0.0])
    m = ARX.from_control(ARX([0.5, 1.0], 1, 1, 3, 0.1).to_control(), nk=2, nb=2)
    np.testing.assert_array_equal(m.theta, [0.5, 0.0, 1.0])
    with pytest.raises(ValueError, match="na = 1 cannot hold the system: it needs na >= 2"):
        ARX.from_control(tf, na=1)
    with pytest.raises(ValueError, match="nk = 2 cannot hold"):
        ARX.from_control(tf, nk=2)


def test_step_responses_equal():
    for m in _random_models(10, seed=7):
        n = 60
        t = np.arange(n) * m.Ts
        resp = control.step_response(m.to_control(), T=t)
        y_control = np.squeeze(resp.outputs)
        y_arx = m.simulate(m.u_op + np.ones(n), y0=m.y_op, u0=m.u_op) - m.y_op
        np.testing.assert_allclose(y_arx, y_control, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.step_response(n - 1), y_control[1:], rtol=1e-9, atol=1e-9)


def test_from_dlti_accepts_python_control_and_scipy():
    g3 = mm.catalog.load("thesis-g3")
    a = ARX.from_dlti(g3.to_control())
    b = ARX.from_dlti(g3.to_dlti())
    np.testing.assert_array_equal(a.theta, b.theta)
    c = ARX.from_dlti(control.ss(g3.to_control()), name="g3ss")
    assert c.name == "g3ss"
    np.testing.assert_allclose(c.theta, g3.theta, rtol=1e-12)
    with pytest.raises(ValueError, match=r"scipy\.signal\.dlti instance or a discrete python"):
        ARX.from_dlti([1.0, 2.0])


@pytest.mark.parametrize(("system", "match"), [
    (lambda: control.tf([1.0], [1.0, 1.0]), r"continuous-time \(dt = 0\)"),
    (lambda: control.tf([1.0], [1.0, -0.5], True), r"without a sampling period \(dt = True\)"),
    (lambda: control.tf([[[1.0], [1.0]]], [[[1.0, -0.5], [1.0, -0.3]]], 0.1),
     r"single-input single-output \(SISO\), got 2 inputs and 1 outputs"),
    (lambda: control.tf([1.0, 2.0, 3.0], [1.0, -0.5], 0.1), "not proper"),
    (lambda: control.tf([1.0, 0.5], [1.0, -0.5], 0.1), "direct feedthrough"),
    (lambda: control.tf([0.0], [1.0, -0.5], 0.1), "numerator is zero"),
    (lambda: "G3", "TransferFunction or StateSpace"),
])
def test_bad_systems(system, match):
    with pytest.raises(ValueError, match=match):
        ARX.from_control(system())


def test_dt_must_match_ts():
    tf = control.tf([0.2], [1.0, -0.8], 0.1)
    assert ARX.from_control(tf, Ts=0.1).Ts == 0.1
    with pytest.raises(ValueError, match=r"dt = 0.1 s differs from Ts = 0.01 s"):
        ARX.from_control(tf, Ts=0.01)


def test_missing_python_control_is_a_clear_import_error():
    code = ("import sys\nsys.modules['control'] = None\nimport mpc_muscle as mm\n"
            "try:\n    mm.catalog.load('thesis-g3').to_control()\n"
            "except ImportError as exc:\n    print(exc)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "pip install mpc-muscle[control]" in p.stdout


def test_import_mpc_muscle_does_not_import_control():
    p = subprocess.run([sys.executable, "-c", "import sys, mpc_muscle, mpc_muscle.cli\n"
                        "print('control' in sys.modules, 'pandas' in sys.modules)"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.strip() == "False False", p.stdout + p.stderr

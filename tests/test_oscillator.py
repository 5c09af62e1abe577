"""Tests of the Bouc-Wen benchmark oscillator (mpc_muscle.dynamics.oscillator).

Reference: J.P. Noel and M. Schoukens, "Hysteretic benchmark with a dynamic nonlinearity",
4TU.ResearchData, doi:10.4121/12967592; M. Schoukens and J.P. Noel, "Three Benchmarks Addressing
Open Challenges in Nonlinear System Identification", IFAC World Congress 2017, pp. 448-453.
True parameters and the linearisation (35.59 Hz, 1.12 %) from ../shared/data/README.md.

NRMSE here is ``rms(y - yhat) / rms(y)`` (the outputs have near-zero mean, so the std-normalised
value is the same to the printed digits; both are printed).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpc_muscle.dynamics.oscillator import (
    PARAM_NAMES,
    BoucWenOscillator,
    OscillatorParameters,
    upsample_input,
)

FS = 750.0          # benchmark data rate [Hz]
UPSAMPLE = 20       # 15 kHz integration, as the benchmark's Newmark integration
NRMSE_MAX = 0.02    # brief: smooth-input RK4 reproduces the validation outputs within 2 %
RTOL_STEP = 1e-12   # CasADi vs numpy RK4


def nrmse(y: np.ndarray, yhat: np.ndarray) -> float:
    """``rms(y - yhat) / rms(y)``."""
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / np.sqrt(np.mean(y ** 2)))


def nrmse_std(y: np.ndarray, yhat: np.ndarray) -> float:
    """``rms(y - yhat) / std(y)``."""
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / np.std(y))


def assert_states_close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> None:
    """Agreement relative to each state's range ([m], [m/s], [N] differ by 1e5)."""
    scale = np.abs(b).max(axis=0)
    np.testing.assert_allclose(a / scale, b / scale, rtol=0.0, atol=rtol)


def load(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    d = np.loadtxt(folder / name, delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1]


@pytest.fixture(scope="module")
def true_model() -> BoucWenOscillator:
    """The benchmark system with its published parameters."""
    return BoucWenOscillator()


@pytest.fixture(scope="module")
def multisine(boucwen_benchmark_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    return load(boucwen_benchmark_dir, "val_multisine.csv")


@pytest.fixture(scope="module")
def sweep(boucwen_benchmark_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    return load(boucwen_benchmark_dir, "val_sinesweep.csv")


@pytest.fixture(scope="module")
def sweep_errors(true_model: BoucWenOscillator, sweep) -> dict[str, float]:
    """NRMSE of the free-run simulation of the sweep (starts at rest) per interpolation."""
    u, y = sweep
    out = {}
    for interp in ("spline", "fft", "zoh"):
        t0 = time.perf_counter()
        yhat = true_model.simulate(u, FS, UPSAMPLE, interp=interp)
        dt = time.perf_counter() - t0
        out[interp] = nrmse(y, yhat)
        print(f"\nsine sweep, {interp:6s}: NRMSE = {100 * out[interp]:.4f} % (rms), "
              f"{100 * nrmse_std(y, yhat):.4f} % (std); {u.size * UPSAMPLE} RK4 steps "
              f"in {dt:.2f} s")
    return out


# -- validation against the benchmark data ------------------------------------------------------
@pytest.mark.parametrize("interp", ["fft", "spline"])
def test_multisine_validation_reproduced(true_model, multisine, interp):
    # The record is one period of the periodic steady state (y(0) = 1.9e-4 m, not rest), so the
    # same periodic input is simulated over one preceding warm-up period from rest and only the
    # second period is compared.
    u, y = multisine
    t0 = time.perf_counter()
    yhat = true_model.simulate(u, FS, UPSAMPLE, interp=interp, periodic=True, warmup_periods=1)
    dt = time.perf_counter() - t0
    e = nrmse(y, yhat)
    print(f"\nmultisine, {interp}: NRMSE = {100 * e:.4f} % (rms), "
          f"{100 * nrmse_std(y, yhat):.4f} % (std), {dt:.2f} s")
    assert yhat.shape == y.shape
    assert e < NRMSE_MAX


def test_multisine_warmup_reaches_steady_state(true_model, multisine):
    u, y = multisine
    one = true_model.simulate(u, FS, UPSAMPLE, periodic=True, warmup_periods=1)
    two = true_model.simulate(u, FS, UPSAMPLE, periodic=True, warmup_periods=2)
    cold = true_model.simulate(u, FS, UPSAMPLE, periodic=True, warmup_periods=0)
    print(f"\nmultisine from rest without warm-up: NRMSE = {100 * nrmse(y, cold):.3f} %")
    # A second warm-up period changes nothing: the first already reached the steady state.
    assert nrmse(two, one) < 1e-4
    # Starting the record from rest (the transient) is clearly worse than the steady state.
    assert nrmse(y, cold) > 10 * nrmse(y, one)


@pytest.mark.parametrize("interp", ["spline", "fft"])
def test_sweep_validation_reproduced(sweep_errors, interp):
    assert sweep_errors[interp] < NRMSE_MAX


def test_zoh_input_is_worse_on_sweep(sweep_errors):
    # README: about 16 % NRMSE with zero-order-hold input, about 1 % with smooth input.
    print(f"\nZOH {100 * sweep_errors['zoh']:.2f} % vs spline {100 * sweep_errors['spline']:.3f} %")
    assert sweep_errors["zoh"] > sweep_errors["spline"]
    assert sweep_errors["zoh"] > sweep_errors["fft"]
    assert sweep_errors["zoh"] > 0.05


def test_zoh_input_is_worse_on_multisine(true_model, multisine):
    u, y = multisine
    kw = dict(periodic=True, warmup_periods=1)
    e_zoh = nrmse(y, true_model.simulate(u, FS, UPSAMPLE, interp="zoh", **kw))
    e_fft = nrmse(y, true_model.simulate(u, FS, UPSAMPLE, interp="fft", **kw))
    print(f"\nmultisine: ZOH {100 * e_zoh:.2f} % vs fft {100 * e_fft:.4f} %")
    assert e_zoh > 10 * e_fft


# -- linearisation --------------------------------------------------------------------------------
def test_linearisation_matches_published_values(true_model):
    lin = true_model.linearisation()
    print(f"\nf_n = {lin.natural_frequency:.4f} Hz, zeta = {100 * lin.damping_ratio:.4f} %")
    assert round(lin.natural_frequency, 2) == 35.59
    assert round(100 * lin.damping_ratio, 2) == 1.12
    # Closed form with stiffness k_L + alpha.
    P = true_model.parameters
    k = P.k_L + P.alpha
    assert lin.natural_frequency == pytest.approx(math.sqrt(k / P.m_L) / (2 * math.pi), rel=1e-12)
    assert lin.damping_ratio == pytest.approx(P.c_L / (2 * math.sqrt(k * P.m_L)), rel=1e-12)
    # Force-to-displacement response of the 3-state model is 1 / (m s^2 + c s + k_L + alpha).
    lti = lin.to_lti()
    s = 2j * np.pi * 10.0
    H = (lti.C @ np.linalg.solve(s * np.eye(3) - lti.A, lti.B) + lti.D).item()
    assert H == pytest.approx(1.0 / (P.m_L * s**2 + P.c_L * s + k), rel=1e-12)


def test_linearisation_matches_small_amplitude_response():
    # A tiny impulse-like start: the free response decays with the linear rate zeta * w_n.
    model = BoucWenOscillator()
    lin = model.linearisation()
    x0 = np.array([0.0, 1e-7, 0.0])
    n = 3000
    y = model.simulate(np.zeros(n), FS, UPSAMPLE, interp="zoh", x0=x0)
    peaks = [np.max(np.abs(y[i:i + 150])) for i in (0, n - 150)]
    rate = -math.log(peaks[1] / peaks[0]) / ((n - 150) / FS)
    assert rate == pytest.approx(lin.damping_ratio * 2 * math.pi * lin.natural_frequency,
                                 rel=0.02)


# -- numerics ---------------------------------------------------------------------------------------
def test_casadi_and_numpy_rk4_steps_agree(true_model):
    rng = np.random.default_rng(20240501)
    U = 50.0 * rng.standard_normal((1000, 3))
    F = true_model.casadi_function
    p = true_model.params
    x = np.zeros(3)
    X_np, X_ca = [], []
    xc = np.zeros(3)
    for k in range(1000):
        x = true_model.step_numpy(x, U[k])
        xc = np.asarray(F(xc, U[k], p)).ravel()
        X_np.append(x)
        X_ca.append(xc)
    X_np, X_ca = np.array(X_np), np.array(X_ca)
    scale = np.max(np.abs(X_np), axis=0)
    err = np.max(np.abs(X_np - X_ca) / scale)
    print(f"\nmax relative CasADi/numpy difference over 1000 steps: {err:.2e}")
    assert err < RTOL_STEP


def test_mapaccum_rollout_equals_stepping(true_model):
    rng = np.random.default_rng(7)
    U = 30.0 * rng.standard_normal((500, 3))
    x0 = np.array([1e-4, -1e-2, 3.0])
    X_ca = true_model.rollout(U, x0, backend="casadi")
    X_np = true_model.rollout(U, x0, backend="numpy")
    assert X_ca.shape == (501, 3)
    assert_states_close(X_ca, X_np)


def test_simulate_backends_agree_across_chunks(true_model, sweep):
    u = sweep[0][:1234]  # longer than one chunk of 1000 intervals, not a multiple
    for interp in ("spline", "zoh"):
        a = true_model.simulate_states(u, FS, UPSAMPLE, interp=interp, backend="casadi")
        b = true_model.simulate_states(u, FS, UPSAMPLE, interp=interp, backend="numpy")
        assert a.shape == (1234, 3)
        assert_states_close(a, b)


def test_data_rate_function_equals_substeps(true_model):
    rng = np.random.default_rng(3)
    r = 4
    model = BoucWenOscillator(Ts=1.0 / (FS * r))
    Ufine = 20.0 * rng.standard_normal(2 * r + 1)
    x0 = np.array([2e-4, 1e-2, -4.0])
    x = x0.copy()
    for j in range(r):
        x = model.step_numpy(x, Ufine[2 * j:2 * j + 3])
    G = model.data_rate_function(FS, r)
    assert G.name() == "bw_oscillator_rk4_x4"
    np.testing.assert_allclose(np.asarray(G(x0, Ufine, model.params)).ravel(), x, rtol=1e-12)


def test_continuous_rhs_numpy_and_casadi(true_model):
    x = np.array([1e-3, 0.05, 20.0])
    u = 12.0
    f = true_model.continuous_rhs(x, u)
    g = np.asarray(true_model.continuous_function(x, u, true_model.params)).ravel()
    np.testing.assert_allclose(f, g, rtol=1e-14)
    # Hand evaluation of the benchmark equations.
    P = true_model.parameters
    zdot = P.alpha * x[1] - P.beta * (P.gamma * abs(x[1]) * x[2] + P.delta * x[1] * abs(x[2]))
    ydd = (u - P.c_L * x[1] - P.k_L * x[0] - x[2]) / P.m_L
    np.testing.assert_allclose(f, [x[1], ydd, zdot], rtol=1e-14)


def test_casadi_function_signature(true_model):
    F = true_model.casadi_function
    assert F.name() == "bw_oscillator_rk4"
    assert [F.size1_in(i) for i in range(3)] == [3, 3, len(PARAM_NAMES)]
    assert F.name_in() == ["x", "u", "p"]


def test_jacobian_finite_at_rest_exact_abs(true_model):
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 3), ca.SX.sym("p", 8)
    F = true_model.casadi_function
    J = ca.Function("J", [x, u, p], [ca.jacobian(F(x, u, p), ca.vertcat(x, p))])
    for x0 in (np.zeros(3), np.array([0.0, 0.1, 0.0]), np.array([1e-4, 0.0, 5.0])):
        assert np.all(np.isfinite(np.asarray(J(x0, np.ones(3), true_model.params))))


def test_smooth_abs_variant():
    exact = BoucWenOscillator()
    smooth = BoucWenOscillator(smooth_eps=(1e-6, 1e-4))
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 3), ca.SX.sym("p", 8)
    F = smooth.casadi_function
    J = ca.Function("J", [x, u, p], [ca.jacobian(F(x, u, p), ca.vertcat(x, p))])
    p_nu = smooth.params.copy()
    p_nu[7] = 1.5  # the nu-derivative at z = 0 exists only in the smooth variant
    assert np.all(np.isfinite(np.asarray(J(np.zeros(3), np.zeros(3), p_nu))))
    rng = np.random.default_rng(11)
    U = 40.0 * rng.standard_normal(400)
    a = exact.simulate(U, FS, 5, interp="spline")
    b = smooth.simulate(U, FS, 5, interp="spline")
    assert nrmse(a, b) < 1e-3


def test_nu_not_one_runs_both_backends():
    model = BoucWenOscillator(OscillatorParameters(nu=1.5, beta=30.0))
    rng = np.random.default_rng(5)
    U = 20.0 * rng.standard_normal((200, 3))
    a = model.rollout(U, backend="casadi")
    b = model.rollout(U, backend="numpy")
    assert_states_close(a, b)


# -- interpolation --------------------------------------------------------------------------------
def test_upsample_input_methods():
    n, r = 64, 8
    k = np.arange(n)
    u = np.sin(2 * np.pi * 3 * k / n)  # band-limited and periodic
    fine = upsample_input(u, r, "fft", periodic=True)
    assert fine.shape == (n * r,)
    np.testing.assert_allclose(fine, np.sin(2 * np.pi * 3 * np.arange(n * r) / (n * r)),
                               atol=1e-12)
    fine = upsample_input(u, r, "spline")
    assert fine.shape == (r * (n - 1) + 1,)
    np.testing.assert_allclose(fine[::r], u, atol=1e-12)
    fine = upsample_input(u, r, "fft")
    np.testing.assert_allclose(fine[::r], u, atol=1e-9)
    zoh = upsample_input(u, r, "zoh")
    np.testing.assert_array_equal(zoh[: 2 * r], np.repeat(u[:2], r))


# -- parameters and errors --------------------------------------------------------------------------
def test_parameter_vector_round_trip(true_model):
    p = true_model.params
    np.testing.assert_array_equal(p, [2.0, 10.0, 5e4, 5e4, 1e3, 0.8, -1.1, 1.0])
    other = true_model.with_params(p * np.r_[1, 2, 1, 1, 1, 1, 1, 1])
    assert other.parameters.c_L == 20.0
    assert OscillatorParameters.from_vector(p) == true_model.parameters


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(m_L=0.0), r"m_L .*\[kg\]"),
    (dict(m_L=-2.0), r"m_L"),
    (dict(c_L=-1.0), r"c_L .*\[0, inf\] \[N s/m\]"),
    (dict(k_L=math.inf), r"k_L .*\[N/m\]"),
    (dict(alpha=-5e4), r"alpha .*\[N/m\]"),
    (dict(beta=-1.0), r"beta .*\[1/m\]"),
    (dict(gamma=math.nan), r"gamma must be finite"),
    (dict(delta="x"), r"delta must be a real number"),
    (dict(nu=0.5), r"nu .*\[1, inf\]"),
])
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OscillatorParameters(**kwargs)


@pytest.mark.parametrize(("call", "match"), [
    (lambda m: m.simulate(np.zeros(10), fs_data=0.0), r"fs_data .*\[Hz\]"),
    (lambda m: m.simulate(np.zeros(10), upsample=0), r"upsample"),
    (lambda m: m.simulate(np.zeros(10), interp="cubic"), r"interp must be one of"),
    (lambda m: m.simulate(np.zeros(10), backend="jax"), r"backend"),
    (lambda m: m.simulate(np.zeros(10), warmup_periods=1), r"periodic=True"),
    (lambda m: m.simulate(np.array([0.0, np.nan, 1.0])), r"u must contain only finite"),
    (lambda m: m.simulate(np.zeros(10), x0=np.zeros(2)), r"x0 must have shape \(3,\)"),
    (lambda m: m.step_numpy(np.zeros(3), [1.0, 2.0]), r"u must be a scalar or"),
    (lambda m: m.continuous_rhs(np.zeros(2), 0.0), r"x must have shape"),
    (lambda m: m.with_params(np.ones(7)), r"p must have 8 entries"),
])
def test_bad_calls_raise(true_model, call, match):
    with pytest.raises(ValueError, match=match):
        call(true_model)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(Ts=0.0), r"Ts .*\[s\]"),
    (dict(smooth_eps=(1e-3,)), r"smooth_eps must be a pair"),
    (dict(smooth_eps=(1e-3, -1.0)), r"eps_z.*\[N\]"),
    (dict(parameters=[2.0, 10.0]), r"OscillatorParameters"),
])
def test_bad_model_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BoucWenOscillator(**kwargs)

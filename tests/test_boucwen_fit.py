"""Bouc-Wen identification: the hysteresis-ARX hybrid and the Noel-Schoukens oscillator.

References: Table 4.2 of the thesis (G1 = 67.22 / (z - 0.9356), Ts = 0.1 s, input in MPa,
A = 1, alpha = 0.935, beta = 0.004, gamma = -0.0002, n = 1); the Bouc-Wen benchmark of Noel &
Schoukens (4TU.ResearchData doi:10.4121/12967592; IFAC World Congress 2017, pp. 448-453) with
its published results in ../shared/data/README.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpc_muscle.dynamics.arx import ARX
from mpc_muscle.dynamics.boucwen import BoucWen
from mpc_muscle.dynamics.hybrid import HysteresisARX
from mpc_muscle.dynamics.oscillator import BoucWenOscillator, OscillatorParameters
from mpc_muscle.exceptions import IdentificationError
from mpc_muscle.ident.boucwen_fit import (
    BoucWenFit,
    OscillatorFit,
    fit_boucwen_oscillator,
    fit_hysteresis_arx,
    fit_percent,
)

# Tolerances in one place.
REL_TOL_NOISE_FREE = 1e-3     # issue 6: relative error of each recovered parameter
FIT_TOL_NOISY = 1.0           # issue 6: free-run fit within 1 % (points) of the truth's
REL_TOL_OSC_SYNTH = 1e-5      # oscillator, noise-free synthetic record from the same model
RMS_VAL_MULTISINE_MAX = 1.0e-5  # issue 6 target [m]; dynoNet 4.52e-5, PNLSS 1.87e-5

TABLE_4_2 = {"alpha": 0.935, "A": 1.0, "beta": 0.004, "gamma": -0.0002}
# Every starting value a factor 2 from Table 4.2 (for alpha: 1 - alpha doubled).
START_FAR = {"alpha": 0.87, "A": 2.0, "beta": 0.008, "gamma": -0.0004}
START_FAR_LOW = {"alpha": 0.5, "A": 0.5, "beta": 0.002, "gamma": -0.0001}

# Benchmark starting values, each a factor 2 (beta gamma, beta delta: 4) from the published ones.
P0_FAR = OscillatorParameters(m_L=4.0, c_L=5.0, k_L=2.5e4, alpha=1.0e5, beta=2.0e3,
                              gamma=1.6, delta=-2.2)
PUBLISHED = OscillatorParameters()  # m_L=2, c_L=10, k_L=5e4, alpha=5e4, beta=1e3, 0.8, -1.1


@pytest.fixture(scope="module")
def g1_arx() -> ARX:
    """G1 = 67.22 / (z - 0.9356), Ts = 0.1 s, pressure [MPa] -> contraction [mm]."""
    return ARX.from_tf([67.22], [1.0, -0.9356], 0.1, input_unit="MPa")


@pytest.fixture(scope="module")
def table_4_2_model(g1_arx: ARX) -> HysteresisARX:
    return HysteresisARX(g1_arx, BoucWen(1.0, 0.004, -0.0002, 1.0, Ts=0.1), 0.935)


@pytest.fixture(scope="module")
def random_steps() -> np.ndarray:
    """40 random pressure levels in 0 .. 0.3 MPa held 3 s each (1200 samples at Ts = 0.1 s)."""
    rng = np.random.default_rng(20240601)
    return np.repeat(rng.uniform(0.0, 0.3, 40), 30)


def _rel_err(params: dict[str, float], truth: dict[str, float]) -> dict[str, float]:
    return {k: abs(params[k] - v) / abs(v) for k, v in truth.items()}


# -- hysteresis-ARX hybrid -----------------------------------------------------------------------
@pytest.mark.parametrize("start", [START_FAR, START_FAR_LOW], ids=["high", "low"])
def test_hybrid_recovers_table_4_2_noise_free(g1_arx, table_4_2_model, random_steps, start):
    y = table_4_2_model.simulate(random_steps)
    res = fit_hysteresis_arx(random_steps, y, g1_arx, x0=start)
    assert isinstance(res, BoucWenFit)
    assert res.success, res.status
    rel = _rel_err(res.params, TABLE_4_2)
    print(f"\nstart {start}: {res.params}, relative errors {rel}, {res.iterations} iterations, "
          f"{res.time:.2f} s")
    # gamma = -2e-4 is 20 times smaller than beta but its relative error is as small as the
    # others' (about 1e-10 here): the random staircase makes it well identifiable.
    for k, e in rel.items():
        assert e < REL_TOL_NOISE_FREE, (k, e)
    assert res.bibo_class == "I"
    assert res.fit_percent > 99.99
    assert res.params["n"] == 1.0
    assert res.model.boucwen.bibo_class == "I"


def test_hybrid_grid_search_without_start(g1_arx, table_4_2_model, random_steps):
    y = table_4_2_model.simulate(random_steps)
    res = fit_hysteresis_arx(random_steps, y, g1_arx, grid=True)
    assert res.n_starts >= 2
    for k, e in _rel_err(res.params, TABLE_4_2).items():
        assert e < REL_TOL_NOISE_FREE, (k, e)
    assert res.bibo_class == "I"


def test_hybrid_fits_n(g1_arx, table_4_2_model, random_steps):
    y = table_4_2_model.simulate(random_steps)
    res = fit_hysteresis_arx(random_steps, y, g1_arx, fit_n=True,
                             x0={**START_FAR, "n": 1.5})
    truth = {**TABLE_4_2, "n": 1.0}
    for k, e in _rel_err(res.params, truth).items():
        assert e < REL_TOL_NOISE_FREE, (k, e)


def test_hybrid_with_noise_fit_close_to_truth(g1_arx, table_4_2_model, random_steps):
    rng = np.random.default_rng(7)
    y_true = table_4_2_model.simulate(random_steps)
    y = y_true + rng.normal(0.0, 2.0, y_true.size)  # 2 mm rms sensor noise
    fit_truth = fit_percent(y, y_true)
    res = fit_hysteresis_arx(random_steps, y, g1_arx, x0=START_FAR, y0=0.0)
    print(f"\nnoisy: fit {res.fit_percent:.3f} % vs truth {fit_truth:.3f} %, {res.params}")
    assert abs(res.fit_percent - fit_truth) < FIT_TOL_NOISY
    assert res.bibo_class == "I"


def test_hybrid_class_constraints_hold(g1_arx, random_steps):
    # Data from a class II hysteresis (beta - gamma < 0): the class I fit must stay class I.
    arx = g1_arx
    with pytest.warns(Warning, match="class II"):
        model = HysteresisARX(arx, BoucWen(1.0, 0.001, 0.003, 1.0), 0.935)
    y = model.simulate(random_steps)
    res = fit_hysteresis_arx(random_steps, y, arx, x0=START_FAR)
    p = res.params
    assert res.bibo_class == "I"
    assert p["beta"] - p["gamma"] >= -1e-9
    assert p["beta"] + p["gamma"] > 0
    assert p["A"] > 0


def test_fit_percent_hand_case():
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(2): 100 (1 - 1/sqrt 2) = 29.289 %
    assert fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 1.0]) == pytest.approx(29.28932188)


# -- oscillator: fast synthetic test -------------------------------------------------------------
def _multisine(n: int, seed: int) -> np.ndarray:
    """Random-phase multisine, 5-150 Hz at 750 Hz, std 50 N (benchmark-like), one period."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / 750.0)
    spec = np.zeros(f.size, complex)
    band = (f >= 5.0) & (f <= 150.0)
    spec[band] = np.exp(2j * np.pi * rng.uniform(size=band.sum()))
    u = np.fft.irfft(spec, n)
    return u * 50.0 / u.std()


@pytest.mark.parametrize("periodic", [
    True,
    # 16 s here and 160 s in a fresh venv (issue "right answers", item 9): slow
    pytest.param(False, marks=pytest.mark.slow),
], ids=["periodic", "from-rest"])
def test_oscillator_recovers_known_parameters(periodic):
    u = _multisine(1024, 1)  # with seed 3 IPOPT stalls from P0_FAR
    true = BoucWenOscillator()
    if periodic:
        y = true.simulate(u, periodic=True, warmup_periods=2)
        res = fit_boucwen_oscillator(u, y, p0=P0_FAR, period=u.size, skip_periods=0)
    else:
        u = np.tile(u, 2)
        y = true.simulate(u)
        res = fit_boucwen_oscillator(u, y, p0=P0_FAR)
    assert isinstance(res, OscillatorFit)
    assert res.success, res.status
    P = res.parameters
    got = {"m_L": P.m_L, "c_L": P.c_L, "k_L": P.k_L, "alpha": P.alpha,
           "beta_gamma": res.products["beta_gamma"], "beta_delta": res.products["beta_delta"]}
    truth = {"m_L": 2.0, "c_L": 10.0, "k_L": 5e4, "alpha": 5e4, "beta_gamma": 800.0,
             "beta_delta": -1100.0}
    rel = _rel_err(got, truth)
    print(f"\nsynthetic ({'periodic' if periodic else 'from rest'}): {rel}, {res.time:.1f} s")
    for k, e in rel.items():
        assert e < REL_TOL_OSC_SYNTH, (k, e)
    assert P.beta == P0_FAR.beta  # normalisation: beta held at the start value
    assert P.gamma * P.beta == pytest.approx(res.products["beta_gamma"])
    assert res.rms_error < 1e-9


# -- oscillator: the benchmark -------------------------------------------------------------------
def _load(folder, name):
    u, y = np.loadtxt(folder / name, delimiter=",", skiprows=1).T
    return u, y


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e ** 2)))


@pytest.mark.slow
def test_oscillator_benchmark(boucwen_benchmark_dir):
    u, y = _load(boucwen_benchmark_dir, "train_multisine.csv")  # training data only
    res = fit_boucwen_oscillator(u, y, p0=P0_FAR, period=8192, skip_periods=1)
    assert res.success, res.status
    uv, yv = _load(boucwen_benchmark_dir, "val_multisine.csv")
    yh = res.model.simulate(uv, periodic=True, warmup_periods=1, interp="fft")
    rms_ms = _rms(yv - yh)
    us, ys = _load(boucwen_benchmark_dir, "val_sinesweep.csv")
    rms_sw = _rms(ys - res.model.simulate(us, interp="fft"))
    print(f"\nbenchmark fit {res.time:.1f} s, {res.iterations} iterations: {res.parameters}, "
          f"products {res.products}; train rms {res.rms_error:.3e} m, val multisine "
          f"{rms_ms:.3e} m, val sweep {rms_sw:.3e} m")
    assert rms_ms <= RMS_VAL_MULTISINE_MAX
    assert rms_sw <= RMS_VAL_MULTISINE_MAX
    assert res.products["beta_gamma"] == pytest.approx(800.0, rel=1e-2)
    assert res.products["beta_delta"] == pytest.approx(-1100.0, rel=1e-2)


# -- bad input -----------------------------------------------------------------------------------
_U_OK = np.repeat(np.linspace(0.0, 0.3, 10), 10)


@pytest.mark.parametrize(("u", "y", "match"), [
    (_U_OK[:20], np.linspace(0, 1, 20), "too few samples"),
    (np.where(np.arange(100) == 5, np.nan, _U_OK), np.linspace(0, 1, 100), "u contains 1 non-finite"),
    (_U_OK, np.where(np.arange(100) == 9, np.inf, np.linspace(0, 1, 100)), "y contains 1 non-finite"),
    (np.full(100, 0.2), np.linspace(0, 1, 100), "u is constant"),
    (_U_OK, np.linspace(0, 1, 99), "same length"),
    (np.ones((100, 2)), np.linspace(0, 1, 100), "1-D"),
], ids=["short", "nan-u", "inf-y", "constant-u", "length", "2-D"])
def test_hybrid_bad_input(g1_arx, u, y, match):
    with pytest.raises(IdentificationError, match=match):
        fit_hysteresis_arx(u, y, g1_arx, x0=START_FAR)


@pytest.mark.parametrize(("u", "y", "kw", "match"), [
    (np.arange(30.0), np.arange(30.0), {}, "too few samples"),
    (np.where(np.arange(200) == 0, np.nan, np.sin(np.arange(200.0))), np.zeros(200) + np.arange(200),
     {}, "u contains 1 non-finite"),
    (np.full(200, 3.0), np.sin(np.arange(200.0)), {}, "u is constant"),
    (np.sin(np.arange(200.0)), np.sin(np.arange(200.0)), {"period": 60}, "not a multiple"),
    (np.sin(np.arange(200.0)), np.sin(np.arange(200.0)), {"period": 100}, "not periodic"),
    (np.tile(np.sin(np.arange(100.0)), 2), np.sin(np.arange(200.0)),
     {"period": 100, "skip_periods": 2}, "leave none"),
], ids=["short", "nan-u", "constant-u", "period-length", "not-periodic", "skip-all"])
def test_oscillator_bad_input(u, y, kw, match):
    with pytest.raises(IdentificationError, match=match):
        fit_boucwen_oscillator(u, y, p0=P0_FAR, **kw)


def test_identification_error_is_value_error():
    with pytest.raises(ValueError, match=r"u is constant .* does not excite the system"):
        fit_boucwen_oscillator(np.full(200, 1.0), np.arange(200.0), p0=PUBLISHED)

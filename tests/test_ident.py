"""Identification (SPEC section 4): PRBS, ARX least squares, k-step prediction, order selection,
CSV import, `mpc-muscle identify`."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

import mpc_muscle as mm
from mpc_muscle.cli import main
from mpc_muscle.exceptions import IdentificationError
from mpc_muscle.ident import compare, fit_arx, fit_percent, load_csv, predict, select_order


@pytest.fixture
def g3():
    return mm.catalog.load("thesis-g3", y_op=0.0)  # the printed model read literally (deviation semantics)


def test_prbs_is_scipy_max_len_seq_held():
    u = mm.prbs(300, bit_period=3, levels=(-2.0, 5.0), seed=4)
    assert u.shape == (300,)
    assert set(np.unique(u)) == {-2.0, 5.0}
    bits = u[::3]
    assert np.all(u.reshape(-1, 3) == bits[:, None])            # held for bit_period samples
    seq, _ = sig.max_len_seq(7, state=np.random.default_rng(4).integers(0, 2, 7), length=100)
    np.testing.assert_array_equal(bits, np.where(seq > 0, 5.0, -2.0))
    assert np.array_equal(mm.prbs(300, 3, seed=4), mm.prbs(300, 3, seed=4))
    assert not np.array_equal(mm.prbs(300, 3, seed=4), mm.prbs(300, 3, seed=5))


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(n_samples=0), "n_samples"), (dict(n_samples=10, bit_period=0), "bit_period"),
    (dict(n_samples=10, levels=(1.0, 1.0)), "levels"), (dict(n_samples=10, seed=-1), "seed"),
])
def test_prbs_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mm.prbs(**kwargs)


def test_g3_recovered_noise_free(g3):
    u = mm.prbs(2000, bit_period=5, seed=1)
    fit = mm.fit_arx(u, g3.simulate(u), na=2, nb=1, nk=1, Ts=0.1)
    np.testing.assert_allclose(fit.theta, g3.theta, rtol=0, atol=1e-9)
    assert isinstance(fit.model, mm.ARX)
    assert fit.fit_percent > 99.999999


def test_noisy_theta_within_three_standard_errors(g3):
    # equation-error noise (the ARX noise model): least squares is unbiased there
    rng = np.random.default_rng(7)
    u = mm.prbs(5000, bit_period=4, seed=2)
    e = rng.normal(0, 0.2, u.size)
    y = sig.lfilter(g3.num, g3.den, u) + sig.lfilter([1.0], g3.den, e)
    fit = mm.fit_arx(u, y, na=2, nb=1, nk=1, Ts=0.1)
    z = np.abs(fit.theta - g3.theta) / fit.std_errors
    assert np.all(z < 3.0), z
    assert np.all(fit.std_errors > 0)


def test_fit_percent_hand_computed():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    yhat = np.array([1.0, 2.0, 3.0, 3.0])
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(1.5^2 * 2 + 0.5^2 * 2) = sqrt(5)
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - 1 / np.sqrt(5)))
    with pytest.raises(ValueError, match="constant"):
        fit_percent(np.ones(3), np.ones(3))


def brute_force_k_step(model, u, y, h):
    """yhat(k | k - h) by explicit simulation from the measured past (independent code)."""
    na, nb, nk = model.na, model.nb, model.nk
    a, b = model.theta[:na], model.theta[na:]
    k0 = max(na, nk + nb - 1)
    out = y.copy()
    for k in range(k0 + h - 1, y.size):
        yy = {j: y[j] for j in range(k - h + 1)}  # measured up to k - h
        for t in range(k - h + 1, k + 1):
            yy[t] = sum(a[i] * yy[t - 1 - i] for i in range(na)) + sum(
                b[j] * u[t - nk - j] for j in range(nb))
        out[k] = yy[k]
    return out


@pytest.mark.parametrize("h", [1, 2, 5])
def test_k_step_prediction_matches_brute_force(h):
    rng = np.random.default_rng(0)
    m = mm.ARX.from_theta([1.2, -0.5, 0.1, 0.3, 0.2], 3, 2, 2, 0.1)
    u = rng.normal(size=120)
    y = m.simulate(u) + rng.normal(0, 0.3, 120)  # predictions differ from y: a real check
    np.testing.assert_allclose(predict(m, u, y, h), brute_force_k_step(m, u, y, h),
                               rtol=1e-12, atol=1e-12)


def test_free_run_and_k_step_fits_fall_with_horizon(g3):
    rng = np.random.default_rng(3)
    u = mm.prbs(3000, bit_period=5, seed=3)
    y = g3.simulate(u) + np.cumsum(rng.normal(0, 0.05, u.size))  # drifting disturbance
    fit = mm.fit_arx(u, y, 2, 1, 1, 0.1)
    f1, f5, finf = (compare(fit.model, u, y, h) for h in (1, 5, None))
    assert f1 > f5 > finf
    assert compare(fit.model, u, y, 1) == pytest.approx(fit.fit_percent, abs=1e-9)


def test_remove_mean_sets_operating_point(g3):
    u = mm.prbs(2000, bit_period=5, levels=(1.0, 4.0), seed=1)
    y = g3.simulate(u, y0=0.0) + 40.0
    fit = mm.fit_arx(u[200:], y[200:], 2, 1, 1, 0.1, remove_mean=True)
    assert fit.model.u_op == pytest.approx(u[200:].mean())
    assert compare(fit.model, u[200:], y[200:], 1) > 99.9


def test_order_selection_picks_true_order():
    true = mm.catalog.load("thesis-g2-signfix")          # na = 2, nb = 2, nk = 1
    rng = np.random.default_rng(11)
    u = mm.prbs(6000, bit_period=3, seed=9)
    y = sig.lfilter(true.num, true.den, u) + sig.lfilter([1.0], true.den,
                                                          rng.normal(0, 0.05, u.size))
    uv = mm.prbs(3000, bit_period=4, seed=10)
    yv = sig.lfilter(true.num, true.den, uv) + sig.lfilter([1.0], true.den,
                                                            rng.normal(0, 0.05, uv.size))
    sel = select_order(u, y, 0.01, na=(1, 2, 3), nb=(1, 2, 3), nk=(1, 2), validation=(uv, yv))
    assert sel.best_aic == (2, 2, 1)
    assert sel.best_fpe == (2, 2, 1)
    assert sel.best_validation[:2] in ((2, 2), (2, 3), (3, 2), (3, 3))


@pytest.mark.parametrize(("u", "y", "orders", "match"), [
    (np.ones(100), np.arange(100.0), (2, 1, 1), "constant"),
    (np.arange(8.0), np.arange(8.0), (2, 2, 1), "too few"),
    (np.r_[np.arange(50.0), np.nan], np.arange(51.0), (1, 1, 1), "finite"),
    (np.arange(10.0), np.arange(11.0), (1, 1, 1), "same length"),
    (np.tile([0.0, 1.0], 50), np.tile([0.0, 1.0], 50), (3, 3, 1), "rank"),
])
def test_bad_identification_data(u, y, orders, match):
    with pytest.raises(IdentificationError, match=match):
        fit_arx(u, y, *orders, Ts=0.1)
    assert issubclass(IdentificationError, ValueError)


def _write_log(path, g3, header="t [s],u [V],l [mm]"):
    u = mm.prbs(800, bit_period=5, seed=0, levels=(-5, 5))
    y = g3.simulate(u)
    t = np.arange(u.size) * 0.1
    np.savetxt(path, np.column_stack([t, u, y]), delimiter=",", header=header, comments="")
    return u, y


def test_csv_import_with_units(tmp_path, g3):
    f = tmp_path / "log.csv"
    u, _y = _write_log(f, g3)
    d = load_csv(f)
    assert d.Ts == 0.1
    assert d.input_unit == "V"
    assert d.output_unit == "mm"
    np.testing.assert_allclose(d.u, u)
    f2 = tmp_path / "log2.csv"
    _write_log(f2, g3, header="time,voltage,displacement")
    d2 = load_csv(f2, units={"voltage": "V", "displacement": "mm"})
    assert d2.input_unit == "V"
    assert d2.input_name == "voltage"
    with pytest.raises(IdentificationError, match="input"):
        load_csv(f, input="pressure")


def test_identify_cli_writes_loadable_toml_and_png(tmp_path, g3, capsys):
    f = tmp_path / "log.csv"
    _write_log(f, g3)
    out = tmp_path / "out"
    assert main(["identify", str(f), "--out", str(out), "--name", "my-g3", "--load-kg", "0"]) == 0
    text = capsys.readouterr().out
    assert "one-step" in text
    assert "free run" in text
    models = mm.catalog.load_file(out / "my-g3.toml")
    np.testing.assert_allclose(models["my-g3"].theta, g3.theta, atol=1e-9)
    assert (out / "my-g3-compare.png").stat().st_size > 10_000


def test_exported_entry_states_its_operating_point(tmp_path):
    from mpc_muscle.ident.export import model_to_toml
    for y_op, words in ((0.0, "not detrended"), (42.0, "means of the identification data")):
        f = tmp_path / f"m{y_op:g}.toml"
        f.write_text(model_to_toml(mm.catalog.load("thesis-g3", y_op=y_op), name="m", source="t"))
        e = mm.catalog.load_file(f)["m"].catalog_entry
        assert e.operating_point["y_op"] == y_op
        assert words in e.operating_point["provenance"]


def test_identify_cli_bad_file(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err

"""Model catalogue (SPEC section 2): entries, validation, unstable models, user files."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.exceptions import UnstableModelWarning

EXPECTED = {"thesis-g1", "thesis-g1-bw", "thesis-g1-bw-load", "thesis-g2", "thesis-g2r",
            "thesis-g3", "thesis-g4", "thesis-g4-bw", "thesis-g2-signfix", "thesis-g2r-signfix"}


def test_every_spec_entry_present():
    assert EXPECTED <= set(mm.catalog.names())


@pytest.mark.parametrize("name", sorted(EXPECTED - {"thesis-g2", "thesis-g2r"}))
def test_stable_entries_load_silently(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = mm.catalog.load(name)
    assert m.is_stable
    assert m.catalog_entry.name == name


def test_spec_facts_through_catalogue():
    g3, g4, g1 = (mm.catalog.load(n) for n in ("thesis-g3", "thesis-g4", "thesis-g1"))
    np.testing.assert_allclose(g3.poles.real, [0.9589, 0.4817], atol=5e-5)
    assert g3.dc_gain == pytest.approx(8.29, abs=5e-3)
    assert g4.poles[0].real == pytest.approx(0.9276)
    assert g4.dc_gain == pytest.approx(4.17, abs=5e-3)
    assert g1.poles[0].real == pytest.approx(0.9356)
    fix = mm.catalog.load("thesis-g2-signfix")
    np.testing.assert_allclose(fix.poles.real, [0.810, 0.311], atol=5e-4)
    assert fix.catalog_entry.hypothesis


@pytest.mark.parametrize(("name", "poles"), [("thesis-g2", [1.3126, -0.1917]),
                                         ("thesis-g2r", [1.5943, -0.4310])])
def test_printed_g2_warns_and_is_refused_as_plant(name, poles):
    with pytest.warns(UnstableModelWarning, match="unstable"):
        m = mm.catalog.load(name)
    np.testing.assert_allclose(m.poles.real, poles, atol=5e-5)
    assert not m.is_stable
    with pytest.raises(ValueError, match="allow_unstable"):
        mm.ModelPlant(m)
    plant = mm.ModelPlant(m, allow_unstable=True)
    assert np.isfinite(plant.step(1.0).displacement)


@pytest.mark.parametrize(("name", "A", "alpha"), [("thesis-g1-bw", 1.0, 0.935),
                                            ("thesis-g1-bw-load", 0.965, 0.98),
                                            ("thesis-g4-bw", 10.0, 0.98)])
def test_hysteresis_entries(name, A, alpha):
    m = mm.catalog.load(name)
    assert isinstance(m, mm.HysteresisARX)
    assert m.boucwen.bibo_class == "I"
    assert m.boucwen.A == A
    assert m.alpha == alpha


def test_unknown_name_lists_known_names():
    with pytest.raises(ValueError, match="thesis-g3"):
        mm.catalog.load("thesis-g9")


def _write(tmp_path, body):
    f = tmp_path / "user.toml"
    f.write_text(body)
    return f


USER = """
[[model]]
name = "{name}"
source = "my rig, 2026-12-01"
Ts = 0.1
input = {{ name = "u", unit = "V" }}
output = {{ name = "l", unit = "mm" }}
num = [0.2]
den = [1.0, -0.9]
stable = {stable}
dc_gain = {dc}
{extra}
"""


def test_user_catalogue_file_and_validation(tmp_path, monkeypatch):
    f = _write(tmp_path, USER.format(name="my-g", stable="true", dc=2.0, extra=""))
    monkeypatch.setenv("MPC_MUSCLE_MODELS", str(tmp_path))
    assert "my-g" in mm.catalog.names()
    assert mm.catalog.load("my-g").dc_gain == pytest.approx(2.0)
    assert set(mm.catalog.load_file(f)) == {"my-g"}


@pytest.mark.parametrize(("stable", "dc", "extra", "match"), [
    ("false", 2.0, "", "stable"),
    ("true", 3.0, "", "dc_gain"),
    ("true", 2.0, "[model.hysteresis]\nA = 1.0\nalpha = 0.9\nbeta = 0.1\ngamma = 0.05\nclass = 'II'",
     "class"),
    ("true", 2.0, "[model.hysteresis]\nA = 1.0\nalpha = 1.5\nbeta = 0.1\ngamma = 0.05", "alpha"),
    ("true", 2.0, "[model.hysteresis]\nA = 1.0\nalpha = 0.5\nbeta = -0.1\ngamma = 0.05", "class V"),
])
def test_user_file_validation_errors(tmp_path, stable, dc, extra, match):
    f = _write(tmp_path, USER.format(name="bad", stable=stable, dc=dc, extra=extra))
    with pytest.raises(ValueError, match=match):
        mm.catalog.load_file(f)


def test_model_plant_follows_model():
    g3 = mm.catalog.load("thesis-g3")
    plant = mm.ModelPlant(g3)
    u = np.random.default_rng(0).uniform(-10, 10, 100)
    y = [plant.step(v).displacement for v in u]
    assert g3.y_op == 95.0
    assert plant.y0 == 95.0
    np.testing.assert_allclose(y, g3.rollout(u)[1:, 0] + g3.y_op, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(y[:-1], g3.simulate(u)[1:], rtol=1e-9, atol=1e-9)
    plant2 = mm.ModelPlant(g3, noise_std=0.5, seed=7)
    a = [plant2.step(1.0).displacement for _ in range(10)]
    plant2.reset(seed=7)
    b = [plant2.step(1.0).displacement for _ in range(10)]
    assert a == b


MALFORMED = {
    "syntax": "[[model]\nname = 'x'\n",
    "model-not-a-table": "model = 5\n",
    "entry-not-a-table": "model = ['thesis-g3']\n",
    "ts-text": USER.replace("Ts = 0.1", "Ts = 'fast'").format(name="bad-ts", stable="true",
                                                                dc=2.0, extra=""),
    "input-text": USER.replace('input = {{ name = "u", unit = "V" }}', 'input = "V"').format(
        name="bad-in", stable="true", dc=2.0, extra=""),
    "name-number": USER.replace('name = "{name}"', "name = 3").format(stable="true", dc=2.0,
                                                                      extra=""),
}


@pytest.mark.parametrize("kind", sorted(MALFORMED))
def test_malformed_user_file_is_skipped_with_a_warning_naming_it(tmp_path, monkeypatch, kind):
    # right-answers issue, item 6: one malformed TOML in MPC_MUSCLE_MODELS made load("thesis-g3")
    # and names() fail with a TypeError traceback
    bad = tmp_path / f"broken-{kind}.toml"
    bad.write_text(MALFORMED[kind])
    _write(tmp_path, USER.format(name="my-ok", stable="true", dc=2.0, extra=""))
    monkeypatch.setenv("MPC_MUSCLE_MODELS", str(tmp_path))
    from mpc_muscle.exceptions import CatalogWarning
    with pytest.warns(CatalogWarning, match=f"broken-{kind}.toml"):
        names = mm.catalog.names()
    assert "thesis-g3" in names
    assert "my-ok" in names
    with pytest.warns(CatalogWarning, match=f"broken-{kind}.toml"):
        assert mm.catalog.load("thesis-g3").dc_gain == pytest.approx(8.29, abs=5e-3)
    with pytest.raises(ValueError, match=f"broken-{kind}.toml"):   # asked for by path: an error
        mm.catalog.load_file(bad)


def test_duplicate_user_name_is_skipped_with_a_warning(tmp_path, monkeypatch):
    _write(tmp_path, USER.format(name="thesis-g3", stable="true", dc=2.0, extra=""))
    monkeypatch.setenv("MPC_MUSCLE_MODELS", str(tmp_path))
    from mpc_muscle.exceptions import CatalogWarning
    with pytest.warns(CatalogWarning, match="user.toml"):
        g3 = mm.catalog.load("thesis-g3")
    assert g3.dc_gain == pytest.approx(8.29, abs=5e-3)          # the first definition wins


@pytest.mark.parametrize("make", [
    lambda g1: mm.MPC(g1, Hp=5),                                   # default +-10 (volts)
    lambda g1: mm.MPC(g1, Hp=5, u_min=-10.0, u_max=10.0),
    lambda g1: mm.AdaptiveMPC(g1, Hp=5),
    lambda g1: mm.OneCoincidentMPC(g1, Hp=4),
    lambda g1: mm.MRAC(g1),
], ids=["mpc-default", "mpc-explicit", "ampc", "one-point", "mrac"])
def test_voltage_bounds_on_a_pressure_input_model_are_refused(make):
    g1 = mm.catalog.load("thesis-g1")                              # p [MPa] -> l [mm]
    with pytest.raises(ValueError, match=r"u_min.*MPa"):
        make(g1)
    mm.MPC(g1, Hp=5, u_min=0.0, u_max=0.3)                          # a pressure range is fine


# --- operating points are data (issue: calibrated twin, item 1) ------------------------------

def test_every_entry_states_its_operating_point_with_provenance():
    for name in mm.catalog.names():
        e = mm.catalog.entry(name)
        op = e.operating_point
        assert "operating_point" in e.data, name
        assert len(op["provenance"]) > 40, name        # says where the numbers come from
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = mm.catalog.load(name)
        arx = getattr(m, "arx", m)
        assert (arx.y_op, arx.u_op) == (op["y_op"], op["u_op"]), name
    for name in ("thesis-g2", "thesis-g3", "thesis-g4", "thesis-g4-bw"):
        assert mm.catalog.entry(name).operating_point["y_op"] == 95.0
    assert mm.catalog.entry("thesis-g1").operating_point["y_op"] == 0.0


def test_y_op_argument_overrides_the_recorded_operating_point():
    g3 = mm.catalog.load("thesis-g3")
    lit = mm.catalog.load("thesis-g3", y_op=0.0)
    assert g3.y_op == 95.0
    assert lit.y_op == 0.0
    np.testing.assert_array_equal(g3.theta, lit.theta)
    # every front end takes the same model: configs.nominal, the THESIS configurations
    from mpc_muscle.configs import NOMINAL_Y_OP, THESIS, nominal
    assert nominal("thesis-g3").y_op == g3.y_op == NOMINAL_Y_OP
    for conf in THESIS.values():
        if conf.model is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UnstableModelWarning)
                model = conf.build().model
            # the printed models about the thesis's 95 mm; the twin's about the mean of their
            # identification record (their entries record it)
            want = (95.0 if conf.model.startswith("thesis-") else
                    getattr(mm.catalog.load(conf.model), "arx", mm.catalog.load(conf.model)).y_op)
            assert getattr(model, "arx", model).y_op == want, conf.name
    assert mm.catalog.load("thesis-g3", y_op=50.0).reach(-10, 10) == pytest.approx(
        (50 - 82.91, 50 + 82.91), abs=0.01)


def test_model_plant_starts_at_rest_at_the_operating_point():
    g3 = mm.catalog.load("thesis-g3")
    plant = mm.ModelPlant(g3)
    ys = [plant.step(0.0).displacement for _ in range(50)]
    assert ys == pytest.approx([95.0] * 50, abs=1e-12)   # at rest: u = u_op holds y_op
    assert mm.ModelPlant(g3, y0=10.0).y0 == 10.0


@pytest.mark.parametrize(("table", "match"), [
    ('y_op = "high"', "operating_point.y_op must be a finite number"),
    ("y_op = 1.0\nspeed = 2.0", "unknown operating_point keys"),
    ("y_op = 1.0\nprovenance = 3", "provenance must be a string"),
])
def test_malformed_operating_point_is_refused(tmp_path, table, match):
    f = tmp_path / "op.toml"
    f.write_text('[[model]]\nname = "op"\nsource = "test"\nTs = 0.1\n'
                 'input = { name = "u", unit = "V" }\noutput = { name = "l", unit = "mm" }\n'
                 f'num = [0.5]\nden = [1.0, -0.5]\n[model.operating_point]\n{table}\n')
    with pytest.raises(ValueError, match=match):
        mm.catalog.load_file(f)

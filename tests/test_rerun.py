"""Runs reproduced from their record (issue 26 item 3): ``mm.rerun`` / ``mpc-muscle rerun``.

Provenance: the saved Run JSON recorded neither the rig's parameters when they were not the
defaults nor the model's y_op / u_op (``config["plant"]`` had type, load, valves, seed;
``config["controller"]`` the model's name and theta), so a run could not be rebuilt from it.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import configs
from mpc_muscle.cli import main
from mpc_muscle.recipes import RerunMismatchError, decode, encode
from mpc_muscle.references import Sine

SIGNALS = ("t", "reference", "measured", "true", "estimate", "command", "pressure")


def _assert_same(a, b):
    for name in SIGNALS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.mode == b.mode
    assert a.status == b.status
    np.testing.assert_array_equal(a.fallback, b.fallback)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    if a.theta is not None or b.theta is not None:
        np.testing.assert_array_equal(a.theta, b.theta)


def _custom_run(tmp_path):
    """Non-default rig parameters, 3.5 kg, a catalogue model about y_op = 80 mm, seeded noise."""
    base = mm.RigParameters.load()
    params = replace(base, dead_band=0.4, discharge_area=1.2 * base.discharge_area,
                     friction_f0=0.8 * base.friction_f0, pot_noise=0.2)
    rig = mm.VirtualRig(load_kg=3.5, Ts=0.1, seed=7, params=params)
    model = mm.catalog.load("thesis-g3", y_op=80.0)
    ctrl = mm.MPC(model, Hp=10, Hu=3, R=0.2)
    run = mm.simulate(rig, ctrl, Sine(offset=75.0, amplitude=10.0), 8.0, seed=11)
    run.save(tmp_path / "run")
    return run


def test_rerun_reproduces_rig_parameters_load_model_operating_point_and_noise(tmp_path):
    run = _custom_run(tmp_path)
    meta = json.loads((tmp_path / "run.json").read_text())
    rec = meta["config"]["recipe"]
    plant = decode(rec["plant"])
    assert plant.params.dead_band == 0.4
    assert plant.load_kg == 3.5
    assert plant.seed == 7
    assert rec["controller"]["args"]["model"]["name"] == "thesis-g3"
    assert decode(rec["controller"]["args"]["model"]["y_op"]) == 80.0
    assert meta["config"]["controller"]["model_y_op"] == 80.0
    again = mm.rerun(tmp_path / "run.json")
    _assert_same(run, again)
    assert np.std(run.measured - run.true) > 0     # the noise is there, and reproduced


def test_rerun_refuses_a_python_reference_function(tmp_path):
    rig = mm.VirtualRig(seed=1)
    run = mm.simulate(rig, mm.PI(0.5, 0.1, 0.1), lambda t: 90.0 + 0.0 * t, 1.0)
    run.save(tmp_path / "fn")
    with pytest.raises(RerunMismatchError, match="reference is a Python function"):
        mm.rerun(tmp_path / "fn")


def test_rerun_reports_a_run_its_record_does_not_reproduce(tmp_path):
    _custom_run(tmp_path)
    p = tmp_path / "run.json"
    meta = json.loads(p.read_text())
    meta["config"]["recipe"]["seed"] = 12            # not the seed the run had
    p.write_text(json.dumps(meta))
    with pytest.raises(RerunMismatchError,
                       match=r"measured differs from sample \d+ on \(saved 0.0, rerun "):
        mm.rerun(p)


@pytest.mark.parametrize("name", sorted(configs.THESIS))
def test_every_thesis_configuration_reruns_bit_identically(tmp_path, name):
    cfg = configs.THESIS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = cfg.build(y_op=90.0) if cfg.model else cfg.build()
        rig = mm.VirtualRig(load_kg=1.0, Ts=cfg.Ts, valves=cfg.valves, seed=2)
        run = mm.simulate(rig, ctrl, Sine(offset=80.0, amplitude=10.0), 3.0, seed=3)
    run.save(tmp_path / "r")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _assert_same(run, mm.rerun(tmp_path / "r"))


def test_rerun_of_an_adaptive_mpc_with_its_own_estimator(tmp_path):
    """Every RLS and AdaptiveMPC argument is recorded from their public read-outs."""
    model = mm.catalog.load("thesis-g3", y_op=85.0)
    gate = mm.estimation.InnovationGate(k=5.0, floor=1.5, persist=2)
    rls = mm.RLS(model.theta * 1.1, P0=[50.0, 50.0, 5.0], window=40, sign_index=2,
                 min_abs=0.02, innovation_gate=gate, compiled=False, refactor_every=3)
    ctrl = mm.AdaptiveMPC(model, Hp=6, Hu=2, R=0.2, solver="active-set", rls=rls,
                          compiled=False)
    rig = mm.VirtualRig(load_kg=2.0, seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = mm.simulate(rig, ctrl, Sine(offset=80.0, amplitude=8.0), 4.0, seed=6)
    run.save(tmp_path / "a")
    rec = json.loads((tmp_path / "a.json").read_text())["config"]["recipe"]
    again = decode(rec["controller"])
    assert again.compiled is False
    assert again.rls.settings.compiled is False
    for name in ("theta0", "P0", "window", "sign_index", "min_abs", "refactor_every"):
        np.testing.assert_array_equal(getattr(again.rls.settings, name),
                                      getattr(rls.settings, name), err_msg=name)
    g = again.rls.settings.innovation_gate
    assert (g.k, g.floor, g.persist) == (5.0, 1.5, 2)
    assert g is not gate
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _assert_same(run, mm.rerun(tmp_path / "a"))


def test_rerun_refuses_an_estimator_with_a_python_projection(tmp_path):
    model = mm.catalog.load("thesis-g3")
    rls = mm.RLS(model.theta, projection=lambda th: th)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = mm.simulate(mm.VirtualRig(seed=1), mm.AdaptiveMPC(model, Hp=5, rls=rls),
                          Sine(offset=80.0, amplitude=5.0), 1.0)
    run.save(tmp_path / "p")
    with pytest.raises(RerunMismatchError, match=r"controller\.rls\.projection: a Python function"):
        mm.rerun(tmp_path / "p")


def test_rerun_of_an_open_loop_record(tmp_path):
    rig = mm.VirtualRig(load_kg=3.5, seed=4)
    run = mm.record(rig, mm.ident.prbs(200, 5, (-4.0, 4.0), seed=2), seed=9)
    run.save(tmp_path / "rec")
    _assert_same(run, mm.rerun(tmp_path / "rec.csv"))


def test_encode_round_trips_values_exactly():
    values = [0.1, -0.0, float("inf"), np.float32(0.3), np.int64(2), (1, 2.5), [1, (2,)],
              {"a": np.arange(3.0)}, mm.ValveMode.SUPPLY, None, "x"]
    back = decode(json.loads(json.dumps(encode(values))))
    assert repr(back) == repr(values)
    with pytest.raises(ValueError, match="from outside mpc_muscle"):
        encode(object(), "thing")


def test_cli_rerun_and_its_refusal(tmp_path, capsys):
    _custom_run(tmp_path)
    assert main(["rerun", str(tmp_path / "run.json"), "--out", str(tmp_path / "again")]) == 0
    out = capsys.readouterr().out
    assert "every recorded signal identical" in out
    _assert_same(mm.Run.load(tmp_path / "run"), mm.Run.load(tmp_path / "again" / "run"))
    run = mm.simulate(mm.VirtualRig(), mm.PI(0.5, 0.1, 0.1), lambda t: 90.0 + 0.0 * t, 0.5)
    run.save(tmp_path / "fn")
    assert main(["rerun", str(tmp_path / "fn.json")]) == 1
    assert "Python function" in capsys.readouterr().err

"""Closed-loop runs (SPEC section 9): metrics on hand-made records, persistence, atomic writes."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import _io
from mpc_muscle.references import Constant, PRBSReference, Rectangle, Samples, Sine, Staircase, Step
from mpc_muscle.sim import Run


def hand_run():
    # 5 samples at Ts = 0.1 s: errors r - l = [1, -2, 0, 3, -1] mm
    t = np.arange(5) * 0.1
    r = np.array([10.0, 10.0, 10.0, 10.0, 10.0])
    true = r - np.array([1.0, -2.0, 0.0, 3.0, -1.0])
    cmd = np.array([10.0, 10.0, 0.0, -10.0, 10.0])
    return Run(t=t, reference=r, measured=true + 0.5, true=true, estimate=np.full(5, np.nan),
               command=cmd, mode=["SUPPLY", "SUPPLY", "KEEP", "DISCHARGE", "SUPPLY"],
               step_time=np.array([1e-5, 2e-5, 3e-5, 4e-5, 1e-3]),
               status=["ok"] * 5, fallback=np.array([False, False, True, False, False]),
               iterations=np.array([0, 1, 2, 3, 4]), config={"Ts": 0.1})


def test_metrics_by_hand():
    m = hand_run().metrics()
    assert m["mean_abs_error"] == pytest.approx(7 / 5)
    assert m["max_abs_error"] == 3.0
    assert m["rms_error"] == pytest.approx(np.sqrt(15 / 5))
    assert m["supply_time"] == pytest.approx(0.3)         # 3 Supply samples x 0.1 s
    assert m["switches"] == 3                              # S S K D S
    assert m["step_time_median"] == pytest.approx(3e-5)
    # linear interpolation at rank 0.99 (5 - 1) = 3.96: 4e-5 + 0.96 (1e-3 - 4e-5)
    assert m["step_time_p99"] == pytest.approx(9.616e-4, rel=1e-12)
    assert m["fallbacks"] == 1
    assert set(m) >= {"mean_abs_error", "max_abs_error", "rms_error", "supply_time", "switches",
                      "step_time_median", "step_time_p99"}
    m2 = hand_run().metrics(skip=0.25)                     # samples 3, 4 only
    assert m2["mean_abs_error"] == pytest.approx(2.0)
    assert m2["switches"] == 1
    with pytest.raises(ValueError, match="skip"):
        hand_run().metrics(skip=10.0)


def test_csv_json_round_trip(tmp_path):
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    run = mm.simulate(mm.ModelPlant(g3), mm.AdaptiveMPC(g3, Hp=5, Hu=5), Sine(30, 10, 0.2), 5.0)
    csv_p, json_p = run.save(tmp_path / "runs" / "ampc")
    back = Run.load(csv_p)
    for name in ("t", "reference", "measured", "true", "command", "step_time", "iterations"):
        np.testing.assert_array_equal(getattr(back, name), getattr(run, name))
    assert back.mode == run.mode
    assert back.status == run.status
    np.testing.assert_array_equal(back.theta, run.theta)
    meta = json.loads(json_p.read_text())
    assert meta["config"]["seed"] is None
    assert meta["config"]["Ts"] == 0.1
    assert meta["config"]["versions"]["numpy"] == np.__version__
    assert meta["config"]["controller"]["type"] == "AdaptiveMPC"
    assert meta["metrics"] == pytest.approx(run.metrics())


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "result.csv"
    target.write_text("old complete content\n")

    def crash(fd):  # the disk "fails" after part of the data was written
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", crash)
    with pytest.raises(OSError, match="disk full"):
        _io.atomic_write_text(target, "new content that never completes\n" * 1000)
    assert target.read_text() == "old complete content\n"  # old file intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.csv"]  # no temp left over
    monkeypatch.undo()
    _io.atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"


def test_simulate_semantics_and_preview():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)

    class Spy:
        Ts = 0.1
        Hp = 3

        def __init__(self):
            self.calls = []

        def reset(self):
            self.calls.clear()

        def step(self, y, r):
            self.calls.append((y, np.array(r)))
            return 1.0

    spy = Spy()
    run = mm.simulate(mm.ModelPlant(g3), spy, Step(final=5.0, t_step=0.2), 0.5)
    assert len(spy.calls) == 5
    assert run.t.size == 5
    # at k the controller sees r(k+1) .. r(k+3): step at t = 0.2 s = k 2
    np.testing.assert_array_equal(spy.calls[0][1], [0.0, 5.0, 5.0])
    np.testing.assert_array_equal(spy.calls[1][1], [5.0, 5.0, 5.0])
    np.testing.assert_allclose(run.true, g3.rollout(np.ones(5))[:5, 0])
    with pytest.raises(ValueError, match="Ts"):
        mm.simulate(mm.ModelPlant(g3), mm.PI(kp=1, ki=1, Ts=0.01), 10.0, 1.0)
    with pytest.raises(ValueError, match="duration"):
        mm.simulate(mm.ModelPlant(g3), spy, 10.0, 0.0)


def test_run_is_deterministic_for_a_seed():
    a = mm.simulate(mm.VirtualRig(Ts=0.1), mm.PI(kp=0.3, ki=0.5, Ts=0.1), 60.0, 5.0, seed=3)
    b = mm.simulate(mm.VirtualRig(Ts=0.1), mm.PI(kp=0.3, ki=0.5, Ts=0.1), 60.0, 5.0, seed=3)
    np.testing.assert_array_equal(a.measured, b.measured)
    c = mm.simulate(mm.VirtualRig(Ts=0.1), mm.PI(kp=0.3, ki=0.5, Ts=0.1), 60.0, 5.0, seed=4)
    assert not np.array_equal(a.measured, c.measured)


def test_references(tmp_path):
    t = np.array([0.0, 1.25, 2.5, 5.0, 12.0])
    np.testing.assert_allclose(Sine(95, 25, 0.2)(t), 95 + 25 * np.sin(2 * np.pi * 0.2 * t))
    np.testing.assert_array_equal(Rectangle(0, 1, 10, 0.5)(t), [1, 1, 1, 0, 1])
    np.testing.assert_array_equal(Staircase((1.0, 2.0, 3.0), hold=2.0)(t), [1, 1, 2, 3, 3])
    np.testing.assert_array_equal(Constant(7.0)(t), 7.0)
    p = PRBSReference(60, 110, 1.0, seed=2)(np.arange(50.0))
    assert set(np.unique(p)) == {60.0, 110.0}
    f = tmp_path / "r.csv"
    f.write_text("t [s],r [mm]\n0,0\n1,10\n2,10\n")
    np.testing.assert_allclose(Samples.from_csv(f)(np.array([0.5, 1.5, 3.0])), [5, 10, 10])
    with pytest.raises(ValueError, match="amplitude"):
        Sine(95, -1, 0.2)


def test_reference_as_samples():
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    r = np.array([0.0, 1.0, 2.0])
    run = mm.simulate(mm.ModelPlant(g3), mm.MPC(g3, Hp=2, Hu=2), r, 0.5)
    np.testing.assert_array_equal(run.reference, [0.0, 1.0, 2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="reference"):
        mm.simulate(mm.ModelPlant(g3), mm.MPC(g3, Hp=2, Hu=2), [np.nan], 0.5)


def test_reference_outside_the_models_reach_warns():
    """G3 read literally (y_op = 0) reaches +-83 mm: a 95 mm sine is out of reach (warning);
    about its recorded operating point (95 mm) it is not."""
    import warnings

    from mpc_muscle.exceptions import ReachWarning
    ref = mm.references.Sine(offset=95, amplitude=25, frequency=0.2)
    literal = mm.MPC(mm.catalog.load("thesis-g3", y_op=0.0), Hp=5, Hu=5, solver="active-set")
    plant = mm.ModelPlant(mm.catalog.load("thesis-g3"))
    with pytest.warns(ReachWarning, match=r"leaves the reach -82.91 .. 82.91 mm of the controller.s model thesis-g3"):
        mm.simulate(plant, literal, ref, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReachWarning)
        run = mm.simulate(plant, mm.MPC(mm.catalog.load("thesis-g3"), Hp=5, Hu=5,
                                        solver="active-set"), ref, 2.0)
    assert np.isfinite(run.command).all()
    # bounds narrow the reach: +-2 V reaches 95 +- 16.6 mm, a 25 mm amplitude leaves it
    with pytest.warns(ReachWarning, match="u in \\[-2, 2\\]"):
        mm.simulate(plant, mm.MPC(mm.catalog.load("thesis-g3"), Hp=5, Hu=5, u_min=-2.0,
                                  u_max=2.0, solver="active-set"), ref, 2.0)


def test_true_values_read_cheaply_equal_the_plant_state():
    """simulate reads ``plant.true_displacement`` (no RigState per step): the same numbers."""
    for plant in (mm.VirtualRig(Ts=0.1, load_kg=3.5, seed=2),
                  mm.ModelPlant(mm.catalog.load("thesis-g3"), noise_std=0.2, seed=2)):
        ctrl = mm.PI(kp=0.5, ki=0.2, Ts=0.1)
        run = mm.simulate(plant, ctrl, 100.0, 5.0, seed=2)
        ctrl.reset()
        m = plant.reset(2)
        true = []
        for _k in range(run.t.size):
            true.append(plant.state.displacement)
            assert plant.true_displacement == plant.state.displacement
            m = plant.step(ctrl.step(m.displacement, np.full(1, 100.0)))
        np.testing.assert_array_equal(run.true, true)
        assert not np.array_equal(run.true, run.measured)     # noise: true is not measured


def test_run_repr_is_a_one_line_summary_and_equality_is_unchanged():
    import dataclasses

    run = hand_run()
    text = repr(run)
    assert text == ("Run(run [?], Ts 0.1 s, 0.5 s, 5 samples, mean |e| 1.40 mm (skip 0 s), "
                    "status ok 5)")
    run.config.update(configuration="MPC", controller={"type": "MPC"}, duration=0.5)
    run.status = ["solved", "fast_path", "solved", "solved", "fast_path"]
    assert repr(run).startswith("Run(MPC [MPC], ")
    assert "status solved 3 / fast_path 2" in repr(run)
    assert Run.__dataclass_params__.eq
    assert run == run
    assert dataclasses.replace(run) == run


def test_startup_skip_and_versions():
    run = hand_run()
    assert run.startup_skip == pytest.approx(0.25)          # min(5 s, 0.5 s / 2)
    run.config["duration"] = 60.0
    assert run.startup_skip == 5.0
    run.config["metrics_skip"] = 2.0
    assert run.startup_skip == 2.0
    assert {"daqp", "h5py", "matplotlib", "numba", "numpy"} <= set(mm.sim.versions())


def test_reach_warning_names_the_catalogue_entry():
    """OnOff-pred-BW predicts with the hybrid thesis-g4-bw; its ARX part is unnamed in the
    catalogue (``thesis_g4_bw`` is a sanitised CasADi name): the warning names the entry."""
    from mpc_muscle.exceptions import ReachWarning

    with pytest.warns(ReachWarning, match=r"controller's model thesis-g4-bw \(y_op = 95 mm"):
        mm.experiments.run_configuration(
            mm.configs.resolve("OnOff-pred-BW", model="thesis-g4-bw"), 3.5, 4.0)

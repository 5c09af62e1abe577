"""The loop's settings: one frozen, validated LoopConfig / FaultPolicy; the protocols as types."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.realtime import (
    Clock,
    FaultPolicy,
    IODevice,
    LoopConfig,
    LoopController,
    MonotonicClock,
    RealtimeLoop,
    RigIO,
    SimulatedClock,
)


def _io(Ts=0.01):
    clock = SimulatedClock()
    return RigIO(mm.VirtualRig(Ts=Ts, seed=4), clock), clock


@pytest.mark.parametrize(("kw", "param", "words"), [
    ({"Ts": 0.0}, "Ts", "[s]"),
    ({"Ts": math.nan}, "Ts", "[s]"),
    ({"budget": 0.0}, "budget", "0"),
    ({"budget": 1.5}, "budget", "1"),
    ({"y_range": (5.0, 5.0)}, "y_range", "[mm]"),
    ({"y_range": "wide"}, "y_range", "[mm]"),
    ({"max_rate": 0.0}, "max_rate", "[mm/s]"),
    ({"stuck_samples": 1}, "stuck_samples", ">= 2"),
    ({"stuck_samples": "often"}, "stuck_samples", ">= 2"),
    ({"stuck_command": -1.0}, "stuck_command", "[V]"),
    ({"stuck_motion": math.inf}, "stuck_motion", "[mm]"),
    ({"saturation_timeout": -3.0}, "saturation_timeout", "[s]"),
    ({"saturation_margin": -1.0}, "saturation_margin", "[mm]"),
    ({"preview": 0}, "preview", ">= 1"),
    ({"u_min": 10.0, "u_max": -10.0}, "u_min", "[V]"),
    ({"policy": "retry"}, "policy", "FaultPolicy"),
])
def test_config_refuses_each_bad_field_naming_it_and_its_unit(kw, param, words):
    kw = {"Ts": 0.01, **kw}
    with pytest.raises(ValueError, match=param) as err:
        LoopConfig(**kw)
    assert words in str(err.value)


@pytest.mark.parametrize(("kw", "param"), [
    ({"on_fault": "ignore"}, "on_fault"), ({"recover_after": 0}, "recover_after"),
    ({"recover_after": 2.5}, "recover_after"),
])
def test_fault_policy_refuses_bad_values(kw, param):
    with pytest.raises(ValueError, match=param):
        FaultPolicy(**kw)


def test_config_is_frozen_and_resolves_auto_once():
    cfg = LoopConfig(0.01)
    assert cfg.stuck_samples == cfg.stuck_periods == 50      # 0.5 s of 0.01 s periods
    assert LoopConfig(0.1).stuck_samples == 8                # at least eight
    assert LoopConfig(0.01, stuck_samples=None).stuck_periods is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.budget = 0.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.policy.on_fault = "stop"
    assert FaultPolicy("retry").retries
    assert FaultPolicy("stop").stops
    assert not FaultPolicy().retries
    assert not FaultPolicy().stops


def test_resolve_takes_the_defaults_from_device_and_controller():
    io, _ = _io(0.01)
    ctrl = mm.MPC(mm.catalog.load("thesis-g3"), Hp=7, Hu=3, u_min=-6.0, u_max=8.0)
    io2 = RigIO(mm.VirtualRig(Ts=ctrl.Ts), SimulatedClock())
    cfg = LoopConfig.resolve(io2, ctrl)
    assert cfg.Ts == ctrl.Ts == io2.Ts
    assert (cfg.preview, cfg.u_min, cfg.u_max) == (7, -6.0, 8.0)
    assert cfg.y_range == tuple(io2.y_range)
    assert cfg.policy == FaultPolicy()
    with pytest.raises(ValueError, match="Ts"):             # the controller runs at 0.1 s
        LoopConfig.resolve(io, ctrl)


def test_loop_from_a_config_equals_the_loop_from_keywords():
    kw = {"on_fault": "retry", "recover_after": 2, "budget": 0.8, "max_rate": 400.0,
          "saturation_timeout": None}
    runs = []
    for how in ("keywords", "config"):
        io, clock = _io()
        ctrl = mm.PI(kp=0.65, ki=12.12, Ts=0.01)
        if how == "keywords":
            loop = RealtimeLoop(io, ctrl, 90.0, clock=clock, **kw)
        else:
            cfg = LoopConfig(0.01, FaultPolicy("retry", 2), budget=0.8, max_rate=400.0,
                             saturation_timeout=None, y_range=io.y_range)
            loop = RealtimeLoop(io, ctrl, 90.0, clock=clock, config=cfg)
            assert loop.config == LoopConfig.resolve(io, ctrl, **kw)
        runs.append(loop.run(150))
    a, b = runs
    np.testing.assert_array_equal(a.command, b.command)
    np.testing.assert_array_equal(a.measured, b.measured)
    assert a.config == b.config
    assert a.config["on_fault"] == "retry"
    assert a.config["budget"] == 0.8


def test_config_and_keywords_together_are_refused():
    io, clock = _io()
    ctrl = mm.PI(kp=0.65, ki=12.12, Ts=0.01)
    with pytest.raises(ValueError, match="config"):
        RealtimeLoop(io, ctrl, 90.0, clock=clock, config=LoopConfig(0.01), budget=0.5)
    with pytest.raises(ValueError, match="Ts"):
        RealtimeLoop(io, ctrl, 90.0, clock=clock, config=LoopConfig(0.02))


def test_the_devices_clocks_and_controllers_satisfy_their_protocols():
    io, clock = _io()
    assert isinstance(io, IODevice)
    assert isinstance(clock, Clock)
    assert isinstance(MonotonicClock(), Clock)
    for ctrl in (mm.PI(kp=1.0, ki=1.0, Ts=0.01), mm.RelayOnOff(band=1.0)):
        assert isinstance(ctrl, LoopController)
    assert not isinstance(object(), LoopController)

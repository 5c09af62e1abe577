"""The rig mechanisms added for the thesis twin (issue 24 item 2), each against a reference.

* the proportional valve's orifice in series with its line: the kernel's one-conductance form
  against two orifices solved for the pressure between them (brentq);
* the rubber's restoring force: the kernel's inlined copy against ``rig.load.rubber_force`` (its
  one home), through a static equilibrium;
* the potentiometer's wire on the load: the reading is the load's position;
* older rig files without the new fields keep the older physics.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import mpc_muscle as mm
from mpc_muscle.rig import RigParameters, physics
from mpc_muscle.rig.load import rubber_force, rubber_stiffness
from mpc_muscle.rig.valves import orifice_conductance

DEFAULT = RigParameters.load()


def _two_orifices(K_valve: float, K_line: float, dp: float) -> float:
    """Flow [mm^3/s] through a valve and a line in series (pure square-root orifices)."""
    # the pressure p_m between them carries the same flow: K_line sqrt(dp - p_m) = K_valve sqrt(p_m)
    f = lambda pm: K_line * math.sqrt(dp - pm) - K_valve * math.sqrt(pm)  # noqa: E731
    pm = brentq(f, 0.0, dp, xtol=1e-15, rtol=1e-15)
    return K_valve * math.sqrt(pm)


@pytest.mark.parametrize("x", [0.05, 0.2, 0.5, 1.0])
def test_valve_in_series_with_its_line_equals_two_orifices(x):
    K_line = orifice_conductance(0.61, 3.7)
    K_valve = orifice_conductance(0.61, 45.0) * x
    dp = 0.2
    keff = K_valve * K_line / math.sqrt(K_valve ** 2 + K_line ** 2)  # the kernel's form
    assert keff * math.sqrt(dp) == pytest.approx(_two_orifices(K_valve, K_line, dp), rel=1e-12)


def test_series_valve_saturates_the_flow_and_zero_area_is_the_older_path():
    P = dataclasses.replace(DEFAULT, dead_band=0.0, valve_area=45.0)
    old = dataclasses.replace(P, valve_area=0.0)

    def inflow(params, u):
        rig = mm.VirtualRig(Ts=0.01, params=params, physics="python")
        for _ in range(20):
            rig.step(u)
        return rig.state.inflow

    # a fifth of the opening already passes most of the full flow with the valve in series
    assert inflow(P, 2.0) > 0.6 * inflow(P, 10.0)
    # without the valve orifice the flow scales with the opening (the older model)
    assert inflow(old, 2.0) < 0.35 * inflow(old, 10.0)


@pytest.mark.parametrize("p", [0.05, 0.15, 0.25])
def test_rubber_force_home_and_the_kernels_copy_agree(p):
    P = DEFAULT
    for l in (-8.0, 20.0, 77.0):
        h = 1e-4
        fd = (rubber_force(P, l + h) - rubber_force(P, l - h)) / (2 * h)
        assert rubber_stiffness(P, l) == pytest.approx(fd, rel=1e-6)
    # the interpreted kernel's static equilibrium in pressure mode balances the home's force
    rig = mm.VirtualRig(Ts=0.1, mode="pressure", params=P, physics="python")
    for _ in range(300):
        rig.step(p)
    s = rig.state
    _, S = mm.muscle.volume_and_area(s.length, rig.geometry)
    assert s.pressure * S - P.wire_tension - s.friction == pytest.approx(
        rubber_force(P, s.displacement), abs=1e-3)


@pytest.mark.parametrize("kind", ["compiled", "python"])
def test_potentiometer_on_the_load_reads_the_load(kind):
    if kind == "compiled" and physics.compiled_advance() is None:
        pytest.skip("numba missing")
    on = dataclasses.replace(DEFAULT, pot_on_load=1.0, pot_noise=0.0, pot_resolution=1e-9)
    off = dataclasses.replace(on, pot_on_load=0.0)
    rigs = {k: mm.VirtualRig(load_kg=3.5, Ts=0.01, params=p, physics=kind)
            for k, p in (("on", on), ("off", off))}
    for k in range(300):
        u = 10.0 if (k // 40) % 2 == 0 else -10.0
        m_on, m_off = (r.step(u) for r in rigs.values())
        s = rigs["on"].state
        stretch = 3.5 * mm.muscle.G / on.hanger_stiffness
        assert m_on.displacement == pytest.approx(s.load_displacement + stretch, abs=1e-6)
        assert m_off.displacement == pytest.approx(s.displacement, abs=1e-6)
    # the load sways: the two readings differ while the muscle moves
    assert abs(m_on.displacement - m_off.displacement) > 0.0
    # without a load both read the muscle end
    a = mm.VirtualRig(Ts=0.01, params=on).step(5.0).displacement
    b = mm.VirtualRig(Ts=0.01, params=off).step(5.0).displacement
    assert a == b


def test_pot_on_load_is_0_or_1_and_valve_area_not_negative():
    with pytest.raises(ValueError, match="pot_on_load must be 0"):
        dataclasses.replace(DEFAULT, pot_on_load=0.5)
    with pytest.raises(ValueError, match="valve_area"):
        dataclasses.replace(DEFAULT, valve_area=-1.0)


def test_an_older_rig_file_without_the_new_fields_keeps_the_older_physics(tmp_path):
    text = (mm.catalog.package_models_dir() / "virtual-rig.toml").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines()
             if not ln.startswith(("valve_area", "pot_on_load"))]
    path = tmp_path / "old-rig.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    P = RigParameters.load(path)
    assert (P.valve_area, P.pot_on_load) == (0.0, 0.0)


@pytest.mark.skipif(physics.compiled_advance() is None, reason="numba missing")
def test_compiled_equals_interpreted_with_every_new_mechanism_on():
    P = dataclasses.replace(DEFAULT, valve_area=30.0, pot_on_load=1.0)
    rng = np.random.default_rng(5)
    for load in (0.0, 3.5):
        rigs = [mm.VirtualRig(load_kg=load, Ts=0.01, params=P, physics=k)
                for k in ("compiled", "python")]
        cmds = np.repeat(rng.uniform(-10, 10, 400), 5)
        for u in cmds:
            ms = [r.step(float(u)) for r in rigs]
            assert ms[0] == ms[1]
        assert rigs[0].state == rigs[1].state

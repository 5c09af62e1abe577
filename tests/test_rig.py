"""Virtual rig (SPEC section 8): the thesis facts it must reproduce, conservation, robustness,
sensors and the shared plant interface.

Thesis values sit beside each check; the tolerances are those of SPEC section 8 / issue 5.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import muscle
from mpc_muscle.rig.measurement import Measurement
from mpc_muscle.rig.model_plant import ModelPlant
from mpc_muscle.rig.plant import RigParameters, VirtualRig
from mpc_muscle.rig.sensors import LagFlowmeter, NoiseStream, PulseFlowmeter
from mpc_muscle.valve_mode import ValveMode

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# thesis facts and their tolerances (SPEC section 8)
ETA_MAX = 0.25            # Eq. 3.3: contraction rate at 0.26 MPa, no load
ETA_TOL = 0.02
SETTLING = 1.83           # section 4.4.1 / Fig. 4.4: T_r of a 10 V step [s]
SETTLING_REL_TOL = 0.30
# the calibrated default rig's 95 % settling time of the 10 V step (measured; the thesis's T_r
# is met as the time constant, test_step_rise_time_of_the_default_rig)
SETTLING_95_CALIBRATED = 3.58
REPEAT_TOL = 0.5          # Fig. 4.8: the five hysteresis cycles trace the same loop [mm]
VOLUME_SINGLE_TOL = 1.0   # Fig. 6.14: displacement-volume without hysteresis [mm]
CONSERVATION_RTOL = 1e-9

L0 = 540.0


def _hold(rig: VirtualRig, p: float, seconds: float) -> None:
    for _ in range(round(seconds / rig.Ts)):
        rig.step(p)


def _staircase() -> np.ndarray:
    """0 -> 0.26 -> 0 MPa in the 0.02 MPa increments of section 3.3.5."""
    up = np.round(np.arange(0.0, 0.2601, 0.02), 3)
    return np.r_[up, up[-2::-1]]


# ---------------------------------------------------------------------------------------------
# 1. static characteristics (Eq. 3.3, Fig. 1.3, 4.2, 4.3)

def test_contraction_rate_at_0p26_mpa_no_load():
    rig = VirtualRig(mode="pressure", Ts=0.1)
    _hold(rig, 0.26, 10.0)
    eta = rig.state.displacement / L0
    assert abs(eta - ETA_MAX) <= ETA_TOL, eta  # thesis: 0.25 (Eq. 3.3)
    assert abs(rig.state.velocity) < 1e-3  # static


def _static_curve(load: float) -> np.ndarray:
    rig = VirtualRig(load_kg=load, mode="pressure", Ts=0.1, supply_pressure=0.3)
    out = []
    for p in np.round(np.arange(0.05, 0.3001, 0.05), 3):
        _hold(rig, p, 5.0)
        out.append(rig.state.displacement)
    return np.array(out)


def test_more_load_less_contraction_at_every_pressure():
    # thesis Fig. 1.3, 4.2 (5 kg), 4.3 (10 kg): loads make the contraction rate smaller
    c0, c5, c10 = (_static_curve(m) for m in (0.0, 5.0, 10.0))
    assert np.all(c5 < c0 - 1.0), (c0, c5)
    assert np.all(c10 < c5 - 1.0), (c5, c10)
    assert np.all(np.diff(c0) > 0)
    assert np.all(np.diff(c10) > 0)


# ---------------------------------------------------------------------------------------------
# 2. step response (section 4.4.1, Fig. 4.4)

def _settling_time(y: np.ndarray, t: np.ndarray, y0: float) -> float:
    yf = y[-1]
    outside = np.nonzero(np.abs(y - yf) > 0.05 * abs(yf - y0))[0]
    return float(t[outside[-1] + 1]) if outside.size else 0.0


def _time_to(y: np.ndarray, t: np.ndarray, y0: float, fraction: float) -> float:
    yf = y[-1]
    return float(t[np.nonzero(y - y0 >= fraction * (yf - y0))[0][0]])


def test_step_rise_time_of_the_default_rig():
    # Fig. 4.4's T_r = 1.83 s read as the step's time constant (63 %): the reading under which
    # it agrees with G3's 2.4 s time constant, which the default rig meets (the thesis row in
    # mpc_muscle.thesis states the reading; the 95 % time is reported beside it)
    rig = VirtualRig(Ts=0.01)
    y0 = rig.state.displacement
    y = np.array([(rig.step(10.0), rig.state.displacement)[1] for _ in range(1000)])
    t = rig.Ts * np.arange(1, y.size + 1)
    t63 = _time_to(y, t, y0, 0.632)
    assert abs(t63 - SETTLING) <= SETTLING_REL_TOL * SETTLING, t63
    ts95 = _settling_time(y, t, y0)
    assert abs(ts95 - SETTLING_95_CALIBRATED) <= 0.1 * SETTLING_95_CALIBRATED, ts95
    assert ts95 > t63


# ---------------------------------------------------------------------------------------------
# 3. hysteresis (Fig. 4.8, 4.9) and displacement-volume (Fig. 6.14)

@pytest.fixture(scope="module")
def staircase_run():
    """Five cycles of the 5 s pressure staircase, Ts = 0.1 s: (levels, l, p, V) per cycle."""
    levels = _staircase()
    rig = VirtualRig(mode="pressure", Ts=0.1)
    n = 50
    out = np.empty((5, levels.size * n, 3))
    for c in range(5):
        i = 0
        for p in levels:
            for _ in range(n):
                rig.step(p)
                s = rig.state
                out[c, i] = s.displacement, s.pressure, s.net_inflow
                i += 1
    return levels, out


def _loop_area(x: np.ndarray, y: np.ndarray) -> float:
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def test_displacement_pressure_loop_has_area_and_repeats(staircase_run):
    levels, out = staircase_run
    l, p = out[..., 0], out[..., 1]
    for c in range(1, 5):
        assert _loop_area(p[c], l[c]) > 0.5  # MPa mm; thesis Fig. 4.8: strong hysteresis
    # static points (end of each 5 s step): extension branch above contraction branch
    ss = l[1, 49::50]
    k = levels.size // 2
    up, down = ss[:k + 1], ss[k:][::-1]
    assert np.all(down[1:-1] - up[1:-1] > 1.0), down - up
    # thesis Fig. 4.8: "the all loops trace the same trajectory" (cycles 2-5)
    assert np.max(np.abs(l[2:] - l[1])) <= REPEAT_TOL


def test_displacement_volume_single_valued(staircase_run):
    levels, out = staircase_run
    l, V = out[1:, :, 0].ravel(), out[1:, :, 2].ravel()
    rising = np.r_[np.diff(V) > 0, False]
    lu, Vu = l[rising], V[rising]
    ld, Vd = l[~rising], V[~rising]
    grid = np.linspace(max(Vu.min(), Vd.min()) + 1, min(Vu.max(), Vd.max()) - 1, 200)
    iu, idn = np.argsort(Vu), np.argsort(Vd)
    gap = np.interp(grid, Vu[iu], lu[iu]) - np.interp(grid, Vd[idn], ld[idn])
    assert np.max(np.abs(gap)) <= VOLUME_SINGLE_TOL  # thesis Fig. 6.14: no hysteresis
    # while the displacement-pressure loop is much wider (section 6.4.3)
    ss = out[1, 49::50, 0]
    assert np.max(ss[levels.size // 2:][::-1] - ss[:levels.size // 2 + 1]) > 5 * np.max(
        np.abs(gap))
    # both branches are represented over most of the volume range (else the gap says nothing)
    assert lu.size > 0.2 * l.size
    assert ld.size > 0.2 * l.size
    assert grid[-1] - grid[0] > 0.5 * (V.max() - V.min())


# ---------------------------------------------------------------------------------------------
# 4. load: slower contraction, faster extension (section 5.4.3, Fig. 4.10)

def _rise_fall(load: float) -> tuple[float, float]:
    """Mean speeds [mm/s] over 10-50 % of a 10 V contraction and 90-50 % of a -10 V extension."""
    rig = VirtualRig(load_kg=load, Ts=0.01)
    n = 600
    y = np.array([(rig.step(10.0 if k < n else -10.0), rig.state.displacement)[1]
                  for k in range(2 * n)])
    lo, hi = y[0], y[n - 1]
    a, m, b = lo + 0.1 * (hi - lo), lo + 0.5 * (hi - lo), lo + 0.9 * (hi - lo)
    rise = (m - a) / ((np.argmax(y[:n] >= m) - np.argmax(y[:n] >= a)) * rig.Ts)
    fall = (b - m) / ((np.argmax(y[n:] <= m) - np.argmax(y[n:] <= b)) * rig.Ts)
    return rise, fall


def test_load_contracts_slower_and_extends_faster():
    rise0, fall0 = _rise_fall(0.0)
    rise35, fall35 = _rise_fall(3.5)  # thesis: 3.5 kg (section 5.4.3)
    assert rise35 < 0.95 * rise0, (rise0, rise35)     # harder to contract
    assert fall35 > 1.3 * fall0, (fall0, fall35)      # easier to expand


# ---------------------------------------------------------------------------------------------
# 5. volume conservation

def _conservation_error(rig: VirtualRig, commands) -> float:
    s0 = rig.state
    C = rig.params.compliance  # mL/MPa
    worst = 0.0
    for u in commands:
        rig.step(u)
        s = rig.state
        change = (s.volume - s0.volume) + C * (s.pressure - s0.pressure)  # mL, muscle.volume_ml
        scale = max(abs(change), abs(s.inflow) + abs(s.outflow), 1.0)
        worst = max(worst, abs(s.net_inflow - change) / scale,
                    abs(s.inflow - s.outflow - s.net_inflow) / scale)
    return worst


@pytest.mark.parametrize("kwargs", [dict(), dict(valves="onoff"), dict(load_kg=7.0),
                                    dict(mode="pressure")])
def test_volume_conservation(kwargs):
    rng = np.random.default_rng(3)
    rig = VirtualRig(Ts=0.05, **kwargs)
    if kwargs.get("mode") == "pressure":
        cmds = np.repeat(rng.uniform(0.0, 0.27, 60), 20)
    elif kwargs.get("valves") == "onoff":
        cmds = np.repeat(rng.choice([10.0, -10.0, 0.0], 60), 20)
    else:
        cmds = np.repeat(rng.uniform(-10, 10, 60), 20)
    assert _conservation_error(rig, cmds) <= CONSERVATION_RTOL


def test_keep_holds_the_volume():
    rig = VirtualRig(valves="onoff", Ts=0.1)
    for _ in range(8):
        rig.step(ValveMode.SUPPLY)
    rig.step(ValveMode.KEEP)  # the valve closes with its lag (15 ms) and seats
    s0 = rig.state
    for _ in range(30):
        rig.step(ValveMode.KEEP)
    s = rig.state
    assert s.net_inflow == s0.net_inflow
    assert s.pv1 == 0.0
    assert s.pv2 == 0.0
    assert abs(s.displacement - s0.displacement) < 1.0  # only the hose compliance gives


# ---------------------------------------------------------------------------------------------
# 6. robustness, determinism, validation

def _all_finite(m: Measurement, s) -> bool:
    vals = [m.t, m.displacement, m.pressure, m.flow_in, m.flow_out, m.flex, m.volume_in,
            m.volume_out, s.displacement, s.length, s.volume, s.pressure, s.velocity, s.w,
            s.net_inflow, s.force]
    return all(math.isfinite(v) for v in vals)


def test_1e5_random_commands_stay_finite():
    rng = np.random.default_rng(11)
    rig = VirtualRig(Ts=0.01, load_kg=10.0)
    u = np.repeat(rng.uniform(-10, 10, 8000), rng.integers(1, 40, 8000))[:100_000]
    assert u.size == 100_000
    lo = hi = 0.0
    for k in range(u.size):
        m = rig.step(u[k])
        if k % 1000 == 0:
            assert _all_finite(m, rig.state), k
        # the muscle end (the potentiometer reads the swaying load)
        lo, hi = min(lo, rig.true_displacement), max(hi, rig.true_displacement)
    assert _all_finite(m, rig.state)
    p = rig.params
    assert p.l_min - 5 < lo
    assert hi < p.l_max + 5


def test_onoff_random_modes_stay_finite_and_obey_the_valves_and_the_water_balance():
    # 5000 random Supply / Discharge / Keep periods: finite, and the physics holds throughout
    from mpc_muscle.muscle import volume_and_area

    rng = np.random.default_rng(12)
    rig = VirtualRig(valves="onoff", Ts=0.1)
    P, p_supply = rig.params, 0.27                   # VirtualRig's default supply [MPa]
    assert P.tau_onoff < rig.Ts                      # a repeated mode finds its valves settled
    modes = list(ValveMode)
    s0 = prev = rig.state
    last, moved = None, {mode: 0.0 for mode in modes}
    for _ in range(5000):
        mode = modes[rng.integers(3)]
        m = rig.step(mode)
        s = rig.state
        d_in, d_out = s.inflow - prev.inflow, s.outflow - prev.outflow
        if mode == last:   # settled valves move water only their own way (SPEC section 8)
            if mode is ValveMode.SUPPLY:
                assert d_out == 0.0, (d_in, d_out)
                assert d_in >= 0.0, (d_in, d_out)
            elif mode is ValveMode.DISCHARGE:
                assert d_in == 0.0, (d_in, d_out)
                assert d_out >= 0.0, (d_in, d_out)
            else:
                assert d_in == 0.0, (d_in, d_out)
                assert d_out == 0.0, (d_in, d_out)
            moved[mode] += d_in + d_out
        # the muscle's gauge pressure stays between the drain's (0) and the supply's
        assert 0.0 <= s.pressure <= p_supply, s.pressure
        last, prev = mode, s
    assert _all_finite(m, rig.state)
    assert moved[ValveMode.SUPPLY] > 0.0
    assert moved[ValveMode.DISCHARGE] > 0.0
    # water balance: what went through the valves is stored in the muscle, V(L) by the muscle
    # module (Eq. 4.12, not the rig's own state), and in the hose compliance C p
    s = rig.state
    stored = ((volume_and_area(s.length, P.geometry)[0]
               - volume_and_area(s0.length, P.geometry)[0]) / 1000.0
              + P.compliance * (s.pressure - s0.pressure))          # [mL]
    scale = abs(s.inflow) + abs(s.outflow)
    assert abs(s.inflow - s.outflow - s.net_inflow) <= CONSERVATION_RTOL * scale
    assert abs(s.net_inflow - stored) <= CONSERVATION_RTOL * scale, (s.net_inflow, stored)
    # a long Supply ends at rest at the hydrostatic equilibrium: no flow, no valve drop, so the
    # muscle is at the supply pressure
    for _ in range(100):
        rig.step(ValveMode.SUPPLY)
    s = rig.state
    assert abs(s.pressure - p_supply) < 1e-6
    assert abs(s.velocity) < 1e-6


def _run(seed: int, n: int = 400):
    rig = VirtualRig(Ts=0.01, seed=seed, load_kg=3.5)
    u = np.repeat(np.random.default_rng(5).uniform(-10, 10, n // 20), 20)
    return [rig.step(x) for x in u], rig.state


def test_same_seed_gives_identical_runs():
    a, sa = _run(1)
    b, sb = _run(1)
    c, sc = _run(2)
    assert a == b
    assert sa == sb
    assert a != c  # another noise realisation ...
    assert sa == sc  # ... of the same deterministic physics


def test_reset_repeats_the_run():
    rig = VirtualRig(Ts=0.01, seed=4)
    first = [rig.step(8.0) for _ in range(50)]
    rig.reset()
    assert [rig.step(8.0) for _ in range(50)] == first
    m0 = rig.reset(seed=9)
    assert m0.t == 0.0
    assert rig.seed == 9


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(load_kg=-1.0), r"load_kg .*\[kg\]"),
    (dict(load_kg=math.nan), r"load_kg"),
    (dict(supply_pressure=0.0), r"supply_pressure .*\(0, 1\] \[MPa\]"),
    (dict(supply_pressure=1.2), r"supply_pressure .*\(0, 1\] \[MPa\]"),
    (dict(Ts=0.0), r"Ts .*\[s\]"),
    (dict(Ts=-0.1), r"Ts .*\[s\]"),
    (dict(valves="servo"), r"valves must be one of"),
    (dict(mode="force"), r"mode must be one of"),
    (dict(flowmeters="x"), r"flowmeters must be one of"),
    (dict(isometric_length=300.0), r"isometric_length .*\[mm\]"),
    (dict(seed="a"), r"seed"),
    (dict(params={"moving_mass": 1.0}), r"params must be a RigParameters"),
])
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VirtualRig(**kwargs)


@pytest.mark.parametrize(("change", "match"), [
    (dict(moving_mass=-0.1), r"moving_mass .*\[kg\]"),
    (dict(compliance=0.0), r"compliance .*\[mL/MPa\]"),
    (dict(k_contract=-1.0), r"k_contract .*\[N/mm\]"),
    (dict(l_max=250.0), r"l_max .*\[mm\]"),
    (dict(bw_beta=0.01, bw_gamma=0.05), r"class I"),
    (dict(cd=1.5), r"cd"),
])
def test_bad_rig_parameters_raise(change, match):
    with pytest.raises(ValueError, match=match):
        replace(RigParameters.load(), **change)


@pytest.mark.parametrize(("valves", "command"), [("proportional", math.nan),
                                             ("proportional", "open"), ("onoff", "half"),
                                             ("onoff", math.inf)])
def test_bad_commands_raise(valves, command):
    rig = VirtualRig(valves=valves)
    with pytest.raises(ValueError, match=r"command|mode"):
        rig.step(command)


def test_commands_saturate_and_modes_coerce():
    a, b = VirtualRig(Ts=0.1), VirtualRig(Ts=0.1)
    assert [a.step(25.0) for _ in range(5)] == [b.step(10.0) for _ in range(5)]
    c, d = VirtualRig(valves="onoff"), VirtualRig(valves="onoff")
    assert [c.step(x) for x in (ValveMode.SUPPLY, ValveMode.KEEP, ValveMode.DISCHARGE)] == \
        [d.step(x) for x in ("supply", 0.0, -10.0)]


# ---------------------------------------------------------------------------------------------
# sensors (SPEC section 7; Tables 3.2-3.4, 6.1, 6.3, 6.4)

def test_flowmeters_one_direction_and_pulse_quantised():
    rig = VirtualRig(Ts=0.01)
    m_fill = [rig.step(10.0) for _ in range(150)]
    m_empty = [rig.step(-10.0) for _ in range(150)]
    assert all(m.flow_out == 0.0 for m in m_fill)  # FM2 sees nothing while filling
    # FM1 sees nothing once PV1 has closed (its orifice in series with the supply line passes
    # flow down to small openings: seated after ~0.2 s) and its 0.2 s gate has emptied
    assert all(m.flow_in == 0.0 for m in m_empty[45:])
    assert max(m.flow_in for m in m_fill) > 1.0
    assert max(m.flow_out for m in m_empty) > 1.0
    vin = np.array([m.volume_in for m in m_fill])
    pulses = vin / 1.12  # Table 6.3: 1.12 mL/pulse
    assert np.allclose(pulses, np.round(pulses), atol=1e-9)
    # counted = true inflow less < 1 pulse, less what passed below 0.5 L/min while PV1 opened
    assert 0.0 <= rig.state.inflow - m_empty[-1].volume_in < 1.12 + 0.5


def test_pulse_flowmeter_misses_flow_below_minimum():
    fm = PulseFlowmeter(pulse_ml=1.12, q_min=0.5, gate_time=0.2, Ts=0.1)
    nz = NoiseStream(0)
    slow = 0.4 / 60.0 * 1e6 * 0.1  # 0.4 L/min for 0.1 s [mm^3]
    for _ in range(100):
        q, v = fm.update(slow, nz)
    assert q == 0.0
    assert v == 0.0
    fast = 3.0 / 60.0 * 1e6 * 0.1
    for _ in range(20):
        q, v = fm.update(fast, nz)
    assert abs(q - 3.0) <= 1.12 / 0.2 * 0.06 + 1e-9  # one pulse per gate: 0.336 L/min
    assert fm.update(-fast, nz)[1] == v  # reverse flow is not counted


def test_fd_m10ay_lag_and_minimum_flow():
    Ts = 0.01
    fm = LagFlowmeter(tau=0.5, q_min=0.5, q_max=10.0, noise=0.0, Ts=Ts)
    nz = NoiseStream(0)
    q = 4.0 / 60.0 * 1e6 * Ts
    r = [fm.update(q, nz)[0] for _ in range(200)]
    assert abs(r[49] - 4.0 * (1 - math.exp(-0.5 / 0.5))) < 0.05  # Table 6.1: response 0.5 s
    assert r[0] == 0.0  # below 0.5 L/min at first: shows 0
    fm.reset()
    assert all(fm.update(0.3 / 60.0 * 1e6 * Ts, nz)[0] == 0.0 for _ in range(300))
    assert fm.update(-q, nz)[0] == 0.0
    rig = VirtualRig(Ts=0.01, flowmeters="fd-m10ay")
    m = [rig.step(10.0) for _ in range(100)]
    assert m[10].flow_in < m[60].flow_in  # lagging reading


def test_potentiometer_and_pressure_sensor_noise_and_resolution():
    rig = VirtualRig(Ts=0.01, seed=3)
    m = [rig.step(0.0) for _ in range(2000)]
    l = np.array([x.displacement for x in m])
    res = rig.params.pot_resolution
    assert np.allclose(l / res, np.round(l / res), atol=1e-6)
    assert 0.5 * rig.params.pot_noise < np.std(l) < 2.0 * rig.params.pot_noise
    assert abs(np.mean(l) - rig.state.displacement) < 0.02
    p = np.array([x.pressure for x in m])
    assert abs(np.mean(p) - rig.state.pressure) < 2e-4
    assert np.std(p) > 0


def test_flex_sensor_follows_diameter_and_drifts():
    P = RigParameters.load()
    rig = VirtualRig(mode="pressure", Ts=0.1, seed=1,
                     params=replace(P, flex_noise=0.0, flex_drift=0.0))
    m0 = rig.measure()
    D0 = muscle.diameter_from_length(rig.state.length)  # Eq. 4.1
    _hold(rig, 0.2, 5.0)
    m1 = rig.step(0.2)
    D1 = muscle.diameter_from_length(rig.state.length)
    assert abs(m1.flex - m0.flex - P.flex_gain * (D1 - D0)) < 1e-3  # linear calibration, Fig. 6.2
    drifting = VirtualRig(Ts=0.1, seed=1, params=replace(P, flex_noise=0.0))
    f = [drifting.step(0.0).flex for _ in range(3000)]
    assert np.std(np.diff(f)) == pytest.approx(P.flex_drift * math.sqrt(0.1), rel=0.1)


def test_isometric_load_cell():
    # Fig. 3.4-3.10: at fixed length the force grows with pressure and falls with contraction
    forces = []
    for L in (540.0, 486.0, 432.0):
        rig = VirtualRig(isometric_length=L, Ts=0.1, seed=2)
        m = [rig.step(10.0) for _ in range(30)]
        s = rig.state
        assert s.displacement == L0 - L
        assert s.velocity == 0.0
        assert abs(s.pressure - 0.27) < 1e-3
        assert m[-1].force == pytest.approx(s.force, abs=2.0)
        forces.append(s.force)
        ideal = float(muscle.ideal_force(L, s.pressure))  # Eq. 4.8
        assert s.force == pytest.approx(ideal - rig.params.k_contract * (L0 - L), rel=1e-9)
    assert forces[0] > forces[1] > forces[2]
    assert math.isnan(VirtualRig().step(1.0).force)


@pytest.mark.parametrize("t_k", [0.0, 1.0])
def test_rig_geometry_is_the_muscle_modules(t_k):
    # the rig's reset, state and tension take V(L), S = -dV/dL from muscle.volume_and_area
    rig = VirtualRig(params=replace(RigParameters.load(), t_k=t_k), isometric_length=450.0)
    rig.step(0.2)
    V, S = muscle.volume_and_area(450.0, rig.geometry)
    s = rig.state
    assert s.stored_volume == pytest.approx((V + rig._C * s.pressure) / 1000.0, rel=1e-12)
    assert s.force == pytest.approx(s.pressure * S - rig.params.k_contract * (L0 - 450.0),
                                    rel=1e-12)


@pytest.mark.parametrize("mode", ["valve", "pressure"])
@pytest.mark.parametrize("t_k", [0.0, 1.0])
def test_hot_loop_volume_matches_muscle_module(mode, t_k):
    # _advance inlines V(L) (Eq. 4.4 / 4.12) for speed; its pressure / stored-volume relation
    # p = (V_f - V(L)) / C must hold with V(L) from the muscle module after every step
    rig = VirtualRig(mode=mode, Ts=0.1, params=replace(RigParameters.load(), t_k=t_k))
    rng = np.random.default_rng(4)
    for _ in range(40):
        cmd = rng.uniform(0.0, 0.27) if mode == "pressure" else rng.uniform(-10, 10)
        rig.step(cmd)
        s = rig.state
        V = float(muscle.thick_wall_volume(s.length, rig.geometry)) / 1000.0   # mL
        C = rig._C / 1000.0                                                     # mL / MPa
        assert s.stored_volume == pytest.approx(V + C * s.pressure, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("load", [0.0, 3.5])
@pytest.mark.parametrize("t_k", [0.0, 1.0])
def test_hot_loop_area_matches_muscle_module(load, t_k):
    # the force p S(L) of _advance uses the inlined S = -dV/dL: at rest without friction it
    # must balance load, wire and rubber with S from the muscle module (the rest residual is
    # about 1e-12 N; a wrong S would leave newtons)
    P = replace(RigParameters.load(), t_k=t_k, friction_f0=0.0, friction_f1=0.0)
    rig = VirtualRig(mode="pressure", Ts=0.1, load_kg=load, params=P)
    for _ in range(300):
        rig.step(0.2)
    s = rig.state
    assert abs(s.velocity) < 1e-9
    assert 0.0 < s.displacement < P.l_max
    S = -float(muscle.thick_wall_dvolume_dlength(s.length, rig.geometry))
    held = load * muscle.G + P.wire_tension + P.k_contract * s.displacement
    assert s.pressure * S == pytest.approx(held, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# plant interface shared with ModelPlant; catalogue unaffected by the rig's TOML

def test_model_plant_and_virtual_rig_share_the_step_interface():
    plants = [ModelPlant(mm.catalog.load("thesis-g3")), VirtualRig(Ts=0.1)]
    for plant in plants:
        m0 = plant.reset(seed=1)
        assert isinstance(m0, Measurement)
        assert m0.t == 0.0
        m = plant.step(5.0)
        assert isinstance(m, Measurement)
        assert m.t == pytest.approx(plant.Ts)
        assert plant.step(ValveMode.KEEP).t == pytest.approx(2 * plant.Ts)
        assert math.isfinite(plant.state.displacement)
        assert math.isfinite(plant.state.t)
        assert plant.measure().t == pytest.approx(2 * plant.Ts)


def test_rig_parameters_file_is_not_a_catalogue_model():
    assert "virtual-rig" not in mm.catalog.names()
    P = RigParameters.load()
    assert P.L0 == 540.0
    assert P.fm1_pulse == 1.12
    assert P.fd_tau == 0.5


# ---------------------------------------------------------------------------------------------
# RigParameters.save: the format RigParameters.load reads, exact round trip

def test_rig_parameters_save_round_trips_the_default_file(tmp_path):
    P = RigParameters.load()
    path = P.save(tmp_path / "rig.toml")
    assert RigParameters.load(path) == P
    text = path.read_text()
    shipped = (mm.catalog.package_models_dir() / "virtual-rig.toml").read_text()
    assert text.startswith(shipped[:shipped.index("\n[")])  # header comment kept
    assert P.save(tmp_path / "again.toml").read_text() == text  # deterministic
    # same sections, units and notes as the shipped file
    assert {s: {n: (r["unit"], r["note"]) for n, r in t.items()}
            for s, t in tomllib.loads(text).items()} == \
        {s: {n: (r["unit"], r["note"]) for n, r in t.items()}
         for s, t in tomllib.loads(shipped).items()}
    assert not [f for f in tmp_path.iterdir() if f.suffix == ".tmp"]  # atomic, no leftovers


def test_rig_parameters_save_is_exact_after_replace_and_overrides_notes(tmp_path):
    P = replace(RigParameters.load(), k_contract=0.1 + 0.2, friction_f1=1 / 3, l_min=-1e-17,
                pressure_resolution=6.1e-5 * (1 + 2 ** -50), compliance=1e16)
    note = 'calibrated: 0.3 +- 0.01 (1 sigma, "log A"), \\ tab\t done'
    path = P.save(tmp_path / "sub" / "cal.toml", notes={"k_contract": note})
    Q = RigParameters.load(path)
    assert Q == P
    assert Q.k_contract == 0.1 + 0.2
    assert Q.friction_f1 == 1 / 3
    doc = tomllib.loads(path.read_text())
    assert doc["mechanics"]["k_contract"]["note"] == note
    assert doc["mechanics"]["damping"]["note"] == \
        tomllib.loads((mm.catalog.package_models_dir() / "virtual-rig.toml").read_text())[
            "mechanics"]["damping"]["note"]


@pytest.mark.parametrize(("notes", "match"), [({"k_nope": "x"}, "unknown rig parameters"),
                                          ({"k_contract": 1.0}, "must be a str")])
def test_rig_parameters_save_rejects_bad_notes(tmp_path, notes, match):
    with pytest.raises(ValueError, match=match):
        RigParameters.load().save(tmp_path / "x.toml", notes=notes)
    assert not (tmp_path / "x.toml").exists()

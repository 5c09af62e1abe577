"""The hanging load as its own degree of freedom (the load sways on its hanger).

Thesis section 5.2.2 (PI oscillates under 3.5 kg, Fig. 5.4 / 5.5) and 5.8.3 ("sway of the
muscle"). Checks: the free sway has the frequency and damping of the linearised 2-DOF system
(:func:`mpc_muscle.rig.load_mode`); without load the rig is bit for bit the rig with the load
lumped into the muscle end; static equilibria do not depend on the hanger; load steps, reset,
energy, stiff hangers, parameter checks, and the figures quoted in ``models/virtual-rig.toml``.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import astuple, fields, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import curve_fit

import mpc_muscle as mm
from mpc_muscle.muscle import G
from mpc_muscle.rig import LoadMode, load_mode
from mpc_muscle.rig.load import hanger_coefficient, rest_displacement, static_displacement
from mpc_muscle.rig.measurement import Measurement
from mpc_muscle.rig.plant import RigParameters, VirtualRig
from mpc_muscle.rig.state import RigState

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REFERENCE = Path(__file__).resolve().parent / "reference" / "rig_no_load_trajectories.npz"
FREQ_RTOL = 0.05      # free sway frequency vs load_mode (issue: ~5 %)
DAMPING_RTOL = 0.25   # decay rate vs load_mode (issue: ~25 %)


def _p() -> RigParameters:
    return RigParameters.load()


# ---------------------------------------------------------------------------------------------
# no load: bit for bit the rig before the load DOF

def _commands(name: str, n: int, seed: int) -> np.ndarray:
    """Random held commands of a reference case (volts, On/Off voltages or MPa)."""
    rng = np.random.default_rng(seed)
    hold = rng.integers(1, 12, n)
    if name.startswith(("prop", "iso")):
        lev = rng.uniform(-10.0, 10.0, n)
    elif name.startswith("onoff"):
        lev = rng.choice([-10.0, 0.0, 10.0], n)
    else:
        lev = rng.uniform(0.0, 0.27, n)
    return np.repeat(lev, hold)[:n]


def _record(rig: VirtualRig, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(state, measurement) rows at t = 0 and after every command."""
    S, M = [astuple(rig.state)], [astuple(rig.measure())]
    for x in u:
        M.append(astuple(rig.step(float(x))))
        S.append(astuple(rig.state))
    return np.array(S), np.array(M)


@pytest.fixture(scope="module")
def no_load_reference():
    """``tests/reference/rig_no_load_trajectories.npz``: made with ``_commands`` and ``_record``
    on the rig of commit 74d1368 (load lumped with the muscle end, one DOF), seed 7, the
    parameters stored in the file; cases: proportional and On/Off valves at Ts 0.1 / 0.01 s
    (200-300 random held commands), pressure mode, isometric with 3.5 kg (load absent)."""
    return np.load(REFERENCE)


@pytest.mark.parametrize("case", ["prop_Ts0.1", "prop_Ts0.01", "onoff_Ts0.1", "onoff_Ts0.01",
                                  "pressure_Ts0.1", "iso_load3.5_Ts0.1"])
def test_no_load_is_bit_identical_to_the_one_dof_rig(no_load_reference, case):
    ref = no_load_reference
    kwargs = json.loads(str(ref["cases"]))[case]
    stored = dict(zip(ref["param_names"].tolist(), ref["param_values"].tolist(), strict=True))
    # the reference predates the valve orifice and the potentiometer on the load: with those
    # mechanisms off the rig is the one-DOF rig bit for bit
    rig = VirtualRig(seed=int(ref["seed"]), params=replace(_p(), valve_area=0.0, pot_on_load=0.0,
                                                           **stored), **kwargs)
    u = ref[case + "_u"]
    assert np.array_equal(u, _commands(case, u.size, 100 + list(json.loads(str(ref["cases"])))
                                       .index(case)))
    S, M = _record(rig, u)
    names = [f.name for f in fields(RigState)]
    cols = [names.index(n) for n in ref["state_names"].tolist()]
    assert [f.name for f in fields(Measurement)] == ref["meas_names"].tolist()
    # same bits (NaN force included), not just close
    assert np.array_equal(S[:, cols].view(np.uint64), ref[case + "_state"].view(np.uint64))
    assert np.array_equal(M.view(np.uint64), ref[case + "_meas"].view(np.uint64))
    if "load_kg" not in kwargs or "isometric_length" in kwargs:   # no load DOF: y = l
        s = rig.state
        assert (s.load_displacement, s.load_velocity, s.hanger_tension) == \
            (s.displacement, s.velocity, 0.0)


# ---------------------------------------------------------------------------------------------
# the free sway: frequency and damping of the 2-DOF linearisation

def _damped_cosine(t, c, A, sigma, w, phi):
    return c + A * np.exp(-sigma * (t - t[0])) * np.cos(w * (t - t[0]) + phi)


def _free_sway(load: float, Ts: float, params: RigParameters | None = None):
    """Fill 0.5 s at 10 V (the load starts to sway), close the valves (0 V, in the dead band),
    wait 0.2 s for them to seat, record 6 s of the true load position."""
    rig = VirtualRig(load_kg=load, Ts=Ts, params=params)
    for _ in range(round(0.5 / Ts)):
        rig.step(10.0)
    for _ in range(round(0.2 / Ts)):
        rig.step(0.0)
    t, y, l = [], [], []
    for _ in range(round(6.0 / Ts)):
        rig.step(0.0)
        s = rig.state
        t.append(s.t)
        y.append(s.load_displacement)
        l.append(s.displacement)
    assert s.pv1 == 0.0
    assert s.pv2 == 0.0
    return rig, np.array(t), np.array(y), np.array(l)


@pytest.mark.parametrize("Ts", [0.01, 0.1])
@pytest.mark.parametrize("load", [3.5, 7.0])
def test_free_sway_has_the_derived_frequency_and_damping(load, Ts):
    rig, t, y, l = _free_sway(load, Ts)
    s = rig.state
    mode = load_mode(rig.params, load, s.pressure, s.displacement)
    sigma0 = mode.damping_ratio * 2 * math.pi * mode.frequency
    w0 = 2 * math.pi * mode.damped_frequency
    # start the fit off the prediction, so that a right answer is not built in
    p0 = [y[-1], y[0] - y[-1], 2.0 * sigma0, 0.8 * w0, 0.0]
    (c, A, sigma, w, phi), _ = curve_fit(_damped_cosine, t, y, p0=p0, maxfev=20000)
    assert abs(A) > 0.5  # a sway of millimetres, not rounding
    # A cos(w t + phi) = A cos(-w t - phi): the fit may land on either sign of w
    assert abs(w) == pytest.approx(w0, rel=FREQ_RTOL)
    assert sigma == pytest.approx(sigma0, rel=DAMPING_RTOL)
    assert np.max(np.abs(y - _damped_cosine(t, c, A, sigma, w, phi))) < 0.1 * abs(A)
    # the muscle end (potentiometer) sways with it, attenuated by the trapped water's stiffness
    ratio = rig.params.hanger_stiffness / (mode.muscle_stiffness + rig.params.hanger_stiffness)
    assert np.ptp(l[:50]) == pytest.approx(ratio * np.ptp(y[:50]), rel=0.3)


def test_a_rigid_load_would_not_sway():
    # the check above can fail: with a near-rigid hanger the load moves with the muscle end,
    # and the sway at 3 Hz is gone
    P = replace(_p(), hanger_stiffness=5000.0)
    _rig, _t, y, l = _free_sway(3.5, 0.01, P)
    assert np.max(np.abs(y - l - (y - l)[-1])) < 0.01
    assert load_mode(P, 3.5).frequency > 10.0  # the load on the muscle: above 5 Hz Nyquist


def test_load_mode_theory():
    P = _p()
    m35 = load_mode(P, 3.5)
    assert isinstance(m35, LoadMode)
    assert len(m35.eigenvalues) == 4
    # the muscle end's stiffness: rubber + p dS/dL + S^2 / C at the static point
    _, S = mm.muscle.volume_and_area(P.L0 - m35.displacement, P.geometry)
    dS = 6 * (P.L0 - m35.displacement) / (4 * math.pi * P.n_turns ** 2)  # t_k = 0 (Eq. 4.8)
    km = P.k_contract + 0.2 * dS + S * S / (P.compliance * 1000)
    assert m35.muscle_stiffness == pytest.approx(km, rel=1e-6)
    assert m35.displacement == pytest.approx(static_displacement(P, 3.5, 0.2), abs=1e-9)
    # very stiff muscle end: the load on the hanger alone, sqrt(k_h / m), c_h / (2 sqrt(k_h m))
    Q = replace(P, compliance=1e-6, damping=0.0)
    m = load_mode(Q, 3.5)
    kh, ch = 1000 * Q.hanger_stiffness, 1000 * Q.hanger_damping  # SI
    assert m.frequency == pytest.approx(math.sqrt(kh / 3.5) / (2 * math.pi), rel=1e-4)
    assert m.damping_ratio == pytest.approx(ch / (2 * math.sqrt(kh * 3.5)), rel=1e-3)
    # springs in series with the muscle end's mass lumped: close to the 2-DOF result
    k_ser = 1 / (1 / m35.muscle_stiffness + 1 / P.hanger_stiffness)
    f_ser = math.sqrt(1000 * k_ser / 3.5) / (2 * math.pi)
    assert m35.frequency == pytest.approx(f_ser, rel=0.02)
    # more load: lower and less damped; pressure held (no trapped water): softer muscle
    m7 = load_mode(P, 7.0)
    assert m7.frequency < m35.frequency
    assert m7.damping_ratio < m35.damping_ratio
    assert load_mode(P, 3.5, valves_closed=False).frequency < m35.frequency
    # no load: one DOF, the muscle end on its hydraulic spring
    m0 = load_mode(P, 0.0)
    assert len(m0.eigenvalues) == 2
    assert m0.frequency == pytest.approx(
        math.sqrt(1000 * m0.muscle_stiffness / P.moving_mass) / (2 * math.pi), rel=1e-9)


def test_toml_notes_quote_the_derived_figures():
    doc = tomllib.loads((mm.catalog.package_models_dir() / "virtual-rig.toml").read_text())
    P = _p()
    for name in ("hanger_stiffness", "hanger_damping"):
        note = doc["load"][name]["note"]
        assert "assumed" in note
        assert "calibrated" in note
        for load in (3.5, 7.0):
            f, z = re.search(rf"([\d.]+) Hz, zeta ([\d.]+) at {load:g} kg", note).groups()
            mode = load_mode(P, load)
            assert (f, z) == (f"{mode.frequency:.2f}", f"{mode.damping_ratio:.3f}")
            assert 1.0 < mode.frequency < 5.0
            assert 0.03 < mode.damping_ratio < 0.15


# ---------------------------------------------------------------------------------------------
# statics, reset, load steps, energy

@pytest.mark.parametrize("load", [3.5, 7.0])
def test_static_equilibria_do_not_depend_on_the_hanger(load):
    P = replace(_p(), friction_f0=0.0, friction_f1=0.0)
    for kh in (0.5, 1.5, 50.0):
        rig = VirtualRig(load_kg=load, mode="pressure", Ts=0.1,
                         params=replace(P, hanger_stiffness=kh))
        for _ in range(400):
            rig.step(0.2)
        s = rig.state
        assert s.displacement == pytest.approx(static_displacement(P, load, 0.2), abs=1e-7)
        assert s.hanger_tension == pytest.approx(load * G, rel=1e-9)
        assert s.displacement - s.load_displacement == pytest.approx(load * G / kh, rel=1e-7)
        assert abs(s.load_velocity) < 1e-7


@pytest.mark.parametrize("load", [3.5, 7.0])
def test_reset_hangs_the_load_at_rest(load):
    rig = VirtualRig(load_kg=load, Ts=0.01)
    for _ in range(20):
        rig.step(10.0)
    rig.reset()
    s = rig.state
    P = rig.params
    assert s.displacement == rest_displacement(P, load * G + P.wire_tension)
    assert s.displacement - s.load_displacement == pytest.approx(load * G / P.hanger_stiffness)
    assert s.load_velocity == 0.0
    assert s.hanger_tension == pytest.approx(load * G, rel=1e-12)
    for _ in range(200):   # valves closed: nothing moves
        rig.step(0.0)
    s = rig.state
    assert abs(s.load_velocity) < 1e-9
    assert abs(s.velocity) < 1e-9


def test_set_load_releases_the_load_on_the_hanger():
    rig = VirtualRig(load_kg=0.0, Ts=0.01)
    for _ in range(50):
        rig.step(0.0)
    l0 = rig.state.displacement
    rig.set_load(3.5)
    s = rig.state
    assert (s.load_displacement, s.hanger_tension) == (l0, 0.0)  # tension continuous
    stretch = []
    for _ in range(3000):
        rig.step(0.0)
        s = rig.state
        stretch.append(s.displacement - s.load_displacement)
    P, mode = rig.params, load_mode(rig.params, 3.5, s.pressure, s.displacement)
    static = 3.5 * G / P.hanger_stiffness
    z = mode.damping_ratio
    assert max(stretch) == pytest.approx(static * (1 + math.exp(-math.pi * z / math.sqrt(
        1 - z * z))), rel=0.03)  # released from the unloaded hanger: overshoot of a step
    assert stretch[-1] == pytest.approx(static, rel=1e-3)
    y = rig.state.load_displacement
    rig.set_load(7.0)   # the load keeps its place
    assert rig.state.load_displacement == y
    rig.set_load(0.0)   # no load DOF any more
    s = rig.state
    assert (s.load_displacement, s.hanger_tension) == (s.displacement, 0.0)


def test_undamped_sway_neither_grows_nor_decays():
    P = replace(_p(), hanger_damping=0.0, damping=0.0, friction_f0=0.0, friction_f1=0.0)
    _rig, _t, y, _l = _free_sway(3.5, 0.01, P)
    seg = np.array_split(y, 10)
    amp = np.array([np.ptp(s) for s in seg])
    assert amp[0] > 0.1
    # no growth (energy): the peak-to-peak of a 3.25 Hz sine sampled at 100 Hz is low by up to
    # 1 - cos(pi f Ts) = 0.5 %, so segments may differ by that much; an explicit integrator
    # would grow the sway by ~3x over these 6 s (dt omega^2 / 2 per 1 ms substep)
    assert np.all(np.diff(amp) <= 0.005 * amp[0])
    assert amp[-1] <= amp[0]
    assert amp[-1] > 0.98 * amp[0]                   # and little numerical damping


def test_gram_loads_and_stiff_hangers_stay_stable():
    P = _p()
    dt = 0.001
    assert hanger_coefficient(P, 3.5, dt) == P.hanger_damping  # explicit spring
    assert hanger_coefficient(P, 1e-4, dt) == P.hanger_damping + dt * P.hanger_stiffness
    rng = np.random.default_rng(8)
    for load, kh in ((1e-4, 1.5), (3.5, 5000.0), (0.05, 1e4)):
        rig = VirtualRig(load_kg=load, Ts=0.01, params=replace(P, hanger_stiffness=kh))
        for u in np.repeat(rng.uniform(-10, 10, 50), 20):
            rig.step(u)
        s = rig.state
        vals = astuple(s)
        assert all(math.isfinite(v) for v in vals)
        assert abs(s.displacement - s.load_displacement) < 5 * load * G / kh + 1.0


# ---------------------------------------------------------------------------------------------
# validation

@pytest.mark.parametrize(("change", "match"), [
    (dict(hanger_stiffness=0.0), r"hanger_stiffness .*\[N/mm\]"),
    (dict(hanger_stiffness=math.inf), r"hanger_stiffness"),
    (dict(hanger_damping=-0.01), r"hanger_damping .*\[N s/mm\]"),
])
def test_bad_hanger_parameters_raise(change, match):
    with pytest.raises(ValueError, match=match):
        replace(_p(), **change)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(load_kg=-1.0), r"load_kg .*\[kg\]"),
    (dict(load_kg=3.5, pressure=-0.1), r"pressure .*\[MPa\]"),
    (dict(load_kg=3.5, pressure=5.0), r"pressure .*\[MPa\]"),   # above any tap supply
    (dict(load_kg=3.5, displacement=300.0), r"displacement .*\[mm\]"),
    (dict(load_kg=3.5, pressure=0.0001, displacement=None, params="x"), r"RigParameters"),
])
def test_bad_load_mode_arguments_raise(kwargs, match):
    params = kwargs.pop("params", _p())
    with pytest.raises(ValueError, match=match):
        load_mode(params, **kwargs)

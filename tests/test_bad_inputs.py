"""Bad inputs across the public constructors and functions: each raises a ValueError (or a
subclass, e.g. ModelError) whose message names the offending parameter."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.experiments import nominal
from mpc_muscle.realtime import RealtimeLoop, RigIO, SimulatedClock


def _g3():
    return nominal("thesis-g3")


def _g4():
    return nominal("thesis-g4")


def _unstable_g2():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mm.catalog.load("thesis-g2")


def _loop(**kw):
    clock = SimulatedClock()
    io = RigIO(mm.VirtualRig(Ts=0.01), clock)
    return RealtimeLoop(io, mm.PI(kp=0.65, ki=12.12, Ts=0.01), 90.0, clock=clock, **kw)


CASES = [
    # controllers: negative weights / gains, horizons, bounds
    ("pi-negative-kp", lambda: mm.PI(kp=-1.0, ki=1.0, Ts=0.01), "kp"),
    ("pi-negative-ki", lambda: mm.PI(kp=1.0, ki=-1.0, Ts=0.01), "ki"),
    ("pi-zero-Ts", lambda: mm.PI(kp=1.0, ki=1.0, Ts=0.0), "Ts"),
    ("pi-ms-Ts-nan", lambda: mm.PI(kp=1.0, ki=1.0, Ts=float("nan")), "Ts"),
    ("pi-swapped-bounds", lambda: mm.PI(kp=1.0, ki=1.0, Ts=0.01, u_min=10, u_max=-10), "u_min"),
    ("mpc-Hu-gt-Hp", lambda: mm.MPC(_g3(), Hp=3, Hu=5), "Hu"),
    ("mpc-horizon-0", lambda: mm.MPC(_g3(), Hp=0), "Hp"),
    ("mpc-negative-Q", lambda: mm.MPC(_g3(), Hp=3, Q=-1.0), "Q"),
    ("mpc-negative-R", lambda: mm.MPC(_g3(), Hp=3, R=-0.1), "R"),
    ("mpc-Q-shape", lambda: mm.MPC(_g3(), Hp=3, Q=[1.0, 1.0]), "Q"),
    ("mpc-R-shape", lambda: mm.MPC(_g3(), Hp=3, Hu=2, R=[0.1, 0.1, 0.1]), "R"),
    ("mpc-unknown-solver", lambda: mm.MPC(_g3(), Hp=3, solver="nope"), "solver"),
    ("mpc-du_min-positive", lambda: mm.MPC(_g3(), Hp=3, du_min=1.0), "du_min"),
    ("one-point-horizon-0", lambda: mm.OneCoincidentMPC(_g3(), Hp=0), "Hp"),
    ("one-point-negative-Tref", lambda: mm.OneCoincidentMPC(_g3(), Hp=3, Tref=-1.0), "Tref"),
    ("ampc-rls-size", lambda: mm.AdaptiveMPC(_g3(), Hp=3, rls=mm.RLS(np.zeros(2))), "rls"),
    ("mrac-lam-one", lambda: mm.MRAC(_g3(), lam=1.0), "lam"),
    ("predictive-horizon-0", lambda: mm.PredictiveOnOff(_g4(), horizon=0), "horizon"),
    ("predictive-method", lambda: mm.PredictiveOnOff(_g4(), method="x"), "method"),
    ("relay-negative-band", lambda: mm.RelayOnOff(band=-1.0), "band"),
    ("step-nonfinite-reference", lambda: mm.PI(kp=1.0, ki=1.0, Ts=0.01).step(1.0, np.nan),
     "r"),
    ("step-empty-reference", lambda: mm.MPC(_g3(), Hp=3).step(90.0, []), "r"),
    # estimation
    ("rls-forgetting-gt-1", lambda: mm.RLS(np.zeros(3), forgetting=1.5), "forgetting"),
    ("rls-negative-P0", lambda: mm.RLS(np.zeros(3), P0=-1.0), "P0"),
    ("rls-window-short", lambda: mm.RLS(np.zeros(3), window=1), "window"),
    ("rls-theta0-nan", lambda: mm.RLS([np.nan, 1.0]), "theta0"),
    ("rls-phi-shape", lambda: mm.RLS(np.zeros(3)).update(np.zeros(2), 1.0), "phi"),
    # models
    ("arx-zero-Ts", lambda: mm.ARX.from_tf([1.0], [1.0, -0.5], Ts=0.0), "Ts"),
    ("arx-den-leading-zero", lambda: mm.ARX.from_tf([1.0], [0.0, -0.5], Ts=0.1), "den"),
    ("arx-simulate-u-2d", lambda: _g3().simulate(np.zeros((3, 3))), "u"),
    ("boucwen-class-V", lambda: mm.BoucWen(A=1.0, beta=-1.0, gamma=-0.5, n=1), "beta"),
    ("hysteresis-arx-mismatched-Ts",
     lambda: mm.HysteresisARX(_g3(), mm.BoucWen(A=1.0, beta=0.5, gamma=0.5, Ts=0.01)), "Ts"),
    ("catalog-unknown-name", lambda: mm.catalog.load("nope"), "name"),
    # identification
    ("prbs-zero-samples", lambda: mm.prbs(0, bit_period=1), "n_samples"),
    ("prbs-zero-bit-period", lambda: mm.prbs(100, bit_period=0), "bit_period"),
    ("fit-arx-length-mismatch",
     lambda: mm.fit_arx(np.zeros(100), np.zeros(90), na=2, nb=1, nk=1, Ts=0.1), "u"),
    ("fit-arx-na-0", lambda: mm.fit_arx(np.zeros(100), np.zeros(100), na=0, nb=1, nk=1, Ts=0.1),
     "na"),
    # plants
    ("rig-negative-load", lambda: mm.VirtualRig(load_kg=-1.0), "load_kg"),
    ("rig-zero-Ts", lambda: mm.VirtualRig(Ts=0.0), "Ts"),
    ("rig-valves", lambda: mm.VirtualRig(valves="x"), "valves"),
    ("rig-supply-in-kPa", lambda: mm.VirtualRig(supply_pressure=270.0), "supply_pressure"),
    ("rig-set-load-negative", lambda: mm.VirtualRig().set_load(-7.0), "load_kg"),
    ("rig-nonfinite-pressure-command", lambda: mm.VirtualRig(mode="pressure").step(np.nan),
     "command"),
    ("unstable-model-as-plant", lambda: mm.ModelPlant(_unstable_g2()), "model"),
    ("valve-mode-voltage", lambda: mm.ValveMode.coerce(5.0), "mode"),
    # simulation and real time
    ("simulate-mismatched-Ts",
     lambda: mm.simulate(mm.VirtualRig(Ts=0.1), mm.PI(kp=1.0, ki=1.0, Ts=0.01), 90.0, 1.0),
     "Ts"),
    ("simulate-negative-duration",
     lambda: mm.simulate(mm.VirtualRig(Ts=0.1), mm.PI(kp=1.0, ki=1.0, Ts=0.1), 90.0, -1.0),
     "duration"),
    ("loop-on-fault", lambda: _loop(on_fault="ignore"), "on_fault"),
    ("loop-recover-after-0", lambda: _loop(recover_after=0), "recover_after"),
    ("loop-budget-gt-1", lambda: _loop(budget=1.5), "budget"),
    ("loop-y-range-swapped", lambda: _loop(y_range=(100.0, 0.0)), "y_range"),
    ("loop-negative-max-rate", lambda: _loop(max_rate=-1.0), "max_rate"),
    ("loop-mismatched-Ts",
     lambda: RealtimeLoop(RigIO(mm.VirtualRig(Ts=0.1), SimulatedClock()),
                          mm.PI(kp=1.0, ki=1.0, Ts=0.01), 90.0), "Ts"),
    ("loop-io-protocol", lambda: RealtimeLoop(object(), mm.PI(kp=1.0, ki=1.0, Ts=0.01), 90.0),
     "io"),
    ("loop-n-steps-0", lambda: _loop().run(0), "n_steps"),
]


@pytest.mark.parametrize(("call", "param"), [(c, p) for _, c, p in CASES],
                         ids=[i for i, _, _ in CASES])
def test_bad_input_names_parameter(call, param):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match=param):
            call()


#: the public constructors and functions of SPEC section 11 that take parameters (and the
#: loop of section 10): each must be where a case of the table raises
SPEC_ENTRY_POINTS = {
    "catalog.load": mm.catalog.load, "ARX.from_tf": mm.ARX.from_tf,
    "ARX.simulate": mm.ARX.simulate, "BoucWen": mm.BoucWen.__init__,
    "HysteresisARX": mm.HysteresisARX.__init__, "RLS": mm.RLS.__init__,
    "RLS.update": mm.RLS.update, "PI": mm.PI.__init__, "MRAC": mm.MRAC.__init__,
    "MPC": mm.MPC.__init__, "OneCoincidentMPC": mm.OneCoincidentMPC.__init__,
    "AdaptiveMPC": mm.AdaptiveMPC.__init__, "RelayOnOff": mm.RelayOnOff.__init__,
    "PredictiveOnOff": mm.PredictiveOnOff.__init__, "controller.step": mm.PI.step,
    "VirtualRig": mm.VirtualRig.__init__, "VirtualRig.step": mm.VirtualRig.step,
    "prbs": mm.prbs, "fit_arx": mm.fit_arx, "simulate": mm.simulate,
    "RealtimeLoop": RealtimeLoop.__init__, "RealtimeLoop.run": RealtimeLoop.run,
}


def _raised_in(call):
    """The code of the package function a case's ValueError came from (its outermost frame)."""
    import traceback

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            call()
    except ValueError as exc:
        for frame, _ in traceback.walk_tb(exc.__traceback__):
            if frame.f_globals.get("__name__", "").startswith("mpc_muscle"):
                return frame.f_code
    return None


def test_table_covers_every_spec_entry_point():
    raised_in = {_raised_in(call) for _, call, _ in CASES}
    missing = [name for name, fn in SPEC_ENTRY_POINTS.items()
               if getattr(fn, "__func__", fn).__code__ not in raised_in]
    assert not missing, f"no bad-input case raises in {missing}"


# -- issue 23, item 15: physical ranges a unit slip leaves (grams, milliseconds) ---------------
def _blocking_load_kg(supply_pressure=0.27):
    """The largest load the rig's muscle lifts at ``supply_pressure`` [kg], from its force model.

    ``p S(L0) = m g + F_wire`` at the natural length (Eq. 4.8 / 4.11, ``S = -dV/dL``).
    """
    from mpc_muscle.muscle import G, volume_and_area

    P = mm.rig.RigParameters.load()
    _, S = volume_and_area(P.L0, P.geometry)
    return (supply_pressure * S - P.wire_tension) / G


def test_a_load_in_grams_is_refused_with_the_muscles_range():
    # VirtualRig(load_kg=3500) raised "math domain error" from volumes.py; load_kg=100 was
    # accepted and rested at -21.85 mm (on the stretch stop)
    n = _blocking_load_kg()
    assert 30.0 < n < 50.0                      # the Table 6.2 muscle at 0.27 MPa: ~38.6 kg
    with pytest.raises(ValueError, match=rf"load_kg \[kg\] must be within 0 \.\. {n:.4g} kg \(the "
                       r"muscle's blocking force at supply pressure\): got 3500 - grams\?"):
        mm.VirtualRig(load_kg=3500)
    with pytest.raises(ValueError, match=r"load_kg \[kg\] must be within 0 \.\. .* got 100"):
        mm.VirtualRig(load_kg=100)
    with pytest.raises(ValueError, match=r"load_kg \[kg\] must be within 0 \.\. .* got 3500"):
        mm.VirtualRig().set_load(3500)
    # the limit follows the supply pressure
    low = _blocking_load_kg(0.1)
    with pytest.raises(ValueError, match=rf"within 0 \.\. {low:.4g} kg"):
        mm.VirtualRig(load_kg=low + 0.5, supply_pressure=0.1)
    for kg in (0.0, 3.5, 10.0, n - 0.01):       # the thesis's loads go to 10 kg
        assert mm.VirtualRig(load_kg=kg, physics="python").load_kg == kg


@pytest.mark.parametrize(("Ts", "hint"), [(100.0, " - milliseconds?"), (2.0, ""), (1e-4, "")])
def test_a_sampling_period_outside_the_rigs_range_is_refused(Ts, hint):
    # VirtualRig(Ts=100) (meant as ms) was accepted
    with pytest.raises(ValueError, match=r"Ts \[s\] must be within 0\.001 \.\. 1 s \(the rig "
                       rf"integrates 1 ms substeps\): got {Ts:g}{hint}"):
        mm.VirtualRig(Ts=Ts)
    assert mm.VirtualRig(Ts=0.001, physics="python").Ts == 0.001
    assert mm.VirtualRig(Ts=1.0, physics="python").Ts == 1.0

"""Rig calibration by simulation error (issue "calibration", item 2; SPEC section 12).

The logs come from the default virtual rig itself (sensor noise on, seeded), driven open loop by
random voltage levels held 1 s; the fits start from parameters perturbed by +-30 % and must come
back within 5 % (the issue's figure). Parameters without effect on a log must be reported, not
invented.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import fields, replace
from types import SimpleNamespace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.cli import main
from mpc_muscle.ident.logs import Log
from mpc_muscle.references import random_levels
from mpc_muscle.rig import (
    Calibration,
    LogSettings,
    RigParameters,
    VirtualRig,
    calibrate,
    default_parameters,
    simulate_log,
)

#: recovery tolerance of the issue: perturbed +-30 %, recovered within 5 %
RECOVERY_RTOL = 0.05
PRIOR = RigParameters.load()
#: the rig the residual-check and collinearity tests were designed on: the shipped one with a
#: 4.26 V valve dead band and 0.1 mm potentiometer noise (the shipped rig since issue 24's
#: search has 2.13 V). Their premises are about the method, not about the shipped rig: a
#: left-out parameter's model error must stand well above the sensor noise (with 0.3 mm a 30 %
#: k_stretch error gives lag-1 0.30, not > 0.5), and cd and the areas act as products only
#: while the valve orifice rarely limits the flow (with the lower dead band the random levels
#: spend more time half open, where the series orifice makes them not exactly collinear)
CHECK_RIG = replace(PRIOR, dead_band=4.26, pot_noise=0.1)


def rig_log(n: int = 300, *, load_kg: float = 0.0, seed: int = 1, level_seed: int = 3,
            params: RigParameters | None = None, source: str = "sim") -> Log:
    """Open-loop log of the rig with sensor noise: random levels in [-10, 10] V held 1 s."""
    u = random_levels(n, -10.0, 10.0, hold=10, seed=level_seed)
    rig = VirtualRig(load_kg=load_kg, Ts=0.1, seed=seed, params=params)
    m = rig.reset()
    y, p = [m.displacement], [m.pressure]
    for v in u[:-1]:
        m = rig.step(v)
        y.append(m.displacement)
        p.append(m.pressure)
    return Log(t=np.arange(n) * 0.1, Ts=0.1,
               channels={"command": u, "displacement": np.array(y), "pressure": np.array(p)},
               meta={"load_kg": load_kg, "valves": "proportional", "supply_pressure": 0.27},
               source=source)


def perturbed(names, factors=(1.3, 0.7)):
    """Start values: the default rig's, alternately +30 % and -30 %."""
    return {n: getattr(PRIOR, n) * factors[i % len(factors)] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def log_no_load() -> Log:
    # 60 s: on the calibrated (slower) rig 30 s of 1 s levels excite the friction too little
    # (friction_f1 standard error 7.7 %, 6.3 % off); 60 s give 1.5 %
    return rig_log(600)


@pytest.fixture(scope="module")
def four_parameter_fit(log_no_load) -> Calibration:
    names = ["supply_area", "discharge_area", "k_contract", "friction_f1"]
    return calibrate([log_no_load], names, x0=perturbed(names))


def test_recovers_four_perturbed_parameters_within_5_percent(four_parameter_fit):
    cal = four_parameter_fit
    assert cal.non_identifiable == {}
    assert cal.converged
    for name, value in cal.parameters.items():
        true = getattr(PRIOR, name)
        assert abs(value / true - 1) < RECOVERY_RTOL, (name, value, true)
        se = cal.std_errors[name]
        assert 0 < se < 0.02 * true, (name, se)
        assert cal.prior.__getattribute__(name) != pytest.approx(true, rel=0.2)
    assert cal.fit_percent["displacement"] > 99.0
    assert cal.fit_percent["pressure"] > 97.0
    assert cal.prior_fit_percent[0]["displacement"] < 90.0
    assert cal.rig_parameters.supply_area == cal.parameters["supply_area"]
    # fields not calibrated stay at the prior
    assert cal.rig_parameters.compliance == PRIOR.compliance


def test_summary_and_dict_name_every_parameter(four_parameter_fit):
    text = four_parameter_fit.summary()
    d = four_parameter_fit.to_dict()
    for name in four_parameter_fit.parameters:
        assert name in text
        assert d["std_errors"][name] > 0
    assert "displacement" in text
    assert "pressure" in text
    json.dumps(d)


def test_save_round_trip_rebuilds_the_calibrated_rig(four_parameter_fit, tmp_path, log_no_load):
    cal = four_parameter_fit
    path = cal.save(tmp_path / "virtual-rig.toml")
    loaded = RigParameters.load(path)
    assert loaded == cal.rig_parameters
    assert "calibrated from 1 log:" in path.read_text()
    rig = VirtualRig(params=loaded)
    settings = LogSettings.of(log_no_load)
    assert (rig.load_kg, rig.Ts, rig.valves_kind) == (settings.load_kg, settings.Ts,
                                                      settings.valves)
    np.testing.assert_array_equal(simulate_log(log_no_load, loaded)["displacement"],
                                  cal.predict(0)["displacement"])
    assert cal.rig.params == loaded


def test_simulated_log_is_the_noise_free_rig_state(log_no_load):
    """The prediction equals the true state of a rig with noise (same physics)."""
    pred = simulate_log(log_no_load, PRIOR)
    rig = VirtualRig(Ts=0.1, seed=7)
    rig.reset()
    u = log_no_load.channels["command"]
    for k in range(40):
        rig.step(u[k])
        assert pred["displacement"][k + 1] == rig.state.displacement
        assert pred["pressure"][k + 1] == rig.state.pressure


@pytest.mark.parametrize("idle", ["onoff_area", "hanger_stiffness"])
def test_parameter_without_effect_is_reported_not_invented(log_no_load, idle):
    """No effect on a proportional-valve log without load: it keeps its start value.

    The On/Off valves are not used; the hanger carries no load (the load DOF is absent).
    """
    start = {"supply_area": PRIOR.supply_area * 1.3, idle: getattr(PRIOR, idle) * 1.3}
    cal = calibrate(log_no_load, ["supply_area", idle], x0=start)
    assert set(cal.non_identifiable) == {idle}
    assert "no effect" in cal.non_identifiable[idle]
    assert cal.parameters[idle] == start[idle]
    assert getattr(cal.rig_parameters, idle) == start[idle]
    assert math.isnan(cal.std_errors[idle])
    assert abs(cal.parameters["supply_area"] / PRIOR.supply_area - 1) < RECOVERY_RTOL
    assert "not identifiable" in cal.summary()
    assert "not identifiable" in cal.notes()[idle]


def test_collinear_parameters_keep_one_at_the_prior():
    """cd and the three areas (two lines, the valve orifice) act only as the products cd * area:
    one is reported."""
    names = ["supply_area", "discharge_area", "valve_area", "cd"]
    start = perturbed(names)
    cal = calibrate(rig_log(200, params=CHECK_RIG), names, VirtualRig(params=CHECK_RIG),
                    x0=start)
    (name, reason), = cal.non_identifiable.items()
    assert "collinear" in reason
    assert cal.parameters[name] == start[name]
    p = cal.rig_parameters
    assert p.cd * p.supply_area == pytest.approx(PRIOR.cd * PRIOR.supply_area, rel=0.01)
    assert p.cd * p.discharge_area == pytest.approx(PRIOR.cd * PRIOR.discharge_area, rel=0.01)


@pytest.mark.slow
def test_recovers_six_parameters_from_two_loads():
    logs = [rig_log(400, source="no load"), rig_log(400, load_kg=3.5, seed=2, level_seed=4,
                                                    source="3.5 kg")]
    names = ["supply_area", "discharge_area", "dead_band", "k_contract", "friction_f1",
             "friction_f0"]
    cal = calibrate(logs, names, x0=perturbed(names))
    assert cal.non_identifiable == {}
    for name, value in cal.parameters.items():
        assert abs(value / getattr(PRIOR, name) - 1) < RECOVERY_RTOL, (name, value)
    assert cal.settings[1].load_kg == 3.5


def test_insensitive_mass_is_reported_not_invented(log_no_load):
    """The moving mass barely shows at Ts = 0.1 s (se > 100 %): reported, kept at its start."""
    cal = calibrate(log_no_load, ["k_contract", "moving_mass"],
                    x0={"moving_mass": 0.39, "k_contract": 0.6})
    assert set(cal.non_identifiable) == {"moving_mass"}
    reason = cal.non_identifiable["moving_mass"]
    assert "standard error" in reason or "bound" in reason
    assert cal.parameters["moving_mass"] == 0.39
    assert cal.rig_parameters.moving_mass == 0.39
    assert abs(cal.parameters["k_contract"] / PRIOR.k_contract - 1) < RECOVERY_RTOL


def test_default_parameters_follow_the_valves(log_no_load):
    names = default_parameters([log_no_load])
    assert {"supply_area", "discharge_area", "dead_band", "k_contract"} <= set(names)
    assert "onoff_area" not in names
    onoff = replace(log_no_load, meta={**log_no_load.meta, "valves": "onoff"})
    assert "onoff_area" in default_parameters([onoff])
    assert all(n in {f.name for f in fields(RigParameters)} for n in names)


def _run_like(log: Log, **columns) -> SimpleNamespace:
    """A project run (duck-typed) of ``log`` with some columns replaced."""
    cols = {"t": log.t, "command": log.channels["command"],
            "measured": log.channels["displacement"], **columns}
    return SimpleNamespace(**cols, config={"Ts": 0.1})


def _nan_displacement(log):
    y = log.channels["displacement"].copy()
    y[57] = np.nan
    return _run_like(log, measured=y)


def _nan_command(log):
    u = log.channels["command"].copy()
    u[12] = np.nan
    return _run_like(log, command=u)


def _gap(log):
    t = np.arange(len(log)) * 0.1
    t[100:] += 0.5
    return _run_like(log, t=t)


def _jitter(log):
    t = np.arange(len(log)) * 0.1
    t[150] += 0.03
    return _run_like(log, t=t)


def _short(log):
    return Log(t=log.t[:30], Ts=0.1, channels={k: v[:30] for k, v in log.channels.items()},
               meta=log.meta, source="short.csv")


@pytest.mark.parametrize(("make", "kwargs", "match"), [
    (None, {"parameters": ["k_contract", "not_a_field"]}, "'not_a_field' is not a RigParam"),
    (None, {"parameters": ["k_contract", "k_contract"]}, "k_contract"),
    (None, {"parameters": ["k_contract"], "bounds": {"k_contract": (0.1, 0.3)}},
     r"bounds\['k_contract'\].*do not contain"),
    (None, {"parameters": ["k_contract"], "bounds": {"compliance": (1, 9)}}, "compliance"),
    (None, {"parameters": ["cd"], "bounds": {"cd": (0.3, 1.5)}}, "cd"),
    (None, {"parameters": ["t_k"]}, "'t_k' starts at 0"),
    (None, {"parameters": ["k_contract"], "x0": {"nope": 1.0}}, "'nope'"),
    (None, {"parameters": ["k_contract"], "weights": {"pressure": -1.0}}, "pressure"),
    (None, {"parameters": ["k_contract"], "weights": {"pressur": 0.0}}, "unknown channels.*pressur"),
    (None, {"parameters": ["k_contract"], "method": "ipopt"}, "method"),
    (_nan_displacement, {"parameters": ["k_contract"]}, r"logs\[0\].*'measured.*sample 57"),
    (_nan_command, {"parameters": ["k_contract"]}, r"logs\[0\].*'command.*sample 12"),
    (_gap, {"parameters": ["k_contract"]}, r"logs\[0\].*'t \[s\]'.*gap"),
    (_jitter, {"parameters": ["k_contract"]}, r"logs\[0\].*'t \[s\]'"),
    (_short, {"parameters": ["k_contract", "friction_f1", "compliance", "supply_area"]},
     "short.csv.*too short"),
])
def test_bad_input_raises_naming_it(log_no_load, make, kwargs, match):
    log = log_no_load if make is None else make(log_no_load)
    with pytest.raises(ValueError, match=match):
        calibrate([log], **kwargs)


def test_calibrate_is_in_the_public_api():
    assert mm.rig.calibrate is calibrate
    assert mm.rig.Calibration is Calibration


def test_cli_calibrate_writes_toml_json_figure(tmp_path, capsys):
    """A closed-loop PI run saved with Run.save is a log; the CLI calibrates from it."""
    true = replace(PRIOR, k_contract=0.5, friction_f1=50.0)
    rig = VirtualRig(load_kg=0.0, Ts=0.1, seed=3, params=true)
    ctrl = mm.PI(kp=0.05, ki=0.1, Ts=0.1)
    ref = np.repeat(random_levels(30, 20.0, 120.0, hold=1, seed=5), 10)
    run = mm.simulate(rig, ctrl, ref, 30.0)
    csv_path, _ = run.save(tmp_path / "pi-run")
    code = main(["calibrate", str(csv_path), "--out", str(tmp_path / "cal"),
                 "--parameters", "k_contract,friction_f1"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "k_contract" in out
    assert "friction_f1" in out
    d = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert d["parameters"]["k_contract"] == pytest.approx(0.5, rel=RECOVERY_RTOL)
    assert d["parameters"]["friction_f1"] == pytest.approx(50.0, rel=RECOVERY_RTOL)
    params = RigParameters.load(tmp_path / "cal" / "virtual-rig.toml")
    assert params.k_contract == d["parameters"]["k_contract"]
    assert (tmp_path / "cal" / "calibration.png").stat().st_size > 10_000


def _write_csv(log: Log, path):
    rows = ["t [s],u [V],l [mm],p [MPa]"]
    rows += [",".join(repr(float(v)) for v in row) for row in zip(
        log.t, log.channels["command"], log.channels["displacement"], log.channels["pressure"], strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(("which", "parameters", "match"), [
    ("missing.csv", "k_contract", "missing.csv"),
    ("log.csv", "k_contract,not_a_field", "'not_a_field' is not a RigParameters field"),
])
def test_cli_calibrate_bad_input_exits_2(tmp_path, capsys, log_no_load, which, parameters,
                                         match):
    _write_csv(log_no_load, tmp_path / "log.csv")
    code = main(["calibrate", str(tmp_path / which), "--out", str(tmp_path / "cal"),
                 "--parameters", parameters])
    assert code == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "cal").exists()


@pytest.mark.parametrize("names", [["k_contract", "friction_f1"], ["onoff_area"]])
def test_each_candidate_replays_each_log_once(monkeypatch, names):
    """Issue 25.8: the cost was ``residual(z) @ residual(z)`` and the result replayed the prior and
    the calibrated rig again; every parameter vector must replay each log exactly once, and
    ``nfev`` count those replays (``onoff_area`` has no effect: the fit-nothing path)."""
    import mpc_muscle.rig.calibration as calibration_module
    import mpc_muscle.rig.simulation_error as simulation_error

    logs = [rig_log(100, source="a"), rig_log(100, load_kg=3.5, seed=2, source="b")]
    seen: dict[tuple[str, str], int] = {}
    real = simulation_error.simulate_log

    def counting(log, params, settings=None, rig=None):
        key = (log.source, repr(params))
        seen[key] = seen.get(key, 0) + 1
        return real(log, params, settings, rig)

    monkeypatch.setattr(simulation_error, "simulate_log", counting)
    monkeypatch.setattr(calibration_module, "simulate_log", counting)
    cal = calibrate(logs, names)
    replayed_twice = {k: n for k, n in seen.items() if n > 1}
    assert not replayed_twice, f"{len(replayed_twice)} candidates replayed more than once"
    assert sum(seen.values()) == len(logs) * cal.nfev


# --- intervals and residual checks (issue 26 item 5) ----------------------------------------

#: The default set of a proportional-valve log (the issue's CLI run).
DEFAULT_SET = ["supply_area", "discharge_area", "dead_band", "k_contract", "friction_f1",
               "compliance"]


def hidden_rig(seed: int, names=DEFAULT_SET, spread: float = 0.3) -> RigParameters:
    """The default rig with ``names`` drawn log-uniform within +-``spread`` (seeded)."""
    rng = np.random.default_rng(seed)
    return replace(PRIOR, **{n: getattr(PRIOR, n) * float(np.exp(rng.uniform(-spread, spread)))
                             for n in names})


def white_noise_se(cal: Calibration, log: Log, prior: RigParameters = PRIOR) -> dict[str, float]:
    """The former standard errors: white-noise sandwich at the estimate (one variance per
    log and channel)."""
    from mpc_muscle.rig.simulation_error import SimulationError, parameter_bounds

    names = list(cal.parameters)
    lo, hi = parameter_bounds(names, prior, None)
    prob = SimulationError([log], [LogSettings.of(log)], prior, names, lo, hi, {})
    x = np.array([cal.parameters[n] for n in names])
    z = prob.to_z(x)
    J = prob.jacobian(z, range(len(names)))
    return dict(zip(names, x * np.sqrt(np.diag(prob.covariance(z, J))), strict=True))


@pytest.fixture(scope="module")
def left_out_fit():
    """k_stretch +30 % on the rig, not calibrated: residuals autocorrelated (lag-1 ~0.8)."""
    true = replace(CHECK_RIG, k_stretch=CHECK_RIG.k_stretch * 1.3)
    log = rig_log(300, load_kg=3.5, params=true)
    with pytest.warns(mm.exceptions.CalibrationWarning, match="displacement: autocorrelated"):
        cal = calibrate(log, ["supply_area", "discharge_area", "k_contract", "friction_f1"],
                        VirtualRig(params=CHECK_RIG))
    return cal, log, true


def test_parameter_left_out_warns_and_a_correct_fit_does_not(left_out_fit, four_parameter_fit):
    cal, _, _ = left_out_fit
    (text,) = cal.warnings
    assert "Ljung-Box" in text
    assert "displacement" in text
    assert "WARNING (CalibrationWarning)" in cal.summary()
    disp = next(c for c in cal.checks if c.channel == "displacement")
    assert disp.lag1 > 0.5
    assert disp.p_value < 1e-3
    # the correct model of the same kind of log: white residuals at the noise floor
    assert four_parameter_fit.warnings == ()
    for c in four_parameter_fit.checks:
        assert c.problems == [], c
        assert 1 / 1.5 < c.rms / c.noise < 1.5
    true = replace(PRIOR, **{n: getattr(PRIOR, n) * 1.1 for n in ["k_contract", "friction_f1"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", mm.exceptions.CalibrationWarning)
        ok = calibrate(rig_log(300, load_kg=3.5, params=true), ["k_contract", "friction_f1"])
    assert ok.warnings == ()


def test_interval_widens_with_autocorrelated_residuals_and_holds(left_out_fit):
    """The mechanism: the old white-noise 95 % interval of discharge_area misses the truth; the
    profile interval with the autocorrelation-scaled threshold is wider and holds it. (With a
    parameter left out the model's best fit is not the truth: other intervals miss, which is
    what the warning says.)"""
    cal, log, true = left_out_fit
    old = white_noise_se(cal, log, CHECK_RIG)
    name = "discharge_area"
    v, t = cal.parameters[name], getattr(true, name)
    lo, hi = cal.intervals[name]
    assert abs(v - t) > 1.96 * old[name]  # the old interval misses
    assert lo <= t <= hi
    assert hi - lo > 2 * 1.96 * old[name] * 1.2
    for n, (a, b) in cal.intervals.items():
        assert a < cal.parameters[n] < b
        assert b - a >= 2 * 1.96 * old[n] * 0.9  # never narrower than the white-noise one


def test_intervals_in_summary_json_and_toml(four_parameter_fit, tmp_path):
    cal = four_parameter_fit
    d = cal.to_dict()
    json.dumps(d)
    assert d["level"] == 0.95
    assert d["warnings"] == []
    text = cal.summary()
    assert "95 % interval" in text
    notes = cal.notes()
    for name, v in cal.parameters.items():
        lo, hi = d["intervals"][name]
        assert lo < v < hi
        assert f"[{lo:.5g}, {hi:.5g}]" in text
        assert f"95 % interval [{lo:.6g}, {hi:.6g}]" in notes[name]
        assert abs(lo / getattr(PRIOR, name) - 1) < 0.05  # the fit is good: so is the interval
    assert len(d["residual_checks"]) == 2
    path = cal.save(tmp_path / "rig.toml")
    assert "95 % interval" in path.read_text()


@pytest.mark.slow
def test_intervals_cover_the_truth_on_hidden_rigs():
    """Coverage: 20 hidden rigs (the six default parameters each +-30 %, seeded), one 30 s log
    at 3.5 kg each (the issue's case); >= 90 % of the 120 true values inside the 95 % intervals."""
    inside, total, warned = 0, 0, 0
    for seed in range(20):
        true = hidden_rig(seed)
        log = rig_log(300, load_kg=3.5, seed=seed, level_seed=100 + seed, params=true)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cal = calibrate(log, DEFAULT_SET)
        warned += bool(caught)
        for name in DEFAULT_SET:
            lo, hi = cal.intervals[name]
            inside += bool(lo <= getattr(true, name) <= hi)
            total += 1
    assert total == 120
    assert inside >= 0.9 * total, f"{inside} of {total} inside, {warned} rigs warned"


@pytest.mark.slow
def test_intervals_cover_the_truth_on_hidden_rigs_from_two_records():
    """The record workflow (issue 26 item 5, a new user's trial): per hidden rig two records,
    0 and 3.5 kg, with one seed (the same sensor noise in both: ``mm.record`` /
    ``mpc-muscle record --seed``); >= 90 % of the 120 true values inside the 95 % intervals.
    Measured: 111 of 120 with the noise shared across the logs counted."""
    inside, total = 0, 0
    for seed in range(20):
        true = hidden_rig(seed)
        u = random_levels(300, -10.0, 10.0, hold=10, seed=100 + seed)
        logs = [mm.ident.read_log(mm.record(VirtualRig(load_kg=kg, Ts=0.1, seed=seed,
                                                       params=true), u, seed=seed))
                for kg in (0.0, 3.5)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", mm.exceptions.CalibrationWarning)
            cal = calibrate(logs, DEFAULT_SET)
        assert any("same sensor noise" in w for w in cal.warnings)
        for name in DEFAULT_SET:
            lo, hi = cal.intervals[name]
            inside += bool(lo <= getattr(true, name) <= hi)
            total += 1
    assert total == 120
    assert inside >= 0.9 * total, f"{inside} of {total} inside"

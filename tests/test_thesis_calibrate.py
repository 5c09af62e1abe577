"""The twin calibration against the scorecard (mpc_muscle.thesis.calibrate, issue 24 item 3)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.thesis import Free, Target, calibrate_twin, tension_report
from mpc_muscle.thesis.calibrate import main
from mpc_muscle.thesis.calibration_targets import (
    CAP,
    DEFAULT_TARGETS,
    measure_targets,
    residual,
    solve_k_contract,
)

#: the hidden rig: the shipped one with three free parameters changed by known factors
HIDDEN = {"supply_area": 1.3, "damping": 0.7, "friction_f1": 1.4}
#: targets the hidden rig's values are read from: smooth rows (the closed-loop errors change
#: by a few % with any change of the rig, see calibrate_twin's seed, so they stay out here)
HIDDEN_ROWS = ("fig4.4-step-settling", "eq4.17-g1-time-constant", "eq5.49-g3-time-constant",
               "eq5.49-g3-dc-gain", "5.2.1-contraction-faster", "fig4.8-loop-width",
               "eq3.3-contraction")
HIDDEN_BUDGET = 40
RECOVERY_REL = 0.05     # each hidden parameter within 5 % (measured: 0.4 %, 0.8 %, 0.9 %)
COST_DROP = 100.0       # the cost falls at least 100-fold (measured: 2.78 -> 0.003)


@pytest.fixture(scope="module")
def hidden():
    """Calibrate from the shipped rig towards the hidden rig's values of HIDDEN_ROWS."""
    P = mm.RigParameters.load()
    changed = dataclasses.replace(P, **{k: getattr(P, k) * f for k, f in HIDDEN.items()})
    H = solve_k_contract(changed)          # the contraction row met as in the calibration
    values = measure_targets(HIDDEN_ROWS, H)
    cal = calibrate_twin(tuple(HIDDEN), targets=values, max_evaluations=HIDDEN_BUDGET)
    return H, values, cal


# the hidden-rig calibration takes ~30 s on 2 cores: slow (.ci/run runs it)
@pytest.mark.slow
def test_a_hidden_rig_is_recovered(hidden):
    H, values, cal = hidden
    for name in HIDDEN:
        assert cal.values[name] == pytest.approx(getattr(H, name), rel=RECOVERY_REL), name
        # the start was off by the hidden factor
        assert abs(cal.prior_values[name] / getattr(H, name) - 1.0) > 0.2
    assert cal.values["k_contract"] == pytest.approx(H.k_contract, rel=RECOVERY_REL)
    assert cal.prior_cost > COST_DROP * cal.cost, (cal.prior_cost, cal.cost)
    assert cal.evaluations <= HIDDEN_BUDGET
    # the result's values are the rows' values on the returned rig (the scorecard's own)
    again = measure_targets(HIDDEN_ROWS, cal.parameters)
    assert again == pytest.approx(cal.after)
    assert set(cal.after) == set(values)


# the hidden-rig calibration takes ~30 s on 2 cores: slow (.ci/run runs it)
@pytest.mark.slow
def test_calibration_saves_a_rig_file_and_reports(hidden, tmp_path):
    _, _, cal = hidden
    path = cal.save(tmp_path / "rig.toml")
    assert mm.RigParameters.load(path) == cal.parameters
    text = path.read_text()
    assert text.count("calibrated (mpc_muscle.thesis.calibrate_twin: weighted fit of 7") == 3
    assert "tuned (brentq within mpc_muscle.thesis.calibrate_twin" in text
    report = cal.report()
    for name in (*HIDDEN, *HIDDEN_ROWS, "Tension at the optimum"):
        assert name in report


def test_b_the_tension_report_finds_a_planted_conflict():
    # two targets on one row with contradicting values (G4's time constant 1 s and 3 s; the
    # rig's is 1.8 s), and a third agreeing with the first
    targets = (Target("eq5.55-g4-time-constant", value=1.0, name="g4 fast"),
               Target("eq5.55-g4-time-constant", value=3.0, name="g4 slow"),
               Target("eq5.55-g4-time-constant", value=1.2, name="g4 fast too"))
    ten = tension_report(None, targets, ("onoff_area", "compliance"))
    c = {(a, b): v for a, b, v in ten.pairs()}
    assert c[("g4 fast", "g4 slow")] < -0.9
    assert c[("g4 slow", "g4 fast too")] < -0.9
    assert c[("g4 fast", "g4 fast too")] > 0.9
    assert {(a, b) for a, b, _ in ten.conflicts()} == {("g4 fast", "g4 slow"),
                                                       ("g4 slow", "g4 fast too")}
    assert ten.jacobian.shape == (3, 2)
    assert ten.evaluations == 4
    # "g4 slow" is outside x1.5 (1.8 / 3); the open On/Off path speeds it up, so it wants
    # onoff_area down, and "g4 fast" pays for that
    out = {o.target: o for o in ten.outside()}
    assert out["g4 slow"].parameter == "onoff_area"
    assert out["g4 slow"].direction == "down"
    assert out["g4 slow"].held_by in ("g4 fast", "g4 fast too")


def test_the_default_targets_state_the_rows_claims():
    """A finding's hinge threshold is its scorecard row's claim (they cannot drift apart)."""
    for t in DEFAULT_TARGETS:
        if not t.hinge:
            continue
        claim = mm.thesis.row(t.row).effective_claim
        inside, outside = (t.goal * 1.01, t.goal / 1.01) if t.hinge == "above" else \
            (t.goal / 1.01, t.goal * 1.01)
        assert claim.holds(inside), t.row
        assert not claim.holds(outside), t.row
        assert t.error(inside) < 1.0 < t.error(outside)


def test_the_residual_rule():
    assert residual(1.5 * 2.0, 2.0) == pytest.approx(1.0)          # x1.5: the band's edge
    assert residual(2.0 / 1.5, 2.0) == pytest.approx(-1.0)
    assert residual(0.05, 0.05, "above") == pytest.approx(1.0)      # at the claim's threshold
    assert residual(0.055, 0.05, "above") == pytest.approx(0.0)     # 10 % to spare
    assert residual(0.05, 0.05, "below") == pytest.approx(1.0)
    assert residual(0.0, 0.05, "below") == 0.0
    assert residual(-1.0, 0.05, "above") == CAP                     # a log cannot take it
    assert residual(math.nan, 1.0) == CAP
    assert residual(1e9, 1.0) == CAP


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"parameters": ("supply_aera",)}, r"unknown rig parameter 'supply_aera'.*supply_area"),
    ({"parameters": (Free("damping", 1.0, 2.0),)},
     r"parameters\['damping'\]: the prior value 0.8 is outside the bounds 1 .. 2"),
    ({"parameters": ("damping", "damping")}, "names a parameter twice"),
    ({"parameters": ("bw_travel", "bw_beta")}, "bw_travel scales bw_beta and bw_gamma"),
    ({"parameters": "damping"}, "parameters must be a non-empty sequence"),
    ({"parameters": ("dead_band", "damping"), "max_evaluations": 2},
     r"max_evaluations must be an integer >= 3 \(the initial simplex"),
    ({"targets": {"table5.2-pj": 1.0}}, "unknown row 'table5.2-pj'"),
    ({"targets": ()}, "targets must not be empty"),
    ({"seed": (1, 1)}, "seed must be an int or a non-empty sequence of distinct ints"),
    ({"quick": 1}, "quick must be a bool"),
    ({"jacobian_step": -0.1}, "jacobian_step"),
])
def test_c_bad_input_is_a_value_error_naming_it(kwargs, match):
    with pytest.raises(ValueError, match=match):
        calibrate_twin(**kwargs)


def test_bad_bounds_and_targets_are_value_errors():
    with pytest.raises(ValueError, match=r"parameters\['damping'\]: bounds must be finite with "
                                         r"0 < lo < hi"):
        Free("damping", 2.0, 1.0)
    with pytest.raises(ValueError, match=r"targets\['table5.2-pi'\].weight must be a finite "
                                         r"number > 0"):
        Target("table5.2-pi", weight=0.0)
    with pytest.raises(ValueError, match="finding row without one thesis value: give value="):
        Target("5.2.1-contraction-faster")
    with pytest.raises(ValueError, match="give one of value, above, below"):
        Target("table5.2-pi", value=1.0, above=0.5)
    with pytest.raises(ValueError, match=r"value must be a finite number > 0"):
        Target("table5.2-pi", value=-1.0)
    with pytest.raises(ValueError, match=r"names .* appear twice"):
        calibrate_twin(targets=(Target("table5.2-pi"), Target("table5.2-pi")))
    with pytest.raises(ValueError, match="step"):
        tension_report(step=0.0)


def test_the_command_refuses_a_budget_below_the_simplex(capsys):
    assert main(["--evaluations", "3"]) == 2
    assert "max_evaluations must be an integer >= 12" in capsys.readouterr().err


@pytest.mark.slow
def test_the_command_calibrates_the_shipped_rig(tmp_path, capsys):
    out = tmp_path / "rig.toml"
    assert main(["--evaluations", "12", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Twin calibration: weighted fit of 13 scorecard targets" in text
    assert "Tension at the optimum" in text
    P = mm.RigParameters.load(out)
    assert np.isfinite(P.supply_area)
    assert P != mm.RigParameters.load()

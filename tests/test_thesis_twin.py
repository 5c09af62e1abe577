"""The default rig against what the thesis publishes (SPEC section 8; mpc_muscle.rig.thesis_targets)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.rig.thesis_targets import (
    THESIS_FIGURES,
    calibrate_to_thesis,
    identify_on_rig,
    thesis_residuals,
)

#: the areas of the rig before its first calibration (tuned to the 1.83 s settling)
PRE_CALIBRATION = {"supply_area": 5.71, "discharge_area": 5.71, "valve_area": 0.0,
                   "pot_on_load": 0.0}
#: the thesis's identification protocol (section 4.4: 12 s PRBS bit): G3's time constant and DC
#: gain within the scorecard's x1.5 ("reproduced"), the step's T_r within 30 % (issue 24)
WITHIN = 1.5


def test_g3_identified_with_the_thesis_protocol_has_g3_dynamics():
    """twin-g3 (12 s PRBS bit, +-10 V, Ts 0.1 s, ARX(2,1,1) detrended) against Eq. 5.50:
    time constant 2.39 s, DC gain 8.29 mm/V; and Fig. 4.4's T_r read as the time constant."""
    v = mm.thesis.evaluate(["eq5.49-g3-time-constant", "eq5.49-g3-dc-gain",
                            "fig4.4-step-settling"], quick=True)
    tau_g3 = -0.1 / np.log(np.max(np.abs(np.roots([1.0, -1.4406, 0.4619]))))
    assert 1 / WITHIN <= v["eq5.49-g3-time-constant"] / tau_g3 <= WITHIN, v
    assert 1 / WITHIN <= v["eq5.49-g3-dc-gain"] / THESIS_FIGURES["g3_dc_gain"] <= WITHIN, v
    assert abs(v["fig4.4-step-settling"] / THESIS_FIGURES["settling_time"] - 1.0) <= 0.30, v


def test_the_short_bit_protocol_is_not_the_thesis_protocol():
    """With 0.1-1 s bits (the earlier calibration's protocol) the DC gain overshoots G3's:
    the identification experiment is part of what the scorecard states (issue 24)."""
    short = [identify_on_rig(None, bp, orders=(2, 1, 1)) for bp in (1, 3, 10)]
    long_ = mm.thesis.evaluate(["eq5.49-g3-dc-gain"], quick=True)["eq5.49-g3-dc-gain"]
    assert np.mean([r.dc_gain for r in short]) > 1.2 * long_


def test_calibrate_to_thesis_validates_and_improves():
    with pytest.raises(ValueError, match="not RigParameters fields"):
        calibrate_to_thesis(("supply_aera",))
    with pytest.raises(ValueError, match="span must be > 1"):
        calibrate_to_thesis(("supply_area",), span=1.0)
    with pytest.raises(ValueError, match="unknown target groups"):
        thesis_residuals(None, {"g5": 1.0})
    start = dataclasses.replace(mm.RigParameters.load(), **PRE_CALIBRATION)
    w = {"g3": 1.0, "operating_point": 0.0, "g4": 0.0, "settling": 0.0, "contraction": 0.0}
    cal = calibrate_to_thesis(("supply_area",), prior=start, weights=w, max_evaluations=8)
    assert cal.cost < cal.prior_cost
    assert cal.values["supply_area"] < 5.71          # the short-bit G3 target wants less flow

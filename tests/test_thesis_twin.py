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

#: the areas of the rig before its calibration to the thesis (tuned to the 1.83 s settling)
PRE_CALIBRATION = {"supply_area": 5.71, "discharge_area": 5.71}
G3_POLE_MIN = 0.93          # issue acceptance: dominant pole >= 0.93
G3_GAIN_REL = 0.30          # DC gain within 30 % of G3's 8.29 mm/V
MOST = 8                    # "for most bit periods": at least 8 of 10


def test_arx_identified_on_the_default_rig_has_g3_dynamics():
    """ARX(2,2,1), +-10 V PRBS at Ts 0.1 s, bit periods 1-10, about the mean (before the
    calibration: 0.80-0.93 and 5.3-10.9 mm/V)."""
    rows = [identify_on_rig(None, bp) for bp in range(1, 11)]
    poles = np.array([r.pole for r in rows])
    gains = np.array([r.dc_gain for r in rows])
    good = (poles >= G3_POLE_MIN) & (np.abs(gains / THESIS_FIGURES["g3_dc_gain"] - 1.0)
                                     <= G3_GAIN_REL)
    assert good.sum() >= MOST, (poles.round(3), gains.round(2))
    assert np.all(poles < 1.0)


def test_the_previous_rig_misses_the_g3_target():
    """The residual the calibration minimised is larger on the pre-calibration areas."""
    P = mm.RigParameters.load()
    old = dataclasses.replace(P, **PRE_CALIBRATION)
    w = {"g3": 1.0, "operating_point": 0.0, "g4": 0.0, "settling": 0.0, "contraction": 0.0}
    r_new = thesis_residuals(P, w, bit_periods=(1, 5, 10))["g3"]
    r_old = thesis_residuals(old, w, bit_periods=(1, 5, 10))["g3"]
    assert r_new @ r_new < 0.25 * (r_old @ r_old)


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
    assert cal.values["supply_area"] < 5.71          # towards the calibrated 2.72 mm^2

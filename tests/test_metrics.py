"""Run and fit metrics (mpc_muscle.metrics): one definition each, re-exported where used."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle.controllers as controllers
import mpc_muscle.controllers.onoff as onoff
import mpc_muscle.ident as ident
import mpc_muscle.ident.metrics as ident_metrics
from mpc_muscle import metrics
from mpc_muscle.exceptions import IdentificationError
from mpc_muscle.valve_mode import ValveMode

S, D, K = ValveMode.SUPPLY, ValveMode.DISCHARGE, ValveMode.KEEP


def test_one_home_per_metric():
    assert ident.fit_percent is metrics.fit_percent
    assert ident_metrics.fit_percent is metrics.fit_percent
    for mod in (onoff, controllers):
        assert mod.supply_time is metrics.supply_time
        assert mod.switches is metrics.switches


def test_fit_percent_hand_computed():
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(1.5^2 * 2 + 0.5^2 * 2) = sqrt(5)
    y = np.array([1.0, 2.0, 3.0, 4.0])
    assert metrics.fit_percent(y, [1.0, 2.0, 3.0, 3.0]) == pytest.approx(100 * (1 - 5 ** -0.5))
    assert metrics.fit_percent(y, y) == 100.0
    assert metrics.fit_percent(y, np.full(4, y.mean())) == 0.0      # no better than the mean


@pytest.mark.parametrize(("y", "yhat", "match"), [
    (np.ones(3), np.ones(3), "constant"),
    ([1.0, 2.0, 3.0], [1.0, 2.0], "same length"),
    (np.ones((3, 1)), np.ones((3, 1)), "1-D"),
    ([1.0], [1.0], ">= 2"),
])
def test_fit_percent_bad_input(y, yhat, match):
    with pytest.raises(IdentificationError, match=match) as err:
        metrics.fit_percent(y, yhat)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize(("command", "mode"), [
    (0.0, K), (0.3, K), (-0.3, K), (0.31, S), (10.0, S), (-0.31, D), (-10.0, D),
    (S, S), (D, D), (K, K),
])
def test_valve_mode_of_dead_band(command, mode):
    assert metrics.VALVE_DEAD_BAND == 0.3
    assert metrics.valve_mode_of(command) is mode


@pytest.mark.parametrize(("modes", "Ts", "on", "sw"), [
    ([], 0.1, 0.0, 0),
    ([S, S, K, D, D, S], 0.1, 0.3, 3),
    (["supply", 10.0, 0.0, -10.0], 0.2, 0.4, 2),
])
def test_valve_metrics_by_hand(modes, Ts, on, sw):
    assert metrics.supply_time(modes, Ts) == pytest.approx(on)
    assert metrics.switches(modes) == sw
    assert metrics.switches(modes, initial=D) == sw + (len(modes) > 0 and
                                                       ValveMode.coerce(modes[0]) is not D)

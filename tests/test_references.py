"""The package against the frozen references of tests/reference/ (how made: README.md there).

The MPC's certified commands against quadprog's sparse-QP closed loop (soft output and rate
bounds, three models); the On/Off search's optimum against brute force over all 3^P sequences
at horizons 9-10, beyond what the default suite can enumerate live.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REFERENCE_DIR, RTOL_ONOFF_COST, TOL_CERTIFIED

import mpc_muscle as mm
from mpc_muscle.controllers.onoff import MODE_ORDER, PredictiveOnOff

MPC_CASES = [  # the settings make_references.py used (kept beside the data they produced)
    dict(na=2, nb=1, nk=1, Hp=10, Hu=5, Q=1.0, R=0.1, du_min=-1.5, du_max=1.5, y_max=60.0),
    dict(na=2, nb=2, nk=1, Hp=20, Hu=3, Q=1.0, R=0.05, du_min=-2.0, du_max=2.0, y_min=5.0,
         y_max=45.0),
    dict(na=3, nb=1, nk=2, Hp=15, Hu=15, Q=1.0, R=0.2, du_min=-3.0, du_max=1.0, y_min=-2.0),
]


@pytest.fixture(scope="module")
def mpc_ref():
    return np.load(REFERENCE_DIR / "mpc_soft_rate_closed_loop.npz")


@pytest.fixture(scope="module")
def onoff_ref():
    return np.load(REFERENCE_DIR / "onoff_brute_force_long_horizon.npz")


@pytest.mark.parametrize("solver", ["osqp", "qpsolvers:daqp"])
@pytest.mark.parametrize("i", range(len(MPC_CASES)))
def test_mpc_commands_equal_the_sparse_quadprog_closed_loop(mpc_ref, i, solver):
    c = dict(MPC_CASES[i])
    na, nb, nk, Hp = c.pop("na"), c.pop("nb"), c.pop("nk"), c["Hp"]
    m = mm.ARX.from_theta(mpc_ref[f"case{i}_theta"], na, nb, nk, 0.1)
    ctrl = mm.MPC(m, solver=solver, **c)
    y, u, r = mpc_ref[f"case{i}_y"], mpc_ref[f"case{i}_u"], mpc_ref[f"case{i}_r"]
    n_active = 0
    for k in range(y.size):
        preview = r[np.minimum(np.arange(k, k + Hp), r.size - 1)]
        uk = ctrl.step(float(y[k]), preview)
        assert uk == pytest.approx(u[k], abs=TOL_CERTIFIED), (k, ctrl.info)
        n_active += bool(ctrl.info.active)
    assert n_active >= 5   # the bounds were active: the reference tests the constrained QP


def test_onoff_optimum_equals_brute_force_at_long_horizons(onoff_ref):
    n = int(onoff_ref["n_cases"])
    assert n == 8
    for i in range(n):
        na, nb, nk, hybrid, P, prev = (int(v) for v in onoff_ref[f"case{i}_structure"])
        arx = mm.ARX.from_theta(onoff_ref[f"case{i}_theta"], na, nb, nk, 0.1)
        model = arx
        if hybrid:
            alpha, A, beta, gamma = onoff_ref[f"case{i}_bw"]
            model = mm.HysteresisARX(arx, mm.BoucWen(A=A, beta=beta, gamma=gamma, n=1),
                                     alpha=alpha)
        sw, sup = onoff_ref[f"case{i}_penalties"]
        best = float(onoff_ref[f"case{i}_best_cost"])
        for method in ("bnb", "auto"):
            ctrl = PredictiveOnOff(model, P, str(onoff_ref[f"case{i}_keep"]), method,
                                   switch_penalty=sw, supply_penalty=sup)
            _seq, J, _ = ctrl.solve(onoff_ref[f"case{i}_x"], onoff_ref[f"case{i}_r"],
                                   MODE_ORDER[prev])
            assert J == pytest.approx(best, rel=RTOL_ONOFF_COST, abs=RTOL_ONOFF_COST), (i, method)

"""MPC with rate limits and soft output bounds against an independent sparse QP (quadprog).

Regression for the right-answers issue, item 3: in 8 of 60 random cases OSQP stopped at
max_iter / solved_inaccurate and the fallback applied the saturated unconstrained move,
ignoring rate and output bounds (up to 12.45 V off the optimum). Now an OSQP answer is
accepted only with a duality-gap certificate, else the same QP is solved exactly by DAQP.

The reference is the sparse formulation of ``test_mpc.sparse_move`` (outputs, moves and the
slack as variables, the ARX difference equation as equality constraints).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TOL_CERTIFIED
from test_mpc import History, random_arx, sparse_move

from mpc_muscle.controllers.mpc import MPC

TOL_U = TOL_CERTIFIED


def closed_loop(seed: int, steps: int = 30, solver: str = "osqp") -> tuple[float, int, int]:
    """One random case: orders 1-3, Hp 2-30, Hu 1..Hp, rate limits, soft output bounds."""
    rng = np.random.default_rng(seed)
    m = random_arx(rng, int(rng.integers(1, 4)))
    Hp = int(rng.integers(2, 31))
    Hu = int(rng.integers(1, Hp + 1))
    gain = float(np.sum(m.theta[m.na:]) / (1 - np.sum(m.theta[: m.na])))
    du = float(rng.uniform(0.5, 4.0))
    ymax = float(abs(gain) * rng.uniform(2, 6))
    ymin = -ymax * float(rng.uniform(0.2, 1.0))
    ctrl = MPC(m, Hp=Hp, Hu=Hu, du_min=-du, du_max=du, y_min=ymin, y_max=ymax, solver=solver)
    y, hist = 0.0, History(m, 0.0)
    worst, fallbacks, qp_steps = 0.0, 0, 0
    for k in range(steps):
        r = 8 * abs(gain) * np.sin(0.3 * (k + 1 + np.arange(Hp)))
        u = ctrl.step(y, r)
        ref = sparse_move(m, hist, r, Hp, Hu, 1.0, 0.1, -10.0, 10.0, du_max=du, du_min=-du,
                          y_min=ymin, y_max=ymax)
        worst = max(worst, abs(u - min(max(ref, -10.0), 10.0)))
        fallbacks += ctrl.info.fallback
        qp_steps += ctrl.info.status == "solved"
        y = hist.plant_step(u)
    return worst, fallbacks, qp_steps


@pytest.mark.parametrize("block", range(4))
def test_random_soft_and_rate_bounded_loops_equal_reference_qp(block):
    seeds = range(15 * block, 15 * block + 15)      # the 60 random cases
    results = [closed_loop(s) for s in seeds]
    assert max(w for w, _, _ in results) <= TOL_U
    assert sum(f for _, f, _ in results) == 0
    assert sum(q for _, _, q in results) > 100        # the QP (not the fast path) was used


@pytest.mark.slow
def test_500_random_closed_loops():
    results = [closed_loop(s) for s in range(500)]
    assert max(w for w, _, _ in results) <= TOL_U
    assert sum(f for _, f, _ in results) == 0

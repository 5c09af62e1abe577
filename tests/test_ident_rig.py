"""SPEC section 8 fact 5: PRBS identification on the virtual rig gives a 2nd-order ARX with a
one-step fit above 95 % (the thesis: > 95 % one step, < 80 % five steps ahead)."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.ident import compare, fit_arx


def rig_prbs_experiment(Ts, bit_period, duration=120.0, seed=1):
    rig = mm.VirtualRig(Ts=Ts, seed=0)
    n = round(duration / Ts)
    u = mm.prbs(n, bit_period=bit_period, levels=(-10.0, 10.0), seed=seed)
    y = [rig.reset().displacement]
    for v in u[:-1]:
        y.append(rig.step(v).displacement)
    return u, np.array(y)


# Ts = 0.01 s is the thesis's identification period for G2 (Eq. 5.1): the SPEC fact, > 95 %
# one step; five steps are only 0.05 s there, and the fit stays above 95 % too. At the coarse
# Ts = 0.1 s the thesis reports the problem of section 5.6.3: good one-step but < 80 % five
# steps (0.5 s) ahead; the rig shows the same (one-step ~96 %, 5-step ~77 %).
@pytest.mark.parametrize(("Ts", "bit_period", "one_step_min", "five_step_above", "five_step_below"),
                         [(0.01, 25, 95.0, 95.0, None), (0.1, 5, 90.0, None, 80.0)])
def test_rig_prbs_second_order_arx(Ts, bit_period, one_step_min, five_step_above,
                                   five_step_below):
    u, y = rig_prbs_experiment(Ts, bit_period)
    half = u.size // 2
    fit = fit_arx(u[:half], y[:half], na=2, nb=2, nk=1, Ts=Ts)   # G2 structure, Eq. 5.1
    f1 = compare(fit.model, u[half:], y[half:], 1)               # validation half, unseen
    f5 = compare(fit.model, u[half:], y[half:], 5)
    print(f"\nrig PRBS Ts={Ts} s: one-step {fit.fit_percent:.2f} % (estimation), "
          f"{f1:.2f} % (validation), 5-step {f5:.2f} %, poles {np.round(fit.model.poles, 4)}")
    assert fit.fit_percent > one_step_min
    assert f1 > one_step_min
    assert f5 < f1                                               # accuracy falls with horizon
    if five_step_above is not None:                              # a 0.05 s horizon: still good
        assert f5 > five_step_above
    if five_step_below is not None:                              # section 5.6.3's problem
        assert f5 < five_step_below

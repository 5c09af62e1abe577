"""Predictive On/Off stays finite and within its model's bounds (issue 23, items 3 and 4).

* The Bouc-Wen hysteretic variable w of the hybrid stays within the bound of its Table 4.1
  class (:meth:`~mpc_muscle.dynamics.boucwen.BoucWen.bibo_bound`), in the measured estimate and
  in the predictions; an estimate the measurements would drive beyond it is a fault
  (``status="fallback"``, Keep), never "ok" with a NaN cost.
* Costs are finite by construction for every admissible state and reference (references and
  displacements within 1e6 mm, w within its bound): the controller checks the bound of its
  predictions when it is built; the searches always return a valid sequence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.controllers.onoff import PredictiveOnOff, SequenceSearch
from mpc_muscle.valve_mode import ValveMode

G4 = mm.catalog.load("thesis-g4")
G3 = mm.catalog.load("thesis-g3")
BW = mm.catalog.load("thesis-g4-bw")


# -- the Bouc-Wen bound (Table 4.1) ------------------------------------------------------------
@pytest.mark.parametrize(("A", "beta", "gamma", "n", "want"), [
    (1.0, 0.004, -0.0002, 1.0, 1.0 / 0.0038),            # Table 4.2: class I, n = 1
    (10.0, 0.085, -0.084, 1.0, 10.0 / 0.001),             # the catalogue's thesis-g4-bw
    (2.0, 0.3, 0.2, 2.0, (2.0 / 0.5) ** 0.5),             # class I, n = 2
    (1.0, 0.1, 0.3, 1.0, 1.0 / 0.4),                      # class II
    (-1.0, 0.3, 0.1, 1.0, 1.0 / 0.2),                     # class III: (-A / (beta - gamma))
    (0.0, 0.3, 0.1, 1.0, 0.0),                            # class IV: |w(0)|
])
def test_bibo_bound_follows_the_table_4_1_class(A, beta, gamma, n, want):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mm.exceptions.HysteresisClassWarning)
        bw = mm.BoucWen(A=A, beta=beta, gamma=gamma, n=n)
    assert bw.bibo_bound() == pytest.approx(want, rel=1e-15)
    assert bw.bibo_bound(w0=want + 1.0) == want + 1.0            # max(|w(0)|, bound)
    # the model driven by a displacement history in fine steps (close to the continuous
    # Eq. 4.21) stays within it, and comes close to it
    k = np.arange(400_000)
    amp = 5.0 * want / abs(A) if A else 60.0     # travel enough to reach the bound
    l = amp * np.sin(2 * np.pi * 8 * k / k.size) * (1 + 0.5 * np.sin(2 * np.pi * k / k.size))
    w = bw.response(l)
    assert np.max(np.abs(w)) <= want * (1 + 1e-6) + 1e-12
    assert np.max(np.abs(w)) >= 0.9 * want


def test_class_v_and_the_printed_form_have_no_bound():
    assert mm.BoucWen(A=1.0, beta=-0.2, gamma=0.1, allow_class_v=True).bibo_bound() == math.inf
    assert mm.BoucWen(A=1.0, beta=0.1, gamma=0.05, form="printed").bibo_bound() == math.inf
    hyb = mm.HysteresisARX(G4, mm.BoucWen(A=1.0, beta=-0.2, gamma=0.1, allow_class_v=True),
                           0.98)
    with pytest.raises(ValueError, match="no bound"):
        PredictiveOnOff(hyb, 4)


# -- item 4: w bounded, divergence a fault -----------------------------------------------------
@pytest.mark.parametrize("method", ["enumerate", "bnb"])
def test_hybrid_w_stays_bounded_on_random_measurements_and_divergence_is_a_fault(method):
    ctrl = PredictiveOnOff(BW, 4, method=method)
    rng = np.random.default_rng(0)
    ys = rng.uniform(-20.0, 160.0, 300)        # in the muscle's range, random every step
    statuses, bad = [], []
    for k, y in enumerate(ys):
        m = ctrl.step(y, 50.0)
        st, J = ctrl.info.status, ctrl.info.extra["cost"]
        statuses.append(st)
        if st == "ok" and not math.isfinite(J):
            bad.append((k, m.value, J))
        elif st != "ok" and not (st == "fallback" and m is ValveMode.KEEP
                                 and "hysteresis" in ctrl.info.extra.get("fault", "")):
            bad.append((k, m.value, st))
    assert not bad, f"{len(bad)} of {len(ys)} steps 'ok' with a non-finite cost: {bad[:4]}"
    assert "fallback" in statuses
    assert "ok" in statuses
    W = BW.boucwen.bibo_bound()
    ctrl.reset()
    for y in ys:
        ctrl.step(y, 50.0)
        assert abs(ctrl.state[-1]) <= W


def test_hybrid_on_the_rig_never_reaches_the_bound():
    # the fault is for measurements no muscle makes: a closed loop on the rig stays "ok"
    ctrl = mm.configs.resolve("OnOff-pred-BW").build()
    run = mm.simulate(mm.VirtualRig(Ts=ctrl.Ts, valves="onoff", seed=1), ctrl,
                      mm.references.thesis_sine(0.0), 60.0)
    assert set(run.status) == {"ok"}
    assert abs(ctrl.state[-1]) < 0.2 * BW.boucwen.bibo_bound()


def test_predicted_w_is_bounded_too():
    pred = PredictiveOnOff(BW, 4).predictor
    W = BW.boucwen.bibo_bound()
    X = np.array([[1e6 - 95.0, W], [-1e6 - 95.0, -W], [0.0, 0.5 * W], [5e5, -W]])
    for _ in range(12):
        C = pred.children(X)
        assert np.all(np.isfinite(C))
        assert np.all(np.abs(C[:, :, -1]) <= W)
        X = C[:, 1, :]


# -- item 3: costs finite by construction, the incumbent always a valid sequence ----------------
@pytest.mark.parametrize(("model", "P", "method"), [
    (G4, 4, "enumerate"), (G4, 8, "bnb"), (G4, 12, "auto"), (G3, 5, "bnb"), (G3, 4, "enumerate"),
    (BW, 4, "enumerate"), (BW, 4, "bnb"),
])
def test_extreme_admissible_inputs_give_finite_costs(model, P, method):
    ctrl = PredictiveOnOff(model, P, method=method, switch_penalty=1.0)
    costs = []
    for k in range(40):
        s = 1.0 if (k // 5) % 2 else -1.0
        ctrl.step(s * 1e6, np.full(P, -s * 1e6))
        assert ctrl.info.status in ("ok", "fallback")
        if ctrl.info.status == "ok":
            costs.append(ctrl.info.extra["cost"])
    assert costs, costs
    assert np.all(np.isfinite(costs)), costs
    assert math.isfinite(ctrl.cost_bound)
    assert max(costs) <= ctrl.cost_bound < 1e300


# the overflow of the costs is what the test provokes (and the search must survive)
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning:mpc_muscle")
def test_a_model_whose_costs_could_overflow_is_refused():
    wild = mm.ARX.from_theta([1e25, 1.0], 1, 1, 1, 0.1)
    with pytest.raises(ValueError, match=r"horizon.*overflow"):
        PredictiveOnOff(wild, 16, method="bnb")
    PredictiveOnOff(wild, 2, method="bnb")      # 1e6 * 1e50: costs still finite


def test_solve_refuses_a_state_outside_the_admissible_range():
    ctrl = PredictiveOnOff(G4, 4)
    with pytest.raises(ValueError, match=r"x must .*\[mm"):
        ctrl.solve([1e200], np.full(4, 50.0))
    with pytest.raises(ValueError, match=r"x: .*overflow"):
        PredictiveOnOff(BW, 12).solve([10.0, 1e200], np.full(12, 50.0))
    with pytest.raises(ValueError, match=r"x must"):
        PredictiveOnOff(BW, 4).solve([10.0, math.nan], np.full(4, 50.0))
    # a w beyond the bound from w(0) = 0 is a state of its own: bounded by |w(0)| (Table 4.1)
    _seq, J, _ = PredictiveOnOff(BW, 4).solve([10.0, 2e4], np.full(4, 50.0))
    assert math.isfinite(J)


# the overflow of the costs is what the test provokes (and the search must survive)
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning:mpc_muscle")
@pytest.mark.parametrize("model", [G4, G3, BW])
def test_the_searches_return_a_valid_sequence_even_when_every_cost_is_infinite(model):
    ctrl = PredictiveOnOff(model, 5)
    s = SequenceSearch(ctrl.predictor, 5)
    x = np.full(ctrl.nx, 1e200)
    r = np.full(5, -1e200)
    for _J, code, _ in (s.solve_enumerate(x, r, 0), s.solve_bnb(x, r, 0)):
        assert 0 <= code < 3 ** 5, code
    assert s.solve_enumerate(x, r, 0)[1] == s.solve_bnb(x, r, 0)[1] == 0    # all Keep


def test_one_overshoot_of_the_w_bound_is_clipped_three_in_a_row_are_a_fault():
    # a single large step overshoots the forward difference's bound: w is held at the bound
    # (the model's own invariant) and the step goes on; held there W_PERSIST samples in a row,
    # the estimate is diverging: a fault
    from mpc_muscle.controllers.onoff.predictive import W_PERSIST

    ctrl = PredictiveOnOff(BW, 4)
    W = BW.boucwen.bibo_bound()
    ctrl.step(50.0, 50.0)
    # drive the estimate to its bound with steps below the jump gate, then overshoot once
    y, k = 50.0, 0
    while True:
        y += 15.0 if k % 2 == 0 else -15.0
        k += 1
        ctrl.step(y, 50.0)
        if ctrl.info.extra.get("w_clipped") or ctrl.info.status == "fallback":
            break
        assert k < 400
    assert abs(ctrl.state[-1]) <= W
    steps = [(ctrl.info.status, ctrl.info.extra.get("fault", ""))]
    for _ in range(W_PERSIST + 2):
        y += 15.0 if k % 2 == 0 else -15.0
        k += 1
        ctrl.step(y, 50.0)
        steps.append((ctrl.info.status, ctrl.info.extra.get("fault", "")))
        assert abs(ctrl.state[-1]) <= W
    assert steps[0][0] == "ok"                       # the first overshoot is clipped
    faults = [f for st, f in steps if st == "fallback"]
    assert faults
    assert all(f"{W_PERSIST} samples in a row" in f or "samples in a row" in f
                          for f in faults)

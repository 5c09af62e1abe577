"""On/Off valve control (section 5.8): valve modes, relays, predictive On/Off (Eq. 5.55-5.59)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import RTOL_ONOFF_METHODS
from hypothesis import given, settings
from hypothesis import strategies as st

import mpc_muscle as mm
from mpc_muscle.controllers.onoff import (
    MODE_ORDER,
    HybridPredictor,
    LinearPredictor,
    PredictiveOnOff,
    RelayOnOff,
    supply_time,
    switches,
)
from mpc_muscle.valve_mode import ValveMode

S, D, K = ValveMode.SUPPLY, ValveMode.DISCHARGE, ValveMode.KEEP
# the printed models read literally (y_op = 0): the tests are in deviation variables
G4 = mm.catalog.load("thesis-g4", y_op=0.0)
G4BW = mm.catalog.load("thesis-g4-bw", y_op=0.0)
RTOL = RTOL_ONOFF_METHODS


# -- independent reference: plain nested-loop brute force ---------------------------------------
def brute_cost(a, b, alpha, bw, l0, w0, seq, r, keep, prev, sw, sup):
    """Cost of one sequence, Eq. 5.56/5.57 written out in scalars (no library code)."""
    A, beta, gamma = bw
    W = A / (beta + gamma) if beta + gamma > 0 else math.inf   # |w| bound (class I, n = 1)
    l, w, J, pm = l0, w0, 0.0, prev
    for m, rj in zip(seq, r, strict=True):
        if m is K and keep == "hold":
            ln = l                                   # both valves closed: l held, dl = 0
        else:
            ln = a * (alpha * l + (1 - alpha) * w) + b * m.voltage
        dl = ln - l
        w = min(max(w + A * dl - beta * abs(dl) * w - gamma * dl * abs(w), -W), W)
        l = ln
        J += (rj - l) ** 2 + sw * (m is not pm) + sup * (m is S)
        pm = m
    return J


def brute_force(model, l0, w0, r, keep, prev=K, sw=0.0, sup=0.0):
    if isinstance(model, mm.HysteresisARX):
        a, b = model.arx.theta
        alpha = model.alpha
        bw = (model.boucwen.A_bw, model.boucwen.beta, model.boucwen.gamma)
    else:
        (a, b), alpha, bw = model.theta, 1.0, (0.0, 0.0, 0.0)
    costs = {}
    for seq in itertools.product(MODE_ORDER, repeat=len(r)):
        costs[seq] = brute_cost(a, b, alpha, bw, l0, w0, seq, r, keep, prev, sw, sup)
    return costs


def first_order(a, b):
    return mm.ARX.from_theta([a, b], 1, 1, 1, 0.1)


models = st.one_of(
    st.just(G4), st.just(G4BW),
    st.builds(first_order, st.floats(0.3, 0.99), st.floats(0.05, 1.0)),
)


@settings(max_examples=120, deadline=None)
@given(model=models, P=st.integers(1, 6), keep=st.sampled_from(["hold", "zero-input"]),
       l0=st.floats(-10, 60), w0=st.floats(-50, 50), seed=st.integers(0, 2**32 - 1),
       prev=st.sampled_from(MODE_ORDER), pen=st.sampled_from([(0.0, 0.0), (2.0, 0.5)]))
def test_enumeration_equals_brute_force(model, P, keep, l0, w0, seed, prev, pen):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-20, 70, P)
    hyb = isinstance(model, mm.HysteresisARX)
    x = [l0, w0] if hyb else [l0]
    costs = brute_force(model, l0, w0 if hyb else 0.0, r, keep, prev, *pen)
    ctrl = PredictiveOnOff(model, P, keep, "enumerate", switch_penalty=pen[0],
                           supply_penalty=pen[1])
    seq, J, nodes = ctrl.solve(x, r, prev)
    best = min(costs.values())
    tol = 1e-9 * (1 + best)
    assert J == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert costs[seq] <= best + tol
    near = [s for s, c in costs.items() if c <= best + tol]
    if len(near) == 1:                         # a clear optimum: the very same sequence
        assert seq == near[0]
    # costs within rounding of each other may be resolved either way (module docstring); the
    # tie-break rule for exact ties is checked in test_exact_ties_pick_the_first_in_mode_order
    assert nodes == (3 ** (P + 1) - 3) // 2


@pytest.mark.parametrize("method", ["enumerate", "bnb", "auto"])
def test_exact_ties_pick_the_first_in_mode_order(method):
    # l' = 0.5 l + u with dyadic numbers: the tied costs are equal in floating point
    model = mm.ARX.from_theta([0.5, 1.0], 1, 1, 1, 0.1)
    c = PredictiveOnOff(model, 1, "zero-input", method)
    assert c.solve([0.0], [5.0])[0] == (K,)          # K -> 0, S -> 10: both cost 25
    assert c.solve([0.0], [-5.0])[0] == (K,)         # K -> 0, D -> -10: both cost 25
    c2 = PredictiveOnOff(model, 2, "zero-input", method)
    # (K, K): 0, 0 and (S, K): 10, 5 both cost 25 + 6.25; K < S decides at the first step
    seq, J, _ = c2.solve([0.0], [5.0, 2.5])
    assert seq == (K, K)
    assert J == 31.25
    # Keep holds 40 (cost 400); S -> 25 and D -> 15 about r = 20 tie at 25: S < D decides
    c3 = PredictiveOnOff(mm.ARX.from_theta([0.5, 0.5], 1, 1, 1, 0.1), 1, "hold", method)
    seq, J, _ = c3.solve([40.0], [20.0])
    assert seq == (S,)
    assert J == 25.0


@pytest.mark.parametrize("model", [G4, G4BW], ids=["g4", "g4-bw"])
@pytest.mark.parametrize("keep", ["hold", "zero-input"])
@pytest.mark.parametrize("P", [1, 2, 3, 5, 7, 8, 10])
def test_bnb_equals_enumeration(model, keep, P):
    rng = np.random.default_rng(100 + P)
    hyb = isinstance(model, mm.HysteresisARX)
    en = PredictiveOnOff(model, P, keep, "enumerate")
    bb = PredictiveOnOff(model, P, keep, "bnb")
    enp = PredictiveOnOff(model, P, keep, "enumerate", switch_penalty=3.0, supply_penalty=1.0)
    bbp = PredictiveOnOff(model, P, keep, "bnb", switch_penalty=3.0, supply_penalty=1.0)
    n_cases = 6 if (hyb and P >= 8) else 12
    fewer = 0
    for t in range(n_cases):
        x = [rng.uniform(0, 45)] + ([rng.uniform(-60, 60)] if hyb else [])
        kind = t % 3
        if kind == 0:
            r = rng.uniform(0, 45, P)                   # random, mostly reachable
        elif kind == 1:
            r = 20 + 15 * np.sin(0.4 * np.arange(1, P + 1) + rng.uniform(0, 6))
        else:
            r = np.full(P, rng.choice([95.0, -30.0]))   # saturated (unreachable) reference
        prev = MODE_ORDER[t % 3]
        for e, b in ((en, bb), (enp, bbp)):
            s1, J1, n1 = e.solve(x, r, prev)
            s2, J2, n2 = b.solve(x, r, prev)
            assert J2 == pytest.approx(J1, rel=RTOL, abs=RTOL)
            assert s2[0] is s1[0]
            fewer += n2 < n1
    if P >= 5:
        assert fewer == 2 * n_cases                     # far fewer nodes, every time


def test_bnb_visits_far_fewer_nodes_on_g4():
    P = 10
    bb = PredictiveOnOff(G4, P, method="bnb")
    r = 20 + 15 * np.sin(0.4 * np.arange(1, P + 1))
    _, _, n_reach = bb.solve([10.0], r)
    _, _, n_sat = bb.solve([30.0], np.full(P, 95.0))
    full = (3 ** (P + 1) - 3) // 2
    assert n_reach < full / 20
    assert n_sat == 1


@pytest.mark.parametrize("keep", ["hold", "zero-input"])
def test_reach_bounds_never_exceed_the_true_minimum(keep):
    # the bound must be conservative: <= the best tracking cost over all 3^j continuations,
    # for the hybrid's interval propagation and the closed-form G4 interval alike
    rng = np.random.default_rng(3)
    for model in (G4, G4BW):
        pred = PredictiveOnOff(model, 6, keep, "bnb").predictor
        hyb = model is G4BW
        for _ in range(8):
            x = np.array([[rng.uniform(0, 40)] + ([rng.uniform(-60, 60)] if hyb else [])])
            X, ls = x, []
            for j in range(6):
                X = pred.children(X).reshape(-1, x.shape[1])
                ls.append(np.repeat(X[:, 0], 3 ** (5 - j)))     # lexicographic leaves
            Lt = np.stack(ls, 1)                                # (3^6, 6) true trajectories
            for r in (rng.uniform(-20, 70, 6), Lt[rng.integers(Lt.shape[0])] + 1e-3,
                      np.full(6, 90.0)):
                true_min = ((r - Lt) ** 2).sum(1).min()
                assert pred.reach_bound(x, r)[0] <= true_min * (1 + 1e-12) + 1e-12
                assert pred.reach_bound(np.repeat(x, 2, 0), r)[0] <= true_min * (1 + 1e-12) \
                    + 1e-12


def test_predictors_expose_what_the_search_reads():
    # the ModePredictor members, read-only: the search and the controller use nothing else
    lin = PredictiveOnOff(G4, 4).predictor
    assert isinstance(lin, LinearPredictor)
    assert lin.affine
    assert lin.bounded
    assert lin.nx == 1
    p, q = lin.first_order_maps
    np.testing.assert_array_equal(p, lin.F[:, 0, 0])
    np.testing.assert_array_equal(q, lin.g[:, 0])
    assert p[0] == 1.0
    assert q[0] == 0.0
    for a in (p, q, lin.F, lin.g):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0
    g3 = PredictiveOnOff(mm.catalog.load("thesis-g3"), 4).predictor
    assert g3.affine
    assert g3.first_order_maps is None
    assert not g3.bounded
    hyb = PredictiveOnOff(G4BW, 4).predictor
    assert isinstance(hyb, HybridPredictor)
    assert not hyb.affine
    assert hyb.bounded
    assert hyb.first_order_maps is None
    assert hyb.tables(2) is None
    assert hyb.nx == 2


def closed_loop(ctrl, n=600, offset=20.0, amp=15.0):
    Ts = 0.1
    plant = mm.ModelPlant(G4, keep="hold")
    r = offset + amp * np.sin(2 * np.pi * 0.2 * Ts * np.arange(n + 20))
    y = plant.reset().displacement
    modes, err = [], []
    for k in range(n):
        m = ctrl.step(y, r[k + 1:k + 1 + 12])
        assert isinstance(m, ValveMode)
        y = plant.step(m).displacement
        modes.append(m)
        err.append(abs(y - r[k + 1]))
    e = np.array(err[100:])        # after the start-up transient
    return {"mean_abs_error": e.mean(), "max_abs_error": e.max(),
            "supply_time": supply_time(modes[100:], Ts), "switches": switches(modes[100:])}


def test_predictive_beats_relay_on_g4():
    # Table 5.4 direction: smaller mean error and shorter Supply time than the two-state relay
    relay = closed_loop(RelayOnOff(band=1.0))
    pred = closed_loop(PredictiveOnOff(G4, horizon=4))
    pred_bnb = closed_loop(PredictiveOnOff(G4, horizon=4, method="bnb"))
    assert pred["mean_abs_error"] < relay["mean_abs_error"]
    assert pred["supply_time"] < relay["supply_time"]
    assert pred_bnb["mean_abs_error"] == pytest.approx(pred["mean_abs_error"], rel=1e-9)
    three = closed_loop(RelayOnOff(band=1.0, three_state=True))
    assert three["switches"] < relay["switches"] or three["supply_time"] < relay["supply_time"]


def test_hybrid_nominal_model_in_closed_loop_follows_eq_5_58():
    # the hysteretic variable is estimated from the measured displacements (Eq. 5.58): each
    # step's reported cost equals the brute force from that estimate, written out here
    ctrl = PredictiveOnOff(G4BW, horizon=4)
    bw = G4BW.boucwen
    plant = mm.ModelPlant(G4, keep="hold")
    y = plant.reset().displacement
    w, l_prev = 0.0, y
    r_all = 20 + 15 * np.sin(2 * np.pi * 0.2 * 0.1 * np.arange(220))
    err = []
    for k in range(200):
        dl = y - l_prev
        w = w + bw.A_bw * dl - bw.beta * abs(dl) * w - bw.gamma * dl * abs(w)
        r = r_all[k + 1:k + 5]
        m = ctrl.step(y, r)
        costs = brute_force(G4BW, y, w, r, "hold")
        assert ctrl.info.extra["cost"] == pytest.approx(min(costs.values()), rel=1e-9)
        l_prev = y
        y = plant.step(m).displacement
        err.append(abs(y - r_all[k + 1]))
    # and it tracks the reachable sine to a few mm (G4 plant, hybrid nominal model)
    assert np.mean(err[50:]) < 2.5                    # 1.65 mm measured


def test_relay_thresholds_by_hand():
    c = RelayOnOff(band=(1.0, 2.0))
    assert c.step(5.0, 10.0) is S                   # below r - 1
    assert c.step(9.5, 10.0) is S                   # inside: previous mode
    assert c.step(12.5, 10.0) is D                  # above r + 2
    assert c.step(11.5, 10.0) is D
    assert c.step(8.9, 10.0) is S
    t = RelayOnOff(band=1.0, three_state=True)
    assert [t.step(y, 10.0) for y in (8.0, 9.5, 10.8, 11.2)] == [S, K, K, D]


def test_valve_modes_table_5_5():
    assert (S.voltage, D.voltage, K.voltage) == (10.0, -10.0, 0.0)
    assert (S.pv1, S.pv2, D.pv1, D.pv2, K.pv1, K.pv2) == (True, False, False, True, False, False)
    assert ValveMode.coerce("supply") is S
    assert ValveMode.coerce(-10) is D
    with pytest.raises(ValueError, match="mode"):
        ValveMode.coerce(5.0)


def test_model_plant_keep_hold_and_zero_input():
    hold = mm.ModelPlant(G4, y0=20.0, keep="hold")
    assert hold.step(K).displacement == 20.0
    zero = mm.ModelPlant(G4, y0=20.0, keep="zero-input")
    assert zero.step(K).displacement == pytest.approx(0.9276 * 20.0)
    assert hold.step(0.0).displacement == pytest.approx(0.9276 * 20.0)  # a voltage is a voltage
    hb = mm.ModelPlant(G4BW, keep="hold")
    hb.step(S)
    x1 = hb.state.x.copy()
    hb.step(K)
    np.testing.assert_array_equal(hb.state.x, x1)                      # l and w unchanged
    with pytest.raises(ValueError, match="keep"):
        mm.ModelPlant(G4, keep="open")


@pytest.mark.parametrize(("modes", "Ts", "on", "sw"), [
    ([], 0.1, 0.0, 0),
    ([S, S, K, D, D, S], 0.1, 0.3, 3),
    ([K, K, K], 0.5, 0.0, 0),
    (["supply", 10.0, 0.0, -10.0], 0.2, 0.4, 2),
])
def test_metrics_by_hand(modes, Ts, on, sw):
    assert supply_time(modes, Ts) == pytest.approx(on)
    assert switches(modes) == sw


def test_switches_from_initial_mode():
    assert switches([S, S], initial=K) == 1
    assert switches([S, S], initial=S) == 0


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(horizon=0), "horizon"),
    (dict(horizon=14, method="enumerate"), "horizon"),
    (dict(horizon=17, method="bnb"), "horizon"),
    (dict(horizon=17), "horizon"),
    (dict(model=G4BW, horizon=13), r"horizon.*\[1, 12\].*Bouc-Wen"),
    (dict(model=mm.catalog.load("thesis-g3"), horizon=14, method="bnb"), r"\[1, 13\].*2-state"),
    (dict(horizon=2.5), "horizon"),
    (dict(keep="open"), "keep"),
    (dict(method="dfs"), "method"),
    (dict(switch_penalty=-1.0), "switch_penalty"),
    (dict(supply_penalty=math.nan), "supply_penalty"),
    (dict(model="g4"), "model"),
])
def test_bad_arguments(kwargs, match):
    kw = dict(model=G4) | kwargs
    with pytest.raises(ValueError, match=match):
        PredictiveOnOff(**kw)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(band=-1.0), "band"), (dict(band=(1.0,)), "band"), (dict(Ts=0.0), "Ts")])
def test_relay_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RelayOnOff(**kwargs)


def test_metric_bad_arguments():
    with pytest.raises(ValueError, match="Ts"):
        supply_time([S], 0.0)
    with pytest.raises(ValueError, match="mode"):
        switches([S, "open"])


@settings(max_examples=40, deadline=None)
@given(ys=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                             st.floats(-100, 100)), min_size=1, max_size=30),
       method=st.sampled_from(["enumerate", "bnb"]), hybrid=st.booleans())
def test_random_measurements_never_break_it(ys, method, hybrid):
    c = PredictiveOnOff(G4BW if hybrid else G4, horizon=4, method=method)
    relay = RelayOnOff(band=1.0)
    for y in ys:
        m = c.step(y, 20.0)
        assert isinstance(m, ValveMode)
        assert isinstance(relay.step(y, 20.0), ValveMode)
        if math.isfinite(y) and abs(y) <= 1e6:
            if c.info.status == "fallback":     # a jump that would drive w past its bound
                assert hybrid
                assert m is K
                assert "hysteresis" in c.info.extra["fault"]
            else:
                assert c.info.status == "ok"
                assert np.isfinite(c.info.extra["cost"])
        else:
            assert m is K
            assert c.info.fallback
            assert c.info.status == "bad_measurement"


def test_step_info_and_reset():
    c = PredictiveOnOff(G4, horizon=4, method="bnb")
    m = c.step(0.0, 30.0)
    assert m is S                                   # far below the reference
    ex = c.info.extra
    assert ex["mode"] is S
    assert ex["voltage"] == 10.0
    assert ex["nodes"] >= 1
    assert len(ex["sequence"]) == 4
    assert c.info.iterations == ex["nodes"]
    c.reset()
    assert c.step(30.0, 30.0) is K                  # at the reference: hold it


@pytest.mark.parametrize(("theta", "na", "nb", "nk"), [
    ([1.3, -0.4, 0.3], 2, 1, 1),            # ARX(2,1,1): two past outputs, no past input
    ([1.2, -0.35, 0.25, 0.18], 2, 2, 1),    # ARX(2,2,1): two past outputs, one past input
    ([1.5, -0.74, 0.12, 0.3], 3, 1, 2),     # ARX(3,1,2): three past outputs, delay 2
])
def test_lost_measurement_is_replaced_by_the_prediction_in_the_output_history(theta, na, nb,
                                                                              nk):
    # the outputs and inputs of the history must stay in step after a lost sample: the missing
    # l(k) is the model's prediction for the mode applied from k-1 (as for a spike), not the
    # previous output left in place (which made y(k-1) stand for y(k), one sample out of step)
    arx = mm.ARX.from_theta(theta, na, nb, nk, 0.1)
    a, b = np.asarray(theta[:na]), np.asarray(theta[na:])
    ctrl = PredictiveOnOff(arx, 5, keep="zero-input")
    ys = [10.0, 12.0, 15.0, 19.0]
    u = {}                                    # applied voltage per step (Keep = 0 V)
    l_hist = {-i: ys[0] for i in range(1, 4)}  # at rest at the first measurement
    for k in range(4):
        l_hist[k] = ys[k]
        m = ctrl.step(ys[k], 30.0)
        u[k] = m.voltage
    ctrl.step(float("nan"), 30.0)            # l(4) lost: Keep applied from 4 to 5
    u[4] = 0.0
    u.update({-i: 0.0 for i in range(1, 4)})

    def model(k):                            # l(k) from the difference equation
        return (sum(a[i] * l_hist[k - 1 - i] for i in range(na))
                + sum(b[j] * u[k - nk - j] for j in range(nb)))

    l_hist[4] = model(4)                     # what stands in for the lost sample
    y5 = 24.0
    l_hist[5] = y5
    ctrl.step(y5, 30.0)
    J_ctrl = ctrl.info.extra["cost"]
    # the same decision from a fresh controller fed the true history with l(4) predicted
    ref = PredictiveOnOff(arx, 5, keep="zero-input")
    x = [l_hist[5 - i] for i in range(na)] + [u[4 - j] for j in range(arx.n_past_u)]
    _, J_ref, _ = ref.solve(np.array(x), np.full(5, 30.0), ValveMode.KEEP)
    assert J_ctrl == pytest.approx(J_ref, rel=1e-12)


def test_compiled_first_order_bnb_equals_the_numpy_search():
    """The compiled depth-first search (onoff/bnb_kernel) against the vectorised numpy one."""
    from mpc_muscle.controllers.onoff.bnb_kernel import compiled_bnb
    if compiled_bnb() is None:
        pytest.skip("numba missing")
    rng = np.random.default_rng(11)
    for trial in range(40):
        a = rng.uniform(0.5, 0.99)
        b = rng.uniform(0.05, 0.6)
        model = mm.ARX.from_tf([b], [1.0, -a], 0.1)
        P = int(rng.integers(2, 11))
        kw = dict(switch_penalty=float(rng.choice([0.0, 2.0])),
                  supply_penalty=float(rng.choice([0.0, 0.5])))
        fast = PredictiveOnOff(model, P, method="bnb", **kw)
        ref = PredictiveOnOff(model, P, method="bnb", **kw)
        ref._searcher._fo = False                       # the numpy search
        assert fast._searcher._fo
        x = [rng.uniform(-20, 60)]
        r = rng.uniform(-10, 70) + rng.uniform(0, 30) * np.sin(0.5 * np.arange(1, P + 1))
        prev = int(rng.integers(0, 3))
        Jf, cf, _ = fast._searcher.solve_bnb(np.array(x), r, prev)
        Jr, cr, _ = ref._searcher.solve_bnb(np.array(x), r, prev)
        assert Jf == pytest.approx(Jr, rel=1e-12, abs=1e-12), trial
        assert cf == cr, trial

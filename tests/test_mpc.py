"""MPC (section 5.6) and one-coincident-point MPC (section 5.4).

The independent reference is a *sparse* formulation: future outputs and moves as decision
variables, the ARX difference equation (not A, B, C) as equality constraints, solved by
quadprog / DAQP through qpsolvers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from conftest import TOL_EXACT, TOL_SPARSE

from mpc_muscle.controllers.mpc import MPC
from mpc_muscle.controllers.one_point import OneCoincidentMPC
from mpc_muscle.dynamics.arx import ARX
from mpc_muscle.qp.condensing import Condensed

G3 = ARX.from_tf([0.1766, 0.0], [1.0, -1.4406, 0.4619], 0.1)  # Eq. 5.49
SOLVERS = ["osqp", "active-set", "explicit", "qpsolvers:quadprog", "qpsolvers:daqp"]


def random_arx(rng: np.random.Generator, na: int) -> ARX:
    poles = rng.uniform(-0.5, 0.95, na)
    a = -np.poly(poles)[1:]
    nb, nk = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    b = rng.uniform(0.05, 0.5, nb)
    return ARX.from_theta(np.concatenate([a, b]), na, nb, nk, 0.1)


class History:
    """Measured outputs and applied inputs, kept by the test (not by the controller)."""

    def __init__(self, m: ARX, y0: float):
        self.m = m
        self.y = [y0] * (m.na + 1)      # y[-1] = y(k)
        self.u = [0.0] * (m.nk + m.nb + 1)  # u[-1] = u(k-1)

    def plant_step(self, u: float) -> float:
        a, b = self.m.theta[: self.m.na], self.m.theta[self.m.na:]
        self.u.append(u)
        yn = sum(a[i] * self.y[-1 - i] for i in range(self.m.na))
        yn += sum(b[j] * self.u[-self.m.nk - j] for j in range(self.m.nb))
        self.y.append(yn)
        return yn


def sparse_move(m: ARX, hist: History, r, Hp, Hu, Q, R, umin, umax, du_max=None,
                solver="quadprog", du_min=None, y_min=None, y_max=None,
                soft_weight=1e4) -> float:
    """u(k) from the sparse QP in z = [y(k+1..k+Hp), du(k..k+Hu-1)(, s)].

    With soft output bounds a slack s >= 0 joins z: ``y_min - s <= y(k+i) <= y_max + s``,
    penalised by ``soft_weight (s^2 + s)``. ``du_min`` defaults to ``-du_max``.
    """
    na, nb, nk = m.na, m.nb, m.nk
    a, b = m.theta[:na], m.theta[na:]
    soft = y_min is not None or y_max is not None
    nz = Hp + Hu + (1 if soft else 0)
    u_prev = hist.u[-1]

    def u_expr(j):  # u(k+j) = const + coef @ z
        coef = np.zeros(nz)
        if j < 0:
            return hist.u[j], coef
        coef[Hp:Hp + min(j, Hu - 1) + 1] = 1.0
        return u_prev, coef

    Aeq, beq = [], []
    for i in range(1, Hp + 1):
        row, rhs = np.zeros(nz), 0.0
        row[i - 1] = 1.0
        for l in range(1, na + 1):
            if i - l >= 1:
                row[i - l - 1] -= a[l - 1]
            else:
                rhs += a[l - 1] * hist.y[-1 + (i - l)]
        for j in range(1, nb + 1):
            c, coef = u_expr(i - nk - j + 1)  # y(k+i) uses u(k+i-nk-j+1)
            row -= b[j - 1] * coef
            rhs += b[j - 1] * c
        Aeq.append(row)
        beq.append(rhs)
    Qv = np.broadcast_to(np.asarray(Q, float), (Hp,))
    Rv = np.broadcast_to(np.asarray(R, float), (Hu,))
    diag = [Qv, Rv] + ([[soft_weight]] if soft else [])
    P = 2 * np.diag(np.concatenate(diag))
    q = np.concatenate([-2 * Qv * r, np.zeros(Hu)] + ([[soft_weight]] if soft else []))
    G, h = [], []
    for j in range(Hu):
        _, coef = u_expr(j)
        G += [coef, -coef]
        h += [umax - u_prev, u_prev - umin]
    if du_max is not None or du_min is not None:
        dmax = math.inf if du_max is None else du_max
        dmin = -dmax if du_min is None else du_min
        for j in range(Hu):
            e = np.zeros(nz)
            e[Hp + j] = 1.0
            if math.isfinite(dmax):
                G.append(e)
                h.append(dmax)
            if math.isfinite(dmin):
                G.append(-e)
                h.append(-dmin)
    if soft:
        for i in range(Hp):
            e = np.zeros(nz)
            e[i] = 1.0
            e[-1] = -1.0
            if y_max is not None:             # y - s <= y_max
                G.append(e.copy())
                h.append(y_max)
            if y_min is not None:             # -y - s <= -y_min
                e2 = -e
                e2[-1] = -1.0
                G.append(e2)
                h.append(-y_min)
        e = np.zeros(nz)
        e[-1] = -1.0                          # s >= 0
        G.append(e)
        h.append(0.0)
    z = qpsolvers.solve_qp(P, q, np.array(G), np.array(h), np.array(Aeq), np.array(beq),
                           solver=solver)
    return u_prev + z[Hp]


@pytest.mark.parametrize("solver", SOLVERS)
def test_condensed_equals_sparse_on_random_arx(solver):
    name = solver.split(":")[-1]
    if name in ("quadprog", "daqp") and name not in qpsolvers.available_solvers:
        pytest.skip(f"{name} not installed")
    rng = np.random.default_rng(11)
    n_sat = 0
    for trial in range(9):
        m = random_arx(rng, na=trial % 3 + 1)
        Hp = int(rng.integers(2, 8))
        Hu = int(rng.integers(1, min(Hp, 5) + 1))
        Q = rng.uniform(0.5, 2.0, Hp)
        R = rng.uniform(0.01, 0.5, Hu)
        ctrl = MPC(m, Hp=Hp, Hu=Hu, Q=Q, R=R, u_min=-3.0, u_max=4.0, solver=solver)
        gain = float(np.sum(m.theta[m.na:]) / (1 - np.sum(m.theta[: m.na])))
        y0 = rng.normal()
        hist = History(m, y0)
        y = y0
        for k in range(40):
            r = 6 * abs(gain) * np.sin(0.3 * (k + 1 + np.arange(Hp))) + rng.normal(size=Hp)
            u = ctrl.step(y, r)
            u_ref = sparse_move(m, hist, r, Hp, Hu, Q, R, -3.0, 4.0,
                                solver="daqp" if name == "quadprog" else "quadprog")
            assert abs(u - u_ref) <= TOL_SPARSE, (trial, k, ctrl.info)
            n_sat += u in (-3.0, 4.0)
            y = hist.plant_step(u)
    assert n_sat > 20  # input saturation was active


def test_rate_bounds_equal_sparse():
    m = G3
    ctrl = MPC(m, Hp=5, Hu=3, du_min=-1.5, du_max=1.5)
    hist, y = History(m, 0.0), 0.0
    n_rate = 0
    for k in range(60):
        r = 60 + 30 * np.sign(np.sin(0.2 * (k + 1 + np.arange(5))))
        u = ctrl.step(y, r)
        assert abs(u - sparse_move(m, hist, r, 5, 3, 1.0, 0.1, -10, 10, du_max=1.5)) <= TOL_SPARSE
        n_rate += abs(abs(u - hist.u[-1]) - 1.5) < 1e-6
        y = hist.plant_step(u)
    assert n_rate > 3


def test_soft_output_bound_is_respected():
    ctrl = MPC(G3, Hp=5, Hu=5, y_max=50.0)
    free = MPC(G3, Hp=5, Hu=5)
    y = yf = 0.0
    hist, histf = History(G3, 0.0), History(G3, 0.0)
    peak, peakf = 0.0, 0.0
    for _ in range(80):
        y = hist.plant_step(ctrl.step(y, 60.0))
        yf = histf.plant_step(free.step(yf, 60.0))
        peak, peakf = max(peak, y), max(peakf, yf)
    assert peakf > 55.0
    assert peak <= 50.0 + 0.5


def _check_at_last_qp(ctrl: MPC, u: float) -> float:
    qp = ctrl.last_qp()
    G = np.vstack([qp.A, -qp.A])
    h = np.concatenate([qp.u, -qp.l])
    keep = np.isfinite(h)
    x = qpsolvers.solve_qp(np.array(qp.P), np.array(qp.q), G[keep], h[keep], solver="quadprog")
    u_ref = min(max(ctrl.last_u_prev + x[0], ctrl.u_min), ctrl.u_max)
    return abs(u - u_ref)


@pytest.mark.parametrize(("solver", "Hp", "Hu"), [("osqp", 5, 5), ("active-set", 5, 5),
                                            ("active-set", 20, 10), ("explicit", 6, 4)])
def test_fast_path_and_exact_paths_equal_reference(solver, Hp, Hu):
    tol = TOL_EXACT if solver != "osqp" else 1e-5
    ctrl = MPC(G3, Hp=Hp, Hu=Hu, solver=solver)
    hist, y = History(G3, 0.0), 0.0
    n_fast = n_solved = 0
    for k in range(400):
        t = 0.1 * (k + 1 + np.arange(Hp))
        r = 95 + 25 * np.sin(2 * np.pi * 0.2 * t) if k < 200 else 30 + 15 * np.sin(1.3 * t)
        u = ctrl.step(y, r)
        if ctrl.info.fast_path:
            n_fast += 1
            assert _check_at_last_qp(ctrl, u) <= TOL_EXACT  # fast path: exact
        else:
            n_solved += 1
            assert _check_at_last_qp(ctrl, u) <= tol
        y = hist.plant_step(u)
    assert n_fast > 20
    assert n_solved > 20


def test_unconstrained_law_is_half_Hinv_G():
    Hp, Hu = 6, 3
    ctrl = MPC(G3, Hp=Hp, Hu=Hu, Q=1.0, R=0.1, constrained=False, u_min=-1e6, u_max=1e6)
    cd = Condensed.build(G3.A, G3.B, G3.C, Hp, Hu, 1.0, 0.1)
    hist, y = History(G3, 2.0), 2.0
    for k in range(30):
        r = 40 * np.sin(0.4 * (k + 1 + np.arange(Hp)))
        u = ctrl.step(y, r)
        x = np.array([hist.y[-1], hist.y[-2]])
        dU = 0.5 * np.linalg.solve(cd.H, cd.G(r, x, hist.u[-1]))
        assert abs(u - (hist.u[-1] + dU[0])) <= 1e-9
        assert abs(u - sparse_move(G3, hist, r, Hp, Hu, 1.0, 0.1, -1e6, 1e6)) <= 1e-6
        y = hist.plant_step(u)


@pytest.mark.parametrize(("solver", "constrained"), [("osqp", False), ("active-set", True)])
def test_one_point_equals_multi_point_with_Hu_1(solver, constrained):
    m = ARX.from_tf([0.2564, 0.1995], [1.0, -1.1209, -0.2517], 0.01)  # G2, Eq. 5.1
    Hp = 4
    Q = np.zeros(Hp)
    Q[-1] = 1.0
    one = OneCoincidentMPC(m, Hp=Hp)
    multi = MPC(m, Hp=Hp, Hu=1, Q=Q, R=0.0, solver=solver, constrained=constrained)
    rng = np.random.default_rng(3)
    n_sat = 0
    for k in range(500):
        y = rng.normal(60, 30)
        r = 60 + 40 * np.sin(0.05 * (k + 1 + np.arange(Hp)))
        u1, u2 = one.step(y, r), multi.step(y, r)
        assert abs(u1 - u2) <= 1e-12
        n_sat += abs(u1) == 10.0
    assert n_sat > 10


def test_maciejowski_basic_example():
    """Maciejowski, Predictive Control with Constraints (2002), section 1.2: plant
    1/(z^2 - 1.4 z + 0.45), Ts = 0.6 s, Tref = 6 s, coincidence point P = 8, Hu = 1,
    set-point 1."""
    m = ARX.from_tf([1.0], [1.0, -1.4, 0.45], 0.6)
    ctrl = OneCoincidentMPC(m, Hp=8, Tref=6.0)
    lam = math.exp(-8 * 0.6 / 6.0)
    ys, us = [0.0, 0.0], [0.0, 0.0]  # plant at rest; y(k) = 1.4 y(k-1) - 0.45 y(k-2) + u(k-2)
    for _k in range(200):
        y = ys[-1]
        u = ctrl.step(y, 1.0)
        # prediction at the coincidence point with u held: equals the reference trajectory
        yp, up = list(ys), [*list(us), u]
        for _ in range(8):
            yp.append(1.4 * yp[-1] - 0.45 * yp[-2] + up[-2])
            up.append(u)
        assert abs(yp[-1] - (1.0 - lam * (1.0 - y))) <= 1e-10
        assert abs(ctrl.reference_trajectory - (1.0 - lam * (1.0 - y))) <= 1e-12
        us.append(u)
        ys.append(1.4 * ys[-1] - 0.45 * ys[-2] + us[-2])
    assert abs(ys[-1] - 1.0) <= 1e-6  # no offset
    assert abs(us[-1] - 0.05) <= 1e-6  # DC gain 1 / (1 - 1.4 + 0.45) = 20


@pytest.mark.parametrize("make", [
    lambda: MPC(G3, Hp=5, Hu=5),
    lambda: MPC(G3, Hp=5, Hu=5, solver="active-set"),
    lambda: MPC(G3, Hp=5, Hu=3, solver="explicit", u_min=-2.0, u_max=7.0),
    lambda: MPC(G3, Hp=5, Hu=5, constrained=False),
    lambda: MPC(G3, Hp=4, Hu=2, du_min=-1, du_max=1, y_min=0.0, y_max=80.0),
    lambda: MPC(ARX.from_tf([1.0], [1.0, -1.4, 0.45], 0.6, y_op=5.0, u_op=1.0), Hp=6,
                disturbance=True),
    lambda: OneCoincidentMPC(G3, Hp=4, Tref=0.3),
])
def test_commands_finite_and_bounded_under_garbage_measurements(make):
    ctrl = make()
    rng = np.random.default_rng(0)
    specials = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0]
    n_bad = 0
    for k in range(10_000):
        if k % 7 == 3:
            y = specials[k % len(specials)]
        else:
            y = rng.normal(50, 80)
        r = float(rng.uniform(-50, 150)) if k % 2 else rng.uniform(-50, 150, 5)
        u = ctrl.step(y, r)
        assert math.isfinite(u)
        assert ctrl.u_min <= u <= ctrl.u_max
        n_bad += ctrl.info.status == "bad_measurement"
        if k == 5000:
            ctrl.reset()
    assert n_bad > 100


def test_bad_first_measurement_holds_zero_and_waits():
    ctrl = MPC(G3, Hp=5, Hu=5)
    assert ctrl.step(np.nan, 10.0) == 0.0
    assert ctrl.info.status == "bad_measurement"
    assert ctrl.info.fallback
    u = ctrl.step(0.0, 10.0)
    ref = MPC(G3, Hp=5, Hu=5).step(0.0, 10.0)
    assert u == ref


def test_osqp_failure_is_completed_by_an_exact_solve_of_the_same_qp():
    # right-answers issue, item 3: a failed OSQP solve used to apply the saturated
    # unconstrained move (up to 12.45 V off the optimum); now DAQP solves the same QP
    failing = MPC(G3, Hp=5, Hu=5, solver_settings={"max_iter": 1, "check_termination": 1})
    exact = MPC(G3, Hp=5, Hu=5, solver="active-set")
    hist, y = History(G3, 0.0), 0.0
    n_solved = 0
    for _k in range(50):
        u = failing.step(y, 95.0)
        assert u == pytest.approx(exact.step(y, 95.0), abs=TOL_EXACT)
        assert not failing.info.fallback
        if failing.info.status == "solved":
            n_solved += 1
            assert failing.info.extra["solver_status"] == "max_iter_reached"
            assert failing.info.extra["exact_solver"] == "daqp"
        y = hist.plant_step(u)
    assert n_solved > 5
    assert failing.exact_completions == n_solved


def test_both_solvers_failing_fall_back_to_saturated_unconstrained_move(monkeypatch):
    from mpc_muscle.qp import exact_backend
    from mpc_muscle.qp.solution import QPSolution, QPStatus

    def broken(self):
        return QPSolution(QPStatus.FAILED, 0, 0.0, np.full(self.n, np.nan))

    monkeypatch.setattr(exact_backend.ExactDenseBackend, "solve", broken)
    failing = MPC(G3, Hp=5, Hu=5, solver_settings={"max_iter": 1, "check_termination": 1})
    unc = MPC(G3, Hp=5, Hu=5, constrained=False)
    hist, y = History(G3, 0.0), 0.0
    n_fb = 0
    for _k in range(50):
        u = failing.step(y, 95.0)
        assert u == unc.step(y, 95.0)
        n_fb += failing.info.fallback
        if failing.info.fallback:
            assert failing.info.status == "fallback"
            assert failing.info.extra["solver_status"] == "max_iter_reached"
        y = hist.plant_step(u)
    assert n_fb > 5


# G3 from the catalogue without its operating point: the reach warning is expected, the test
# checks that OSQP prints nothing
@pytest.mark.filterwarnings("ignore::mpc_muscle.exceptions.ReachWarning:test_mpc")
def test_osqp_solves_print_nothing(capfd):
    # OSQP 1.x polishing printed "Polishing not needed ..." to stdout in the fault campaign
    # (MPC-osqp on the rig), corrupting `mpc-muscle campaign --json`
    import mpc_muscle as mm
    from mpc_muscle.experiments import nominal

    for ctrl in (MPC(G3, Hp=10, Hu=5, du_max=1.0, du_min=-1.0, y_max=50.0),
                 MPC(nominal("thesis-g3"), Hp=5, Hu=5)):
        run = mm.simulate(mm.VirtualRig(Ts=0.1, seed=1), ctrl,
                          mm.references.Sine(95.0, 25.0, 0.2), 30.0)
        assert sum(s == "solved" for s in run.status) > 10
    out, err = capfd.readouterr()
    assert out == ""
    assert err == ""


def test_step_info_reports_paths_and_active_bounds():
    ctrl = MPC(G3, Hp=5, Hu=5, solver="active-set")
    ctrl.step(0.0, 200.0)
    assert ctrl.info.status == "solved"
    assert ctrl.info.active == (0, 1, 2, 3, 4)
    ctrl.reset()
    ctrl.step(0.0, 1.0)
    assert ctrl.info.fast_path
    assert ctrl.info.active == ()
    o = MPC(G3, Hp=5, Hu=5)
    o.step(0.0, 200.0)
    assert o.info.status == "solved"
    assert o.info.iterations > 0
    assert len(o.info.active) > 0


def test_update_model_equals_fresh_controller():
    G3b = ARX.from_theta([1.3, -0.4, 0.25], 2, 1, 1, 0.1)
    a = MPC(G3, Hp=5, Hu=5)
    a.update_model(G3b)
    b = MPC(G3b, Hp=5, Hu=5)
    y = 0.0
    hist = History(G3b, 0.0)
    for _k in range(40):
        ua, ub = a.step(y, 80.0), b.step(y, 80.0)
        assert abs(ua - ub) <= 1e-6
        y = hist.plant_step(ub)
    with pytest.raises(ValueError, match="nx = 2"):
        a.update_model(ARX.from_tf([0.2564, 0.1995], [1.0, -1.1209, -0.2517], 0.1))


def test_disturbance_estimate_removes_offset():
    plant = ARX.from_theta([1.4406, -0.4619, 0.12], 2, 1, 1, 0.1)  # gain mismatch
    for dist, expect_offset in [(False, True), (True, False)]:
        ctrl = MPC(G3, Hp=5, Hu=5, disturbance=dist)
        hist, y = History(plant, 0.0), 0.0
        for _ in range(300):
            y = hist.plant_step(ctrl.step(y, 30.0))
        assert (abs(y - 30.0) > 0.05) == expect_offset


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(Hp=0), "Hp"),
    (dict(Hp=2.5), "Hp"),
    (dict(Hp=5, Hu=0), "Hu"),
    (dict(Hp=5, Hu=6), "Hu"),
    (dict(Hp=5, Q=-1.0), "Q must contain finite weights >= 0"),
    (dict(Hp=5, Q=0.0), "Q must have at least one weight > 0"),
    (dict(Hp=5, Q=[1.0, 1.0]), "Q must be a scalar or have 5"),
    (dict(Hp=5, Hu=2, R=[0.1, 0.1, 0.1]), "R must be a scalar or have 2"),
    (dict(Hp=5, R=-0.1), "R must contain finite weights >= 0"),
    (dict(Hp=5, u_min=1.0, u_max=1.0), "u_min must be < u_max"),
    (dict(Hp=5, u_min=np.nan), "u_min"),
    (dict(Hp=5, u_max=np.inf), "u_max"),
    (dict(Hp=5, solver="nope"), "solver must be"),
    (dict(Hp=5, solver="active-set", du_max=1.0), "input bounds only"),
    (dict(Hp=9, solver="explicit"), "Hu <= 7"),
    (dict(Hp=5, du_min=0.5), "du_min"),
    (dict(Hp=5, du_max=-0.5), "du_max"),
    (dict(Hp=5, y_min=10.0, y_max=5.0), "y_min must be < y_max"),
    (dict(Hp=5, soft_weight=0.0), "soft_weight"),
    (dict(Hp=5, constrained="yes"), "constrained"),
    (dict(Hp=3, Hu=3, Q=[0.0, 0.0, 1.0], R=0.0), "singular"),
])
def test_mpc_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MPC(G3, **kwargs)


@pytest.mark.parametrize(("model", "kwargs", "match"), [
    # a delay of 2: the last move reaches no output in the horizon, R = 1e-12 is all that
    # weighs it (the old message said "use R > 0" although R > 0)
    (ARX.from_theta([1.4406, -0.4619, 0.1766], 2, 1, 2, 0.1), dict(Hp=5, Hu=5, R=1e-12),
     r"condition number 2\.\d+e\+12.*du\(k\+4\).*reach no weighted output.*Hu to 4"),
    # a near-double pole at 0.99999 over a long horizon: Theta itself is ill-conditioned
    (ARX.from_tf([0.1766, 0.0], np.poly([0.99999, 0.99999 + 1e-8]), 0.1),
     dict(Hp=120, Hu=120, R=1e-12), r"Theta is ill-conditioned.*raise R"),
])
def test_singular_hessian_says_what_is_wrong(model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        MPC(model, **kwargs)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(Hp=0), "Hp"),
    (dict(Hp=4, Tref=-1.0), "Tref"),
    (dict(Hp=4, u_min=5.0, u_max=-5.0), "u_min must be < u_max"),
])
def test_one_point_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OneCoincidentMPC(G3, **kwargs)


def test_one_point_rejects_horizon_inside_the_delay():
    m = ARX.from_tf([1.0], [1.0, -1.4, 0.45], 0.6)  # nk = 2: S(1) = 0
    with pytest.raises(ValueError, match="S\\(Hp\\) is zero"):
        OneCoincidentMPC(m, Hp=1)


def test_model_and_reference_validated():
    with pytest.raises(ValueError, match="model must be an ARX"):
        MPC(object(), Hp=3)
    ctrl = MPC(G3, Hp=3)
    for bad in (np.nan, [1.0, np.inf], np.array([1.0, np.nan, 2.0, 3.0])):
        with pytest.raises(ValueError, match="r must"):
            ctrl.step(0.0, bad)

"""Adaptive MPC (sections 5.5, 5.6.4): RLS-estimated model, matrices rebuilt every step."""

from __future__ import annotations

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.controllers.adaptive import AdaptiveMPC

LOADED = [1.5, -0.56, 0.25]   # poles 0.8, 0.7; DC gain 4.17 mm/V (slower, weaker than G3)


@pytest.fixture
def g3():
    return mm.catalog.load("thesis-g3", y_op=0.0)  # the printed model read literally (deviation semantics)


def run_switching(ctrl, g3, n=1200, switch=600, ref=None):
    """G3 plant whose parameters jump to LOADED at ``switch``; returns |error| per step."""
    loaded = g3.with_theta(LOADED)
    t = np.arange(n + 10) * 0.1
    r = 25 + 10 * np.sin(2 * np.pi * 0.2 * t) if ref is None else ref
    x = np.zeros(2)
    ys = []
    for k in range(n):
        u = ctrl.step(x[0], r[k + 1: k + 6])
        assert np.isfinite(u)
        assert -10.0 <= u <= 10.0
        x = (g3 if k < switch else loaded).step_numpy(x, u)
        ys.append(x[0])
    return np.abs(np.array(ys) - r[1: n + 1])


@pytest.mark.parametrize("solver", ["osqp", "active-set"])
def test_ampc_recovers_after_parameter_jump(g3, solver):
    e_mpc = run_switching(mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, solver=solver), g3)
    e_ampc = run_switching(AdaptiveMPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, solver=solver), g3)
    after = slice(900, 1200)  # re-converged
    assert e_mpc[after].mean() > 0.5          # the fixed model is clearly off
    assert e_ampc[after].mean() <= 0.5 * e_mpc[after].mean()
    assert e_ampc[after].mean() < 0.05


def test_estimates_converge_with_persistent_excitation(g3):
    rng = np.random.default_rng(3)
    ref = np.repeat(rng.uniform(5, 35, 200), 8)   # random steps: persistently exciting
    ctrl = AdaptiveMPC(g3.with_theta([1.3, -0.4, 0.3]), Hp=5, Hu=5, Q=1.0, R=0.1,
                       rls=mm.RLS([1.3, -0.4, 0.3], P0=1e3))
    loaded = g3.with_theta(LOADED)
    x = np.zeros(2)
    for k in range(1500):
        u = ctrl.step(x[0], ref[k + 1: k + 6])
        x = loaded.step_numpy(x, u)
    np.testing.assert_allclose(ctrl.rls.theta, LOADED, atol=1e-6)
    np.testing.assert_allclose(ctrl.info.extra["theta"], LOADED, atol=1e-6)


def test_rebuilt_matrices_equal_a_fresh_design(g3):
    # the lean per-step rebuild gives the same QP as building the MPC from scratch
    loaded = g3.with_theta(LOADED)
    for kw in (dict(), dict(solver="active-set"), dict(constrained=False),
               dict(Hp=20, Hu=10), dict(Hp=4, Hu=1, Q=[0, 0, 0, 1], R=0.0)):
        args = {**dict(Hp=5, Hu=5, Q=1.0, R=0.1), **kw}
        a = mm.AdaptiveMPC(g3, **args)
        a.update_model(loaded)             # the lean rebuild, where it applies
        b = mm.MPC(loaded, **args)         # the full block condensing
        assert not a.law.full
        assert b.law.full
        assert np.allclose(a.condensed.H, b.condensed.H)  # also derives the deferred QP data
        for att in ("Fq", "K", "Cchk", "P", "Pqp"):
            np.testing.assert_allclose(getattr(a.law.qp, att), getattr(b.law.qp, att),
                                       rtol=1e-12, atol=1e-12)
        r = 30 + 10 * np.sin(np.arange(40) * 0.3)
        tol = 1e-6 if a.solver == "osqp" and a.constrained else 1e-9  # OSQP eps 1e-8
        lean = mm.MPC(g3, **args)
        lean.use_law(a.law)                # the MPC step on the lean law, no estimator
        for k in range(30):
            ua = lean.step(20.0 + k, r[k:k + 5])
            assert ua == pytest.approx(b.step(20.0 + k, r[k:k + 5]), abs=tol)


def test_g2_structure(g3):
    # Eq. 5.36-5.38: phi = [l(k-1), l(k-2), u(k-1), u(k-2)]; the signfix G2 as the true plant
    g2 = mm.catalog.load("thesis-g2-signfix", y_op=0.0)
    nominal = g2.with_theta([1.0, -0.2, 0.3, 0.1])
    ctrl = AdaptiveMPC(nominal, Hp=4, Hu=4, rls=mm.RLS(nominal.theta, P0=1e3))
    rng = np.random.default_rng(0)
    ref = np.repeat(rng.uniform(2, 30, 300), 10)
    plant = mm.ModelPlant(g2)
    y = plant.reset().displacement
    for k in range(2500):
        y = plant.step(ctrl.step(y, ref[k + 1: k + 5])).displacement
    np.testing.assert_allclose(ctrl.rls.theta, g2.theta, atol=1e-5)


def test_bad_measurements_keep_estimate_and_bounds(g3):
    ctrl = AdaptiveMPC(g3, Hp=5, Hu=5)
    rng = np.random.default_rng(1)
    for k in range(3000):
        y = rng.normal(30, 100)
        if k % 7 == 0:
            y = np.nan
        elif k % 11 == 0:
            y = np.inf
        theta_before = ctrl.rls.theta
        u = ctrl.step(y, rng.uniform(0, 100))
        assert np.isfinite(u)
        assert -10.0 <= u <= 10.0
        if not np.isfinite(y):
            np.testing.assert_array_equal(ctrl.rls.theta, theta_before)
    assert np.all(np.isfinite(ctrl.rls.theta))


def test_reset_restores_nominal(g3):
    ctrl = AdaptiveMPC(g3, Hp=5, Hu=5)
    run_switching(ctrl, g3, n=700, switch=10)
    assert not np.allclose(ctrl.model.theta, g3.theta)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.model.theta, g3.theta)
    np.testing.assert_array_equal(ctrl.rls.theta, g3.theta)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(rls="x"), "rls"),
    (dict(rls=mm.RLS([1.0, 2.0], P0=1.0)), "rls"),
    (dict(Hp=0), "Hp"),
])
def test_bad_arguments(g3, kwargs, match):
    with pytest.raises(ValueError, match=match):
        AdaptiveMPC(g3, **{**dict(Hp=5, Hu=5), **kwargs})


def test_exact_path_equals_independent_solver_every_step(g3):
    # the active-set AMPC (box QP rebuilt each step, K skipped after constrained steps) gives the
    # same commands as AMPC solving its QP with quadprog, on a mostly saturated reference
    t = np.arange(700) * 0.1
    ref = 60 + 40 * np.sin(2 * np.pi * 0.2 * t)
    a = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    b = AdaptiveMPC(g3, Hp=5, Hu=5, solver="qpsolvers:quadprog")
    loaded = g3.with_theta(LOADED)
    x = np.zeros(2)
    n_solved = 0
    for k in range(600):
        ua = a.step(x[0], ref[k + 1: k + 6])
        ub = b.step(x[0], ref[k + 1: k + 6])
        assert ua == pytest.approx(ub, abs=1e-8)
        n_solved += a.info.status == "solved"
        x = (g3 if k < 300 else loaded).step_numpy(x, ua)
    assert n_solved > 100


def _reference_ampc(g3, **kw):
    """AMPC on the numpy references everywhere: rebuild, box QP and the RLS arithmetic."""
    b1 = float(g3.theta[g3.na])
    rls = mm.RLS(g3.theta, P0=1e3, forgetting=0.98, sign_index=g3.na, min_abs=0.1 * abs(b1),
                 innovation_gate=mm.InnovationGate(k=6.0, floor=2.0), compiled=False)
    return AdaptiveMPC(g3, rls=rls, compiled=False, **kw)


@pytest.mark.parametrize("ref_kind", ["saturated sine", "levels", "spikes"])
def test_compiled_ampc_equals_the_numpy_references(g3, ref_kind):
    # issue "speed" item 5: the compiled step gives the commands of the numpy paths to 1e-9 V
    # (the saturated thesis sine 95 +/- 25 mm on the printed G3, random levels, and spikes
    # that the innovation gate refuses), with a parameter jump of the plant half-way
    rng = np.random.default_rng(3)
    t = np.arange(1300) * 0.1
    ref = {"saturated sine": 95 + 25 * np.sin(2 * np.pi * 0.2 * t),
           "levels": np.repeat(rng.uniform(0, 130, 140), 10)[:1300],
           "spikes": 30 + 15 * np.sin(2 * np.pi * 0.2 * t)}[ref_kind]
    a = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    b = _reference_ampc(g3, Hp=5, Hu=5, solver="active-set")
    assert a._rb is not None
    assert b._rb is None
    loaded = g3.with_theta(LOADED)
    x = np.zeros(2)
    worst, statuses = 0.0, set()
    for k in range(1200):
        y = x[0] + (40.0 if ref_kind == "spikes" and k % 97 == 50 else 0.0)
        ua = a.step(y, ref[k + 1: k + 6])
        ub = b.step(y, ref[k + 1: k + 6])
        worst = max(worst, abs(ua - ub))
        assert a.info.status == b.info.status
        statuses.add(a.info.status)
        x = (g3 if k < 600 else loaded).step_numpy(x, ua)
    assert worst <= 1e-9
    np.testing.assert_allclose(a.rls.theta, b.rls.theta, rtol=1e-9)
    assert {"solved", "fast_path"} <= statuses
    # and what a reader of the deferred matrices sees is the same (from estimates that differ
    # by rounding, accumulated over 1,200 samples)
    np.testing.assert_allclose(a.condensed.H, b.condensed.H, rtol=1e-9)
    np.testing.assert_allclose(a.law.K, b.law.K, rtol=1e-9, atol=1e-12)


def test_compiled_rebuild_refuses_a_non_finite_estimate_and_keeps_the_model(g3):
    a = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    a.step(10.0, 30.0)
    a.step(10.5, 30.0)
    H0 = a.condensed.H.copy()
    law = a.law
    assert a._compiled_law(np.array([np.inf, 0.1, 0.2])) is None
    with pytest.raises(ValueError, match=r"theta must contain only finite values \[-\]"):                 # and the whole route refuses it
        a._set_theta(np.array([np.inf, 0.1, 0.2]))
    assert a.law is law
    np.testing.assert_array_equal(a.condensed.H, H0)


def test_a_bad_reference_raises_before_the_estimate_moves(g3):
    a = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    b = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    for k in range(20):
        a.step(10.0 + k, 40.0)
        b.step(10.0 + k, 40.0)
    for bad in (np.nan, [30.0, np.inf], []):
        with pytest.raises(ValueError, match="r must"):
            a.step(35.0, bad)
    for k in range(30):
        assert a.step(30.0 + 0.1 * k, 40.0) == b.step(30.0 + 0.1 * k, 40.0)
    np.testing.assert_array_equal(a.rls.theta, b.rls.theta)


def test_the_mpc_keywords_are_the_mpcs():
    # AdaptiveMPC names MPC's keyword-only settings itself (it holds an MPC, not subclasses
    # it): the same names, defaults and kinds, so a rerun records and rebuilds them
    import inspect

    own = inspect.signature(AdaptiveMPC.__init__).parameters
    for name, p in inspect.signature(mm.MPC.__init__).parameters.items():
        assert name in own, name
        assert (own[name].kind, own[name].default) == (p.kind, p.default), name


def test_the_mpcs_settings_and_read_outs_are_the_adaptive_mpcs(g3):
    kw = dict(Hp=6, Hu=3, Q=2.0, R=0.3, u_min=-4.0, u_max=6.0, du_max=0.5,
              solver_settings={"max_iter": 4000})
    a, m = AdaptiveMPC(g3, **kw), mm.MPC(g3, **kw)
    names = {n for n in dir(m) if not n.startswith("_")} - {"set_preview", "step_preview"}
    assert names <= {n for n in dir(a) if not n.startswith("_")}
    assert not isinstance(a, mm.MPC)
    for n in ("Hp", "Hu", "Ts", "u_min", "u_max", "y_op", "u_op", "na", "nx", "n_p",
              "constrained", "solver", "solver_settings", "du_min", "du_max", "y_min", "y_max",
              "soft_weight", "disturbance", "disturbance_gain", "layout", "bounds",
              "exact_completions", "last_u_prev"):
        assert getattr(a, n) == getattr(m, n), n
    for n in ("Q", "R", "last_parameters"):
        np.testing.assert_array_equal(getattr(a, n), getattr(m, n), err_msg=n)
    np.testing.assert_array_equal(a.condensed.H, m.condensed.H)
    for ctrl in (a, m):
        ctrl.step(20.0, 60.0)
    assert a.info.status == m.info.status == "solved"
    assert a.last_u_prev == m.last_u_prev
    np.testing.assert_array_equal(a.last_qp().q, m.last_qp().q)
    assert isinstance(a.qp_solver, type(m.qp_solver))


def test_a_substituted_certified_solver_reaches_the_mpc(g3):
    # the campaign's forced double solver failure (campaign.inject.exact_disabled) substitutes
    # certified_solver on the class; the MPC the adaptive MPC steps with uses it
    from mpc_muscle.campaign.inject import AdaptiveMPCNoExact

    a = AdaptiveMPCNoExact(g3, Hp=5, Hu=5)
    assert type(a.qp_solver).__name__ == "FailingExact"
    assert type(AdaptiveMPC(g3, Hp=5, Hu=5).qp_solver) is mm.qp.certified.CertifiedSolver


def test_a_rerun_rebuilds_the_mpc_keywords(g3):
    from mpc_muscle.recipes import decode, encode

    again = decode(encode(AdaptiveMPC(g3, Hp=5, Hu=2, du_max=0.4, soft_weight=2e3)))
    assert isinstance(again, AdaptiveMPC)
    assert (again.du_max, again.soft_weight, again.Hu) == (0.4, 2e3, 2)

"""The adaptive MPC's compiled step (one call: bookkeeping, rebuild, box QP; the law made when
read) gives the commands of its law evaluated straightforwardly with numpy, step by step.

Regression guard of the fast path of ``AdaptiveMPC.step`` (``_step_fast``, ``_rebuild_solve``):
on the bench's saturated thesis sine (95 +/- 25 mm on the printed G3), a tracking sine and a
3.5 kg load on the virtual rig, 2,000+ steps each, every command equals

* the same controller on its general route (the per-step law built and adopted, the MPC's
  two-part step: the code before the fast path), bit for bit, and
* a numpy evaluation of the law of the step's estimate: the full block condensing of
  ``ARX.with_theta(theta)`` (``MPCLaw.build``), the box QP in the absolute inputs
  (``input_space_qp``) solved from cold by the numpy reference ``solve_box_qp``, to 1e-12 V
  or, where the box QP is ill-conditioned, to its rounding (``eps cond(P_v) max(1, max|v|)``: 7e-12 V
  on the rig run, where cond(P_v) ~ 1e4, for the code before the fast path as for it);

and the law read from the controller is the one of its estimate.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.controllers.adaptive import AdaptiveMPC
from mpc_muscle.qp.box_active_set import solve_box_qp
from mpc_muscle.qp.box_warm import input_space_qp
from mpc_muscle.qp.mpc_law import MPCLaw

N_STEPS = 2100
LOADED = [1.5, -0.56, 0.25]   # a parameter jump of the plant half-way (as test_adaptive_mpc)


def numpy_command(ctrl: AdaptiveMPC, theta: np.ndarray,
                  p: np.ndarray) -> tuple[float, float]:
    """The command [V] of the law of ``theta`` for ``p`` in numpy, and its rounding scale [V].

    The scale ``eps cond(P_v) max(1, max|v|)`` bounds what two correct evaluations in different
    orders (LAPACK's solve here, the kernel's Cholesky loops) may differ by.
    """
    m = ctrl.nominal.with_theta(theta)
    law = MPCLaw.build(m.A, m.B, m.C, ctrl.layout, ctrl.Hu, ctrl.Q, ctrl.R, ctrl.u_min,
                       ctrl.u_max, ctrl.u_op, ctrl.y_op, True, ctrl.bounds)
    d = law.qp
    Pv, Fv = input_space_qp(d.P, d.Fq, ctrl.layout.iu)
    lo = np.full(ctrl.Hu, ctrl.u_min - ctrl.u_op)
    hi = np.full(ctrl.Hu, ctrl.u_max - ctrl.u_op)
    v, _, _ = solve_box_qp(Pv, Fv @ p, lo, hi)
    scale = np.finfo(float).eps * np.linalg.cond(Pv) * max(1.0, float(np.abs(v).max()))
    return min(max(float(v[0]) + ctrl.u_op, ctrl.u_min), ctrl.u_max), scale


def _scenario(name: str):
    """``(model, measure(k, x_or_plant), advance)`` closures of one closed loop."""
    t = np.arange(N_STEPS + 10) * 0.1
    if name == "rig 3.5 kg":
        g3 = mm.catalog.load("thesis-g3")                      # y_op 95 mm
        ref = 95.0 + 20.0 * np.sin(2 * np.pi * 0.1 * t)
        return g3, ref, mm.VirtualRig(Ts=0.1, load_kg=3.5, seed=4)
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)               # the bench's printed model
    ref = {"saturated sine": 95 + 25 * np.sin(2 * np.pi * 0.2 * t),
           "tracking sine": 30 + 15 * np.sin(2 * np.pi * 0.2 * t)}[name]
    return g3, ref, None


@pytest.mark.parametrize("name", ["saturated sine", "tracking sine", "rig 3.5 kg"])
def test_the_compiled_step_equals_the_general_route_and_a_numpy_evaluation(name):
    model, ref, rig = _scenario(name)
    fast = AdaptiveMPC(model, Hp=5, Hu=5, solver="active-set")
    slow = AdaptiveMPC(model, Hp=5, Hu=5, solver="active-set")
    assert fast._fast_ok
    base = fast.law.base           # the full build's, shared by every lean law
    slow._fast_ok = False          # the general route: the code before the fast path
    loaded = model.with_theta(LOADED)
    x = np.zeros(model.nx)
    y = rig.reset().displacement if rig is not None else 0.0
    worst_numpy, worst_ratio, fast_steps, statuses = 0.0, 0.0, 0, set()
    for k in range(N_STEPS):
        r = ref[k + 1: k + 6]
        u = fast.step(y, r)
        fast_steps += fast._mpc.pending_law      # the law left to be made (the compiled step)
        assert u == slow.step(y, r)
        assert fast.info.status == slow.info.status
        assert fast.info.active == slow.info.active
        assert fast.info.iterations == slow.info.iterations
        np.testing.assert_array_equal(fast.info.extra["theta"], slow.info.extra["theta"])
        np.testing.assert_array_equal(fast.last_parameters, slow.last_parameters)
        statuses.add(fast.info.status)
        if k > 0:
            ref_u, scale = numpy_command(fast, fast.info.extra["theta"], fast.last_parameters)
            worst_numpy = max(worst_numpy, abs(u - ref_u))
            # beyond 1e-12 V only within 8 x the rounding scale (seen: 1.4 x)
            worst_ratio = max(worst_ratio, max(abs(u - ref_u) - 1e-12, 0.0) / scale)
        if k % 500 == 250:   # what a reader of the law sees: the law of the estimate
            law = fast.law
            assert not law.full
            np.testing.assert_array_equal(law.condensed.H, slow.law.condensed.H)
            np.testing.assert_array_equal(law.qp.Fq, slow.law.qp.Fq)
            np.testing.assert_array_equal(law.A0, slow.law.A0)
            assert law.B0 == slow.law.B0
            for att in ("Psi", "S", "Theta", "H", "ThQE"):
                np.testing.assert_array_equal(getattr(law.source, att),
                                              getattr(slow.law.source, att), err_msg=att)
            for f in dataclasses.fields(MPCLaw):
                if f.name not in ("source", "input_space", "base", "A0", "Q", "R"):
                    assert getattr(law, f.name) == getattr(slow.law, f.name), f.name
            assert law.base is base
        if rig is not None:
            y = rig.step(u).displacement
        else:
            x = (model if k < N_STEPS // 2 else loaded).step_numpy(x, u)
            y = x[0]
    assert worst_ratio <= 8.0, (worst_numpy, worst_ratio)
    if name != "rig 3.5 kg":
        assert worst_numpy <= 1e-12     # cond(P_v) small enough there for 1e-12 V outright
    assert fast_steps > N_STEPS // 2          # the compiled path ran (not only the general one)
    assert "solved" in statuses
    np.testing.assert_array_equal(fast.rls.theta, slow.rls.theta)
    np.testing.assert_array_equal(fast.rls.P, slow.rls.P)


def test_spikes_missing_samples_and_a_reset_keep_the_two_routes_equal():
    # the guards on the way: an innovation-gate refusal (replaced by the prediction), a
    # persistent change (re-synchronisation), NaN / out-of-range / non-float measurements,
    # a bad reference (ValueError, nothing moved) and a reset
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    fast = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    slow = AdaptiveMPC(g3, Hp=5, Hu=5, solver="active-set")
    slow._fast_ok = False
    t = np.arange(1300) * 0.1
    ref = 30 + 15 * np.sin(2 * np.pi * 0.2 * t)
    x = np.zeros(2)
    seen = set()
    for k in range(1200):
        y: object = float(x[0]) + (40.0 if k % 97 == 50 else 0.0)
        if 600 <= k < 606:
            y = float(x[0]) + 25.0            # a change that persists: accepted as real
        if k % 151 == 7:
            y = np.nan
        elif k % 173 == 9:
            y = 2e6                           # beyond the measurement range
        elif k % 131 == 3:
            y = np.float32(x[0])
        if k == 900:
            for c in (fast, slow):
                with pytest.raises(ValueError, match="r must"):
                    c.step(10.0, [30.0, np.inf])
        if k == 1000:
            fast.reset()
            slow.reset()
        u = fast.step(y, ref[k + 1: k + 6])
        assert u == slow.step(y, ref[k + 1: k + 6])
        assert fast.info.status == slow.info.status
        assert fast.info.extra.get("outlier") == slow.info.extra.get("outlier")
        seen.add(fast.info.status)
        seen.add(fast.rls.info.status)
        x = g3.step_numpy(x, u)
    np.testing.assert_array_equal(fast.rls.theta, slow.rls.theta)
    assert {"rejected_outlier", "outlier_restart", "bad_measurement"} <= seen


def test_the_regressor_gather_is_the_models_regressor():
    # AdaptiveMPC._regressor gathers phi(k-1) from [x(k-1); u(k-1)]: ARX.regressor's
    rng = np.random.default_rng(0)
    for na, nb, nk in [(2, 1, 1), (2, 2, 1), (1, 1, 1), (3, 2, 2), (2, 1, 3)]:
        theta = np.concatenate([[0.5] + [0.1] * (na - 1), [0.3] * nb])
        m = mm.ARX(theta, na=na, nb=nb, nk=nk, Ts=0.1)
        a = AdaptiveMPC(m, Hp=4, Hu=2, solver="active-set")
        for _ in range(5):
            a._hx.x[:] = rng.normal(size=m.nx)
            a._u1 = float(rng.normal())
            a._xu[-1] = a._u1
            np.testing.assert_array_equal(a._regressor(), m.regressor(a._hx.x, a._u1))


def test_the_flat_law_is_the_lean_law_of_the_rebuild():
    # the law made from the flat rebuild's array (FlatLawMaker) is MPCLaw.lean of the seven
    # arrays of the compiled rebuild (rebuild_kernel) for the same estimate, field by field
    from mpc_muscle.qp.condensing import StepResponse

    g3 = mm.catalog.load("thesis-g3")
    a = AdaptiveMPC(g3, Hp=5, Hu=4, solver="active-set")
    for k in range(40):
        a.step(90.0 + 0.3 * k, 100.0)
    theta = a.rls.theta + np.array([0.01, -0.02, 0.03])
    law = a._compiled_law(theta)
    a0, b0, na, npu = a._rb_layout
    lay = a.layout
    A, b = np.zeros((a.nx, a.nx)), np.zeros(a.nx)
    Psi, S, Theta, H, ThQE, Pv, Fv, ok = a._rb(theta, a0, b0, na, npu, a._c_t, a._Q_t, a._R_t,
                                                lay.n_p, lay.ix, lay.iu, a.Hu, A, b)
    assert ok
    ref = a._mpc.adopted_law.lean(StepResponse(Psi, S, Theta, H, ThQE), A[0].copy(),
                                  float(b[0]), input_space=(Pv, Fv))
    assert type(law) is MPCLaw
    assert isinstance(law.source, StepResponse)
    assert not law.full
    for f in dataclasses.fields(MPCLaw):
        got, want = getattr(law, f.name), getattr(ref, f.name)
        if f.name == "source":
            for att in ("Psi", "S", "Theta", "H", "ThQE"):
                np.testing.assert_array_equal(getattr(got, att), getattr(want, att))
                assert getattr(got, att).shape == getattr(want, att).shape
        elif f.name == "input_space":
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)
                assert g.shape == w.shape
        elif isinstance(want, np.ndarray):
            np.testing.assert_array_equal(got, want)
        else:
            assert got is want or got == want, f.name
    # the derived parts, as a reader (or the C export) computes them
    np.testing.assert_array_equal(law.K, ref.K)
    np.testing.assert_array_equal(law.Cchk, ref.Cchk)
    np.testing.assert_array_equal(law.qp.Pqp, ref.qp.Pqp)
    np.testing.assert_array_equal(law.condensed.Psi, ref.condensed.Psi)
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.source.H = H

"""QP layer: problem validation, the stateful OSQP backend, qpsolvers backends, the exact box
active-set solver. References: quadprog (Goldfarb-Idnani dual active set, exact to rounding)."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import qpsolvers
from conftest import TOL_EXACT, TOL_OSQP

from mpc_muscle.qp import (
    BoxActiveSet,
    OSQPBackend,
    QPProblem,
    QpsolversBackend,
    QPStatus,
    make_backend,
)
from mpc_muscle.qp.osqp_backend import STATUS_MAP, map_status


def random_qp(rng: np.random.Generator, n: int = 4, m: int = 4) -> QPProblem:
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.5 * np.eye(n)
    A = rng.normal(size=(m, n))
    return QPProblem(P=P, q=5 * rng.normal(size=n), A=A, l=-np.ones(m), u=np.ones(m))


def quadprog_x(pr: QPProblem) -> np.ndarray:
    G = np.vstack([pr.A, -pr.A])
    h = np.concatenate([pr.u, -pr.l])
    keep = np.isfinite(h)
    return qpsolvers.solve_qp(np.array(pr.P), np.array(pr.q), G[keep], h[keep],
                              solver="quadprog")


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(P=np.ones((2, 3)), q=[0, 0], A=np.eye(2), l=[0, 0], u=[1, 1]), "square"),
    (dict(P=[[1.0, 2.0], [0.0, 1.0]], q=[0, 0], A=np.eye(2), l=[0, 0], u=[1, 1]), "symmetric"),
    (dict(P=np.eye(2), q=[0, 0, 0], A=np.eye(2), l=[0, 0], u=[1, 1]), "q must have 2"),
    (dict(P=np.eye(2), q=[0, 0], A=np.eye(3), l=[0, 0], u=[1, 1]), "A must have shape"),
    (dict(P=np.eye(2), q=[0, 0], A=np.eye(2), l=[2, 0], u=[1, 1]), "l must be <= u"),
    (dict(P=np.eye(2), q=[np.nan, 0], A=np.eye(2), l=[0, 0], u=[1, 1]), "q must not"),
    (dict(P=np.eye(2), q=[0, 0], A=np.eye(2), l=[0], u=[1, 1]), "l must have 2"),
])
def test_problem_rejects_bad_data(kwargs, match):
    with pytest.raises(ValueError, match=match):
        QPProblem(**kwargs)


def test_problem_is_frozen():
    pr = random_qp(np.random.default_rng(0))
    with pytest.raises(AttributeError):
        pr.q = np.zeros(4)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        pr.q[0] = 1.0  # read-only buffer


def test_every_osqp_status_is_mapped():
    for member in osqp.SolverStatus:
        assert int(member) in STATUS_MAP
    assert map_status(int(osqp.SolverStatus.OSQP_SOLVED)) is QPStatus.SOLVED
    assert map_status(-12345) is QPStatus.FAILED
    assert len(set(STATUS_MAP.values())) == len(STATUS_MAP)


def test_osqp_backend_matches_quadprog_and_updates_in_place():
    rng = np.random.default_rng(1)
    pr = random_qp(rng)
    be = OSQPBackend(pr)
    for _ in range(20):
        pr = pr.with_vectors(q=5 * rng.normal(size=4), l=-rng.uniform(0.1, 2, 4),
                             u=rng.uniform(0.1, 2, 4))
        be.update(q=pr.q, l=pr.l, u=pr.u)
        sol = be.solve()
        assert sol.status is QPStatus.SOLVED
        assert sol.ok
        assert sol.iterations > 0
        assert sol.solve_time > 0
        np.testing.assert_allclose(sol.x, quadprog_x(pr), atol=TOL_OSQP)
    # a model change: new P and A values, same pattern, no new setup
    pr2 = random_qp(rng)
    sol = be.solve_problem(pr2)
    np.testing.assert_allclose(sol.x, quadprog_x(pr2), atol=TOL_OSQP)


def test_osqp_backend_reports_infeasible_and_max_iter():
    P = np.eye(2)
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    infeasible = QPProblem(P=P, q=[0, 0], A=A, l=[1.0, -np.inf], u=[np.inf, 0.0])
    sol = OSQPBackend(infeasible).solve()
    assert sol.status in (QPStatus.PRIMAL_INFEASIBLE, QPStatus.PRIMAL_INFEASIBLE_INACCURATE)
    assert not sol.ok
    pr = random_qp(np.random.default_rng(2))
    sol = OSQPBackend(pr, max_iter=1, check_termination=1).solve()
    assert sol.status is QPStatus.MAX_ITER_REACHED
    assert not sol.ok


def test_osqp_warm_start_cuts_iterations():
    pr = random_qp(np.random.default_rng(3))
    be = OSQPBackend(pr)
    first = be.solve()
    again = be.solve()  # warm-started from the solution just found
    assert again.iterations <= first.iterations


@pytest.mark.parametrize("name", ["quadprog", "daqp"])
def test_qpsolvers_backends_match_quadprog(name):
    if name not in qpsolvers.available_solvers:
        pytest.skip(f"{name} not installed")
    rng = np.random.default_rng(4)
    for _ in range(10):
        pr = random_qp(rng)
        sol = make_backend(pr, f"qpsolvers:{name}").solve()
        assert sol.ok
        np.testing.assert_allclose(sol.x, quadprog_x(pr), atol=1e-9)


def test_qpsolvers_backend_rejects_unknown_solver():
    with pytest.raises(ValueError, match="solver must be one of"):
        QpsolversBackend(random_qp(np.random.default_rng(0)), "no-such-solver")


@pytest.mark.parametrize("precompute", [False, True])
def test_box_active_set_is_exact(precompute):
    rng = np.random.default_rng(5)
    n, n_p = 5, 7
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    F = rng.normal(size=(n, n_p))
    lo, hi = -np.ones(n), 2 * np.ones(n)
    box = BoxActiveSet(P, F, lo, hi, precompute=precompute)
    n_active = 0
    for _ in range(300):
        p = np.append(rng.normal(scale=3, size=n_p - 1), 1.0)
        v, reg, _it = box.solve(p)
        ref = qpsolvers.solve_qp(P, F @ p, lb=lo, ub=hi, solver="quadprog")
        np.testing.assert_allclose(v, ref, atol=TOL_EXACT)
        v0, _, _ = box.solve_first(p)
        assert abs(v0 - ref[0]) <= TOL_EXACT
        n_active += bool(reg.active)
    assert n_active > 50  # the bounds were really active


def test_box_active_set_rejects_bad_data():
    with pytest.raises(ValueError, match="positive definite"):
        BoxActiveSet(np.zeros((2, 2)), np.zeros((2, 3)), [-1, -1], [1, 1])
    with pytest.raises(ValueError, match="lo < hi"):
        BoxActiveSet(np.eye(2), np.zeros((2, 3)), [1, -1], [1, 1])


def _random_box(rng, n, n_p):
    M = rng.normal(size=(n, n))
    return M @ M.T + 0.1 * np.eye(n), rng.normal(size=(n, n_p)), -np.ones(n), 2 * np.ones(n)


def test_box_cache_is_bounded_and_least_recently_used_goes_first():
    rng = np.random.default_rng(6)
    P, F, lo, hi = _random_box(rng, 8, 10)
    free = BoxActiveSet(P, F, lo, hi, adaptive=False)
    one = free.unconstrained.nbytes
    box = BoxActiveSet(P, F, lo, hi, max_bytes=6 * one, adaptive=False)
    keys = [tuple(int(v) for v in rng.integers(-1, 2, 8)) for _ in range(40)]
    for key in keys:
        box.region(key)
        assert box.cache_bytes <= 6 * one + 2 * one       # budget (laws of a few sizes)
    assert (0,) * 8 in box._cache                          # the free law is never evicted
    assert keys[-1] in box._cache
    assert keys[0] not in box._cache
    box.region(keys[-3])                                    # a use refreshes a law ...
    for key in keys[:3]:
        box.region(key)                                     # ... so newer ones go first
    assert keys[-3] in box._cache


def test_long_horizon_random_levels_stay_within_32_mb_and_exact():
    # right-answers issue, item 5: Hp = Hu = 40 on a random-level reference (0-130 mm held
    # 5 samples) grew the cache to 11,865 laws / 386 MB in 6,000 steps
    import daqp

    import mpc_muscle as mm
    from mpc_muscle.controllers.mpc import MPC

    g3 = mm.catalog.load("thesis-g3", y_op=0.0)
    H, N = 40, 1200
    levels = mm.references.random_levels(N + H + 1)
    ctrl = MPC(g3, Hp=H, Hu=H, solver="active-set")
    plant = mm.ModelPlant(g3)
    y = plant.reset().displacement
    box = ctrl.solve_strategy.box
    went_uncached = False
    for k in range(N):
        u = ctrl.step(y, levels[k + 1:k + 1 + H])
        went_uncached |= box.uncached
        assert box.cache_bytes <= 32 * 2**20
        if k % 97 == 0:       # the same box QP, DAQP called directly
            v, _, flag, _ = daqp.solve(box.P, box.F @ ctrl.last_parameters, np.zeros((0, H)), box.hi,
                                       box.lo, np.zeros(H, dtype=np.int32), primal_tol=1e-12,
                                       dual_tol=1e-12)
            assert flag == 1
            assert abs(min(max(v[0], -10.0), 10.0) - u) <= 1e-9
        y = plant.step(u).displacement
    assert went_uncached
    # steady operation (a constant reachable reference: cached active sets again) brings
    # the cache back
    for _ in range(600):
        u = ctrl.step(y, 60.0)
        y = plant.step(u).displacement
    assert not box.uncached


def test_certified_solver_completes_an_unfinished_osqp_solve_exactly():
    from mpc_muscle.qp import CertifiedSolver

    rng = np.random.default_rng(7)
    n_exact = 0
    for _ in range(20):
        pr = random_qp(rng, n=5, m=6)
        ref = quadprog_x(pr)
        cs = CertifiedSolver(pr, "osqp", max_iter=2, check_termination=1)
        res = cs.solve()
        assert res.ok
        assert res.exact
        assert res.primary.status is QPStatus.MAX_ITER_REACHED
        np.testing.assert_allclose(res.solution.x, ref, atol=1e-8)
        n_exact += cs.exact_completions
    assert n_exact == 20


def test_certified_solver_accepts_osqp_only_within_its_bound():
    from mpc_muscle.qp import CERTIFY_TOL, CertifiedSolver

    rng = np.random.default_rng(8)
    for loose in (False, True):
        for _ in range(20):
            pr = random_qp(rng, n=5, m=6)
            ref = quadprog_x(pr)
            kw = {"eps_abs": 1e-2, "eps_rel": 1e-2} if loose else {}
            res = CertifiedSolver(pr, "osqp", **kw).solve()
            assert res.ok
            if not res.exact:  # accepted: the certificate holds, and so does the truth
                assert res.error_bound <= CERTIFY_TOL
                assert abs(res.solution.x[0] - ref[0]) <= res.error_bound + 1e-12
            else:
                np.testing.assert_allclose(res.solution.x, ref, atol=1e-8)


def test_certified_solver_follows_matrix_updates():
    from mpc_muscle.qp import CertifiedSolver

    rng = np.random.default_rng(9)
    pr = random_qp(rng, n=4, m=4)
    cs = CertifiedSolver(pr, "osqp", max_iter=2, check_termination=1)
    cs.solve()
    M = rng.normal(size=(4, 4))
    P2 = M @ M.T + np.eye(4)
    cs.update(P=np.triu(P2) + np.triu(P2, 1).T)
    res = cs.solve()
    ref = quadprog_x(QPProblem(P=P2, q=pr.q, A=pr.A, l=pr.l, u=pr.u))
    np.testing.assert_allclose(res.solution.x, ref, atol=1e-8)
    with pytest.raises(ValueError, match="tol"):
        CertifiedSolver(pr, tol=0.0)


def test_polish_of_the_right_active_set_is_the_exact_optimum_and_certified():
    # issue 27: the certified solver polishes the primary's active set; with DAQP's
    # multipliers (the right set) the polished point is quadprog's optimum, its gap bound at
    # rounding level, the compiled kernel equal to the Python reference; a wrong sign refused
    from mpc_muscle.qp.certificate import DualityCertificate
    from mpc_muscle.qp.exact_backend import ExactDenseBackend
    from mpc_muscle.qp.polish_kernel import compiled_polish, polish_kernel

    kernel = compiled_polish()
    rng = np.random.default_rng(11)
    n_active = 0
    for _ in range(40):
        pr = random_qp(rng, n=5, m=7)
        ref = quadprog_x(pr)
        ex = ExactDenseBackend(pr).solve()
        assert ex.status is QPStatus.SOLVED
        cert = DualityCertificate(np.array(pr.P))
        args = (cert.P, cert.pinv, cert.Li, np.array(pr.A), np.array(pr.q), np.array(pr.l),
                np.array(pr.u), ex.y, 1e-9, 1e-8, 1e30)
        outs = []
        for fn in (kernel, polish_kernel):
            x, y = np.empty(5), np.empty(7)
            err = fn(*args, x, y)
            outs.append((err, x, y))
            assert err <= 1e-7
            np.testing.assert_allclose(x, ref, atol=1e-9)
            # the certificate's own bound of the polished point is at rounding level too
            assert cert.bound(np.array(pr.q), np.array(pr.A), np.array(pr.l), np.array(pr.u),
                              x, y) <= 1e-7
        np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=0, atol=1e-13)
        act = np.abs(ex.y) > 1e-9
        n_active += int(act.any())
        if act.any():   # a multiplier of the wrong sign for its bound is not an optimum
            i = int(np.flatnonzero(act)[0])
            y_bad = ex.y.copy()
            y_bad[i] = -y_bad[i]
            assert kernel(*args[:7], y_bad, *args[8:], np.empty(5), np.empty(7)) == np.inf
    assert n_active > 20


def test_default_mpc_polishes_osqp_instead_of_completing_with_daqp():
    # issue 27: on the saturated sine the duality bound of OSQP's own answer (1e-8
    # tolerances) is ~1e-4 V, and DAQP completed 92 % of the QPs; the polished answers are
    # certified and equal the exact active-set path's commands
    from mpc_muscle.controllers.mpc import MPC
    from mpc_muscle.dynamics.arx import ARX

    g3 = ARX.from_tf([0.1766, 0.0], [1.0, -1.4406, 0.4619], 0.1)
    ours, exact = MPC(g3, Hp=5, Hu=5), MPC(g3, Hp=5, Hu=5, solver="active-set")
    t = 0.1 * np.arange(330)
    ref = 95.0 + 25.0 * np.sin(2 * np.pi * 0.2 * t)
    y1 = y2 = 0.0
    n_qp = 0
    for k in range(300):
        u = ours.step(y1, ref[k + 1:k + 6])
        assert u == pytest.approx(exact.step(y1, ref[k + 1:k + 6]), abs=1e-9)
        if ours.info.status == "solved":
            n_qp += 1
            assert ours.info.extra["error_bound"] <= 1e-6
        y1, y2 = 1.4406 * y1 - 0.4619 * y2 + 0.1766 * u, y1
    qp = ours.qp_solver
    assert n_qp > 200
    assert qp.polished >= 0.95 * n_qp
    assert qp.exact_completions <= 0.05 * n_qp

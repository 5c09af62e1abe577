"""Code generation of the MPCs (issue "embedded code generation"): MPC (input, rate and soft
output bounds), OneCoincidentMPC and AdaptiveMPC as C, run in lockstep with Python on the rig.

The Python references solve exactly: solver="active-set" (box QP) or "daqp" (rate / soft
bounds); the C solves the same QP exactly, so the commands agree to rounding (<= 1e-9 V)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from codegen_support import ABSURD, compiled, lockstep, needs_cc, reference_signal

import mpc_muscle as mm
from mpc_muscle.codegen.emitters.mpc import MAX_HU
from mpc_muscle.codegen.emitters.mpc_adaptive import rebuild_function
from mpc_muscle.qp.box_warm import input_space_qp

N = 10_000

MPC_CASES = {
    "box": dict(solver="active-set"),
    "rate": dict(solver="daqp", du_min=-0.3, du_max=0.3),
    "soft": dict(solver="daqp", y_min=20.0, y_max=110.0, soft_weight=1e4),
    "rate+soft": dict(solver="daqp", du_min=-1.0, du_max=0.5, y_max=100.0, soft_weight=1e3),
}


def _mpc(**kw):
    return mm.configs.resolve("MPC", **kw).build()


def _check(upy, uc, spy, sc, tol=1e-9):
    assert np.all(np.isfinite(uc))
    assert np.max(np.abs(np.subtract(upy, uc))) <= tol
    assert spy == sc


@needs_cc
@pytest.mark.parametrize("case", list(MPC_CASES))
def test_mpc_in_c_equals_exact_python_on_the_rig(tmp_path, case):
    kw = MPC_CASES[case]
    py, c = _mpc(**kw), compiled(_mpc(**kw), tmp_path)
    upy, uc, spy, sc = lockstep(py, c, n=N, load_kg=3.5, preview=py.Hp, bad_every=97)
    _check(upy, uc, spy, sc)
    assert "solved" in sc
    assert "fast_path" in sc
    assert "bad_measurement" in sc


@needs_cc
def test_mpc_exported_from_the_osqp_config_is_the_exact_solution(tmp_path):
    # the thesis config solves with OSQP (certified to 1e-6 V); its C is the exact QP solution
    c = compiled(_mpc(), tmp_path)
    upy, uc, _, _sc = lockstep(_mpc(solver="explicit"), c, n=3000, preview=5)
    assert np.max(np.abs(np.subtract(upy, uc))) <= 1e-9
    upy, uc, _, _ = lockstep(_mpc(), c.__class__(c.export, c.library), n=3000, preview=5)
    assert np.max(np.abs(np.subtract(upy, uc))) <= 1e-6


@needs_cc
def test_mpc_with_an_input_operating_point_and_unconstrained(tmp_path):
    g3 = mm.configs.nominal("thesis-g3")
    model = mm.ARX(g3.theta, g3.na, g3.nb, g3.nk, g3.Ts, y_op=95.0, u_op=0.5)
    for i, kw in enumerate((dict(solver="active-set", u_min=-2.0, u_max=3.0),
                            dict(constrained=False),
                            dict(solver="daqp", du_min=-0.4, du_max=0.4, y_min=30.0))):
        py = mm.MPC(model, 4, 3, R=0.05, **kw)
        c = compiled(mm.MPC(model, 4, 3, R=0.05, **kw), tmp_path / str(i))
        _check(*lockstep(py, c, n=3000, preview=4, bad_every=53))


@needs_cc
@pytest.mark.parametrize("Tref", [0.0, 0.05])
def test_one_point_mpc_in_c_equals_python(tmp_path, Tref):
    py = mm.configs.resolve("MPC-1pt").build()
    kw = dict(Hp=py.Hp, Tref=Tref)
    py = mm.OneCoincidentMPC(py.model, **kw)
    c = compiled(mm.OneCoincidentMPC(py.model, **kw), tmp_path)
    upy, uc, spy, sc = lockstep(py, c, n=N, load_kg=3.5, preview=4, bad_every=101)
    _check(upy, uc, spy, sc)
    assert "bad_measurement" in sc
    assert "ok" in sc


def _ampc():
    return mm.configs.resolve("AMPC", solver="active-set").build()


def test_ampc_rebuild_function_equals_the_python_rebuild():
    # the CasADi rebuild against the box QP of the controller's law after its (lean) rebuild,
    # and against a fixed MPC of the same model (the block condensing)
    py = _ampc()
    f = rebuild_function(py)
    for th in ([1.4406, -0.4619, 0.1766], [1.2, -0.3, 0.05], [0.9, 0.05, 0.4]):
        model = py.nominal.with_theta(th)
        py.update_model(model)
        fixed = mm.MPC(model, py.Hp, py.Hu, py.Q, py.R, py.u_min, py.u_max, solver="active-set")
        assert not py.law.full
        assert fixed.law.full
        pv, fv = (np.array(a) for a in f(np.array(th)))
        for law in (py.law, fixed.law):
            Pv, Fv = input_space_qp(law.qp.P, law.qp.Fq, law.layout.iu)
            assert np.allclose(pv.reshape(py.Hu, py.Hu), Pv, rtol=1e-13, atol=1e-12)
            assert np.allclose(fv.reshape(py.Hu, py.n_p), Fv, rtol=1e-13, atol=1e-12)


@needs_cc
def test_ampc_in_c_equals_python_on_the_rig(tmp_path):
    c = compiled(mm.configs.resolve("AMPC").build(), tmp_path)   # exported from the OSQP config
    upy, uc, spy, sc = lockstep(_ampc(), c, n=N, load_kg=3.5, preview=5, bad_every=97)
    _check(upy, uc, spy, sc)
    assert "solved" in sc
    assert "bad_measurement" in sc


@needs_cc
@pytest.mark.parametrize(("nk", "kw"), [(1, dict(Hp=6, Hu=3)), (1, dict(Hp=5, constrained=False)),
                                    (2, dict(Hp=6, Hu=4, u_min=-3.0, u_max=4.0))])
def test_ampc_other_structures_and_an_input_operating_point(tmp_path, nk, kw):
    # na = nb = 2 (past inputs in the state), u_op = 0.5 V. This closed loop amplifies
    # rounding: the Python AMPC's own two implementations (compiled=True / False) part by
    # > 1e-9 V after 40 steps and by 8e-3 V after 3000; C and Python agree to 1e-9 V over 300.
    m = mm.ARX([1.2, -0.35, 0.15, 0.1], 2, 2, nk, 0.1, y_op=95.0, u_op=0.5)
    py = mm.AdaptiveMPC(m, solver="active-set", **kw)
    c = compiled(mm.AdaptiveMPC(m, solver="active-set", **kw), tmp_path)
    _check(*lockstep(py, c, n=300, load_kg=3.5, preview=py.Hp, bad_every=37))


@needs_cc
def test_ampc_without_an_innovation_gate_as_python(tmp_path):
    # the gate's C (gate.c.jinja, shared with MRAC) is emitted only with a gate: an RLS
    # without one learns from every sample, a spike included, in C as in Python
    m = mm.catalog.load("thesis-g3")

    def ampc():
        rls = mm.RLS(m.theta, P0=1e3, forgetting=0.98, sign_index=m.na, min_abs=0.02)
        return mm.AdaptiveMPC(m, 5, solver="active-set", rls=rls)

    ex = mm.codegen.export(ampc(), tmp_path)
    assert "gate_accept" not in ex.sources[0].read_text()
    c = ex.compile()
    py = ampc()
    upy, uc, spy, sc, out = _lockstep_spikes(py, c, 600, {k: 40.0 for k in range(100, 600, 97)})
    _check(upy, uc, spy, sc)
    assert out == 0


def _lockstep_spikes(py, c, n, spikes):
    """Rig run with in-range spikes ``{k: +mm}`` added to the measurement (the gate's cases)."""
    rig = mm.VirtualRig(load_kg=0.0, Ts=py.Ts, seed=3)
    m = rig.reset()
    ref = reference_signal(n + 7, py.Ts, 3)
    upy, uc, spy, sc, out = [], [], [], [], 0
    for k in range(n):
        y = m.displacement + spikes.get(k, 0.0)
        r = ref[k + 1: k + 6]
        a, b = py.step(y, r), c.step(y, r)
        out += bool(py.info.extra.get("outlier")) + 1000 * (py.rls.info.status
                                                            == "outlier_restart")
        upy.append(a)
        uc.append(b)
        spy.append(py.info.status)
        sc.append(c.info.status)
        m = rig.step(a)
    return upy, uc, spy, sc, out


@needs_cc
def test_ampc_outliers_and_persistent_changes_as_python(tmp_path):
    spikes = {k: 40.0 for k in range(200, 3000, 150)}            # single spikes: replaced
    spikes.update({k: 25.0 for k in range(1507, 1513)})           # a run: accepted as real
    spikes.update({k: -1e300 for k in range(2200, 2203)})         # absurd: bad measurements
    c = compiled(mm.configs.resolve("AMPC").build(), tmp_path)
    upy, uc, spy, sc, out = _lockstep_spikes(_ampc(), c, 3000, spikes)
    _check(upy, uc, spy, sc)
    assert out % 1000 >= 15
    assert out // 1000 >= 1


@needs_cc
@pytest.mark.parametrize("which", ["MPC", "MPC-rate", "MPC-1pt", "AMPC"])
def test_absurd_measurements_give_the_python_safe_command(tmp_path, which):
    def build():
        if which == "MPC-rate":
            return _mpc(**MPC_CASES["rate+soft"])
        if which == "AMPC":
            return _ampc()
        return mm.configs.resolve(which, solver="active-set").build() if which == "MPC" \
            else mm.configs.resolve(which).build()

    py, c = build(), compiled(build(), tmp_path)
    ys = (*ABSURD, 10.0, 12.0, *ABSURD, "text", None, 10**400, 30.0, math.nan, 31.0)
    for y in ys:
        a, b = py.step(y, 50.0), c.step(y, 50.0)
        assert math.isfinite(b)
        assert abs(a - b) <= 1e-12
        assert py.info.status == c.info.status
    c.reset()
    py.reset()
    for y in (math.nan, 20.0, 21.0):        # a bad first measurement holds 0 V, then at rest
        assert abs(c.step(y, 40.0) - py.step(y, 40.0)) <= 1e-12
        assert py.info.status == c.info.status


@needs_cc
def test_generated_sources_allocate_nothing_and_report_their_footprint(tmp_path):
    for name, ctrl in (("box", _mpc()), ("soft", _mpc(**MPC_CASES["soft"])),
                       ("ampc", _ampc()), ("one", mm.configs.resolve("MPC-1pt").build())):
        e = mm.codegen.export(ctrl, tmp_path / name, name=name)
        src = e.sources[0].read_text()
        assert "malloc" not in src
        assert "printf" not in src
        assert "stdio" not in src
        c = e.compile()
        assert 0 < c.state_bytes <= 2048
        assert 0 < c.table_bytes <= 64 * 1024
    assert "rebuild" in (tmp_path / "ampc" / "ampc.c").read_text()


@needs_cc
def test_bench_runs_inside_c(tmp_path):
    c = compiled(_mpc(), tmp_path)
    us, ns = c.bench(np.linspace(60, 120, 2000), np.full(5, 95.0))
    assert us.shape == ns.shape == (2000,)
    assert np.all(ns >= 0)
    assert np.all(np.abs(us) <= 10)


@pytest.mark.parametrize(("kw", "match"), [
    (dict(disturbance=True), "disturbance=True cannot be exported"),
    (dict(Hp=MAX_HU + 2, Hu=MAX_HU + 1), "exceeds the exportable control horizon"),
    (dict(Hp=250, Hu=20, solver="active-set"), "64 KiB"),
])
def test_settings_that_cannot_be_exported_are_named(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        mm.codegen.export(_mpc(**kw), tmp_path)


def test_ampc_settings_that_cannot_be_exported_are_named(tmp_path):
    g3 = mm.configs.nominal("thesis-g3")
    win = mm.AdaptiveMPC(g3, 5, rls=mm.RLS(g3.theta, window=50))
    with pytest.raises(ValueError, match="rectangular window"):
        mm.codegen.export(win, tmp_path)
    with pytest.raises(ValueError, match="projection callable"):
        mm.codegen.export(mm.AdaptiveMPC(g3, 5, rls=mm.RLS(g3.theta, projection=lambda t: t)),
                          tmp_path)
    with pytest.raises(ValueError, match="rate and soft output bounds"):
        mm.codegen.export(mm.AdaptiveMPC(g3, 5, du_max=0.5), tmp_path)
    with pytest.raises(ValueError, match="R: every move weight"):
        mm.codegen.export(mm.AdaptiveMPC(g3, 5, R=[0.1, 0.1, 0.0, 0.1, 0.1]), tmp_path)


@needs_cc
def test_compiled_mpc_refuses_a_bad_reference(tmp_path):
    c = compiled(_mpc(), tmp_path)
    with pytest.raises(ValueError, match="r must contain only finite reference values"):
        c.step(50.0, math.nan)
    with pytest.raises(ValueError, match="r must contain only finite reference values"):
        c.step(50.0, [1.0, math.inf])


def _qp_library(tmp_path, n, m):
    """The C QP solvers of the MPCs behind two entry points, compiled like an export."""
    import ctypes
    import subprocess

    from mpc_muscle.codegen.emitters.qp_dense import qp_source
    from mpc_muscle.codegen.export import CFLAGS, find_compiler

    src = tmp_path / "qp.c"
    src.write_text("#include <math.h>\n" + qp_source(n, m, box=True) + """
int dual(int n, int m, const double *P, const double *q, const double *A, const double *b,
         double *x);
int dual(int n, int m, const double *P, const double *q, const double *A, const double *b,
         double *x) { int act[QP_N], na = 0; return qp_dual(n, m, P, q, A, b, x, act, &na); }
int box(int n, const double *P, const double *q, const double *lo, const double *hi,
        signed char *key, double *v);
int box(int n, const double *P, const double *q, const double *lo, const double *hi,
        signed char *key, double *v) { return qp_box(n, P, q, lo, hi, key, v); }
""")
    lib = tmp_path / "libqp.so"
    res = subprocess.run([find_compiler(), *CFLAGS, "-fPIC", "-shared", "-o", str(lib), str(src),
                          "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert not res.stderr, res.stderr
    return ctypes.CDLL(str(lib))


@needs_cc
def test_c_qp_solvers_equal_quadprog_on_random_and_degenerate_problems(tmp_path):
    import ctypes

    import quadprog

    n, m = 6, 14
    lib = _qp_library(tmp_path, n, m)
    dp = ctypes.POINTER(ctypes.c_double)

    def ptr(a):
        return a.ctypes.data_as(dp)

    rng = np.random.default_rng(1)
    infeasible = 0
    for t in range(600):
        M = rng.normal(size=(n, n)) * rng.choice([1.0, 1e-2])
        P = M @ M.T + 1e-3 * np.eye(n)
        q = rng.normal(size=n) * 3
        A = rng.normal(size=(m, n))
        b = rng.normal(size=m)
        if t % 3 == 0:                       # degenerate: repeated and nearly parallel rows
            A[5:9] = A[0] + 1e-9 * rng.normal(size=(4, n))
            b[5:9] = b[0]
        A = np.ascontiguousarray(A)
        x = np.zeros(n)
        it = lib.dual(n, m, ptr(P), ptr(q), ptr(A), ptr(b), ptr(x))
        try:
            xq = quadprog.solve_qp(P, -q, A.T.copy(), b)[0]
        except ValueError:                   # infeasible
            infeasible += 1
            assert it == 0
            continue
        assert it > 0
        assert np.max(np.abs(x - xq)) <= 1e-7 * (1 + np.max(np.abs(xq)))
        # the box solver, warm-started from a random active set
        lo, hi = -rng.uniform(0.1, 2, n), rng.uniform(0.1, 2, n)
        key = np.ascontiguousarray(rng.integers(-1, 2, n), dtype=np.int8)
        v = np.zeros(n)
        assert lib.box(n, ptr(P), ptr(q), ptr(lo), ptr(hi),
                       key.ctypes.data_as(ctypes.POINTER(ctypes.c_int8)), ptr(v)) > 0
        C = np.vstack([np.eye(n), -np.eye(n)]).T.copy()
        vq = quadprog.solve_qp(P, -q, C, np.concatenate([lo, -hi]))[0]
        assert np.max(np.abs(v - vq)) <= 1e-7 * (1 + np.max(np.abs(vq)))
    assert infeasible > 0


@pytest.mark.parametrize("kind", ["MPC", "AMPC"])
def test_export_reads_the_frozen_law_and_leaves_the_controller_as_it_was(kind):
    # the emitters read only the public law (no compiler needed for the C text); exporting
    # mid-run changes neither the law object nor the next commands
    a = mm.configs.resolve(kind, solver="active-set").build()
    b = mm.configs.resolve(kind, solver="active-set").build()
    r = 60 + 40 * np.sin(np.arange(80) * 0.2)
    for k in range(40):
        y = 50.0 + 0.5 * k
        assert a.step(y, r[k:k + 5]) == b.step(y, r[k:k + 5])
    law = a.law
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.B0 = 0.0
    assert mm.codegen.generated.emit(a).render("x")[0]
    assert a.law is law
    for k in range(40, 75):
        y = 50.0 + 0.5 * k
        assert a.step(y, r[k:k + 5]) == b.step(y, r[k:k + 5])

"""Per-step latency of our MPC against CVXPY (+OSQP) and do-mpc (+IPOPT) on the same problem.

Scenario (issue 3): nominal G3 (``mm.catalog.load("thesis-g3")``), Ts = 0.1 s, state
``x(k) = [y(k), y(k-1)]``, ``x(k+1) = A x + B u``; Hp = Hu = 5,
``V = sum_{i=1..5} (y(k+i) - r(k+i))^2 + 0.1 sum_{i=0..4} du(k+i)^2``, ``u = u(k-1) + du``,
``|u(k+j)| <= 10 V`` for ``j = 0..4``; references 95 +/- 25 mm (saturated most of the time) and
30 +/- 15 mm, 0.2 Hz; closed loops of ``--steps`` samples against G3 from rest.

* ours: ``mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1)`` with OSQP (default) and ``solver="active-set"``;
* CVXPY: one DPP problem with parameters x(k), u(k-1), r(k+1..k+5), variables du (5) and the
  state trajectory, ``prob.solve(solver=cp.OSQP, warm_start=True, eps_abs=1e-8, eps_rel=1e-8)``;
* do-mpc: a discrete model with states x (2) and u_prev, input du; stage cost
  ``(y(k+i+1) - r(k+i+1))^2 + 0.1 du(k+i)^2`` (lterm, the move penalty is on the input du
  itself, so no set_rterm), bounds on the state u_prev at stages 1..5 (= u(k..k+4); do-mpc's
  ``bounds`` skip the terminal stage, which needs ``terminal_bounds`` as well); IPOPT (do-mpc's
  NLP solver, MUMPS), tol 1e-10, warm started by do-mpc.

Each library runs its own closed loop (a warm-up of ``--warmup`` steps first, then a restart
from rest); the time is taken around the per-step call only (``ctrl.step``, ``prob.solve`` plus
reading ``du``, ``mpc.make_step``). Agreement: every library is also replayed on the states of
our OSQP closed loop (x(k), u(k-1) and preview), untimed, and compared with our command.
Commands of the other libraries are clipped to +/-10 V, as ours are.

The libraries' timed loops are interleaved repeat by repeat (do-mpc runs one loop, in the first
repeat). Results as JSON (``--json PATH``, default ``benchmarks/results/bench_mpc_external.json``;
ratios against ours, active set); ``--quick``: 20-step loops.

Run: ``python benchmarks/bench_mpc_external.py [--steps N] [--dompc-steps N] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import os
import platform
import time
import warnings
from collections.abc import Callable

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm

HP = 5
Q, R = 1.0, 0.1
UMAX = 10.0
REFS = {"sine 95+/-25": (95.0, 25.0), "sine 30+/-15": (30.0, 15.0)}
OSQP_TOL = dict(eps_abs=1e-8, eps_rel=1e-8)

# a step function maps (x(k), u(k-1), r(k+1..k+Hp)) -> u(k); it may keep its own state
StepFn = Callable[[np.ndarray, float, np.ndarray], float]


def reference(offset: float, amp: float, n: int) -> np.ndarray:
    t = 0.1 * np.arange(n)
    return offset + amp * np.sin(2 * np.pi * 0.2 * t)


def clip(u: float) -> float:
    return min(max(u, -UMAX), UMAX)


# -- controllers ------------------------------------------------------------------------------
def make_ours(g3: mm.ARX, **kw: object) -> tuple[StepFn, Callable[[], None]]:
    ctrl = mm.MPC(g3, Hp=HP, Hu=HP, Q=Q, R=R, **kw)
    step = ctrl.step

    def f(x: np.ndarray, u_prev: float, r: np.ndarray) -> float:
        return step(float(x[0]), r)  # ours uses only y(k) and its own past commands

    return f, ctrl.reset


def make_cvxpy(g3: mm.ARX) -> tuple[StepFn, Callable[[], None]]:
    import cvxpy as cp

    A, B = np.asarray(g3.A), np.asarray(g3.B)[:, 0]
    x0 = cp.Parameter(2, name="x0")
    up = cp.Parameter(name="u_prev")
    r = cp.Parameter(HP, name="r")
    du = cp.Variable(HP, name="du")
    X = cp.Variable((2, HP + 1), name="X")
    u = up + cp.cumsum(du)
    cons = [X[:, 0] == x0, cp.abs(u) <= UMAX]
    cons += [X[:, i + 1] == A @ X[:, i] + B * u[i] for i in range(HP)]
    obj = Q * cp.sum_squares(X[0, 1:] - r) + R * cp.sum_squares(du)
    prob = cp.Problem(cp.Minimize(obj), cons)
    assert prob.is_dpp()
    solve = prob.solve

    def f(x: np.ndarray, u_prev: float, rr: np.ndarray) -> float:
        x0.value = x
        up.value = u_prev
        r.value = rr
        solve(solver=cp.OSQP, warm_start=True, **OSQP_TOL)
        return clip(u_prev + float(du.value[0]))

    def inner() -> float:  # OSQP's own solve time of the last call [s]
        return float(prob.solver_stats.solve_time or np.nan)

    f.inner = inner  # type: ignore[attr-defined]
    return f, lambda: None


def make_dompc(g3: mm.ARX) -> tuple[StepFn, Callable[[], None]]:
    import casadi as ca
    import do_mpc

    A, B = np.asarray(g3.A), np.asarray(g3.B)[:, 0]
    model = do_mpc.model.Model("discrete")
    x = model.set_variable("_x", "x", shape=(2, 1))
    up = model.set_variable("_x", "u_prev")
    du = model.set_variable("_u", "du")
    rn = model.set_variable("_tvp", "r_next")  # r(k+i+1) at stage i
    u = up + du
    model.set_rhs("x", ca.DM(A) @ x + ca.DM(B) * u)
    model.set_rhs("u_prev", u)
    model.setup()
    # setup() rebuilds the symbols: write the cost with the model's own ones
    x, up, du, rn = model.x["x"], model.x["u_prev"], model.u["du"], model.tvp["r_next"]
    u = up + du
    y_next = A[0, 0] * x[0] + A[0, 1] * x[1] + B[0] * u

    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = HP
    mpc.settings.t_step = float(g3.Ts)
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0,
                                "record_time": True, "ipopt.tol": 1e-10}
    mpc.set_objective(lterm=Q * (y_next - rn) ** 2 + R * du ** 2, mterm=0 * up)
    mpc.bounds["lower", "_x", "u_prev"] = -UMAX
    mpc.bounds["upper", "_x", "u_prev"] = UMAX
    # do-mpc's bounds cover stages 1..N-1 only; the terminal u_prev is u(k+Hu-1)
    mpc.terminal_bounds["lower", "u_prev"] = -UMAX
    mpc.terminal_bounds["upper", "u_prev"] = UMAX
    tvp = mpc.get_tvp_template()
    preview = np.zeros(HP)

    def tvp_fun(t_now: float) -> object:
        for i in range(HP):
            tvp["_tvp", i, "r_next"] = preview[i]
        tvp["_tvp", HP, "r_next"] = preview[-1]
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    with contextlib.redirect_stdout(io.StringIO()):
        mpc.setup()
    mpc.x0 = np.zeros((3, 1))
    mpc.set_initial_guess()
    x3 = np.zeros((3, 1))
    make_step = mpc.make_step

    def f(xk: np.ndarray, u_prev: float, rr: np.ndarray) -> float:
        preview[:] = rr
        x3[0, 0], x3[1, 0], x3[2, 0] = xk[0], xk[1], u_prev
        return clip(u_prev + float(make_step(x3)[0, 0]))

    def inner() -> float:  # IPOPT's wall time of the last call [s]
        return float(mpc.S.stats().get("t_wall_total", np.nan))

    f.inner = inner  # type: ignore[attr-defined]

    def reset() -> None:
        mpc.reset_history()

    return f, reset


# -- loops ------------------------------------------------------------------------------------
def closed_loop(g3: mm.ARX, f: StepFn, ref: np.ndarray, n: int, quiet: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop from rest; returns (latencies [s], commands [V], states x(k) (n, 2),
    the solver's own time per call [s] (NaN if it does not report one))."""
    x = np.zeros(2)
    u_prev = 0.0
    inner = getattr(f, "inner", None)
    tin = np.full(n, np.nan)
    lat = np.empty(n)
    us = np.empty(n)
    xs = np.empty((n, 2))
    pc = time.perf_counter
    sink = io.StringIO()
    for k in range(n):
        r = ref[k + 1:k + 1 + HP]
        xs[k] = x
        if quiet:  # do-mpc: swallow anything it prints, outside the timed call
            with contextlib.redirect_stdout(sink):
                t0 = pc()
                u = f(x, u_prev, r)
                lat[k] = pc() - t0
        else:
            t0 = pc()
            u = f(x, u_prev, r)
            lat[k] = pc() - t0
        if inner is not None:
            tin[k] = inner()
        us[k] = u
        u_prev = u
        x = g3.step_numpy(x, u)
    return lat, us, xs, tin


def replay(f: StepFn, ref: np.ndarray, xs: np.ndarray, us: np.ndarray, n: int) -> float:
    """max |u - u_ours| over the first n states of our closed loop (x(k), u(k-1), preview)."""
    err = 0.0
    with contextlib.redirect_stdout(io.StringIO()):
        for k in range(n):
            u_prev = us[k - 1] if k else 0.0
            err = max(err, abs(f(xs[k], u_prev, ref[k + 1:k + 1 + HP]) - us[k]))
    return err


def compare(g3: mm.ARX, libs: dict, rname: str, ref: np.ndarray, n: int, warmup: int,
            res: Results) -> list[list]:
    """Time every library on one reference (interleaved); return the table rows."""
    rows: list[list] = []
    # our OSQP closed loop defines the states on which everyone is compared
    f, reset = make_ours(g3)
    _, us_ref, xs_ref, _ = closed_loop(g3, f, ref, n)
    sat = float(np.mean(np.abs(us_ref) >= UMAX - 1e-9))
    med_ours: dict[str, float] = {}
    start = len(rows)
    built: dict[str, list] = {}
    for name, (factory, steps, reps) in libs.items():
        quiet = name.startswith("do-mpc")
        try:
            f, reset = factory()
            closed_loop(g3, f, ref, min(warmup, steps), quiet)
        except Exception as exc:  # a broken third-party install must not stop the rest
            print(f"SKIP {name} ({rname}): {type(exc).__name__}: {exc}")
            continue
        built[name] = [f, reset, steps, reps, quiet, [], [], None]
    # the libraries interleaved repeat by repeat (do-mpc: its one loop in the first)
    for i in range(max((b[3] for b in built.values()), default=0)):
        for name, b in list(built.items()):
            f, reset, steps, reps, quiet, lats, tins, _ = b
            if i >= reps:
                continue
            try:
                reset()
                lat, us, _, tin = closed_loop(g3, f, ref, steps, quiet)
            except Exception as exc:
                print(f"SKIP {name} ({rname}): {type(exc).__name__}: {exc}")
                del built[name]
                continue
            lats.append(lat)
            tins.append(tin)
            b[7] = us
    for name, (f, reset, steps, reps, _quiet, lats, tins, us) in built.items():
        try:
            cl_err = float(np.max(np.abs(us - us_ref[:steps])))
            reset()
            err = replay(f, ref, xs_ref, us_ref, steps)
        except Exception as exc:
            print(f"SKIP {name} ({rname}): {type(exc).__name__}: {exc}")
            continue
        lat_us = np.concatenate(lats) * 1e6
        med, p99 = float(np.median(lat_us)), float(np.percentile(lat_us, 99))
        if name.startswith("ours"):
            med_ours[name] = med
        tin_us = float(np.median(np.concatenate(tins))) * 1e6
        rows.append([name, rname, steps * reps, med, p99, tin_us, err, cl_err, med, sat])
        res.case(f"{name} | {rname}", lat_us, library=name, reference=rname,
                 solver_us=tin_us, max_abs_u_minus_ours_same_x_V=err,
                 max_abs_u_minus_ours_own_loop_V=cl_err, saturated=sat,
                 contender=None if name == "ours active-set"
                 else f"ours active-set | {rname}")
    for row in rows[start:]:  # ratios against ours, measured in this run
        row.insert(9, row[8] / med_ours.get("ours active-set", np.nan))
        row[8] /= med_ours.get("ours OSQP", np.nan)

    return rows

def version(name: str) -> str | None:
    if importlib.util.find_spec(name) is None:
        return None
    from importlib.metadata import version as v
    dist = {"do_mpc": "do-mpc"}.get(name, name)
    try:
        return v(dist)
    except Exception:  # pragma: no cover
        return "?"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--dompc-steps", type=int, default=600)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed closed loops for ours and CVXPY (do-mpc: 1)")
    add_arguments(ap, "bench_mpc_external")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.dompc_steps, args.warmup, args.repeats = 20, 10, 3, 1
    res = Results("bench_mpc_external", args, interleaved=True,
                  extra_versions=("cvxpy", "do-mpc", "qpsolvers"),
                  note="ours and CVXPY interleaved repeat by repeat; do-mpc one loop")
    warnings.filterwarnings("ignore", module="do_mpc")
    # do-mpc 5.1 calls np.any on casadi values (casadi >= 3.8 warns once, issue #2959)
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    g3 = mm.catalog.load("thesis-g3", y_op=0.0)  # deviation variables, as the contenders
    n = args.steps

    vers = {k: version(k) for k in ("numpy", "osqp", "cvxpy", "do_mpc", "casadi")}
    print(f"Python {platform.python_version()}, mpc_muscle {mm.__version__}, "
          + ", ".join(f"{k} {v or 'not installed'}" for k, v in vers.items()))
    print(f"G3 = {g3}, Ts = {g3.Ts} s, Hp = Hu = {HP}, Q = {Q}, R = {R}, |u| <= {UMAX} V; "
          f"{n}-step closed loops from rest, warm-up {args.warmup} steps; "
          f"{os.cpu_count()} CPUs")

    libs: dict[str, tuple[Callable[[], tuple[StepFn, Callable[[], None]]], int, int]] = {
        "ours OSQP": (lambda: make_ours(g3), n, args.repeats),
        "ours active-set": (lambda: make_ours(g3, solver="active-set"), n, args.repeats),
    }
    if vers["cvxpy"] is None:
        print("SKIP CVXPY: not installed (pip install cvxpy)")
    else:
        libs["CVXPY+OSQP"] = (lambda: make_cvxpy(g3), n, args.repeats)
    if vers["do_mpc"] is None:
        print("SKIP do-mpc: not installed (pip install do-mpc)")
    else:
        nd = min(args.dompc_steps, n)
        libs["do-mpc+IPOPT"] = (lambda: make_dompc(g3), nd, 1)
        if nd < n:
            print(f"NOTE do-mpc: only the first {nd} steps (timing and agreement)")

    rows = []
    for rname, (off, amp) in REFS.items():
        rows += compare(g3, libs, rname, reference(off, amp, n + 2 * HP + 1), n, args.warmup,
                        res)

    print()
    print(f"{'controller':16s} {'reference':13s} {'steps':>6s} {'median us':>10s} "
          f"{'p99 us':>9s} {'solver us':>10s} {'max|u-ours| same x':>19s} "
          f"{'max|u-ours| own loop':>21s} {'med/ours OSQP':>14s} {'med/ours AS':>12s} {'sat':>5s}")
    for name, rname, steps, med, p99, tin, err, cl_err, r1, r2, sat in rows:
        print(f"{name:16s} {rname:13s} {steps:6d} {med:10.1f} {p99:9.1f} {tin:10.1f} {err:19.2e} "
              f"{cl_err:21.2e} {r1:14.2f} {r2:12.2f} {sat:5.0%}")
    print("solver us: median time the inner solver reports for itself (CVXPY: "
          "solver_stats.solve_time; do-mpc: IPOPT t_wall_total), the rest is wrapper overhead.")
    print("max|u-ours| same x: replayed on the states of our OSQP closed loop; own loop: that "
          "library's own closed-loop commands against ours. sat: fraction of our OSQP commands "
          "at +/-10 V.")
    res.write()


if __name__ == "__main__":
    main()

"""Latency and accuracy of the MPC step (issue 3, Performance).

Scenario: nominal G3 (Eq. 5.49), Ts = 0.1 s, Hp = Hu = 5, Q = 1, R = 0.1, |u| <= 10 V; references
the thesis sine 95 +/- 25 mm at 0.2 Hz (saturated most of the time: G3's DC gain caps the steady
displacement at 83 mm) and 30 +/- 15 mm at 0.2 Hz (rarely saturated); 600-step closed-loop runs
against G3 as the plant, repeated; latency measured around ``step()`` only.

Accuracy: at every step of a closed loop, the command is compared with the exact optimum of the
same QP (``MPC.last_qp()``) solved by quadprog through qpsolvers (an active-set method, exact to
rounding), for Hp = Hu = 5 and Hp = 20, Hu = 10.

The configurations are timed interleaved, run by run (run 0 of each is its warm-up). Results as
JSON (``--json PATH``, default ``benchmarks/results/bench_mpc.json``; ratios against the exact
active-set path); ``--quick``: 40-step runs, one repeat.

Run: ``python benchmarks/bench_mpc.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import qpsolvers
from _results import Results, add_arguments

from mpc_muscle.controllers.mpc import MPC
from mpc_muscle.dynamics.arx import ARX

G3 = ARX.from_tf([0.1766, 0.0], [1.0, -1.4406, 0.4619], 0.1)
N = 600
REFS = {"sine 95+/-25": (95.0, 25.0), "sine 30+/-15": (30.0, 15.0)}

CONFIGS = {
    "unconstrained+clip (floor)": dict(constrained=False),
    "OSQP ours (1e-8)": dict(solver="osqp"),
    "OSQP 1e-3 (OSQP's defaults)": dict(solver="osqp",
                                        solver_settings=dict(eps_abs=1e-3, eps_rel=1e-3)),
    "OSQP tight 1e-10": dict(solver="osqp", solver_settings=dict(eps_abs=1e-10, eps_rel=1e-10)),
    "OSQP 1e-5 + polishing": dict(solver="osqp", solver_settings=dict(eps_abs=1e-5, eps_rel=1e-5,
                                                                      polishing=True)),
    "active-set (exact)": dict(solver="active-set"),
    "explicit (exact)": dict(solver="explicit"),
}


def reference(offset: float, amp: float, n: int) -> np.ndarray:
    t = 0.1 * np.arange(n)
    return offset + amp * np.sin(2 * np.pi * 0.2 * t)


def run(ctrl: MPC, ref: np.ndarray, Hp: int, timed: bool = True,
        check: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed loop against G3; returns (latencies [s], commands [V], max |u - u_exact|)."""
    a1, a2, b1 = 1.4406, -0.4619, 0.1766
    y1 = y2 = 0.0
    lat = np.empty(N)
    us = np.empty(N)
    err = 0.0
    step = ctrl.step
    pc = time.perf_counter
    for k in range(N):
        r = ref[k + 1:k + 1 + Hp]
        t0 = pc()
        u = step(y1, r)
        lat[k] = pc() - t0
        us[k] = u
        if check and not ctrl.info.fast_path and ctrl.constrained:
            qp = ctrl.last_qp()
            G = np.vstack([qp.A, -qp.A])
            h = np.concatenate([qp.u, -qp.l])
            keep = np.isfinite(h)
            x = qpsolvers.solve_qp(np.array(qp.P), np.array(qp.q), G[keep], h[keep],
                                   solver="quadprog")
            u_ref = min(max(ctrl.last_u_prev + x[0], ctrl.u_min), ctrl.u_max)
            err = max(err, abs(u - u_ref))
        y1, y2 = a1 * y1 + a2 * y2 + b1 * u, y1
    return lat, us, err


def main(argv: list[str] | None = None) -> None:
    global N
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    add_arguments(ap, "bench_mpc")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, N = 1, 40
    res = Results("bench_mpc", args, interleaved=True)
    loops = {(name, rname): (MPC(G3, Hp=5, Hu=5, Q=1.0, R=0.1, **cfg),
                             reference(off, amp, N + 30), [], [])
             for name, cfg in CONFIGS.items() for rname, (off, amp) in REFS.items()}
    for i in range(args.repeats + 1):  # the configurations interleaved, run by run
        for ctrl, ref, first, lats in loops.values():
            lat, _, _ = run(ctrl, ref, 5)
            # reset() forgets the history but keeps the model-dependent caches (the
            # lazily built active-set laws), as one long run would; run 0 is the warm-up
            ctrl.reset()
            (first if i == 0 else lats).append(lat)
    rows = []
    for name, cfg in CONFIGS.items():
        for rname, (off, amp) in REFS.items():
            _, _, first, lats = loops[(name, rname)]
            lat = np.concatenate(lats) * 1e6
            acc = []
            for Hp, Hu in ((5, 5), (20, 10)):
                if name.startswith("explicit") and Hu > 7:
                    acc.append(float("nan"))
                    continue
                ctrl = MPC(G3, Hp=Hp, Hu=Hu, Q=1.0, R=0.1, **cfg)
                _, _, e = run(ctrl, reference(off, amp, N + 30), Hp, check=True)
                acc.append(e)
            sat = float(np.percentile(first[0], 99) * 1e6)
            rows.append((name, rname, np.median(lat), np.percentile(lat, 99), acc[0], acc[1], sat))
            res.case(f"{name} | {rname}", lat, configuration=name, reference=rname,
                     err_Hp5_V=acc[0], err_Hp20_Hu10_V=acc[1], p99_run0_us=sat,
                     contender=None if name == "active-set (exact)"
                     else f"active-set (exact) | {rname}")
    print(f"G3, Ts = 0.1 s, Q = 1, R = 0.1, |u| <= 10 V, {N}-step runs x {args.repeats}")
    print(f"{'configuration':30s} {'reference':14s} {'median us':>10s} {'p99 us':>8s} "
          f"{'err Hp=5 [V]':>13s} {'err Hp=20,Hu=10 [V]':>20s} {'p99 run 0 us':>13s}")
    for name, rname, med, p99, e5, e20, p99f in rows:
        print(f"{name:30s} {rname:14s} {med:10.2f} {p99:8.2f} {e5:13.2e} {e20:20.2e} "
              f"{p99f:13.2f}")
    res.write()


if __name__ == "__main__":
    main()

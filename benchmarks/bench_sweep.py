"""Sweep throughput: 1000 closed-loop runs x 600 steps with 1 / 2 local workers and Dask.

The grid mixes PI, MPC, AMPC and predictive On/Off (``controller=PI,MPC,AMPC,OnOff-pred``,
Ts = 0.1 s, 60 s per run, 250 seeds each) on the virtual rig, as ``mpc-muscle sweep`` runs
it. For each executor it prints the wall time, runs per second and the CPU cost of one run
(the sum of the rows' ``wall_time``: what every worker of a cluster of N machines pays, so N
machines with c cores each finish in about ``runs * cost / (N c)``), and checks that every
executor returns the same rows as serial (except wall times).

The executors run one after the other (each needs the whole machine: not interleaved).
Results as JSON (``--json PATH``, default ``benchmarks/results/bench_sweep.json``): per
executor the median / p99 of the rows' ``wall_time`` [ms], the wall time, and the speed-ups
against serial in the same run; ``--quick``: 8 runs, no Dask.

Run: ``python benchmarks/bench_sweep.py [--runs N] [--no-dask] [--no-serial]``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from _results import Results, add_arguments

from mpc_muscle.sweep import grid
from mpc_muscle.sweep.executors import run_sweep

CONTROLLERS = ["PI", "MPC", "AMPC", "OnOff-pred"]


def configs(runs: int) -> list[dict[str, Any]]:
    """``runs`` configurations: the four controllers x ``runs / 4`` seeds, 600 steps each."""
    seeds = list(range(max(1, runs // len(CONTROLLERS))))
    return grid(controller=CONTROLLERS, Ts=[0.1], seed=seeds, duration=[60.0])


def _rows(rows: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    return [tuple(sorted((k, v) for k, v in r.items() if "time" not in k)) for r in rows]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--no-serial", action="store_true")
    add_arguments(ap, "bench_sweep")
    args = ap.parse_args(argv)
    if args.quick:
        args.runs, args.no_dask = 8, True
    res = Results("bench_sweep", args, interleaved=False, extra_versions=("distributed",),
                  note="executors one after the other on the same configurations")
    cfgs = configs(args.runs)
    execs: dict[str, dict[str, Any]] = {"jobs 2": {"jobs": 2}}
    if not args.no_serial:
        execs["jobs 1"] = {"jobs": 1}
    cluster = None
    if not args.no_dask:
        try:
            import distributed
        except ImportError:
            print("SKIP Dask: install the 'dist' extra")
        else:
            cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                               processes=True, host="127.0.0.1",
                                               dashboard_address=":0")
            execs["Dask LocalCluster 2 workers"] = {"dask": cluster.scheduler_address}
    print(f"{len(cfgs)} runs x 600 steps ({', '.join(CONTROLLERS)}; Ts 0.1 s, 60 s each)")
    print(f"{'executor':<30} {'wall [s]':>9} {'runs/s':>8} {'cost/run [ms]':>14} "
          f"{'failed':>7} {'same rows':>10}")
    ref = None
    walls: dict[str, float] = {}
    try:
        for name, kw in execs.items():
            t0 = time.perf_counter()
            rows = run_sweep(cfgs, progress=False, **kw)
            wall = time.perf_counter() - t0
            cost = float(np.sum([r.get("wall_time", np.nan) for r in rows])) / len(rows)
            failed = sum(r["status"] != "ok" for r in rows)
            same = "-" if ref is None else str(_rows(rows) == ref)
            ref = _rows(rows) if ref is None else ref
            print(f"{name:<30} {wall:9.1f} {len(rows) / wall:8.1f} {cost * 1e3:14.1f} "
                  f"{failed:7d} {same:>10}")
            walls[name] = wall
            res.case(name, [r.get("wall_time", np.nan) * 1e3 for r in rows],
                     unit="ms per run", wall_s=wall, runs=len(rows),
                     runs_per_s=len(rows) / wall, cost_per_run_ms=cost * 1e3, failed=failed,
                     same_rows_as_first=None if same == "-" else same == "True",
                     contender=None if name == "jobs 1" or "jobs 1" not in execs
                     else "jobs 1")
    finally:
        if cluster is not None:
            cluster.close()
    if "jobs 1" in walls:
        res.figure("speedup_jobs2_vs_serial", walls["jobs 1"] / walls["jobs 2"], "x")
    if "Dask LocalCluster 2 workers" in walls:
        res.figure("dask_wall_over_jobs2", walls["Dask LocalCluster 2 workers"]
                   / walls["jobs 2"], "x")
    res.write()


if __name__ == "__main__":
    main()

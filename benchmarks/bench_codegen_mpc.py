"""Step time of the generated C MPCs against the Python step (issue "embedded code generation").

For each controller: a 10^4-step closed-loop run of the Python controller on the virtual rig
(3.5 kg, thesis references) records the measurements and previews; the C step is then timed
inside C (``CompiledController.bench``: ``clock_gettime`` around each call) over ``--calls``
calls replaying the recording, and the Python step with ``perf_counter`` over ``--py-calls``
calls of the same recording. Prints median / p99 [us], the ratio Python / C of the medians,
the C state and table bytes. Targets: MPC Hp = Hu = 5 <= 1 us, AMPC <= 5 us.

C and Python are timed interleaved, in ten blocks each of the calls. Results as JSON
(``--json PATH``, default ``benchmarks/results/bench_codegen_mpc.json``; ratios Python / C);
``--quick``: two controllers, a few hundred calls.

Run: ``python benchmarks/bench_codegen_mpc.py [--calls 100000] [--py-calls 20000]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from codegen_support import reference_signal

BLOCKS = 10

CASES = {
    "MPC Hp=Hu=5 box (py active-set)": ("MPC", dict(solver="active-set")),
    "MPC Hp=Hu=5 box (py osqp, thesis)": ("MPC", {}),
    "MPC rate |du|<=0.3 (py daqp)": ("MPC", dict(solver="daqp", du_min=-0.3, du_max=0.3)),
    "MPC soft y in [20,110] (py daqp)": ("MPC", dict(solver="daqp", y_min=20.0, y_max=110.0)),
    "MPC-1pt Hp=4": ("MPC-1pt", {}),
    "AMPC Hp=Hu=5 (py active-set)": ("AMPC", dict(solver="active-set")),
    "AMPC Hp=Hu=5 (py osqp, thesis)": ("AMPC", {}),
}


def record(py, n, preview):
    """Closed-loop run of ``py`` on the rig: measurements ``(n,)``, previews ``(n, preview)``."""
    rig = mm.VirtualRig(load_kg=3.5, Ts=py.Ts, seed=0)
    m = rig.reset()
    ref = reference_signal(n + preview + 1, py.Ts, 0)
    ys, rs = np.empty(n), np.empty((n, preview))
    for k in range(n):
        ys[k] = m.displacement
        rs[k] = ref[k + 1: k + 1 + preview]
        m = rig.step(py.step(ys[k], rs[k]))
    return ys, rs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--py-calls", type=int, default=20_000)
    add_arguments(ap, "bench_codegen_mpc")
    args = ap.parse_args(argv)
    n_rec, cases = 10_000, list(CASES.items())
    if args.quick:
        args.calls, args.py_calls, n_rec, cases = 1000, 200, 300, cases[:2]
    res = Results("bench_codegen_mpc", args, interleaved=True, extra_versions=("cffi",),
                  note="C timed inside C (clock_gettime), Python by perf_counter; ten blocks "
                       "each, alternating")
    print(f"{'controller':36s} {'C med':>7s} {'C p99':>7s} {'Py med':>8s} {'Py p99':>8s} "
          f"{'ratio':>7s} {'state B':>8s} {'table B':>8s}   [us]")
    with tempfile.TemporaryDirectory() as d:
        for i, (label, (name, kw)) in enumerate(cases):
            build = mm.configs.resolve(name, **kw).build
            py = build()
            c = mm.codegen.export(build(), Path(d) / str(i), name=f"c{i}").compile()
            ys, rs = record(build(), n_rec, c.export.preview)
            reps = -(-args.calls // ys.size)
            yc, rc = np.tile(ys, reps)[: args.calls], np.tile(rs, (reps, 1))[: args.calls]
            c.reset()
            c.bench(yc[:1000], rc[:1000])        # warm the caches
            c.reset()
            parts = []
            tp = np.empty(args.py_calls)
            for b in range(BLOCKS):  # C and Python interleaved, block by block
                lo, hi = b * args.calls // BLOCKS, (b + 1) * args.calls // BLOCKS
                if hi > lo:
                    parts.append(c.bench(yc[lo:hi], rc[lo:hi])[1])
                for k in range(b * args.py_calls // BLOCKS, (b + 1) * args.py_calls // BLOCKS):
                    j = k % ys.size
                    if j == 0:
                        py.reset()
                    y, r = float(ys[j]), rs[j]
                    t0 = time.perf_counter()
                    py.step(y, r)
                    tp[k] = time.perf_counter() - t0
            ns = np.concatenate(parts)
            cm, c99 = np.median(ns) / 1e3, np.percentile(ns, 99) / 1e3
            pm, p99 = np.median(tp) * 1e6, np.percentile(tp, 99) * 1e6
            print(f"{label:36s} {cm:7.3f} {c99:7.3f} {pm:8.2f} {p99:8.2f} {pm / cm:7.0f} "
                  f"{c.state_bytes:8d} {c.table_bytes:8d}")
            res.case(f"{label} C", ns / 1e3, controller=label, language="C",
                     state_bytes=c.state_bytes, table_bytes=c.table_bytes)
            res.case(f"{label} Python", tp * 1e6, controller=label, language="Python",
                     contender=f"{label} C")
    res.write()


if __name__ == "__main__":
    main()

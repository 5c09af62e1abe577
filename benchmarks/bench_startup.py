"""Start-up: wall time of ``import mpc_muscle`` and ``mpc-muscle --help`` in fresh processes.

Each round starts three fresh processes, in an order shuffled per round (seed 0): the bare
interpreter (``python -c pass``, the contender), ``python -c "import mpc_muscle"`` and the
console script ``mpc-muscle --help``; the wall time of each is taken around the whole process
(``perf_counter`` before the spawn and after the exit). Prints median / p99 over the rounds and
the ratio to the bare interpreter of the same run, and the import's own share (median of the
import minus the bare interpreter). Results as JSON (``--json PATH``, default
``benchmarks/results/bench_startup.json``); ``--quick``: 2 rounds.

Run: ``python benchmarks/bench_startup.py [--rounds N]``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _results import Results, add_arguments


def commands() -> dict[str, list[str]]:
    """The timed commands by case name (the console script beside this interpreter)."""
    script = Path(sys.executable).with_name("mpc-muscle")
    cli = [str(script)] if script.exists() else \
        [shutil.which("mpc-muscle") or "mpc-muscle"]
    return {"python -c pass": [sys.executable, "-c", "pass"],
            "import mpc_muscle": [sys.executable, "-c", "import mpc_muscle"],
            "mpc-muscle --help": [*cli, "--help"]}


def wall(cmd: list[str]) -> float:
    """Wall time [s] of one run of ``cmd`` (it must succeed)."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    add_arguments(ap, "bench_startup")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds = 2
    res = Results("bench_startup", args, interleaved=True,
                  note="fresh processes, order shuffled each round")
    cmds = commands()
    for cmd in cmds.values():  # warm the file cache and numba's / Python's bytecode caches
        wall(cmd)
    rng = np.random.default_rng(0)
    times: dict[str, list[float]] = {name: [] for name in cmds}
    names = list(cmds)
    for _ in range(args.rounds):
        for i in rng.permutation(len(names)):
            times[names[i]].append(wall(cmds[names[i]]))
    print(f"{args.rounds} rounds, wall time of a fresh process [s]")
    print(f"{'command':<22} {'median':>8} {'p99':>8} {'x python -c pass':>17}")
    base = float(np.median(times["python -c pass"]))
    for name, t in times.items():
        a = np.array(t)
        print(f"{name:<22} {np.median(a):8.3f} {np.percentile(a, 99):8.3f} "
              f"{np.median(a) / base:17.2f}")
        res.case(name, a, unit="s", contender=None if name == "python -c pass"
                 else "python -c pass")
    share = float(np.median(times["import mpc_muscle"])) - base
    print(f"import mpc_muscle beyond the bare interpreter: {share:.3f} s")
    res.figure("import_beyond_interpreter", share, "s")
    res.figure("help_beyond_interpreter", float(np.median(times["mpc-muscle --help"])) - base,
               "s")
    res.write()


if __name__ == "__main__":
    main()

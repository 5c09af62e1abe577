"""Rig step time (compiled vs interpreted physics), real-time factor, hysteresis figure.

Run: ``python benchmarks/bench_rig.py [--steps N] [--seconds S] [--repeats R] [--figure PATH]
[--json PATH] [--quick]`` (results as JSON, default ``benchmarks/results/bench_rig.json``).
First the step time of ``VirtualRig.step`` (median and p99 over N steps of a random command
held 5 samples, the two physics kernels interleaved in blocks of 100 steps in one process, and
the ratio interpreted / compiled) for Ts = 0.1 and 0.01 s, both valve kinds, 0 / 3.5 kg. For
Ts = 0.01 s and 0.1 s the rig is driven for S simulated seconds by a 0.2 Hz sine valve command
(+-10 V) under the thesis loads 0 and 3.5 kg; the median over R repeats is printed (the thesis
needs real time, factor 1, at Ts = 0.01 s). With ``--figure`` the displacement-pressure
hysteresis loop of the 5 s pressure staircase 0 -> 0.26 -> 0 MPa (5 cycles, as thesis
Fig. 4.8 / 4.9) is also saved as a PNG (default ``docs/figures/rig-hysteresis.png``).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from _results import Results, add_arguments

from mpc_muscle.rig.plant import VirtualRig

ROOT = Path(__file__).resolve().parents[1]


def real_time_factor(Ts: float, seconds: float, load_kg: float = 0.0,
                     valves: str = "proportional") -> float:
    """Simulated seconds per wall second for one run of ``seconds`` simulated seconds."""
    rig = VirtualRig(load_kg=load_kg, Ts=Ts, valves=valves)
    n = round(seconds / Ts)
    u = (10.0 * np.sin(2 * math.pi * 0.2 * Ts * np.arange(n))).tolist()
    if valves == "onoff":
        u = [10.0 if x > 3 else -10.0 if x < -3 else 0.0 for x in u]
    step = rig.step
    t0 = time.perf_counter()
    for x in u:
        step(x)
    return n * Ts / (time.perf_counter() - t0)


def step_times(Ts: float, load_kg: float, valves: str, n: int) -> dict[str, np.ndarray]:
    """Per-step wall times [s] of ``rig.step`` for both physics kernels, interleaved."""
    rigs = {k: VirtualRig(load_kg=load_kg, Ts=Ts, valves=valves, physics=k)
            for k in ("compiled", "python")}
    rng = np.random.default_rng(0)
    if valves == "onoff":
        cmds = rng.choice([-10.0, 0.0, 10.0], size=n).tolist()
    else:
        cmds = np.repeat(rng.uniform(-10.0, 10.0, n // 5 + 1), 5)[:n].tolist()
    for r in rigs.values():
        r.step(0.0)  # compile / warm up
    out: dict[str, list[float]] = {k: [] for k in rigs}
    perf = time.perf_counter
    for b in range(0, n, 100):
        for k, r in rigs.items():
            step, acc = r.step, out[k]
            for u in cmds[b:b + 100]:
                t0 = perf()
                step(u)
                acc.append(perf() - t0)
    return {k: np.array(v) for k, v in out.items()}


def staircase_loop(cycles: int = 5, hold: float = 5.0) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """(commanded pressure, measured pressure, displacement) of the 5 s pressure staircase."""
    up = np.round(np.arange(0.0, 0.2601, 0.02), 3)
    levels = np.r_[up, up[-2::-1]]
    rig = VirtualRig(mode="pressure", Ts=0.1, seed=0)
    n = round(hold / rig.Ts)
    cmd, p, l = [], [], []
    for _ in range(cycles):
        for lev in levels:
            for _ in range(n):
                m = rig.step(lev)
                cmd.append(lev)
                p.append(m.pressure)
                l.append(m.displacement)
    return np.array(cmd), np.array(p), np.array(l)


def save_figure(path: Path) -> None:
    """Displacement-pressure loop (thesis Fig. 4.9 layout: pressure on x, displacement on y)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cmd, p, l = staircase_loop()
    n_cycle = cmd.size // 5
    fig, ax = plt.subplots(figsize=(6.0, 4.5), dpi=120)
    for c in range(5):
        sl = slice(c * n_cycle, (c + 1) * n_cycle)
        ax.plot(p[sl], l[sl], lw=0.8, label=f"cycle {c + 1}")
    ends = np.arange(49, cmd.size, 50)[n_cycle // 50: 2 * n_cycle // 50]
    ax.plot(cmd[ends], l[ends], "ko", ms=3, label="end of each 5 s step (cycle 2)")
    ax.set_xlabel("muscle pressure p [MPa]")
    ax.set_ylabel("displacement l [mm]")
    ax.set_title("Virtual rig: displacement-pressure hysteresis\n"
                 "5 s staircase 0 -> 0.26 -> 0 MPa, no load, 5 cycles (cf. thesis Fig. 4.8/4.9)",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--figure", nargs="?", const=str(ROOT / "docs" / "figures" /
                                                     "rig-hysteresis.png"), default=None)
    add_arguments(ap, "bench_rig")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.seconds, args.repeats = 200, 0.5, 2
    res = Results("bench_rig", args, interleaved=True,
                  note="step times: the two physics kernels interleaved in blocks of 100 steps")
    print(f"VirtualRig.step [us], {args.steps} steps per case; interpreted / compiled ratio")
    print(f"{'Ts [s]':>7} {'valves':>13} {'load':>5} {'compiled med':>13} {'p99':>7} "
          f"{'python med':>11} {'p99':>7} {'ratio':>6}")
    for Ts in (0.1, 0.01):
        for valves, load in (("proportional", 0.0), ("proportional", 3.5),
                             ("proportional", 7.0), ("onoff", 0.0)):
            tt = step_times(Ts, load, valves, args.steps)
            c, p = (np.median(tt[k]) * 1e6 for k in ("compiled", "python"))
            c99, p99 = (np.percentile(tt[k], 99) * 1e6 for k in ("compiled", "python"))
            print(f"{Ts:7.2f} {valves:>13} {load:5.1f} {c:13.2f} {c99:7.2f} {p:11.2f} "
                  f"{p99:7.2f} {p / c:6.1f}")
            case = f"step Ts {Ts:g} {valves} {load:g} kg"
            res.case(f"{case} compiled", tt["compiled"] * 1e6, Ts=Ts, valves=valves,
                     load_kg=load, physics="compiled")
            res.case(f"{case} python", tt["python"] * 1e6, contender=f"{case} compiled",
                     Ts=Ts, valves=valves, load_kg=load, physics="python")
    print(f"virtual rig real-time factor, {args.seconds:g} s simulated, median of "
          f"{args.repeats} repeats (0.2 Hz sine command)")
    print(f"{'Ts [s]':>7} {'substeps':>9} {'valves':>13} {'load [kg]':>10} {'RTF median':>11} "
          f"{'RTF min':>9}")
    for Ts in (0.01, 0.1):
        for valves, load in (("proportional", 0.0), ("proportional", 3.5), ("onoff", 0.0)):
            r = np.array([real_time_factor(Ts, args.seconds, load, valves)
                          for _ in range(args.repeats)])
            n_sub = VirtualRig(Ts=Ts).n_sub
            print(f"{Ts:7.2f} {n_sub:9d} {valves:>13} {load:10.1f} {np.median(r):11.0f} "
                  f"{r.min():9.0f}")
            # the samples: wall seconds per simulated second (the p99 is the slow tail)
            res.case(f"real time Ts {Ts:g} {valves} {load:g} kg", 1.0 / r,
                     unit="wall s per simulated s", Ts=Ts, valves=valves, load_kg=load,
                     substeps=n_sub, rtf_median=float(np.median(r)), rtf_min=float(r.min()))
    if args.figure:
        save_figure(Path(args.figure))
        print(f"figure: {args.figure}")
    res.write()


if __name__ == "__main__":
    main()

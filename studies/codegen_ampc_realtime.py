"""C export: the thesis AMPC exported to C, compiled, and run in the real-time loop on the rig.

Run: ``python studies/codegen_ampc_realtime.py [--duration S] [--out DIR]``. The thesis adaptive
MPC (G3 initial, Hp = Hu = 5, Q 1, R 0.1, Ts 0.1 s, RLS with forgetting 0.98; its QP solved
exactly, ``solver="active-set"``) is written as C99 by ``mm.codegen.export``, built with the
system compiler (``-std=c99 -Wall -Wextra -Werror -pedantic -O2``) and run by
``mm.run_realtime`` on the virtual rig against the wall clock (``duration`` seconds), beside the
Python controller in a second loop. Table: periods, overruns, median / max compute time of a
period [us] and the mean / max tracking error [mm] after the start-up; figure: both runs.
Needs a C compiler (``cc``); without one the study says so and runs the Python loop only.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import configs, plotting
from mpc_muscle import experiments as ex


def _loop(ctrl: Any, duration: float, reference: Any) -> dict[str, Any]:
    Ts = float(ctrl.Ts)
    rec = mm.run_realtime(mm.VirtualRig(Ts=Ts, seed=1), ctrl, reference,
                          max(2, round(duration / Ts)), seed=1)
    st = rec.deadline_stats()
    t = rec.k * Ts
    err = np.array([reference(tk) for tk in t]) - rec.measured
    late = t >= min(ex.SKIP, duration / 2)
    return {"steps": int(st["steps"]), "overruns": int(st["overruns"]),
            "compute_median_us": 1e6 * st["compute_median"],
            "compute_max_us": 1e6 * st["compute_max"],
            "mean": float(np.nanmean(np.abs(err[late]))) if late.any() else float("nan"),
            "max": float(np.nanmax(np.abs(err[late]))) if late.any() else float("nan"),
            "t": t, "y": rec.measured, "r": t * 0 + np.array([reference(tk) for tk in t])}


def main(duration: float = 20.0, out: str | Path = "out/codegen_ampc_realtime") -> dict[str, Any]:
    """Export, compile and run the AMPC in the real-time loop; print and return the table."""
    conf = configs.resolve("AMPC", solver="active-set")
    reference = ex.thesis_sine(0.0)
    ctrls: dict[str, Any] = {"AMPC (Python)": conf.build()}
    note = ""
    build = Path(tempfile.mkdtemp(prefix="mm_ampc_c_"))
    try:
        exp = mm.codegen.export(conf.build(), build, name="ampc")
        c = exp.compile()
        ctrls["AMPC (C)"] = c
        note = (f"C: {exp.summary()}; state {c.state_bytes} bytes")
    except ValueError as exc:   # no compiler, or a setting the exporter refuses
        note = f"C controller not run: {exc}"
    rows: list[dict[str, Any]] = []
    runs: dict[str, Any] = {}
    for name, ctrl in ctrls.items():
        res = _loop(ctrl, duration, reference)
        rows.append({"controller": name, **{k: v for k, v in res.items()
                                            if k not in ("t", "y", "r")}})
        runs[name] = res
    print(f"{'controller':<15} {'periods':>7} {'overruns':>8} {'compute med':>11} "
          f"{'compute max':>11} {'mean':>6} {'max':>6}")
    for r in rows:
        print(f"{r['controller']:<15} {r['steps']:>7d} {r['overruns']:>8d} "
              f"{r['compute_median_us']:>11.1f} {r['compute_max_us']:>11.1f} {r['mean']:>6.2f} "
              f"{r['max']:>6.2f}")
    print(f"compute: one period's read + step + write [us]; errors |r - y| [mm] after "
          f"{min(ex.SKIP, duration / 2):g} s; wall-clock loop, Ts 0.1 s, no load. {note}")
    _figure(runs, Path(out))
    return {"rows": rows, "note": note}


def _figure(runs: dict[str, Any], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    first = next(iter(runs.values()))
    a1.plot(first["t"], first["r"], "k--", lw=1, label="reference")
    for name, r in runs.items():
        a1.plot(r["t"], r["y"], label=name)
        a2.plot(r["t"], r["r"] - r["y"], label=name)
    a1.set_ylabel("l [mm]")
    a2.set_ylabel("r - l [mm]")
    a2.set_xlabel("t [s]")
    a1.legend(fontsize=8)
    a1.set_title("thesis AMPC in the real-time loop, Python and exported C (Ts 0.1 s)")
    out.mkdir(parents=True, exist_ok=True)
    plotting.save_figure(fig, out / "codegen_ampc_realtime.png")
    plt.close(fig)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="wall-clock run length [s]")
    ap.add_argument("--out", default="out/codegen_ampc_realtime", help="output folder")
    a = ap.parse_args()
    main(a.duration, a.out)

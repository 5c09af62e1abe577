"""Sampling-time study: PI, MPC and AMPC at Ts 0.01 - 0.2 s on the rig (sections 5.2, 5.6).

Run: ``python studies/sampling_time.py [--duration S] [--out DIR]``. For each Ts in 0.01, 0.02,
0.05, 0.1 and 0.2 s, no load, thesis sine (95 +/- 25 mm, 0.2 Hz): the thesis PI gains (Kp 0.65,
Ki 12.12, Fig. 5.2 / 5.3); and an MPC and AMPC (Hp = Hu = 5, Q 1, R 0.1, the section 5.6
design) on a G3-structure ARX (na 2, nb 1, nk 1) identified on the rig at that Ts from a 60 s
valve PRBS +/- 10 V with 0.25 s bits (Eq. 4.16), in deviations about the data mean. Table: mean
/ max abs error [mm], median controller step time [ms], and the identified model's one-step and
5-step fit [%] on the second half of the PRBS record (thesis at 0.1 s: > 95 % one step,
< 80 % five steps, section 5.6.3). First the scorecard rows these figures stand beside
(``mm.thesis``: the thesis's identification protocol at Ts 0.1 s, a 12 s bit).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import configs, plotting
from mpc_muscle import experiments as ex
from mpc_muscle.ident import compare, fit_arx, prbs

ROWS = ("fig5.3-pi-ts0.1", "5.6.2-g3-one-step-fit", "5.6.5-five-step-fit",
        "eq5.49-g3-time-constant", "eq5.49-g3-dc-gain")
TS_LIST = (0.01, 0.02, 0.05, 0.1, 0.2)
PRBS_RECORD = 60.0   # [s]
BIT = 0.25           # PRBS bit period [s] (Eq. 4.16: T_r / 7)
THESIS = {("PI", 0.01): "1.588 / 4.370 (Table 5.2, Fig. 5.2)",
          ("PI", 0.1): "- (Fig. 5.3: degraded, 'cannot track')",
          ("MPC", 0.1): "- (Fig. 5.27 - 5.30: tracks, plots only)"}


def identify(Ts: float, record: float, seed: int = 1) -> tuple[Any, float, float]:
    """G3-structure ARX from a rig PRBS at ``Ts`` [s]: (model, one-step, 5-step fit [%])."""
    rig = mm.VirtualRig(Ts=Ts, seed=seed)
    n = round(record / Ts)
    u = prbs(n, bit_period=max(1, round(BIT / Ts)), levels=(-10.0, 10.0), seed=seed)
    y = [rig.reset().displacement]
    for v in u[:-1]:
        y.append(rig.step(float(v)).displacement)
    yy = np.array(y)
    half = n // 2
    model = fit_arx(u[:half], yy[:half], na=2, nb=1, nk=1, Ts=Ts, remove_mean=True,
                    name=f"rig ARX(2,1,1) Ts {Ts:g} s").model
    return model, compare(model, u[half:], yy[half:], 1), compare(model, u[half:], yy[half:], 5)


def main(duration: float = 30.0, out: str | Path = "out/sampling_time") -> dict[str, Any]:
    """Print the scorecard rows and the Ts table; write one tracking figure per controller."""
    card = mm.thesis.scorecard(rows=ROWS, context=mm.thesis.study_context(duration))
    print(card.table())
    rows: list[dict[str, Any]] = []
    skip = min(ex.SKIP, duration / 2)
    record = min(PRBS_RECORD, max(10.0, 2 * duration))
    ref = ex.thesis_sine(0.0)
    figs: dict[str, dict[str, Any]] = {}
    for Ts in TS_LIST:
        model, f1, f5 = identify(Ts, record)
        ctrls = {"PI": configs.resolve("PI", Ts=Ts).build(),
                 "MPC": mm.MPC(model, Hp=5, Q=1.0, R=0.1),
                 "AMPC": mm.AdaptiveMPC(model, Hp=5, Q=1.0, R=0.1)}
        for name, ctrl in ctrls.items():
            run = mm.simulate(mm.VirtualRig(Ts=Ts, seed=1), ctrl, ref, duration, seed=1)
            m = run.metrics(skip=skip)
            rows.append({"controller": name, "Ts": Ts, "mean": m["mean_abs_error"],
                         "max": m["max_abs_error"], "step_ms": 1e3 * m["step_time_median"],
                         "fit1": f1 if name != "PI" else math.nan,
                         "fit5": f5 if name != "PI" else math.nan,
                         "thesis": THESIS.get((name, Ts), "-")})
            figs.setdefault(name, {})[f"Ts {Ts:g} s"] = run
    for name, runs in figs.items():
        plotting.plot_tracking(runs, Path(out) / f"sampling_time_{name}", t_max=20.0,
                               title=f"{name} at several sampling periods, no load")
    print(f"\n{'controller':<10} {'Ts':>5} {'mean':>7} {'max':>7} {'step':>7} {'fit1 %':>7} "
          f"{'fit5 %':>7}  | thesis mean / max [mm]")
    for r in rows:
        print(f"{r['controller']:<10} {r['Ts']:>5g} {r['mean']:>7.2f} {r['max']:>7.2f} "
              f"{r['step_ms']:>7.3f} {r['fit1']:>7.1f} {r['fit5']:>7.1f}  | {r['thesis']}")
    print(f"Ts [s], errors [mm], step: median step time [ms]; fits of the ARX identified at Ts "
          f"(PRBS {record:g} s, bits {BIT:g} s), validation half; thesis at Ts 0.1 s: one-step "
          "> 95 %, 5-step < 80 %")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="out/sampling_time")
    a = ap.parse_args()
    main(a.duration, a.out)

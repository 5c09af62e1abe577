"""One-point AMPC (G2 + RLS) on a slowly drifting rig under 3.5 kg, long term (Fig. 5.20-5.24).

Run: ``python studies/one_point_ampc_long_term.py [--duration S] [--out DIR]``. The scorecard
row of Fig. 5.20 (``mm.thesis``), then the AMPC of section 5.5 over ``duration`` s: one
coincident point at Hp = 4 (Table 5.1, Ts 0.01 s; as the QP MPC with Hu = 1, Q = (0, 0, 0, 1),
R = 0, which is Eq. 5.13 with the +/- 10 V bounds), twin-g2 (G2 identified on the rig with the
thesis's protocol; the printed G2 is unstable) as theta(0), the thesis's estimator: RLS with a
rectangular window (5.5.2; 5 s = 500 samples, the thesis gives no length) and P(0) = 1e3 I
(``mm.thesis.thesis_rls``). The rig is time varying: the hanging load creeps from 3.5 to
4.5 kg over the run (``VirtualRig.set_load`` every sample), a stand-in for the slow changes
of rubber tube and sleeve the thesis names (section 5.5.4). Thesis sine under load (75 +/- 25
mm, 0.2 Hz). Table, for the first and the last 30 s: tracking error, the one-step-ahead
prediction of the running estimate (theta(k-1) phi(k), Fig. 5.23 / 5.24) against the
potentiometer as fit [%] and mean abs error [mm], the mean estimates (Fig. 5.22), and the
fixed-model one-point MPC for contrast.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

import mpc_muscle as mm
from mpc_muscle import plotting
from mpc_muscle.ident import fit_percent, regressors
from mpc_muscle.references import thesis_sine

TS = 0.01
HP = 4
LOAD_START, LOAD_END = 3.5, 4.5   # [kg]
WINDOW = 30.0                     # [s] (Fig. 5.23, 5.24)
ROWS = ("fig5.20-ampc-compensates-load",)
THETA_NAMES = ("theta1 (a1) [-]", "theta2 (a2) [-]", "theta3 (b1) [mm/V]", "theta4 (b2) [mm/V]")


class CreepingLoadRig:
    """A :class:`~mpc_muscle.rig.VirtualRig` whose load moves linearly over ``duration`` [s].

    The plant interface of :func:`mpc_muscle.simulate` (``Ts``, ``reset``, ``step``,
    ``state``); after each step the load is set to ``load0 + (load1 - load0) t / duration`` [kg].
    """

    def __init__(self, load0: float, load1: float, duration: float, seed: int = 1) -> None:
        self.rig = mm.VirtualRig(load_kg=load0, Ts=TS, seed=seed)
        self.Ts = self.rig.Ts
        self.load0, self.load1, self.duration = load0, load1, duration

    def reset(self, seed: int | None = None) -> Any:
        """Back to rest with the initial load (see ``VirtualRig.reset``)."""
        m = self.rig.reset(seed)
        self.rig.set_load(self.load0)
        return m

    def step(self, command: Any) -> Any:
        """One sample of the rig, then the load creeps on."""
        m = self.rig.step(command)
        frac = min(self.rig.t / self.duration, 1.0)
        self.rig.set_load(self.load0 + (self.load1 - self.load0) * frac)
        return m

    @property
    def state(self) -> Any:
        """The rig's true state."""
        return self.rig.state

    @property
    def load_kg(self) -> float:
        """The current load [kg]."""
        return float(self.rig.load_kg)


def one_point_ampc(g2: Any) -> mm.AdaptiveMPC:
    """Adaptive one-coincident-point MPC of section 5.5 (``g2`` initial, Hp 4, window RLS)."""
    Q = np.zeros(HP)
    Q[-1] = 1.0
    return mm.AdaptiveMPC(g2, Hp=HP, Hu=1, Q=Q, R=0.0, rls=mm.thesis.thesis_rls(g2))


def one_step_ahead(run: Any, model: Any) -> np.ndarray:
    """Return the running one-step prediction ``theta(k-1)^T phi(k)`` of l(k) [mm] (NaN: none)."""
    u = np.asarray(run.command) - model.u_op
    y = np.asarray(run.measured) - model.y_op
    Phi, _, k0 = regressors(u, y, model.na, model.nb, model.nk)
    yhat = np.full(y.size, np.nan)
    th = np.asarray(run.theta)[k0 - 1: y.size - 1]
    yhat[k0:] = np.einsum("ij,ij->i", Phi, th) + model.y_op
    return yhat


def main(duration: float = 300.0, out: str | Path = "out/ampc_long_term") -> dict[str, Any]:
    """Print the scorecard row, the first / last window table; write the figures."""
    ctx = mm.thesis.study_context(duration)
    card = mm.thesis.scorecard(rows=ROWS, context=ctx)
    print(card.table())
    out = Path(out)
    win = min(WINDOW, duration / 3)
    ref = thesis_sine(LOAD_START)
    g2 = mm.thesis.twin(ctx, "twin-g2")
    runs = {}
    for name, ctrl in (("AMPC one point", one_point_ampc(g2)),
                       ("MPC one point", mm.OneCoincidentMPC(g2, Hp=HP))):
        plant = CreepingLoadRig(LOAD_START, LOAD_END, duration)
        runs[name] = mm.simulate(plant, ctrl, ref, duration, seed=1)
    ampc = runs["AMPC one point"]
    yhat = one_step_ahead(ampc, g2)
    yhat_fixed = g2.predict_one_step(ampc.command, ampc.measured)
    t = ampc.t
    skip = min(mm.thesis.SKIP, duration / 6)
    windows = {"first": (t >= skip) & (t < skip + win), "last": t >= t[-1] - win}
    rows: list[dict[str, Any]] = []
    for wname, sel in windows.items():
        ok = sel & np.isfinite(yhat)
        for name, run in runs.items():
            r = {"controller": name, "window": wname,
                 "track": float(np.mean(np.abs(run.error[sel])))}
            if run is ampc:
                r["fit1"] = fit_percent(run.measured[ok], yhat[ok])
                r["err1"] = float(np.mean(np.abs(run.measured[ok] - yhat[ok])))
                r["fit1_g2"] = fit_percent(run.measured[ok], yhat_fixed[ok])
                r["theta"] = np.mean(run.theta[sel], axis=0).tolist()
            rows.append(r)
    plotting.plot_tracking(runs, out / "ampc_long_term", t_max=min(duration, 30.0),
                           title=f"one-point AMPC vs MPC, load {LOAD_START:g} -> {LOAD_END:g} kg "
                           "(Fig. 5.20)")
    plotting.plot_estimates(ampc, out / "ampc_long_term_theta", names=list(THETA_NAMES),
                            title=f"RLS estimates over {duration:g} s (Fig. 5.21, 5.22)")
    for wname, sel in windows.items():
        plotting.plot_compare(t[sel], ampc.measured[sel], {"one-step-ahead (RLS)": yhat[sel]},
                              out / f"ampc_one_step_{wname}.png",
                              title=f"one-step-ahead estimation, {wname} {win:g} s "
                              f"(Fig. {'5.23' if wname == 'first' else '5.24'})")
    print(f"\n{'controller':<15} {'window':<6} {'|r-l|':>7} {'fit1 %':>7} {'|e1|':>6} "
          f"{'G2 fit1':>8}  {'mean theta (a1, a2, b1, b2)':<32} | thesis")
    thesis = {"first": "- (Fig. 5.23: one-step estimate follows l)",
              "last": "- (Fig. 5.24: 'almost same' as first; theta changed, Fig. 5.22)"}
    for r in rows:
        if "fit1" in r:
            th = " ".join(f"{v:+.4f}" for v in r["theta"])
            print(f"{r['controller']:<15} {r['window']:<6} {r['track']:>7.2f} {r['fit1']:>7.2f} "
                  f"{r['err1']:>6.3f} {r['fit1_g2']:>8.2f}  {th:<32} | {thesis[r['window']]}")
        else:
            print(f"{r['controller']:<15} {r['window']:<6} {r['track']:>7.2f} {'':>7} {'':>6} "
                  f"{'':>8}  {'':<32} | -")
    th0 = np.asarray(rows[0]["theta"])
    th1 = np.asarray(rows[2]["theta"])
    print(f"[mm]; windows of {win:g} s; load {LOAD_START:g} -> {LOAD_END:g} kg over {duration:g} "
          f"s; |theta change| last - first = {np.round(np.abs(th1 - th0), 4).tolist()}; "
          f"G2 fit1: the fixed twin-g2's one-step fit in the same window")
    if math.isnan(float(rows[0]["fit1"])):
        print("(window too short for a one-step fit)")
    return {"rows": rows, "scorecard": card.rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--out", default="out/ampc_long_term")
    a = ap.parse_args()
    main(a.duration, a.out)

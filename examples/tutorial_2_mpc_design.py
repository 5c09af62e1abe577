""".. Tutorial 2: design and tune a model predictive controller.

Design and tune an MPC
======================

The MPC of the thesis (Eq. 5.39-5.52) predicts the displacement over ``Hp`` samples with a
model, and picks the next ``Hu`` valve commands that minimise the tracking error weighted by
``Q`` plus the command moves weighted by ``R``, within the valve's +/- 10 V. This tutorial
tunes ``Hp`` and ``R`` on the virtual rig (``studies/design_hp_r_sweep.py``), then compares
the constrained MPC, which solves a QP, with the unconstrained optimum clipped to the bounds
(``studies/constrained_vs_unconstrained.py``).
"""

# %%
# The model and one closed-loop run
# ---------------------------------
# G3 is the thesis's valve command -> displacement model (Ts = 0.1 s), identified about an
# operating point of 95 mm that the catalogue records. :func:`~mpc_muscle.simulate` runs a
# controller against a plant and returns a :class:`~mpc_muscle.Run` with the signals and
# :meth:`~mpc_muscle.Run.metrics` (errors after ``skip`` seconds of start-up).

import matplotlib.pyplot as plt
import numpy as np

import mpc_muscle as mm

g3 = mm.catalog.load("thesis-g3")
print(g3, "y_op =", g3.y_op, "mm")

duration, skip = 20.0, 5.0            # [s]; the studies run 30 s
sine = mm.experiments.thesis_sine(0.0)  # 0.2 Hz, 25 mm about 95 mm (no load)
run = mm.simulate(mm.VirtualRig(Ts=0.1, seed=1), mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1), sine,
                  duration, seed=1)
m = run.metrics(skip=skip)
print(f"Hp 5, R 0.1: mean |e| {m['mean_abs_error']:.2f} mm, max {m['max_abs_error']:.2f} mm, "
      f"step {m['step_time_median'] * 1e3:.3f} ms")

# %%
# A horizon x weight sweep, without load and with 3.5 kg
# ------------------------------------------------------
# Each point is a fresh rig and controller. A few hundred closed-loop steps per point take
# milliseconds, so the whole grid runs in a couple of seconds.

HPS = (2, 3, 5, 8, 12)
RS = (0.01, 0.1, 1.0)
LOADS = (0.0, 3.5)
err = np.zeros((len(LOADS), len(HPS), len(RS)))
for i, load in enumerate(LOADS):
    for j, Hp in enumerate(HPS):
        for k, R in enumerate(RS):
            ctrl = mm.MPC(g3, Hp=Hp, Hu=Hp, Q=1.0, R=R)
            rig = mm.VirtualRig(load_kg=load, Ts=0.1, seed=1)
            res = mm.simulate(rig, ctrl, mm.experiments.thesis_sine(load), duration, seed=1)
            err[i, j, k] = res.metrics(skip=skip)["mean_abs_error"]

for i, load in enumerate(LOADS):
    print(f"load {load:g} kg: mean |e| [mm]")
    print("   Hp " + " ".join(f"R={R:<6g}" for R in RS))
    for j, Hp in enumerate(HPS):
        print(f"{Hp:>5} " + " ".join(f"{err[i, j, k]:8.2f}" for k in range(len(RS))))

# %%
# Drawn as one panel per load: expensive moves (R = 1) follow the sine worst at every horizon,
# and every point is worse under 3.5 kg, where the no-load G3 mispredicts the loaded muscle and
# a longer horizon adds to that error (the thesis's motivation for the adaptive MPC, tutorial
# 3). The thesis design is Hp 4 or 5, R 0.1.

fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
for ax, i in zip(axes, range(len(LOADS)), strict=True):
    for k, R in enumerate(RS):
        ax.plot(HPS, err[i, :, k], "o-", label=f"R = {R:g}")
    ax.set_title(f"load {LOADS[i]:g} kg")
    ax.set_xlabel("prediction horizon Hp = Hu")
    ax.grid(alpha=0.3)
axes[0].set_ylabel("mean |r - l| [mm]")
axes[0].legend()
fig.tight_layout()

# %%
# The same grid as data: :mod:`mpc_muscle.sweep`
# ----------------------------------------------
# For larger grids, :func:`mpc_muscle.sweep.grid` writes the configurations as plain data and
# :func:`mpc_muscle.sweep.run_sweep` runs them on local worker processes (``jobs``), or a Dask
# cluster, with a timeout per configuration; ``mpc-muscle sweep --grid Hp=4,5 R=0.1,1`` is the
# command line. Two points of the grid above, in this process, give the same numbers:

configs = mm.sweep.grid(R=[0.1, 1.0], Hp=5, Hu=5, duration=duration, seed=1, skip=skip)
for row in mm.sweep.run_sweep(configs, jobs=1, progress=False):
    print(f"Hp {row['controller.Hp']}, R {row['controller.R']:g}: "
          f"mean |e| {row['mean_abs_error']:.2f} mm")

# %%
# Constrained against clipped
# ---------------------------
# With tighter input bounds the saturation is active often. ``constrained=True`` (default)
# solves the QP with the bounds; ``constrained=False`` computes the unconstrained optimum and
# clips its first move. At 0.3 Hz with ``|u| <= 5 V`` and 3 V (at 3 V the model can only just
# reach the sine's extremes, which :func:`~mpc_muscle.simulate` warns about):

fast = mm.experiments.thesis_sine(0.0, frequency=0.3)
runs = {}
for ub in (5.0, 3.0):
    for constrained in (True, False):
        ctrl = mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, u_min=-ub, u_max=ub,
                      constrained=constrained)
        r = mm.simulate(mm.VirtualRig(Ts=0.1, seed=1), ctrl, fast, duration, seed=1)
        runs[ub, constrained] = r
        mk = r.metrics(skip=skip)
        sat = np.mean(np.abs(r.command) >= ub - 1e-9)
        print(f"|u| <= {ub:g} V, {'constrained QP' if constrained else 'clipped':<14}: mean |e| "
              f"{mk['mean_abs_error']:5.2f} mm, max {mk['max_abs_error']:5.2f} mm, "
              f"saturated {100 * sat:3.0f} % of the steps")

fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
ax1.plot(runs[3.0, True].t, runs[3.0, True].reference, "k--", lw=1, label="reference")
for constrained in (True, False):
    r = runs[3.0, constrained]
    lab = "constrained QP" if constrained else "clipped"
    ax1.plot(r.t, r.measured, lw=1.1, label=lab)
    ax2.step(r.t, r.command, where="post", lw=1, label=lab)
ax1.set_title("MPC, |u| <= 3 V, 0.3 Hz sine, no load")
ax1.set_ylabel("displacement l [mm]")
ax1.legend(loc="lower right")
ax2.set_ylabel("command u [V]")
ax2.set_xlabel("time t [s]")
fig.tight_layout()

# %%
# With a nominal model that is not the rig, the QP's optimum is not the rig's either, so which
# of the two tracks better depends on the bound (:doc:`/findings`, "Other studies"). The
# constrained MPC's QP is solved exactly on the fast path when no bound is active, else by a
# certified OSQP / DAQP call (``solver=`` chooses; see :class:`mpc_muscle.controllers.MPC`).

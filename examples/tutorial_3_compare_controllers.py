""".. Tutorial 3: compare the thesis controllers with and without load.

Compare controllers with and without load
=========================================

The thesis compares PI, MPC with one coincident point, MPC, adaptive MPC and three On/Off valve
controllers on a 0.2 Hz sine, without load and with a 3.5 kg load (Tables 5.2 and 5.4).
:func:`mpc_muscle.experiments.compare` runs every one of them on the virtual rig, returns the
table and writes a tidy CSV, every run and the figures; ``mpc-muscle compare`` is the same on
the command line. What the rig reproduces of the thesis's findings, and why some differ:
:doc:`/findings`.
"""

# %%
# The configurations
# ------------------
# Each configuration is frozen data (:class:`mpc_muscle.configs.ControllerConfig`): a
# controller kind with the thesis's settings, its sampling period and the valves it needs
# (proportional, or On/Off).

import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import mpc_muscle as mm
from mpc_muscle import experiments

for name, conf in experiments.CONFIGURATIONS.items():
    print(f"{name:<14} Ts {conf.Ts:<5g} {conf.valves:<13} {conf.label}")

# %%
# Run the comparison
# ------------------
# 20 s per run here (the default is 30 s; the metrics leave out the first 5 s, the start from
# rest at 0 mm). Files go to a temporary folder: ``compare.csv`` (tidy, units in the header),
# ``compare.json`` and each run's CSV + JSON under ``runs/``. The two predictive On/Off
# controllers warn under load: the bottom of the loaded sine (50 mm) lies below what their
# no-load G4 can reach about its 95 mm operating point (53 mm at -10 V). That is the thesis's
# setting, kept as it is.

out = Path(tempfile.mkdtemp(prefix="mm_tutorial_compare_"))
result = experiments.compare(duration=20.0, out=out, loads=(0.0, 3.5), figures=False)
print(result.table())
print(f"{len(result.files)} files in the output folder, {result.wall_time:.1f} s")

# %%
# Mean absolute error by controller and load
# ------------------------------------------
# :meth:`~mpc_muscle.experiments.Comparison.to_dict` gives controller -> load -> metric, the
# object ``mpc-muscle compare --json`` prints.

table = result.to_dict()
names = list(table)
x = np.arange(len(names))
fig, ax = plt.subplots(figsize=(9, 3.6))
for i, load in enumerate(("0", "3.5")):
    ax.bar(x + (i - 0.5) * 0.38, [table[n][load]["mean_abs_error"] for n in names], 0.38,
           label=f"load {load} kg")
ax.set_xticks(x, names, rotation=20)
ax.set_ylabel("mean |r - l| [mm]")
ax.legend()
ax.grid(axis="y", alpha=0.3)
fig.tight_layout()

# %%
# Tracking under 3.5 kg
# ---------------------
# ``result.runs[(name, load)]`` holds every :class:`~mpc_muscle.Run`. The fixed-model MPC
# uses the no-load G3; the adaptive MPC re-estimates its model by recursive least squares
# every sample and so follows the load.

fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
first = result.runs[("MPC", 3.5)]
ax1.plot(first.t, first.reference, "k--", lw=1, label="reference")
for name in ("PI", "MPC", "AMPC"):
    run = result.runs[(name, 3.5)]
    ax1.plot(run.t, run.measured, lw=1.1, label=name)
    ax2.plot(run.t, run.command, lw=0.9, label=name)
ax1.set_ylabel("displacement l [mm]")
ax1.legend(loc="lower right", ncol=4)
ax2.set_ylabel("command u [V]")
ax2.set_xlabel("time t [s]")
ax1.set_xlim(0, 20)
fig.tight_layout()

# %%
# A saved run can be loaded again (:meth:`mpc_muscle.Run.load`) or read as an identification
# log (:func:`mpc_muscle.ident.read_log`, tutorial 1):

saved = mm.Run.load(out / "runs" / "AMPC_load3p5")
print(f"AMPC, 3.5 kg: {saved.t.size} samples, metrics "
      f"{ {k: round(v, 3) for k, v in saved.metrics(skip=5.0).items() if 'error' in k} }")
print(mm.ident.read_log(out / "runs" / "AMPC_load3p5.csv").meta)

# %%
# The command line
# ----------------
# ``mpc-muscle compare`` takes the same choices (``--duration``, ``--loads``,
# ``--controllers``, ``--out``, ``--json``, ``--no-figures``); it is called in-process here:

from mpc_muscle.cli import main  # noqa: E402

main(["compare", "--duration", "10", "--controllers", "PI", "AMPC", "--no-output", "-q"])

# %%
# Everything this tutorial wrote is in one temporary folder; remove it.

shutil.rmtree(out, ignore_errors=True)

""".. Tutorial 1: identify a model of the muscle from a rig log.

Identify a model from a log
===========================

A model for predictive control comes from data: excite the muscle with a pseudo-random binary
sequence (PRBS), log what it did, fit an ARX model by least squares and check it on data the
fit has not seen. Here the log comes from the virtual rig, so the tutorial runs anywhere; a log
from a real rig (CSV with units in the header, a saved run, a MAT file) is read the same way.

This is step (3) of ``studies/identification_workflow.py`` (thesis section 4.4): the pressure
-> displacement model G1, ARX(1, 1, 1), identified without load.
"""

# %%
# Make a log: a pressure PRBS on the virtual rig
# ----------------------------------------------
# :func:`~mpc_muscle.ident.prbs` gives a maximum-length sequence between two levels; a bit
# lasts ``bit_period`` samples. With ``mode="pressure"`` the rig takes the muscle pressure
# [MPa] as its input (the thesis's G1 experiment, Fig. 4.6). The rig is sampled every 0.1 s;
# 300 s of data take about two seconds to simulate.

import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import mpc_muscle as mm

Ts = 0.1                                  # sampling period [s]
n = 3000                                  # samples: 300 s
p = mm.prbs(n, bit_period=60, levels=(0.0, 0.25), seed=1)   # 6 s bits, 0 / 0.25 MPa

rig = mm.VirtualRig(Ts=Ts, mode="pressure", seed=1)
l = [rig.reset().displacement]            # l(0) at rest [mm]
for pk in p[:-1]:                         # p(k) is applied from t(k) to t(k+1)
    l.append(rig.step(float(pk)).displacement)
l = np.array(l)
print(f"{n} samples, displacement {l.min():.1f} .. {l.max():.1f} mm")

# %%
# Write it as a CSV log with units, and read it back
# --------------------------------------------------
# A rig log is any table with a time column and the channels; the units are written in the
# header and converted on reading: here time in milliseconds and pressure in kPa.
# :func:`~mpc_muscle.ident.read_log` returns a :class:`~mpc_muscle.ident.Log` with canonical
# channel names and units (``pressure`` [MPa], ``displacement`` [mm]) and checks that the
# time base is uniform (a gap or a NaN is an error that names the column and the row).

workdir = Path(tempfile.mkdtemp(prefix="mm_tutorial_ident_"))
t_ms = np.arange(n) * Ts * 1e3
np.savetxt(workdir / "prbs_log.csv", np.column_stack([t_ms, p * 1e3, l]), delimiter=",",
           header="t [ms],p [kPa],l [mm]", comments="", fmt="%.6g")

log = mm.ident.read_log(workdir / "prbs_log.csv")
print(f"Ts = {log.Ts:g} s, {len(log)} samples, channels {log.units}")
p_log, l_log = log.channel("pressure"), log.channel("displacement")

# %%
# Fit ARX(1, 1, 1) on the first half
# ----------------------------------
# :func:`~mpc_muscle.fit_arx` fits ``l(k) = a l(k-1) + b p(k-1)`` (orders na = 1, nb = 1,
# delay nk = 1) by least squares. The thesis found a pole 0.9356 and b = 67.22 mm/MPa for its
# muscle (Eq. 4.17); the virtual rig is a different muscle and gives its own numbers.

half = n // 2
fit = mm.fit_arx(p_log[:half], l_log[:half], na=1, nb=1, nk=1, Ts=log.Ts, input_unit="MPa",
                 name="G1 rig")
g1 = fit.model
print(g1)
print(f"pole {g1.poles[0].real:.4f}, DC gain {g1.dc_gain:.1f} mm/MPa, "
      f"one-step fit on the estimation data {fit.fit_percent:.1f} %")

# %%
# Validate on the second half
# ---------------------------
# :func:`~mpc_muscle.ident.compare` scores a model on new data as the NRMSE fit
# ``100 (1 - ||l - l_hat|| / ||l - mean l||)`` [%]: ``1`` predicts one step ahead from the
# measured past, ``None`` runs the model free from the first sample (the harder test: errors
# accumulate, and the rig's hysteresis is not in a linear model).

val_p, val_l = p_log[half:], l_log[half:]
for horizon, label in ((1, "one-step"), (10, "10-step"), (None, "free run")):
    print(f"{label:>9}: {mm.ident.compare(g1, val_p, val_l, horizon):6.1f} %")

# %%
# Choose the orders
# -----------------
# :func:`~mpc_muscle.ident.select_order` fits a grid of orders and ranks them by AIC, FPE and
# the validation fit. The criteria prefer (2, 2, 1), by about one percent of fit (95.95 vs 94.96 %
# one step, 90.00 vs 89.68 % on the validation half);
# the tutorial keeps the first-order G1 structure of the thesis (Eq. 4.17), whose single
# pole is what the hysteresis model of the next step builds on. Choose the larger model
# where the extra fit matters more than the structure.

sel = mm.ident.select_order(p_log[:half], l_log[:half], log.Ts, na=(1, 2), nb=(1, 2), nk=(1,),
                            validation=(val_p, val_l))
print(f"{'na':>2} {'nb':>2} {'nk':>2} {'AIC':>8} {'one-step [%]':>12} {'validation [%]':>14}")
for row in sel.rows:
    print(f"{row['na']:>2} {row['nb']:>2} {row['nk']:>2} {row['aic']:>8.3f} "
          f"{row['fit_one_step']:>12.2f} {row['fit_validation']:>14.2f}")
print("best by AIC:", sel.best_aic, "by validation:", sel.best_validation)

# %%
# The free run against the log
# ----------------------------
# The linear model follows the transients; where it departs from the rig is the
# displacement-pressure hysteresis of the muscle (see the :doc:`rig </api/rig>` page), which
# :func:`~mpc_muscle.ident.fit_hysteresis_arx` adds as a Bouc-Wen term (Eq. 4.25; steps (4)
# and (5) of the identification study).

t = log.t[half:] - log.t[half]
l_free = g1.simulate(val_p, y0=val_l[0])
fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
ax1.plot(t, val_l, "k", lw=1.2, label="rig (validation half)")
ax1.plot(t, l_free, "C1", lw=1.0, label="G1, free run")
ax1.set_ylabel("displacement l [mm]")
ax1.legend(loc="lower right")
ax2.step(t, val_p, "C0", where="post")
ax2.set_ylabel("pressure p [MPa]")
ax2.set_xlabel("time t [s]")
ax1.set_xlim(0, 120)
fig.tight_layout()

# %%
# Save the model as a catalogue entry
# -----------------------------------
# ``mpc_muscle.ident.export.write_model_toml`` writes the model as a catalogue entry
# (TOML) that :func:`mpc_muscle.catalog.load_file` reads back. From the command line the same
# fit is ``mpc-muscle identify prbs_log.csv --input p --na 1 --nb 1 --out DIR``.
#
# A log taken under a load says so in comment lines before its column header
# (``# load_kg = 3.5``, ``# Ts = 0.1``; ``mpc_muscle.ident.header``): ``identify`` writes that
# load into the TOML (``--load-kg KG`` overrides it). ``mm.record(rig, u)`` or
# ``mpc-muscle record --prbs --load-kg 3.5 --out DIR`` writes such a log from the virtual rig,
# and ``mpc-muscle calibrate A.csv:3.5 B.csv:0 --out DIR`` gives each log its own load. Any
# saved run is reproduced bit-identically by ``mm.rerun(path)`` / ``mpc-muscle rerun RUN.json``.

from mpc_muscle.ident.export import write_model_toml  # noqa: E402

toml = write_model_toml(workdir / "g1_rig.toml", g1, name="g1-rig",
                        source="tutorial 1: pressure PRBS on the virtual rig", input_name="p")
print(toml.read_text())
print(mm.catalog.load_file(toml)["g1-rig"])

# %%
# Everything this tutorial wrote is in one temporary folder; remove it.

shutil.rmtree(workdir, ignore_errors=True)

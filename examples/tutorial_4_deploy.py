""".. Tutorial 4: deploy a controller, in the real-time loop and as C.

Deploy: the real-time loop and C export
=======================================

On the rig a controller runs in a fixed-rate loop: read the sensors, compute the command,
write it to the valves, every ``Ts`` seconds, on time, and safely when anything goes wrong.
:class:`mpc_muscle.RealtimeLoop` is that loop (absolute deadlines, measurement and command
checks, a safe state on every fault, a JSON-lines log); :class:`mpc_muscle.RigIO` makes the
virtual rig an I/O device that advances with the loop's clock. For an embedded target,
:func:`mpc_muscle.codegen.export` writes a controller's step as self-contained C99.
"""

# %%
# The loop on a simulated clock
# -----------------------------
# A :class:`~mpc_muscle.realtime.SimulatedClock` makes the loop run as fast as the computer
# can while keeping its schedule in simulated time: the same code as on the wall clock, for
# tests and tutorials. The device and the loop share the clock.

import dataclasses
import json
import math
import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import mpc_muscle as mm
from mpc_muscle.exceptions import SolverError
from mpc_muscle.realtime import SimulatedClock

workdir = Path(tempfile.mkdtemp(prefix="mm_tutorial_deploy_"))
g3 = mm.catalog.load("thesis-g3")
sine = mm.experiments.thesis_sine(0.0)       # 0.2 Hz, 25 mm about 95 mm

clock = SimulatedClock()
io = mm.RigIO(mm.VirtualRig(Ts=0.1, seed=1), clock)
loop = mm.RealtimeLoop(io, mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1), sine, clock=clock,
                       log=workdir / "mpc_loop.jsonl")
rec = loop.run(200)                          # 200 periods of 0.1 s
stats = rec.deadline_stats()
print(f"{stats['steps']} periods, {stats['overruns']} overruns, faults {rec.fault_counts()}")

records = [json.loads(line) for line in (workdir / "mpc_loop.jsonl").read_text().splitlines()]
print(len(records), "log lines:", [r["type"] for r in records[:3]], "...", records[-1]["type"])
print("first step:", records[1])

# %%
# A sensor dropout
# ----------------
# A device that returns a NaN displacement for five periods. The loop flags each as a fault,
# commands the safe state (both valves closed, 0 V) in the same period, waits for
# ``recover_after`` good readings, resets the controller and carries on.


class DroppingRigIO(mm.RigIO):
    """A :class:`~mpc_muscle.RigIO` whose sensor reads NaN in periods 80 to 84."""

    def read(self):
        """Return the measurement, with a NaN displacement during the dropout."""
        m = super().read()
        return dataclasses.replace(m, displacement=math.nan) if 80 <= self.period <= 84 else m


clock = SimulatedClock()
io = DroppingRigIO(mm.VirtualRig(Ts=0.1, seed=1), clock)
rec = mm.RealtimeLoop(io, mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1), sine, clock=clock).run(200)
print("faults:", rec.fault_counts(), "first:", rec.faults[0])
print("recoveries (first good reading, resumed):", rec.recoveries)

t = rec.k * rec.Ts
fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
ax1.plot(t, sine(t), "k--", lw=1, label="reference")
ax1.plot(t, rec.measured, "C0", lw=1.1, label="measured (NaN: dropout)")
ax1.axvspan(8.0, 8.5, color="C3", alpha=0.15, label="sensor dropout")
ax1.set_ylabel("displacement l [mm]")
ax1.legend(loc="lower right")
ax2.step(t, rec.command, "C1", where="post", lw=1)
ax2.set_ylabel("applied command u [V]")
ax2.set_xlabel("time t [s]")
fig.tight_layout()

# %%
# Against the wall clock
# ----------------------
# :func:`mpc_muscle.run_realtime` wraps a plant in :class:`~mpc_muscle.RigIO` and runs the
# loop on a :class:`~mpc_muscle.realtime.MonotonicClock` (the default): here the thesis PI at
# 100 Hz for 2 s of real time. Lateness is how late the loop woke after each deadline; the
# watchdog thread commands the safe state if a write misses its deadline. On a real rig,
# :class:`~mpc_muscle.RigServer` runs the device in its own process, so a stalled interpreter
# cannot leave the valves open.

rec = mm.run_realtime(mm.VirtualRig(Ts=0.01, seed=1), mm.PI(kp=0.65, ki=12.12, Ts=0.01),
                      90.0, 200, seed=1)
st = rec.deadline_stats()
print(f"{st['steps']} periods, {st['overruns']} overruns; lateness mean "
      f"{st['lateness_mean'] * 1e6:.0f} us, p99 {st['lateness_p99'] * 1e6:.0f} us; compute "
      f"median {st['compute_median'] * 1e6:.0f} us")

# %%
# C export
# --------
# ``mm.codegen.export(controller, directory)`` writes ``NAME.h``, ``NAME.c`` (constant tables,
# fixed-size state, no allocation, no I/O in ``step``) and a timing harness;
# :meth:`~mpc_muscle.codegen.Export.compile` builds them with the system C compiler (a warning
# is an error) and returns a controller with the same ``step(y, r)`` / ``reset()`` as the
# Python one, so it runs in :func:`~mpc_muscle.simulate` and in the real-time loop. The
# compiled controller reads a reference preview of ``export.preview`` samples: pass it as
# ``preview=`` (the Python MPC's own ``Hp`` is not visible on the compiled one).
#
# Both sides solve the MPC's box QP exactly here (``solver="active-set"``), so they agree to
# rounding. This section runs when a C compiler is installed and the exporter accepts the
# controller; otherwise it says why it did not.

print("exportable:", mm.codegen.exportable())
mpc = mm.MPC(g3, Hp=5, Hu=5, Q=1.0, R=0.1, solver="active-set")   # the exact box QP
try:
    exported = mm.codegen.export(mpc, workdir / "c", name="mpc_g3")
    compiled = exported.compile()
except (ValueError, SolverError) as exc:   # no compiler, or a controller it cannot export
    compiled = None
    print("C export not run:", exc)

if compiled is not None:
    # the summary names the folder it wrote to: here a fresh temporary one, shown as workdir
    print(exported.summary().replace(str(workdir), "workdir"))
    print(compiled)
    header = exported.header.read_text().splitlines()
    print("\n".join(line for line in header if line.startswith(("void", "double", "size_t"))))
    run_py = mm.simulate(mm.VirtualRig(Ts=0.1, seed=1), mpc, sine, 20.0, seed=1)
    run_c = mm.simulate(mm.VirtualRig(Ts=0.1, seed=1), compiled, sine, 20.0, seed=1,
                        preview=exported.preview)
    print(f"largest command difference C - Python over {run_c.t.size} steps: "
          f"{np.max(np.abs(run_c.command - run_py.command)):.2e} V")
    compiled.reset()
    _, ns = compiled.bench(run_py.measured, np.array([sine(tk + 0.1 * np.arange(1, 6))
                                                      for tk in run_py.t]))
    print(f"C step: median {np.median(ns) / 1e3:.2f} us; Python step: median "
          f"{run_py.metrics()['step_time_median'] * 1e6:.1f} us")
    clock = SimulatedClock()
    rec = mm.RealtimeLoop(mm.RigIO(mm.VirtualRig(Ts=0.1, seed=1), clock), compiled, sine,
                          clock=clock, preview=exported.preview).run(200)
    print("compiled MPC in the loop:", rec.deadline_stats()["steps"], "periods, faults",
          rec.fault_counts())

# %%
# Everything this tutorial wrote is in one temporary folder; remove it.

shutil.rmtree(workdir, ignore_errors=True)

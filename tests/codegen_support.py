"""Shared by the code-generation tests: compile an exported controller, run C and Python in
lockstep on the virtual rig, and feed both the same absurd measurements."""

from __future__ import annotations

import math
import shutil

import numpy as np

import mpc_muscle as mm
from mpc_muscle.valve_mode import ValveMode

HAVE_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
try:      # the benchmarks import this module too, without pytest
    import pytest

    needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler (cc / gcc / clang) on PATH")
except ImportError:  # pragma: no cover
    pass

#: measurements a sensor fault can produce: NaN, infinities, absurd magnitudes
ABSURD = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e7, -2e6)


def compiled(ctrl, tmp_path, name=None):
    """Export ``ctrl`` into ``tmp_path`` and compile it (warnings are errors)."""
    return mm.codegen.export(ctrl, tmp_path, name=name).compile()


def reference_signal(n, Ts, seed=0, lo=10.0, hi=120.0, hold_s=3.0):
    """Random piecewise-constant levels [mm] plus a thesis sine, ``n`` samples."""
    rng = np.random.default_rng(seed)
    hold = max(1, int(round(hold_s / Ts)))
    levels = np.repeat(rng.uniform(lo, hi, n // hold + 1), hold)[:n]
    t = np.arange(n) * Ts
    sine = 95 + 25 * np.sin(2 * np.pi * 0.2 * t)
    return np.where((np.arange(n) // (4 * hold)) % 2 == 0, levels, sine)


def lockstep(py, c, n=10_000, load_kg=0.0, seed=0, valves="proportional", preview=1,
             bad_every=0, each=None):
    """Run the rig with the Python controller's commands; step C on the same measurements.

    Returns ``(u_py, u_c, statuses_py, statuses_c)``; for On/Off the commands are the modes'
    values. ``bad_every > 0`` replaces every that many measurements with an absurd one;
    ``each(py, c)`` is called after both steps of every sample (to collect diagnostics).
    """
    rig = mm.VirtualRig(load_kg=load_kg, Ts=py.Ts, valves=valves, seed=seed)
    m = rig.reset()
    ref = reference_signal(n + preview + 1, py.Ts, seed)
    upy, uc, spy, sc = [], [], [], []
    for k in range(n):
        y = m.displacement
        if bad_every and k % bad_every == bad_every - 1:
            y = ABSURD[(k // bad_every) % len(ABSURD)]
        r = ref[k + 1: k + 1 + preview]
        a = py.step(y, r)
        b = c.step(y, r)
        upy.append(a.value if isinstance(a, ValveMode) else a)
        uc.append(b.value if isinstance(b, ValveMode) else b)
        spy.append(py.info.status)
        sc.append(c.info.status)
        if each is not None:
            each(py, c)
        m = rig.step(a)
    return upy, uc, spy, sc
